"""A CPU depth renderer of triangles and capsules (pure numpy, no GL).

It gives the twin's depth camera an image without any GL backend: triangles (the cloth)
are z-buffered pixel by pixel inside their bounding boxes, capsules and spheres (the
body's collision shapes) are ray-cast analytically. Depth is the optical-frame z
(see :mod:`robodress.perception.camera`); 0 = nothing within ``max_depth``.
"""

from __future__ import annotations

import numpy as np

from robodress.perception.camera import pixel_rays

#: Triangles closer than this to the camera plane are dropped [m].
NEAR = 0.02
#: Cap on candidate pixels per call (a triangle filling the view would need them all).
MAX_CANDIDATES = 4_000_000


def to_optical(points_world: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
    """World points in the optical frame. Shape (n, 3)."""
    R, t = T_world_camera[:3, :3], T_world_camera[:3, 3]
    return (np.asarray(points_world, float) - t) @ R


def rasterize_triangles(
    depth: np.ndarray, K: np.ndarray, vertices_cam: np.ndarray, faces: np.ndarray
) -> None:
    """Z-buffer triangles into ``depth`` (in place; ``inf`` where empty).

    Args:
        depth: Current depth buffer [m], shape (h, w), ``inf`` for no surface yet.
        K: Intrinsics, shape (3, 3).
        vertices_cam: Vertices in the optical frame [m], shape (n, 3).
        faces: Triangles, shape (m, 3); both sides are visible.
    """
    h, w = depth.shape
    frag = _fragments(h, w, K, vertices_cam, faces)
    if frag is not None:
        _, px, py, z, _ = frag
        np.minimum.at(depth.reshape(-1), py * w + px, z)


def rasterize_surface(
    height: int, width: int, K: np.ndarray, vertices_cam: np.ndarray, faces: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The nearest triangle at every pixel and where on it the pixel's ray lands.

    Args:
        height: Image height [px].
        width: Image width [px].
        K: Intrinsics, shape (3, 3).
        vertices_cam: Vertices in the optical frame [m], shape (n, 3).
        faces: Triangles, shape (m, 3).

    Returns:
        depth: Nearest depth [m], shape (h, w), ``inf`` where no triangle is.
        face: Index of the nearest triangle, shape (h, w), -1 where none is.
        bary: Barycentric weights of the pixel's point on it, shape (h, w, 3).
    """
    depth = np.full((height, width), np.inf)
    face = np.full((height, width), -1, dtype=np.int64)
    bary = np.zeros((height, width, 3))
    frag = _fragments(height, width, K, vertices_cam, faces)
    if frag is None:
        return depth, face, bary
    f_id, px, py, z, b = frag
    pix = py * width + px
    order = np.lexsort((z, pix))  # by pixel, nearest first
    first = order[np.r_[True, pix[order][1:] != pix[order][:-1]]]
    first = first[np.isfinite(z[first])]
    depth.reshape(-1)[pix[first]] = z[first]
    face.reshape(-1)[pix[first]] = f_id[first]
    bary.reshape(-1, 3)[pix[first]] = b[first]
    return depth, face, bary


def _fragments(
    h: int, w: int, K: np.ndarray, vertices_cam: np.ndarray, faces: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Every (triangle, pixel) pair whose pixel centre the triangle covers.

    Returns:
        (face index (k,), px (k,), py (k,), depth z (k,) [m] (inf behind the near
        plane), barycentric weights (k, 3)), or None when no triangle covers a pixel.
    """
    faces = np.asarray(faces, dtype=np.int64)
    tri = vertices_cam[faces]  # (m, 3, 3)
    keep = np.all(tri[:, :, 2] > NEAR, axis=1)
    f_idx = np.flatnonzero(keep)
    tri = tri[keep]
    if len(tri) == 0:
        return None
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    u = fx * tri[:, :, 0] / tri[:, :, 2] + cx
    v = fy * tri[:, :, 1] / tri[:, :, 2] + cy
    u0 = np.clip(np.ceil(u.min(axis=1)), 0, w).astype(np.int64)
    u1 = np.clip(np.floor(u.max(axis=1)), -1, w - 1).astype(np.int64)
    v0 = np.clip(np.ceil(v.min(axis=1)), 0, h).astype(np.int64)
    v1 = np.clip(np.floor(v.max(axis=1)), -1, h - 1).astype(np.int64)
    bw, bh = u1 - u0 + 1, v1 - v0 + 1
    visible = (bw > 0) & (bh > 0)
    if not visible.any():
        return None
    f_idx, tri, u, v, u0, v0, bw, bh = (a[visible] for a in (f_idx, tri, u, v, u0, v0, bw, bh))
    counts = bw * bh
    total = int(counts.sum())
    if total > MAX_CANDIDATES:
        order = np.argsort(counts)
        keep_n = int(np.searchsorted(np.cumsum(counts[order]), MAX_CANDIDATES))
        sel = order[:keep_n]
        f_idx, tri, u, v, u0, v0, bw, bh, counts = (
            a[sel] for a in (f_idx, tri, u, v, u0, v0, bw, bh, counts)
        )
        total = int(counts.sum())
    t_id = np.repeat(np.arange(len(tri)), counts)
    start = np.repeat(np.cumsum(counts) - counts, counts)
    local = np.arange(total) - start
    px = u0[t_id] + local % bw[t_id]
    py = v0[t_id] + local // bw[t_id]
    # inside test with 2-D edge functions (either winding)
    ua, va = u[t_id], v[t_id]
    e = []
    for a, b in ((0, 1), (1, 2), (2, 0)):
        e.append((ua[:, b] - ua[:, a]) * (py - va[:, a]) - (va[:, b] - va[:, a]) * (px - ua[:, a]))
    e0, e1, e2 = e
    inside = ((e0 >= 0) & (e1 >= 0) & (e2 >= 0)) | ((e0 <= 0) & (e1 <= 0) & (e2 <= 0))
    t_id, px, py = t_id[inside], px[inside], py[inside]
    e0, e1, e2 = e0[inside], e1[inside], e2[inside]
    if len(t_id) == 0:
        return None
    # exact depth: the pixel ray (z = 1) meets the triangle's plane
    p0 = tri[:, 0]
    n = np.cross(tri[:, 1] - p0, tri[:, 2] - p0)
    d = np.stack([(px - cx) / fx, (py - cy) / fy, np.ones(len(px))], axis=1)
    denom = np.einsum("ij,ij->i", n[t_id], d)
    num = np.einsum("ij,ij->i", n[t_id], p0[t_id])
    ok = np.abs(denom) > 1e-12
    z = np.where(ok, num / np.where(ok, denom, 1.0), np.inf)
    z = np.where(z > NEAR, z, np.inf)
    # barycentrics of the 3-D point (perspective-correct): the edge function opposite a
    # corner, over the triangle's, weighted by 1 / z at the corners
    opposite = np.stack([e1, e2, e0], axis=1) / tri[t_id, :, 2]
    total_w = opposite.sum(axis=1, keepdims=True)
    bary = opposite / np.where(np.abs(total_w) > 1e-12, total_w, 1.0)
    return f_idx[t_id], px, py, z, bary


def raycast_capsules(
    depth: np.ndarray,
    K: np.ndarray,
    capsules_cam: list[tuple[np.ndarray, np.ndarray, float]],
) -> None:
    """Ray-cast capsules (p0, p1, radius) in the optical frame into ``depth`` (in place).

    A capsule with ``p0 == p1`` is a sphere.
    """
    h, w = depth.shape
    rays = pixel_rays(K, w, h).reshape(-1, 3)
    norm = np.linalg.norm(rays, axis=1)
    rd = rays / norm[:, None]
    flat = depth.reshape(-1)
    for a, b, r in capsules_cam:
        t = _ray_capsule(rd, np.asarray(a, float), np.asarray(b, float), float(r))
        z = t * rd[:, 2]
        hit = np.isfinite(t) & (z > NEAR)
        np.minimum(flat, np.where(hit, z, np.inf), out=flat)


def _ray_sphere(rd: np.ndarray, center: np.ndarray, r: float) -> np.ndarray:
    oc = -center  # rays start at the optical centre (origin)
    b = rd @ oc
    c = oc @ oc - r * r
    disc = b * b - c
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    return np.where((disc >= 0) & (t > 0), t, np.inf)


def _ray_capsule(rd: np.ndarray, a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    """Distance along unit rays from the origin to a capsule; inf = miss. Shape (n,)."""
    ba = b - a
    baba = float(ba @ ba)
    if baba < 1e-16:
        return _ray_sphere(rd, a, r)
    oa = -a
    bard = rd @ ba
    baoa = float(ba @ oa)
    rdoa = rd @ oa
    oaoa = float(oa @ oa)
    qa = baba - bard * bard
    qb = baba * rdoa - baoa * bard
    qc = baba * oaoa - baoa * baoa - r * r * baba
    disc = qb * qb - qa * qc
    with np.errstate(divide="ignore", invalid="ignore"):
        t_side = (-qb - np.sqrt(np.maximum(disc, 0.0))) / qa
    y = baoa + t_side * bard
    side = (disc >= 0) & (qa > 1e-12) & (y > 0) & (y < baba) & (t_side > 0)
    t_caps = np.minimum(_ray_sphere(rd, a, r), _ray_sphere(rd, b, r))
    return np.where(side, np.minimum(t_side, t_caps), t_caps)


def render_depth(
    K: np.ndarray,
    T_world_camera: np.ndarray,
    width: int,
    height: int,
    meshes: list[tuple[np.ndarray, np.ndarray]],
    capsules_world: list[tuple[np.ndarray, np.ndarray, float]],
    max_depth: float,
) -> np.ndarray:
    """Depth image of triangle meshes and capsules, all given in the world frame.

    Args:
        K: Intrinsics, shape (3, 3).
        T_world_camera: Optical-frame pose, shape (4, 4).
        width: Image width [px].
        height: Image height [px].
        meshes: (vertices (n, 3), faces (m, 3)) pairs, world frame [m].
        capsules_world: (p0, p1, radius) triples, world frame [m].
        max_depth: Farther surfaces read as 0 [m].

    Returns:
        Depth [m], shape (height, width), float32, 0 = no measurement.
    """
    depth = np.full((height, width), np.inf)
    for verts, faces in meshes:
        if len(faces):
            rasterize_triangles(depth, K, to_optical(verts, T_world_camera), np.asarray(faces))
    caps = []
    for p0, p1, r in capsules_world:
        ends = to_optical(np.stack([p0, p1]), T_world_camera)
        caps.append((ends[0], ends[1], r))
    if caps:
        raycast_capsules(depth, K, caps)
    depth[~np.isfinite(depth) | (depth > max_depth)] = 0.0
    return depth.astype(np.float32)
