"""Task files: what to dress, with which rig and scene, and the action queue.

A task is a YAML file (``sim/tasks/*.yaml``); every command that takes a task
accepts a shipped task's name (``sleeve``) or a path. Validation errors name the
file, the action's index and the field, and nothing moves.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from robodress.errors import ConfigError
from robodress.yamlfile import read_yaml

TASKS_DIR = Path(__file__).resolve().parents[2] / "sim" / "tasks"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


#: A joint position [rad] in a pose: a finite number (the rig's range is checked by
#: :func:`robodress.control.task_check.check_task`).
JointValue = Annotated[float, Field(allow_inf_nan=False)]


class GarmentSpec(_Strict):
    """The garment to generate (sizes in metres)."""

    kind: Literal["sleeve"] = "sleeve"
    radius: float = Field(0.06, gt=0.02, lt=0.3)
    length: float = Field(0.45, gt=0.1, lt=1.5)
    n_vertices: int = Field(528, ge=200, le=8000)
    interior_depth: float = Field(0.09, gt=0.0, lt=0.5)
    friction: float = Field(0.5, ge=0.0, le=2.0)
    edge_solref: float = Field(
        0.01,
        gt=0.0,
        le=0.1,
        description="edge time constant [s] at the reference sleeve's 2 cm edges; the twin "
        "scales it with the mesh's edge length so every resolution is as stiff",
    )
    mass: float = Field(0.03, gt=0.0, le=2.0)


class HoldSpec(_Strict):
    """How the twin builds the held garment (the scene's own layout when absent)."""

    arc_in_pad_plane: bool | None = Field(
        None, description="rim held in the clamp pad's face plane instead of hanging below it"
    )
    tilt_deg: float | None = Field(None, ge=-90.0, le=90.0)


class GripSpec(_Strict):
    """A grip declared at scene build time (simulator equalities exist from compile time)."""

    effector: str
    feature: str
    arc_deg: float = Field(120.0, gt=0.0, le=360.0)


class GripAction(_Strict):
    type: Literal["grip"]
    effector: str
    feature: str


class ReleaseAction(_Strict):
    type: Literal["release"]
    effector: str


class IdleAction(_Strict):
    type: Literal["idle"]
    seconds: float = Field(gt=0.0, le=60.0)


class TrackAction(_Strict):
    """Move to named poses (keyframes) or follow a reference trajectory file."""

    type: Literal["track"]
    poses: list[str] = Field(min_length=1)
    optional: bool = Field(False, description="skip the move (with a warning) if no path exists")


class ApproachAction(_Strict):
    """Go above and outside an opening found on the cloth (the pre-alignment pose)."""

    type: Literal["approach"]
    effector: str
    feature: str = Field(description="the opening (e.g. armhole)")
    target: str = Field(description="a loop inside the garment: the normal points away from it")
    distance: float = Field(0.1, gt=0.0, le=0.5, description="[m] outside the opening")
    seed_pose: str = Field(description="a key of `poses`: the IK's start and reference")


class AlignAction(_Strict):
    """The seed's cloth-aware alignment of an effector with a feature."""

    type: Literal["align"]
    effector: str
    feature: str = Field(description="the loop the limb must pass (success test)")
    target: str = Field(description="the interior loop that is the geodesic source")
    step: float = Field(0.007, gt=0.0, le=0.03, description="[m] per tick")
    timeout: float = Field(8.0, gt=0.0, le=120.0, description="[s]")
    orientation_weight: float = Field(0.05, ge=0.0)
    tie_tolerance: float = Field(
        0.0,
        ge=0.0,
        le=0.05,
        description="[m] head for the mean direction of every visible point within this "
        "geodesic distance of the nearest (0: the nearest point alone, the seed's rule)",
    )


class StretchAction(_Strict):
    """Straighten a limb into the tube, anchored on the part that holds the garment."""

    type: Literal["stretch"]
    effector: str
    anchor: str = Field(description="site held fixed (the clamp holding the garment)")
    distance: float = Field(gt=0.0, le=1.0, description="[m] along anchor -> effector")
    max_seconds: float = Field(20.0, gt=0.0)


class DragAction(_Strict):
    """Drag the garment with one effector along a limb (path nodes off its surface)."""

    type: Literal["drag"]
    effector: str
    along: list[str] = Field(min_length=1, description="joint anchors, e.g. r_wrist_pitch")
    offset: list[float] = Field(default=[0.0, 0.0, 0.0], min_length=3, max_length=3)
    stop_short: float = Field(0.0, ge=0.0, le=0.3, description="[m] end before the last node")
    offset_from: str | None = Field(
        None, description="add the offset from this feature's centroid to the effector at the start"
    )
    max_seconds: float = Field(30.0, gt=0.0)


Action = Annotated[
    GripAction
    | ReleaseAction
    | IdleAction
    | TrackAction
    | ApproachAction
    | AlignAction
    | StretchAction
    | DragAction,
    Field(discriminator="type"),
]


class SuccessSpec(_Strict):
    """What counts as a dressed limb at the end of the task."""

    feature: str = "armhole"
    limb: list[str] = Field(
        default=["r_wrist_pitch", "r_elbow", "r_shoulder_pitch"],
        min_length=2,
        description="joints whose anchors make the wrist-elbow-shoulder polyline",
    )
    min_whole_arm_ratio: float = Field(0.8, ge=0.0, le=1.0)
    require_crossing: bool = True


class MarkerSpec(_Strict):
    """Coloured dots on the garment, seen in the camera's colour image.

    Depth places the cloth's surface but not its slide along itself; each dot seen
    pins its vertex (see :mod:`robodress.perception.markers`). The twin paints them on
    its garment; on a real rig, put dots of the palette's colours at the layout's vertices.
    """

    spacing: float = Field(0.04, gt=0.0, le=0.5, description="[m] largest distance to a dot")
    radius: float = Field(0.018, gt=0.0, le=0.1, description="[m] radius of a dot")
    colours: int = Field(6, ge=1, le=6, description="colours of the palette used")
    image_scale: int = Field(
        1, ge=1, le=4, description="twin only: colour pixels per depth pixel along a row"
    )

    @model_validator(mode="after")
    def _dots_do_not_touch(self) -> MarkerSpec:
        if self.radius >= self.spacing / 2:
            raise ValueError(
                f"radius {self.radius} m must be under half the spacing {self.spacing} m"
            )
        return self


class CameraSpec(_Strict):
    """The depth camera that feeds alignment when ``cloth_source`` is ``camera``."""

    fps: float = Field(30.0, gt=0.0, le=120.0, description="frames per second")
    noise: bool = Field(True, description="twin only: add the OAK-like stereo depth noise")
    render: Literal["auto", "gl", "cpu"] = Field(
        "cpu",
        description="twin only: depth from the CPU rasteriser (cloth and collision capsules, "
        "the same on every machine) or the GL renderer (the whole scene)",
    )
    stride: int = Field(1, ge=1, le=8, description="use every n-th pixel row and column")
    grip_follow: float = Field(
        0.0,
        ge=0.0,
        le=2.0,
        description="[m] the estimate's warm start slides the cloth with a moving grip over "
        "this rest distance from the gripped vertices (0: off; see EstimatorSettings); "
        "a physics prior's motion replaces it",
    )
    prior_vertices: int = Field(
        0,
        ge=0,
        le=2000,
        description="vertices of the physics prior, a coarse flex of the garment moved by the "
        "joint state whose motion starts each fit (0: off; see perception.cloth_prior)",
    )
    prior_gain: float = Field(
        1.0, ge=0.0, le=1.0, description="share of the gap between the prior and each fit closed"
    )
    markers: MarkerSpec | None = Field(
        None, description="dots on the garment that the colour image shows (None: depth only)"
    )

    @model_validator(mode="after")
    def _prior_is_big_enough(self) -> CameraSpec:
        if 0 < self.prior_vertices < 30:
            raise ValueError(f"prior_vertices must be 0 (off) or >= 30, got {self.prior_vertices}")
        return self


def with_markers(task: Task, markers: bool | None) -> Task:
    """``task`` with its camera's garment dots on (its own or the default layout) or off.

    None leaves the task as it is; benchmarks compare both on one task.
    """
    if markers is None or (markers and task.camera.markers is not None):
        return task
    spec = MarkerSpec() if markers else None
    return task.model_copy(update={"camera": task.camera.model_copy(update={"markers": spec})})


class Task(_Strict):
    """One dressing task."""

    name: str
    description: str = ""
    rig: str | None = Field(None, description="rig MJCF path; the reference rig when absent")
    scene: Literal["sleeve", "assist"]
    garment: GarmentSpec = GarmentSpec()
    grips: list[GripSpec] = []
    hold: HoldSpec = HoldSpec()
    cloth_source: Literal["sim", "camera"] = "sim"
    camera: CameraSpec = CameraSpec()
    start_pose: str = Field(description="a key of `poses`: the pose the scene is built in")
    poses: dict[str, dict[str, JointValue]] = Field(description="named poses: joint -> [rad]")
    actions: list[Action] = Field(min_length=1)
    success: SuccessSpec = SuccessSpec()

    @model_validator(mode="after")
    def _poses_exist(self) -> Task:
        if self.start_pose not in self.poses:
            raise ValueError(f"start_pose {self.start_pose!r} is not in poses {sorted(self.poses)}")
        for i, action in enumerate(self.actions):
            seed = getattr(action, "seed_pose", None)
            named = [*getattr(action, "poses", []), *([seed] if seed else [])]
            for pose in named:
                if pose not in self.poses:
                    raise ValueError(
                        f"actions[{i}] names pose {pose!r}; poses are {sorted(self.poses)}"
                    )
        return self


ACTION_TYPES = ("align", "approach", "drag", "grip", "idle", "release", "stretch", "track")


def shipped_tasks() -> list[str]:
    """Names of the tasks shipped in ``sim/tasks``."""
    return sorted(p.stem for p in TASKS_DIR.glob("*.yaml"))


def resolve_task_path(name_or_path: str | Path) -> Path:
    """A shipped task's file from its name, or the given path."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise ConfigError(path, None, "no such task file")
        return path
    shipped = TASKS_DIR / f"{name_or_path}.yaml"
    if not shipped.is_file():
        raise ConfigError(None, "task", f"unknown task {str(name_or_path)!r}", shipped_tasks())
    return shipped


def _field_path(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ACTION_TYPES and out:
            continue  # the discriminator's tag, not a field
        else:
            out += ("." if out else "") + str(part)
    return out


def load_task(name_or_path: str | Path) -> Task:
    """Load and validate a task.

    Raises:
        ConfigError: Missing file, not UTF-8 text, bad YAML, a key given twice, or a field
            that does not validate; the message names the file, the action's index and the
            field.
    """
    path = resolve_task_path(name_or_path)
    raw = read_yaml(path, "task")
    if not isinstance(raw, dict):
        raise ConfigError(path, None, "a task file is a mapping of fields")
    try:
        return Task.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        field = _field_path(tuple(err["loc"]))
        msg = err["msg"]
        if err["type"] == "union_tag_invalid":
            msg = "unknown action type"
            raise ConfigError(
                path,
                field + ".type",
                msg,
                ACTION_TYPES,
            ) from None
        raise ConfigError(path, field or None, msg) from None
