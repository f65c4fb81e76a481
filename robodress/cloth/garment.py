"""The garment: a single-layer triangle mesh with named feature loops."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robodress.cloth.feature import Feature
from robodress.cloth.mesh_ops import mean_edge_length, unique_edges
from robodress.cloth.validation import validate_features, validate_mesh
from robodress.errors import ConfigError, UnknownNameError

logger = logging.getLogger(__name__)

#: Mean edge length above this fraction of the effector's width is reported: a 7 cm
#: hand was measured to push through 2-3 cm edges.
EDGE_TO_WIDTH_LIMIT = 1.0 / 3.0


@dataclass(frozen=True)
class Garment:
    """A cloth mesh (one layer) whose faces are oriented with normals pointing outward.

    The vertex order is the OBJ's and the simulator's (MuJoCo ``flexcomp type="mesh"``
    keeps it), so indices in features and grips mean the same vertex everywhere.

    Attributes:
        vertices: Rest positions in the garment's own frame [m]. Shape (n, 3).
        faces: Triangles, counter-clockwise seen from outside. Shape (m, 3).
        features: Named loops (openings and interior target rings).
        name: Label used in file names and messages.

    Raises:
        ConfigError: If the mesh or a feature is invalid (see :mod:`.validation`).
    """

    vertices: NDArray[np.float64] = field(repr=False)
    faces: NDArray[np.int64] = field(repr=False)
    features: Mapping[str, Feature] = field(default_factory=dict)
    name: str = "garment"

    def __post_init__(self) -> None:
        vertices = np.array(self.vertices, dtype=np.float64)
        faces = np.array(self.faces, dtype=np.int64)
        validate_mesh(vertices, faces, None)
        features = dict(self.features)
        validate_features(features, len(vertices), faces, None)
        vertices.setflags(write=False)
        faces.setflags(write=False)
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "features", features)

    def __repr__(self) -> str:
        return (
            f"Garment({self.name!r}, {self.n_vertices} vertices, {len(self.faces)} faces, "
            f"mean edge {self.mean_edge_length * 100:.2f} cm, features {sorted(self.features)})"
        )

    @property
    def n_vertices(self) -> int:
        """Number of vertices."""
        return len(self.vertices)

    @cached_property
    def edges(self) -> NDArray[np.int64]:
        """Unique undirected edges, each row sorted. Shape (k, 2)."""
        edges, _ = unique_edges(self.faces, self.n_vertices)
        edges.setflags(write=False)
        return edges

    @cached_property
    def mean_edge_length(self) -> float:
        """Mean rest edge length [m]."""
        return mean_edge_length(self.vertices, self.edges)

    def feature(self, name: str) -> Feature:
        """The feature called ``name``.

        Raises:
            UnknownNameError: Listing the garment's features.
        """
        try:
            return self.features[name]
        except KeyError:
            raise UnknownNameError("feature", name, self.features) from None

    def check_resolution(self, effector_width: float) -> bool:
        """Whether the mesh is fine enough for an effector of this width.

        Logs a warning when the mean edge exceeds a third of ``effector_width``: a hand
        pushes through cloth between vertices spaced like that.

        Args:
            effector_width: Width of the body part that must pass the cloth [m].

        Returns:
            True if the mean edge length <= effector_width / 3.
        """
        limit = EDGE_TO_WIDTH_LIMIT * effector_width
        if self.mean_edge_length > limit:
            logger.warning(
                "garment %r: mean edge %.1f mm exceeds a third of the %.0f mm effector "
                "(%.1f mm): the effector may push through the cloth; use more vertices",
                self.name,
                self.mean_edge_length * 1e3,
                effector_width * 1e3,
                limit * 1e3,
            )
            return False
        return True

    def arc(self, feature_name: str, center_dir: ArrayLike, arc_deg: float) -> NDArray[np.int64]:
        """The feature's vertices within ``arc_deg / 2`` of a direction around its centroid.

        Used to declare grip vertices, e.g. the top 120 degrees of an armhole. Angles are
        measured in the loop's best-fit plane, at rest.

        Args:
            feature_name: Feature to take the arc from.
            center_dir: Direction of the arc's middle in the garment frame. Shape (3,).
            arc_deg: Total angle of the arc [deg], 0 < arc_deg <= 360.

        Returns:
            Vertex indices in loop order, contiguous around the loop. Shape (j,).

        Raises:
            UnknownNameError: If the feature does not exist.
            ConfigError: If ``center_dir`` is along the loop's normal or the arc is empty.
        """
        feat = self.feature(feature_name)
        where = f"features.{feature_name}"
        if not 0.0 < arc_deg <= 360.0:
            raise ConfigError(None, where, f"arc_deg must be in (0, 360], got {arc_deg}")
        pts = self.vertices[feat.loop]
        centroid = pts.mean(axis=0)
        _, _, vt = np.linalg.svd(pts - centroid)
        normal = vt[2]
        d = np.asarray(center_dir, dtype=np.float64).reshape(3)
        d = d - normal * (d @ normal)
        if np.linalg.norm(d) < 1e-9:
            raise ConfigError(None, where, "center_dir is along the loop's normal")
        d /= np.linalg.norm(d)
        rel = pts - centroid
        rel -= np.outer(rel @ normal, normal)
        cos = (rel @ d) / np.maximum(np.linalg.norm(rel, axis=1), 1e-12)
        inside = cos >= np.cos(np.radians(arc_deg / 2.0)) - 1e-12
        if not inside.any():
            raise ConfigError(None, where, f"no vertex within {arc_deg} degrees around center_dir")
        if inside.all():
            return feat.loop.copy()
        start = int(np.flatnonzero(inside & ~np.roll(inside, 1))[0])
        order = np.roll(np.arange(len(inside)), -start)
        return feat.loop[order[inside[order]]]

    def to_files(self, obj_path: str | Path, json_path: str | Path) -> None:
        """Write the mesh as OBJ (vertex order kept) and the features as JSON."""
        from robodress.cloth.garment_io import save_garment

        save_garment(self, obj_path, json_path)

    @classmethod
    def load(cls, obj_path: str | Path, json_path: str | Path) -> Garment:
        """Read a garment from an OBJ mesh and a features JSON.

        Raises:
            ConfigError: Naming the file and the field at fault.
        """
        from robodress.cloth.garment_io import load_garment

        return load_garment(obj_path, json_path)
