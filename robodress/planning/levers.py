"""Bounds on how far a sphere centre moves when a joint turns.

For a hinge j and a point on its downstream chain, the point's speed due to
j is |qdot_j| times its distance from j's axis. That distance changes with the
joints in between, so it is bounded by the exact distance of the first rigid
segment from the axis plus the lengths of the later segments (triangle
inequality). Summed over joints this bounds the motion of any point, and of the
distance between two spheres, along any joint-space segment: the basis of the
conservative edge checks in :mod:`robodress.planning.motion`.
"""

from __future__ import annotations

import numpy as np

from robodress.planning.fk_batch import BatchSphereFK


def _chain(fk: BatchSphereFK, body: int) -> list:
    """Steps from the root to ``body``: a list of _BodyStep."""
    by_body = {s.body: s for s in fk.steps}
    out = []
    b = body
    while b in by_body:
        step = by_body[b]
        out.append(step)
        b = step.parent
    return out[::-1]


def sphere_levers(fk: BatchSphereFK) -> np.ndarray:
    """Upper bounds on each sphere centre's distance from each active joint's axis [m].

    Returns:
        Shape (ns, d), zero where the joint does not move the sphere (and for fixed spheres).
    """
    sph = fk.rig.spheres
    out = np.zeros((len(sph.radii), len(fk.joints)))
    for slot, s in enumerate(fk.moving):
        # Alternate the chain as [rotation, vector after it, rotation, vector, ...]; each
        # vector (in the frame after its rotation) runs to the next rotation's anchor.
        items: list[tuple] = []
        for step in _chain(fk, int(sph.body_ids[s])):
            for i, rot in enumerate(step.rotations):
                items.append(("t", step.raw[i][1]))
                items.append(("r", rot))
            if not step.rotations:
                items.append(("t", step.raw[0][1]))
        items.append(("t", fk.local[slot]))
        vectors: list[np.ndarray] = []
        rots: list = []
        for kind, val in items:
            if kind == "r":
                rots.append((val, len(vectors)))
            elif val is not None and rots:
                vectors.append(np.asarray(val, dtype=float))
        norms = np.array([np.linalg.norm(v) for v in vectors])
        for rot, first in rots:
            if first >= len(vectors):
                continue
            v = vectors[first]
            perp = v - np.dot(v, rot.axis) * rot.axis
            out[s, rot.col] = np.linalg.norm(perp) + norms[first + 1 :].sum()
    return out
