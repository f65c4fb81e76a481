"""A parametric jacket-like top: the vest's body with a sleeve sewn into each armhole."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from robodress.cloth.body import BodySpec, make_body
from robodress.cloth.feature import Feature
from robodress.cloth.garment import Garment
from robodress.cloth.mesh_ops import directed_edges
from robodress.cloth.tube import stitch_rings
from robodress.errors import ConfigError


def make_jacket(
    width: float = 0.34,
    depth: float = 0.22,
    length: float = 0.55,
    neck_radius: float = 0.075,
    armhole_radius: float = 0.08,
    sleeve_length: float = 0.5,
    cuff_radius: float = 0.055,
    sleeve_drop_deg: float = 40.0,
    n_vertices: int = 3000,
    interior_depth: float = 0.09,
    name: str = "jacket",
) -> Garment:
    """A top in its own frame: z up, hem ring in z = 0, +x toward the wearer's left.

    The sleeves leave the armholes outward (+-x) and ``sleeve_drop_deg`` downward,
    narrowing from the armhole to ``cuff_radius``. Features: ``collar``, ``hem``,
    ``left_cuff``, ``right_cuff`` (boundary); ``left_armhole``, ``right_armhole``
    (interior: the seams where the sleeves are sewn in); ``left_armhole_target``,
    ``right_armhole_target`` (interior rings ``interior_depth`` inside each sleeve,
    opening the armhole seam: alignment's geodesic sources for the seed's jacket).

    Args:
        width: Chest width [m].
        depth: Chest depth, front to back [m].
        length: Hem to collar [m].
        neck_radius: Collar radius [m].
        armhole_radius: Armhole radius [m].
        sleeve_length: Armhole centre to cuff along the sleeve [m].
        cuff_radius: Cuff radius [m].
        sleeve_drop_deg: Sleeve axis angle below horizontal [deg].
        n_vertices: Target number of vertices (about 600 to 6000).
        interior_depth: Depth of the sleeve target rings from the armhole seam [m].
        name: Garment name.

    Raises:
        ConfigError: On sizes that do not fit together.
    """
    if not 0.0 < interior_depth < sleeve_length:
        raise ConfigError(
            None, "interior_depth", f"must be in (0, sleeve_length), got {interior_depth}"
        )
    if n_vertices < 300:
        raise ConfigError(None, "n_vertices", f"need at least 300, got {n_vertices}")
    for key, value in (("cuff_radius", cuff_radius), ("sleeve_length", sleeve_length)):
        if not value > 0.0:
            raise ConfigError(None, key, f"must be > 0, got {value}")
    spec = BodySpec(width, depth, length, neck_radius, 0.15 * length, armhole_radius, 0.03)
    spec.check()
    sleeve_area = 2.0 * math.pi * 0.5 * (armhole_radius + cuff_radius) * sleeve_length
    spacing = math.sqrt(2.0 * (spec.area + 2.0 * sleeve_area) / (math.sqrt(3.0) * n_vertices))
    for _ in range(3):  # the sleeves' rings inherit the seam's vertex count: correct once
        garment = _build(
            spec, spacing, sleeve_length, cuff_radius, sleeve_drop_deg, interior_depth, name
        )
        ratio = garment.n_vertices / n_vertices
        if abs(ratio - 1.0) < 0.1:
            break
        spacing *= math.sqrt(ratio)
    return garment


def _build(
    spec: BodySpec,
    spacing: float,
    sleeve_length: float,
    cuff_radius: float,
    sleeve_drop_deg: float,
    interior_depth: float,
    name: str,
) -> Garment:
    body = make_body(spec, spacing)
    vertices = [body.vertices]
    faces = [body.faces]
    count = len(body.vertices)
    features: dict[str, Feature] = {
        "collar": Feature("collar", "boundary", body.loops["collar"]),
        "hem": Feature("hem", "boundary", body.loops["hem"]),
    }
    drop = math.radians(sleeve_drop_deg)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        seam = body.loops[f"{side}_armhole"]
        axis = np.array([sign * math.cos(drop), 0.0, -math.sin(drop)])
        v, f, cuff, target = _sleeve(
            body.vertices,
            body.faces,
            seam,
            axis,
            sleeve_length,
            cuff_radius,
            interior_depth,
            count,
            spacing,
        )
        vertices.append(v)
        faces.append(f)
        count += len(v)
        features[f"{side}_armhole"] = Feature(f"{side}_armhole", "interior", seam)
        features[f"{side}_cuff"] = Feature(f"{side}_cuff", "boundary", cuff)
        key = f"{side}_armhole_target"
        features[key] = Feature(key, "interior", target, f"{side}_armhole")
    return Garment(np.concatenate(vertices), np.concatenate(faces), features, name)


def _sleeve(
    body: NDArray[np.float64],
    body_faces: NDArray[np.int64],
    seam: NDArray[np.int64],
    axis: NDArray[np.float64],
    length: float,
    cuff_radius: float,
    target_depth: float,
    first_index: int,
    spacing: float,
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """A tube from the body's armhole loop out along ``axis``.

    Ring 0 is the seam itself; the rings blend from its shape to circles about the
    axis within the first third of the sleeve and alternate half-step offsets.

    Returns:
        New vertices (r k, 3), faces, the cuff loop and the target loop (new indices).
    """
    centre = body[seam].mean(axis=0)
    k = len(seam)
    u = np.cross(axis, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(axis, u)
    rel = body[seam] - centre
    phi = np.unwrap(np.arctan2(rel @ w, rel @ u))
    if phi[-1] < phi[0]:  # run the rings counter-clockwise about the axis
        seam = seam[::-1]
        rel = rel[::-1]
        phi = np.unwrap(np.arctan2(rel @ w, rel @ u))
    step = np.diff(np.r_[phi, phi[0] + 2.0 * np.pi])
    seam_radius = float(np.linalg.norm(rel, axis=1).mean())
    h = math.sqrt(3.0) / 2.0 * 2.0 * math.pi * seam_radius / k
    n_a = max(1, round(target_depth / h))
    n_b = max(1, round((length - target_depth) / h))
    s = np.r_[
        np.linspace(0.0, target_depth, n_a + 1), np.linspace(target_depth, length, n_b + 1)[1:]
    ]
    rings = []
    for j, sj in enumerate(s[1:], start=1):
        ang = phi + 0.5 * (j % 2) * step
        radius = seam_radius + (cuff_radius - seam_radius) * sj / length
        circle = centre + sj * axis + radius * (np.outer(np.cos(ang), u) + np.outer(np.sin(ang), w))
        blend = min(1.0, sj / (length / 3.0))
        seam_shape = np.interp(ang, np.r_[phi, phi[0] + 2 * np.pi], np.r_[rel @ u, rel[0] @ u])
        seam_shape_w = np.interp(ang, np.r_[phi, phi[0] + 2 * np.pi], np.r_[rel @ w, rel[0] @ w])
        along = np.interp(ang, np.r_[phi, phi[0] + 2 * np.pi], np.r_[rel @ axis, rel[0] @ axis])
        seam_like = centre + sj * axis + np.outer(seam_shape, u) + np.outer(seam_shape_w, w)
        seam_like += np.outer(along, axis)
        rings.append((1.0 - blend) * seam_like + blend * circle)
    vertices = np.concatenate(rings)
    ring_index = [seam] + [first_index + j * k + np.arange(k) for j in range(len(rings))]
    faces = np.concatenate(
        [
            stitch_rings(ring_index[j], ring_index[j + 1], 0.5 if (j % 2 == 0) else -0.5)
            for j in range(len(ring_index) - 1)
        ]
    )
    # the sleeve must run each seam edge opposite to the body's face there
    body_dir = {(int(a), int(b)) for a, b in directed_edges(body_faces)}
    a, b = int(seam[0]), int(seam[1])
    sleeve_dir = {(int(x), int(y)) for x, y in directed_edges(faces[: 2 * k])}
    if ((a, b) in body_dir and (a, b) in sleeve_dir) or (
        (b, a) in body_dir and (b, a) in sleeve_dir
    ):
        faces = faces[:, ::-1]
    return vertices, faces, ring_index[-1], ring_index[n_a]
