"""Helpers shared by the planning tests."""

import mujoco
import numpy as np


def dense(path: np.ndarray, step: float = 0.005) -> np.ndarray:
    """States along a polyline with no joint moving more than ``step`` between them."""
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.abs(b - a).max() / step)))
        seg = a + np.linspace(0, 1, n + 1)[1:, None] * (b - a)
        seg[-1] = b
        out.append(seg)
    return np.concatenate(out)


def with_obstacles(rig, obstacles):
    """The rig's model plus the obstacle spheres as a static body appended last."""
    spec = mujoco.MjSpec.from_file(str(rig.path))
    body = spec.worldbody.add_body(name="mannequin")
    for c, r in zip(obstacles.centers, obstacles.radii):
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[r, 0, 0], pos=c)
    m = spec.compile()
    first = m.body_geomadr[m.nbody - 1]
    return m, list(range(first, first + len(obstacles.radii)))


def mujoco_min_distance(rig, Q, obstacles=None):
    """Smallest mj_geomDistance over the rig's sphere pairs (+ obstacles) at each state."""
    if obstacles is None:
        m, obs = rig.mj_model, []
    else:
        m, obs = with_obstacles(rig, obstacles)
    d = mujoco.MjData(m)
    g = [int(x) for x in rig.spheres.geom_ids]
    pairs = [(g[i], g[j]) for i, j in rig.spheres.pairs] + [(a, o) for a in g for o in obs]
    out = np.empty(len(Q))
    for k, q in enumerate(Q):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        out[k] = min(mujoco.mj_geomDistance(m, d, a, b, 1.0, None) for a, b in pairs)
    return out
