"""Coloured dots on the garment: where the image pins the cloth's slide along itself.

Depth fixes a garment's surface to a few millimetres but says nothing of where the cloth
is *along* that surface: on the twin's sleeve the estimated surface lies within 0.6 cm of
the true one while vertices slide 2-3 cm along it (`benchmarks/README.md`). Dots of a few
colours sewn or stuck on the garment at known template vertices (a :class:`MarkerLayout`)
give that missing coordinate: each dot the colour image shows, with the depth under it,
is a 3-D target for its own vertex (point-to-point, the registration's ``tracks``).

Three steps, pure math on arrays:

- :func:`marker_layout` picks the dots' vertices by farthest-point sampling on the
  template's rest shape and colours them so that dots of one colour lie far apart;
- :func:`detect_markers` finds the dots of each colour in an image (connected pixels
  near the colour) and places each in 3-D with the median depth under it;
- :func:`match_markers` names each detection's vertex: per colour, the dot whose
  predicted position (the estimate's warm start) is nearest, one detection per dot,
  within a gate well under the spacing of same-coloured dots;
  :func:`neighbour_shift` carries the first matches' correction to the other dots, so
  that a second matching finds the dots the prediction had carried too far.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from robodress.errors import ConfigError
from robodress.perception.camera import scaled_intrinsics

#: Saturated, well-separated colours (RGB) a dot can have, in the order they are used.
PALETTE = np.array(
    [
        [220, 40, 40],  # red
        [40, 170, 60],  # green
        [40, 80, 220],  # blue
        [230, 200, 30],  # yellow
        [200, 50, 200],  # magenta
        [30, 190, 200],  # cyan
    ],
    dtype=np.uint8,
)


@dataclass(frozen=True)
class MarkerLayout:
    """Where the dots are on a garment template.

    Attributes:
        vertex_ids: Template vertex at the centre of each dot, shape (k,).
        colours: Index into ``palette`` of each dot, shape (k,).
        palette: RGB of each colour, shape (c, 3) uint8.
        radius: Radius of a dot on the cloth [m].
        separation: Smallest rest distance between two dots of one colour [m].
    """

    vertex_ids: np.ndarray
    colours: np.ndarray
    palette: np.ndarray
    radius: float
    separation: float

    @property
    def n_markers(self) -> int:
        """Number of dots."""
        return len(self.vertex_ids)


def farthest_points(rest: np.ndarray, spacing: float, start: int = 0) -> np.ndarray:
    """Vertices spread over a point set: farthest-point sampling until all are near one.

    Args:
        rest: Positions [m], shape (n, 3).
        spacing: Stop when every point is within this of a chosen one [m].
        start: The first chosen point.

    Returns:
        Indices of the chosen points, shape (k,), in the order chosen.
    """
    chosen = [int(start)]
    nearest = np.linalg.norm(rest - rest[start], axis=1)
    while True:
        far = int(np.argmax(nearest))
        if nearest[far] <= spacing:
            return np.array(chosen, dtype=np.int64)
        chosen.append(far)
        nearest = np.minimum(nearest, np.linalg.norm(rest - rest[far], axis=1))


def spread_colours(
    D: np.ndarray, colours: np.ndarray, n_colours: int, max_rounds: int = 500, depth: int = 8
) -> np.ndarray:
    """Recolour dots to push dots of one colour further apart (steepest ascent).

    Each round looks at the closest pair of one colour and tries every other colour
    for either dot, and every swap of either's colour with a dot of another colour;
    it keeps the change that most raises the ``depth`` smallest same-colour distances
    (compared smallest first), and stops when none does. The greedy colouring in
    sampling order leaves the sleeve's dots 8.9 cm from their nearest same-coloured
    dot; this takes them to 9.8 cm in 5 rounds (a few ms), and the matching gate, a
    share of that separation, widens with it.

    Args:
        D: Distances between the dots [m], shape (k, k).
        colours: A colour index per dot, shape (k,).
        n_colours: Colours to use.
        max_rounds: Most changes made.
        depth: How many of the smallest same-colour distances are compared.

    Returns:
        The new colour of each dot, shape (k,).
    """
    k = len(colours)
    rows, cols = np.triu_indices(k, 1)
    pair_d = D[rows, cols]

    def spread_key(c: np.ndarray) -> tuple[float, ...]:
        return tuple(np.sort(pair_d[c[rows] == c[cols]])[:depth])

    def candidates(c: np.ndarray, a: int):  # noqa: ANN202 - a generator of recolourings
        for colour in range(n_colours):  # dot a takes another colour
            if colour != c[a]:
                cand = c.copy()
                cand[a] = colour
                yield cand
        for other in np.flatnonzero(c != c[a]):  # or swaps colours with a dot of another
            cand = c.copy()
            cand[a], cand[other] = c[other], c[a]
            yield cand

    colours = np.asarray(colours, dtype=np.int64).copy()
    best = spread_key(colours)
    for _ in range(max_rounds):
        same = colours[rows] == colours[cols]
        if not same.any():
            break
        closest = int(np.argmin(np.where(same, pair_d, np.inf)))
        top, top_c = best, None
        for a in (rows[closest], cols[closest]):
            for cand in candidates(colours, a):
                key = spread_key(cand)
                if key > top:
                    top, top_c = key, cand
        if top_c is None:
            break
        colours, best = top_c, top
    return colours


def marker_layout(
    rest_vertices: np.ndarray, spacing: float, radius: float, n_colours: int = 6
) -> MarkerLayout:
    """Dots about ``spacing`` apart over a template, coloured to keep same colours apart.

    Distances are straight-line distances on the rest shape: a tube's two sides are far
    apart at rest, so a flattened sleeve's layers get different colours where they meet.

    Args:
        rest_vertices: The template's rest shape [m], shape (n, 3).
        spacing: Largest distance from any vertex to its nearest dot [m].
        radius: Radius of a dot [m] (under half the spacing, so dots do not touch).
        n_colours: Colours used, 1 to ``len(PALETTE)``.

    Raises:
        ConfigError: A size or count out of range (names the field).
    """
    rest = np.asarray(rest_vertices, dtype=float)
    if spacing <= 0:
        raise ConfigError(None, "camera.markers.spacing", f"must be > 0 [m], got {spacing}")
    if not 0 < radius < spacing / 2:
        raise ConfigError(
            None, "camera.markers.radius", f"must be in (0, spacing / 2), got {radius}"
        )
    if not 1 <= n_colours <= len(PALETTE):
        raise ConfigError(
            None, "camera.markers.colours", f"must be 1 to {len(PALETTE)}, got {n_colours}"
        )
    ids = farthest_points(rest, spacing)
    D = cdist(rest[ids], rest[ids])
    colours = np.zeros(len(ids), dtype=np.int64)
    for i in range(1, len(ids)):  # greedy: the colour whose nearest dot is farthest
        near = [
            np.min(D[i, :i][colours[:i] == c], initial=np.inf) for c in range(n_colours)
        ]
        colours[i] = int(np.argmax(near))
    colours = spread_colours(D, colours, n_colours)
    same = (colours[:, None] == colours[None, :]) & ~np.eye(len(ids), dtype=bool)
    separation = float(np.min(D[same], initial=np.inf))
    return MarkerLayout(ids, colours, PALETTE[:n_colours].copy(), float(radius), separation)


@dataclass(frozen=True)
class MarkerDetections:
    """Dots found in one image.

    Attributes:
        colours: Colour index of each detection, shape (d,).
        pixels: Centroid (u, v) of each [px], shape (d, 2).
        points: World position of each [m], shape (d, 3) (the median depth under the
            dot, back-projected through the centroid).
        sizes: Pixels in each dot, shape (d,).
    """

    colours: np.ndarray
    pixels: np.ndarray
    points: np.ndarray
    sizes: np.ndarray

    def __len__(self) -> int:
        return len(self.colours)


def detect_markers(
    image: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    palette: np.ndarray,
    tolerance: float = 60.0,
    min_pixels: int = 2,
    saturation: int = 60,
) -> MarkerDetections:
    """Find the dots of each palette colour in a colour image registered to its depth.

    Args:
        image: RGB image, shape (s h, s w, 3) uint8, s >= 1 (see
            :class:`~robodress.perception.camera.DepthFrame`).
        depth: Depth [m], shape (h, w), 0 = none.
        K: Intrinsics of the depth image, shape (3, 3).
        T_world_camera: Optical-frame pose, shape (4, 4).
        palette: RGB of each colour, shape (c, 3).
        tolerance: Largest RGB distance from a colour for a pixel to be of it.
        min_pixels: Smaller blobs are noise.
        saturation: Pixels whose channels span less than this are grey: not a dot.

    Returns:
        The detections with a depth under them (dots over holes in the depth are dropped).
    """
    img = np.asarray(image)
    h, w = depth.shape
    scale = img.shape[0] // h if img.ndim == 3 else 0
    if scale < 1 or img.shape != (scale * h, scale * w, 3):
        raise ValueError(f"image must be (s h, s w, 3) for depth {depth.shape}, got {img.shape}")
    K = scaled_intrinsics(K, scale)
    # only saturated pixels can be dots (cloth, skin and the scene are near grey)
    r, g, b = (img[:, :, k] for k in range(3))
    chroma = np.maximum(np.maximum(r, g), b) - np.minimum(np.minimum(r, g), b)
    empty = MarkerDetections(
        np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0, np.int64)
    )
    rows, cols = np.nonzero(chroma >= saturation)
    if len(rows) == 0:
        return empty
    rgb = img[rows, cols].astype(np.float32)
    dist = np.linalg.norm(rgb[:, None, :] - np.asarray(palette, np.float32)[None], axis=2)
    colour = np.argmin(dist, axis=1)
    ok = np.min(dist, axis=1) < tolerance
    rows, cols, colour = rows[ok], cols[ok], colour[ok]
    if len(rows) == 0:
        return empty
    # blobs are labelled in the candidates' bounding box only (the cloth is a small part)
    r0, c0 = rows.min(), cols.min()
    bh, bw = rows.max() - r0 + 1, cols.max() - c0 + 1
    out_c, out_uv, out_z, out_n = [], [], [], []
    for c in np.unique(colour):
        mine = colour == c
        pr, pc = rows[mine] - r0, cols[mine] - c0
        mask = np.zeros((bh, bw), dtype=bool)
        mask[pr, pc] = True
        labels, n = ndimage.label(mask)  # 4-connected blobs of one colour
        blob = labels[pr, pc] - 1
        size = np.bincount(blob, minlength=n)
        u = np.bincount(blob, pc + c0, minlength=n) / size
        v = np.bincount(blob, pr + r0, minlength=n) / size
        z_pix = depth[(pr + r0) // scale, (pc + c0) // scale]
        z_med, has = _blob_medians(blob, z_pix, n)  # stereo holes left out
        for k in np.flatnonzero((size >= min_pixels) & has):
            out_c.append(c)
            out_uv.append((u[k], v[k]))
            out_z.append(float(z_med[k]))
            out_n.append(int(size[k]))
    if not out_c:
        return empty
    uv, z = np.array(out_uv), np.array(out_z)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    cam = np.stack([(uv[:, 0] - cx) / fx * z, (uv[:, 1] - cy) / fy * z, z], axis=1)
    world = cam @ T_world_camera[:3, :3].T + T_world_camera[:3, 3]
    return MarkerDetections(np.array(out_c, np.int64), uv, world, np.array(out_n, np.int64))


def _blob_medians(blob: np.ndarray, z: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Median of the positive ``z`` of each blob label 0..n-1, and whether it has any."""
    valid = z > 0
    b, zv = blob[valid], z[valid]
    order = np.lexsort((zv, b))
    b, zv = b[order], zv[order]
    count = np.bincount(b, minlength=n)
    start = np.cumsum(count) - count
    has = count > 0
    lo, hi = (start + (count - 1) // 2)[has], (start + count // 2)[has]  # the middle pair
    med = np.zeros(n)
    med[has] = 0.5 * (zv[lo] + zv[hi])
    return med, has


def match_markers(
    detections: MarkerDetections,
    layout: MarkerLayout,
    predicted: np.ndarray,
    gate: float,
    candidates: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Name each detection's dot: the nearest predicted dot of its colour, one to one.

    Args:
        detections: Dots found in the image.
        layout: The garment's dots.
        predicted: Predicted template positions [m], shape (n, 3) (the fit's warm start).
        gate: A detection farther than this from every free dot of its colour is dropped
            [m] (keep it under half of ``layout.separation``).
        candidates: Dots that may be seen, shape (k,) bool (e.g. not behind the body in
            the prediction), or None for all.

    Returns:
        vertex_ids: The matched dots' vertices, shape (t,).
        points: Their detected world positions [m], shape (t, 3).
    """
    ids_out, pts_out = [], []
    P = np.asarray(predicted, dtype=float)[layout.vertex_ids]
    ok = np.ones(layout.n_markers, bool) if candidates is None else np.asarray(candidates, bool)
    for c in np.unique(detections.colours):
        det = np.flatnonzero(detections.colours == c)
        dots = np.flatnonzero((layout.colours == c) & ok)
        if len(dots) == 0:
            continue
        cost = cdist(detections.points[det], P[dots])
        big = 1e6
        rows, cols = linear_sum_assignment(np.where(cost <= gate, cost, big))
        keep = cost[rows, cols] <= gate
        ids_out.append(layout.vertex_ids[dots[cols[keep]]])
        pts_out.append(detections.points[det[rows[keep]]])
    if not ids_out:
        return np.zeros(0, np.int64), np.zeros((0, 3))
    return np.concatenate(ids_out), np.concatenate(pts_out)


def neighbour_shift(
    rest: np.ndarray, shift: np.ndarray, at: np.ndarray, neighbours: int = 3
) -> np.ndarray:
    """The correction the matched dots suggest elsewhere: the median of the nearest ones'.

    Args:
        rest: Rest positions of the matched dots [m], shape (t, 3).
        shift: Detected minus predicted position of each [m], shape (t, 3).
        at: Rest positions to predict the correction at [m], shape (p, 3).
        neighbours: Matched dots each prediction uses.

    Returns:
        Shape (p, 3) [m].
    """
    k = min(neighbours, len(rest))
    near = np.argsort(cdist(at, rest), axis=1)[:, :k]
    return np.median(shift[near], axis=1)
