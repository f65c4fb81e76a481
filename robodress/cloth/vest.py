"""A parametric vest: body tube with collar, hem, two armholes and targets around them."""

from __future__ import annotations

import math

from robodress.cloth.body import BodySpec, make_body
from robodress.cloth.feature import Feature
from robodress.cloth.garment import Garment
from robodress.errors import ConfigError


def make_vest(
    width: float = 0.34,
    depth: float = 0.22,
    length: float = 0.55,
    neck_radius: float = 0.075,
    armhole_radius: float = 0.08,
    n_vertices: int = 2000,
    interior_depth: float = 0.05,
    name: str = "vest",
) -> Garment:
    """A vest in its own frame: z up, hem ring in z = 0, +x toward the wearer's left.

    Features: ``hem``, ``collar``, ``left_armhole``, ``right_armhole`` (boundary) and
    ``left_armhole_target``, ``right_armhole_target`` (interior rings on the body at
    ``interior_depth`` around each armhole, opening the armhole).

    Args:
        width: Chest width [m].
        depth: Chest depth, front to back [m].
        length: Hem to collar [m].
        neck_radius: Collar radius [m].
        armhole_radius: Armhole radius [m] (circumference / 2 pi).
        n_vertices: Target number of vertices (about 300 to 6000).
        interior_depth: Distance of the target rings from the armholes [m].
        name: Garment name.

    Raises:
        ConfigError: On sizes that do not fit together.
    """
    spec = BodySpec(
        width, depth, length, neck_radius, 0.15 * length, armhole_radius, interior_depth
    )
    if n_vertices < 100:
        raise ConfigError(None, "n_vertices", f"need at least 100, got {n_vertices}")
    spec.check()
    spacing = math.sqrt(2.0 * spec.area / (math.sqrt(3.0) * n_vertices))
    body = make_body(spec, spacing)
    features = {}
    for key, loop in body.loops.items():
        if key.endswith("_target"):
            features[key] = Feature(key, "interior", loop, key.removesuffix("_target"))
        else:
            features[key] = Feature(key, "boundary", loop)
    return Garment(body.vertices, body.faces, features, name)
