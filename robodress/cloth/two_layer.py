"""The two-layer mesh: a garment's outer and inner surfaces, joined at its openings.

The simulator and the camera give one layer; alignment must tell the inside of a
sleeve from its outside. Each vertex is copied onto an outer layer (offset along its
normal) and an inner layer (offset against it), and every boundary edge is closed by
a strip of two triangles, so the result is a closed surface whose faces all point out
of the cloth's thickness: outer faces away from a tube's axis, inner faces toward it.

Topology is built once; :meth:`TwoLayerMesh.update` only recomputes normals and the
offset, vectorised, so it can run every control tick.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from robodress.cloth.garment import Garment
from robodress.cloth.mesh_ops import boundary_edges
from robodress.errors import ConfigError

Layer = Literal["outer", "inner"]
LAYERS: tuple[str, ...] = ("outer", "inner")
OUTER, INNER, STRIP = 0, 1, 2
DEFAULT_OFFSET = 0.003  # [m] half the distance between the layers


@dataclass(frozen=True, eq=False)
class TwoLayerMesh:
    """Outer and inner copies of a single-layer mesh, closed at the boundary.

    Vertex ``i`` of the source is vertex ``i`` (outer) and ``n + i`` (inner) here.

    Attributes:
        faces: Outer faces, then inner faces (reversed), then boundary strips.
            Shape (2m + 2b, 3).
        source: Source (single-layer) vertex of each vertex. Shape (2n,).
        layer: :data:`OUTER` or :data:`INNER` per vertex. Shape (2n,).
        face_layer: :data:`OUTER`, :data:`INNER` or :data:`STRIP` per face.
        offset: Distance of each layer from the source surface [m].
        rest_positions: Positions from the garment's rest shape [m]. Shape (2n, 3).
        cache: Per-vertex fields computed once on the rest mesh (geodesic distances,
            see :func:`robodress.cloth.geodesic.feature_distance`).
    """

    faces: NDArray[np.int64] = field(repr=False)
    source: NDArray[np.int64] = field(repr=False)
    layer: NDArray[np.int8] = field(repr=False)
    face_layer: NDArray[np.int8] = field(repr=False)
    offset: float
    rest_positions: NDArray[np.float64] = field(repr=False)
    _single_faces: NDArray[np.int64] = field(repr=False)  # (3, m) corner columns
    _corner_to_vertex: sp.csr_matrix = field(repr=False)
    cache: dict[object, NDArray[np.float64]] = field(default_factory=dict, repr=False)

    @classmethod
    def from_garment(cls, garment: Garment, offset: float = DEFAULT_OFFSET) -> TwoLayerMesh:
        """Build the two-layer mesh of ``garment`` (faces must point outward).

        Args:
            garment: The single-layer garment.
            offset: Distance of each layer from the cloth's mid-surface [m], > 0.

        Raises:
            ConfigError: If ``offset`` is not positive.
        """
        return cls.from_mesh(garment.vertices, garment.faces, offset)

    @classmethod
    def from_mesh(
        cls, vertices: ArrayLike, faces: ArrayLike, offset: float = DEFAULT_OFFSET
    ) -> TwoLayerMesh:
        """Build from a single-layer mesh with consistently oriented faces.

        Args:
            vertices: Rest positions [m]. Shape (n, 3).
            faces: Triangles, normals pointing to the "outer" side. Shape (m, 3).
            offset: Distance of each layer from the mid-surface [m], > 0.
        """
        if not offset > 0.0:
            raise ConfigError(None, "offset", f"must be > 0, got {offset}")
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        n, m = len(v), len(f)
        b = boundary_edges(f, n)
        a_, b_ = b[:, 0], b[:, 1]
        # outer face runs a -> b; the strip must run b -> a on the outer layer and
        # a + n -> b + n on the inner one (whose faces are reversed)
        strips = np.concatenate(
            [np.stack([b_, a_, a_ + n], 1), np.stack([b_, a_ + n, b_ + n], 1)], axis=0
        )
        all_faces = np.concatenate([f, f[:, ::-1] + n, strips]).astype(np.int64)
        face_layer = np.concatenate(
            [np.full(m, OUTER), np.full(m, INNER), np.full(len(strips), STRIP)]
        ).astype(np.int8)
        corner = sp.csr_matrix(
            (np.ones(3 * m), (f.reshape(-1), np.repeat(np.arange(m), 3))), shape=(n, m)
        )
        mesh = cls(
            faces=all_faces,
            source=np.concatenate([np.arange(n), np.arange(n)]),
            layer=np.concatenate([np.full(n, OUTER), np.full(n, INNER)]).astype(np.int8),
            face_layer=face_layer,
            offset=float(offset),
            rest_positions=np.empty((0, 3)),
            _single_faces=np.ascontiguousarray(f.T),
            _corner_to_vertex=corner,
        )
        object.__setattr__(mesh, "rest_positions", mesh.update(v))
        for arr in (mesh.faces, mesh.source, mesh.layer, mesh.face_layer, mesh.rest_positions):
            arr.setflags(write=False)
        return mesh

    @property
    def n_source(self) -> int:
        """Number of single-layer vertices."""
        return len(self.source) // 2

    def update(self, vertices: ArrayLike) -> NDArray[np.float64]:
        """Two-layer positions from new single-layer positions.

        Args:
            vertices: Single-layer positions, same order as the garment [m]. Shape (n, 3).

        Returns:
            Outer then inner positions [m]. Shape (2n, 3).
        """
        v = np.asarray(vertices, dtype=np.float64)
        f0, f1, f2 = self._single_faces
        v0 = v.take(f0, axis=0)
        e1 = v.take(f1, axis=0) - v0
        e2 = v.take(f2, axis=0) - v0
        fn = np.empty_like(e1)
        fn[:, 0] = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
        fn[:, 1] = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
        fn[:, 2] = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        normal = self._corner_to_vertex @ fn  # area-weighted vertex normals
        length = np.sqrt(np.einsum("ij,ij->i", normal, normal))
        normal *= (self.offset / np.where(length > 0.0, length, 1.0))[:, None]
        out = np.empty((2 * len(v), 3))
        np.add(v, normal, out=out[: len(v)])
        np.subtract(v, normal, out=out[len(v) :])
        return out

    def vertex(self, layer: Layer, source: ArrayLike) -> NDArray[np.int64]:
        """Two-layer indices of single-layer vertices on one layer.

        Raises:
            ConfigError: If ``layer`` is not ``"outer"`` or ``"inner"``.
        """
        return np.asarray(source, dtype=np.int64) + self.n_source * layer_id(layer)


def layer_id(layer: str) -> int:
    """:data:`OUTER` or :data:`INNER` for a layer name.

    Raises:
        ConfigError: Listing the valid names.
    """
    if layer not in LAYERS:
        raise ConfigError(None, "layer", f"unknown layer {layer!r}", LAYERS)
    return OUTER if layer == "outer" else INNER
