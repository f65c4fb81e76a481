"""A parametric sleeve: an open tube with armhole, cuff and an interior target ring."""

from __future__ import annotations

import numpy as np

from robodress.cloth.feature import Feature
from robodress.cloth.garment import Garment
from robodress.cloth.tube import ring_count, ring_spacing, ring_stations, stitch_stack
from robodress.errors import ConfigError


def make_sleeve(
    radius: float = 0.06,
    length: float = 0.45,
    cuff_radius: float | None = None,
    n_vertices: int = 500,
    interior_depth: float = 0.09,
    name: str = "sleeve",
) -> Garment:
    """An open tube in its own frame, armhole at the origin, running down local -z.

    The armhole ring lies in z = 0 centred on the origin, the cuff ring at
    z = -length; the radius varies linearly from ``radius`` to ``cuff_radius``. Rings
    are rotated by half a step from one to the next (near-equilateral triangles); a
    ring lies exactly at z = -interior_depth and is the ``armhole_target`` feature.

    Features: ``armhole`` and ``cuff`` (boundary) and ``armhole_target`` (interior,
    opening ``armhole``). All loops run counter-clockwise about +z.

    Args:
        radius: Armhole radius [m].
        length: Sleeve length [m].
        cuff_radius: Cuff radius [m]; None means ``radius``.
        n_vertices: Target number of vertices (about 300 to 6000).
        interior_depth: Depth of the target ring inside the armhole [m],
            0 < interior_depth < length.
        name: Garment name.

    Raises:
        ConfigError: On non-positive sizes or a target ring outside the sleeve.
    """
    cuff_radius = radius if cuff_radius is None else cuff_radius
    _check_positive(radius=radius, length=length, cuff_radius=cuff_radius)
    if not 0.0 < interior_depth < length:
        raise ConfigError(
            None, "interior_depth", f"must be in (0, length={length}), got {interior_depth}"
        )
    if n_vertices < 30:
        raise ConfigError(None, "n_vertices", f"need at least 30, got {n_vertices}")
    mean_radius = 0.5 * (radius + cuff_radius)
    k = ring_count(n_vertices, length, mean_radius)
    z = ring_stations(
        [(0.0, -interior_depth), (-interior_depth, -length)], ring_spacing(k, mean_radius)
    )
    r = radius + (cuff_radius - radius) * (-z / length)
    offsets = 0.5 * (np.arange(len(z)) % 2)
    theta = 2.0 * np.pi * (np.arange(k)[None, :] + offsets[:, None]) / k
    zz = np.broadcast_to(z[:, None], theta.shape)
    vertices = np.stack([r[:, None] * np.cos(theta), r[:, None] * np.sin(theta), zz], axis=-1)
    vertices = vertices.reshape(-1, 3)
    rings = np.arange(len(z) * k).reshape(len(z), k)
    faces = stitch_stack(rings, offsets)
    target = int(np.argmin(np.abs(z + interior_depth)))
    features = {
        "armhole": Feature("armhole", "boundary", rings[0]),
        "cuff": Feature("cuff", "boundary", rings[-1]),
        "armhole_target": Feature("armhole_target", "interior", rings[target], "armhole"),
    }
    return Garment(vertices, faces, features, name)


def _check_positive(**values: float) -> None:
    for key, value in values.items():
        if not value > 0.0:
            raise ConfigError(None, key, f"must be > 0, got {value}")
