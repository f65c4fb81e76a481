"""Checks that a mesh and its features are usable as a garment.

Every failure raises :class:`~robodress.errors.ConfigError` naming the file (when
there is one), the field (``faces[12]``, ``features.cuff``) and what is wrong.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from robodress.cloth.feature import FEATURE_KINDS, Feature
from robodress.cloth.mesh_ops import (
    boundary_edges,
    directed_edges,
    edge_keys,
    loop_edges,
    unique_edges,
)
from robodress.errors import ConfigError

PathLike = str | Path | None


def validate_mesh(vertices: NDArray[np.float64], faces: NDArray[np.int64], path: PathLike) -> None:
    """Check shapes, finiteness, index ranges and edge-manifoldness with one orientation.

    Args:
        vertices: Shape (n, 3) [m].
        faces: Shape (m, 3).
        path: File the mesh came from, for the error message (None for in-memory).

    Raises:
        ConfigError: On NaN/inf, out-of-range or repeated indices, an unused vertex, an
            edge shared by more than two faces, faces of opposite orientation across an
            edge, or a boundary vertex where two openings touch.
    """
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 3:
        raise ConfigError(path, "vertices", f"need shape (n >= 3, 3), got {vertices.shape}")
    bad = np.flatnonzero(~np.isfinite(vertices).all(axis=1))
    if bad.size:
        raise ConfigError(path, f"vertices[{bad[0]}]", "is not finite (NaN or inf)")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise ConfigError(path, "faces", f"need shape (m >= 1, 3) triangles, got {faces.shape}")
    n = len(vertices)
    bad = np.flatnonzero(((faces < 0) | (faces >= n)).any(axis=1))
    if bad.size:
        raise ConfigError(
            path, f"faces[{bad[0]}]", f"index out of range 0..{n - 1}: {faces[bad[0]].tolist()}"
        )
    bad = np.flatnonzero(
        (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
    )
    if bad.size:
        raise ConfigError(path, f"faces[{bad[0]}]", f"repeats a vertex: {faces[bad[0]].tolist()}")
    unused = np.setdiff1d(np.arange(n), faces.ravel())
    if unused.size:
        raise ConfigError(path, f"vertices[{unused[0]}]", "is used by no face")
    edges, counts = unique_edges(faces, n)
    bad = np.flatnonzero(counts > 2)
    if bad.size:
        a, b = edges[bad[0]]
        raise ConfigError(
            path, "faces", f"non-manifold edge ({a}, {b}) is shared by {counts[bad[0]]} faces"
        )
    d = directed_edges(faces)
    dkeys = d[:, 0] * np.int64(n) + d[:, 1]
    _, first, dcount = np.unique(dkeys, return_index=True, return_counts=True)
    bad = np.flatnonzero(dcount > 1)
    if bad.size:
        a, b = d[first[bad[0]]]
        raise ConfigError(
            path,
            "faces",
            f"two faces run edge ({a}, {b}) the same way: face orientation is inconsistent",
        )
    boundary = boundary_edges(faces, n)
    out_degree = np.bincount(boundary[:, 0], minlength=n)
    bad = np.flatnonzero(out_degree > 1)
    if bad.size:
        raise ConfigError(
            path, f"vertices[{bad[0]}]", "is a non-manifold boundary vertex (two openings touch)"
        )


def validate_features(
    features: Mapping[str, Feature],
    n_vertices: int,
    faces: NDArray[np.int64],
    path: PathLike,
) -> None:
    """Check every feature is a closed loop of mesh edges of the right kind.

    Args:
        features: Features by name.
        n_vertices: Number of mesh vertices.
        faces: Shape (m, 3), already validated with :func:`validate_mesh`.
        path: Features file, for the error message (None for in-memory).

    Raises:
        ConfigError: Naming the feature (``features.<name>``) and the fault.
    """
    edges, counts = unique_edges(faces, n_vertices)
    all_keys = edges[:, 0] * np.int64(n_vertices) + edges[:, 1]
    for key, feat in features.items():
        where = f"features.{key}"
        if feat.name != key:
            raise ConfigError(path, where, f"is stored under a different name {feat.name!r}")
        if feat.kind not in FEATURE_KINDS:
            raise ConfigError(path, where + ".kind", f"unknown kind {feat.kind!r}", FEATURE_KINDS)
        loop = feat.loop
        if len(loop) < 3:
            raise ConfigError(path, where + ".loop", f"needs >= 3 vertices, got {len(loop)}")
        bad = np.flatnonzero((loop < 0) | (loop >= n_vertices))
        if bad.size:
            raise ConfigError(
                path, where + ".loop", f"index {loop[bad[0]]} out of range 0..{n_vertices - 1}"
            )
        if len(np.unique(loop)) != len(loop):
            raise ConfigError(path, where + ".loop", "visits a vertex twice (not a simple loop)")
        lkeys = edge_keys(loop_edges(loop), n_vertices)
        pos = np.searchsorted(all_keys, lkeys).clip(max=len(all_keys) - 1)
        missing = np.flatnonzero(all_keys[pos] != lkeys)
        if missing.size:
            i = int(missing[0])
            a, b = int(loop[i]), int(loop[(i + 1) % len(loop)])
            raise ConfigError(
                path,
                where + ".loop",
                f"is not a closed loop of mesh edges: ({a}, {b}) is not an edge",
            )
        on_boundary = counts[pos] == 1
        if feat.kind == "boundary" and not on_boundary.all():
            i = int(np.flatnonzero(~on_boundary)[0])
            a, b = int(loop[i]), int(loop[(i + 1) % len(loop)])
            raise ConfigError(path, where, f"is a boundary feature but edge ({a}, {b}) is interior")
        if feat.kind == "interior" and on_boundary.any():
            i = int(np.flatnonzero(on_boundary)[0])
            a, b = int(loop[i]), int(loop[(i + 1) % len(loop)])
            raise ConfigError(
                path, where, f"is an interior feature but edge ({a}, {b}) is on the boundary"
            )
        if feat.opening is not None:
            if feat.kind == "boundary":
                raise ConfigError(path, where + ".opening", "only interior loops have an opening")
            if feat.opening not in features or feat.opening == key:
                others = [k for k in features if k != key]
                raise ConfigError(
                    path, where + ".opening", f"unknown feature {feat.opening!r}", others
                )
