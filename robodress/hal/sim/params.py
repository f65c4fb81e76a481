"""Parameters of a twin scene: which scene, the garment's resolution and the physics choices.

The physics defaults are the measured working setting (see the twin's README section
and ``FACTS.md``): edge-equality cloth (no bending), ``implicitfast`` + ``CG``,
timestep 2 ms, friction 0.5, edge solref 0.01 s, grip arc 120 degrees, about 500
vertices (a 7 cm hand pushes through the cloth at about 300).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from robodress.errors import ConfigError

SCENE_NAMES: tuple[str, ...] = ("sleeve", "assist")
MAX_TIMESTEP = 0.004  # [s] the edge-equality cloth tunnels into a 4 cm capsule at 8 ms
#: [m] Mean edge length of the reference sleeve (513 vertices, r 6 cm, 45 cm long), the
#: mesh the default ``edge_solref`` was tuned on.
REFERENCE_EDGE_LENGTH = 0.019878


def edge_solref_for(edge_solref: float, mean_edge: float, reference_edge: float | None) -> float:
    """The edge equalities' time constant [s] that gives a mesh the reference's stiffness.

    MuJoCo's ``solref`` sets a constraint's stiffness in acceleration units (1 / tc^2),
    so an edge's force stiffness is the vertex mass over tc^2. For a sheet of fixed
    density the vertex mass grows with the edge length squared, and a triangulated
    sheet's membrane stiffness is about its edges' force stiffness; the sheet keeps
    the same stiffness at every resolution when tc grows in proportion to the edge
    length. Without this, doubling a sleeve's vertices halves its stretch stiffness
    (measured in ``assist``: a 1026-vertex sleeve pulled up the arm slid 10 cm back
    when released; scaled, it stayed).

    Args:
        edge_solref: Time constant at the reference edge length [s].
        mean_edge: The mesh's mean edge length [m].
        reference_edge: The reference edge length [m], or None for no scaling.
    """
    if reference_edge is None:
        return float(edge_solref)
    return float(edge_solref) * float(mean_edge) / float(reference_edge)


@dataclass(frozen=True)
class SceneParams:
    """What to build.

    Attributes:
        scene: ``"sleeve"`` or ``"assist"``.
        n_vertices: Target number of garment vertices (the sleeve generator rounds it).
        radius: Sleeve radius at the armhole [m].
        length: Sleeve length [m].
        interior_depth: Depth of the sleeve's ``armhole_target`` ring [m].
        mass: Garment mass [kg].
        friction: Sliding friction between cloth and body (the cloth's value wins).
        edge_solref: Time constant of the edge equalities [s] (smaller = stiffer) for a
            mesh whose mean edge is ``edge_reference_length`` long; see
            :func:`edge_solref_for` for other resolutions.
        edge_reference_length: Mean edge length [m] at which ``edge_solref`` holds as given
            (the 513-vertex reference sleeve's), or None to use ``edge_solref`` unscaled.
        flex_radius: Cloth thickness used for contact [m].
        grip_arc_deg: Angle of the armhole rim held by the clamp [deg].
        arc_in_pad_plane: Hold the rim in the pad's face plane (its opening beyond the pad
            along the clamp's tip) instead of hanging below a horizontal pad; None = the
            scene's own choice.
        tilt_deg: Built pose only: rotation of the held rim about the pad axis [deg]
            (the settle lets the sleeve hang from there); None = the scene's own (0).
        arc_in_pad_plane: The held arc curves in the clamp pad's face plane (the opening
            lies beyond the pad along the clamp's tip) instead of hanging in a vertical
            plane; None = the scene's own (``sleeve`` True, ``assist`` False).
        self_collision: Cloth-cloth contact (off by default: it costs and the measured
            working setting had none).
        timestep: Physics step [s], at most 4 ms.
        vertex_damping: Damping of each cloth vertex while running [N s/m].
        settle_time: Simulated time the hanging garment settles before the start [s].
        settle_damping: Vertex damping while settling [N s/m].
        cache: Cache the settled state on disk (in memory it is always cached).
        q_start: Start pose, shape (nq,); None = the scene's documented pose.
        mannequin: ``assist`` only: overrides of :class:`~robodress.hal.sim.mannequin.Mannequin`
            fields (e.g. ``{"shoulder": [0.35, -0.05, 1.04]}``).
        camera_width: Width of the scene's depth camera image [px].
        camera_height: Height of the scene's depth camera image [px].
        camera_fovy_deg: Vertical field of view of the depth camera [deg].
    """

    scene: str = "sleeve"
    n_vertices: int = 500
    radius: float = 0.06
    length: float = 0.45
    interior_depth: float = 0.09
    mass: float = 0.03
    friction: float = 0.5
    edge_solref: float = 0.01
    edge_reference_length: float | None = REFERENCE_EDGE_LENGTH
    flex_radius: float = 0.004
    grip_arc_deg: float = 120.0
    tilt_deg: float | None = None
    arc_in_pad_plane: bool | None = None
    self_collision: bool = False
    timestep: float = 0.002
    vertex_damping: float = 2e-5
    settle_time: float = 2.0
    settle_damping: float = 1e-3
    cache: bool = True
    q_start: tuple[float, ...] | None = None
    mannequin: Mapping[str, Any] = field(default_factory=dict)
    camera_width: int = 160
    camera_height: int = 120
    camera_fovy_deg: float = 60.0

    def __post_init__(self) -> None:
        if self.edge_reference_length is not None and not self.edge_reference_length > 0:
            msg = f"must be > 0 or None, got {self.edge_reference_length}"
            raise ConfigError(None, "edge_reference_length", msg)
        if self.scene not in SCENE_NAMES:
            raise ConfigError(None, "scene", f"unknown scene {self.scene!r}", SCENE_NAMES)
        positive = (
            "radius",
            "length",
            "mass",
            "friction",
            "edge_solref",
            "flex_radius",
            "timestep",
            "camera_fovy_deg",
        )
        for name in positive:
            if not float(getattr(self, name)) > 0.0:
                raise ConfigError(None, name, f"must be > 0, got {getattr(self, name)}")
        if self.timestep > MAX_TIMESTEP:
            msg = f"must be <= {MAX_TIMESTEP} s (cloth tunnels), got {self.timestep}"
            raise ConfigError(None, "timestep", msg)
        if not 0.0 < self.grip_arc_deg < 360.0:
            raise ConfigError(None, "grip_arc_deg", f"must be in (0, 360), got {self.grip_arc_deg}")
        if self.settle_time < 0 or self.vertex_damping < 0 or self.settle_damping < 0:
            raise ConfigError(None, "settle", "settle_time and dampings must be >= 0")
        if self.n_vertices < 30:
            raise ConfigError(None, "n_vertices", f"need at least 30, got {self.n_vertices}")
        if self.q_start is not None:
            q = np.asarray(self.q_start, dtype=float).reshape(-1)
            if not np.all(np.isfinite(q)):
                raise ConfigError(None, "q_start", "must be finite")
            object.__setattr__(self, "q_start", tuple(float(x) for x in q))
        object.__setattr__(self, "mannequin", dict(self.mannequin))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], path: str | None = None) -> SceneParams:
        """Parameters from a task file's ``scene`` section (unknown keys are an error)."""
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise ConfigError(path, f"scene.{unknown[0]}", "unknown scene parameter", names)
        return cls(**dict(values))

    def replace(self, **changes: Any) -> SceneParams:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)
