"""Alignment's intermediate goal for one garment and target feature, tick by tick."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robodress.cloth.cubemap import CubeMap, GoalPick, pick_goal, render_cubemap
from robodress.cloth.garment import Garment
from robodress.cloth.geodesic import Method, feature_distance
from robodress.cloth.two_layer import DEFAULT_OFFSET, TwoLayerMesh


class AlignmentGoal:
    """The seed's intermediate goal: the visible cloth point nearest the target feature.

    Built once per garment and feature (two-layer topology and the one-sided geodesic
    are precomputed); :meth:`pick` then runs every control tick on the current
    single-layer vertex positions (simulator or estimated mesh, garment vertex order).

    Args:
        garment: The garment.
        feature: Geodesic source, normally an interior target ring such as
            ``"armhole_target"`` (the rim itself stalls the effector in the opening).
        layer: Layer of the source loop, ``"inner"`` by default.
        toward: Side the distance spreads to; default the feature's opening.
        offset: Half the distance between the two layers [m].
        method: Geodesic method (see :mod:`robodress.cloth.geodesic`).
        res: Cube-map pixels per face side.
    """

    def __init__(
        self,
        garment: Garment,
        feature: str,
        layer: str = "inner",
        toward: str | None = None,
        offset: float = DEFAULT_OFFSET,
        method: Method = "fmm",
        res: int = 32,
    ) -> None:
        self.garment = garment
        self.feature = feature
        self.two_layer = TwoLayerMesh.from_garment(garment, offset)
        self.distance = feature_distance(garment, self.two_layer, feature, layer, toward, method)
        self.res = res

    def positions(self, vertices: ArrayLike) -> NDArray[np.float64]:
        """Two-layer positions for single-layer ``vertices`` (n, 3) [m]. Shape (2n, 3)."""
        return self.two_layer.update(vertices)

    def render(
        self,
        vertices: ArrayLike,
        eye: ArrayLike,
        rotation: ArrayLike,
        occluders: ArrayLike | None = None,
    ) -> CubeMap:
        """The geodesic cube map seen from the effector (see :func:`render_cubemap`).

        Args:
            vertices: Single-layer cloth positions, world [m]. Shape (n, 3).
            eye: Effector position, world [m]. Shape (3,).
            rotation: R_world_eff. Shape (3, 3).
            occluders: Extra opaque triangles, world [m]. Shape (k, 3, 3).
        """
        return render_cubemap(
            self.two_layer.update(vertices),
            self.two_layer.faces,
            self.distance,
            eye,
            rotation,
            self.res,
            occluders,
        )

    def pick(
        self,
        vertices: ArrayLike,
        eye: ArrayLike,
        rotation: ArrayLike,
        occluders: ArrayLike | None = None,
        tie_tolerance: float = 0.0,
    ) -> GoalPick | None:
        """The intermediate goal, or None when no cloth is visible.

        Args as :meth:`render`; ``tie_tolerance`` [m] as in :func:`pick_goal`.
        """
        return pick_goal(
            self.two_layer.update(vertices),
            self.two_layer.faces,
            self.distance,
            eye,
            rotation,
            self.res,
            occluders,
            tie_tolerance=tie_tolerance,
        )
