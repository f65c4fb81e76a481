"""Turn a task into something that runs: the world, the action queue, a twin trial.

:func:`build_actions` maps task actions onto primitives; :func:`run_trial` builds the
twin scene for a task, runs the controller and measures the dressing metrics.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robodress.actions.align import Align
from robodress.actions.approach import Approach
from robodress.actions.base import ActionContext, ActionPrimitive
from robodress.actions.grip import Grip, Idle, Release
from robodress.actions.solvers import SolverCache
from robodress.actions.track import Track
from robodress.actions.traverse import Drag, Stretch
from robodress.cloth import LimbLink, limb_link, pierced
from robodress.control import end_state, metrics, tasks
from robodress.control.cloth_feed import twin_cloth_feed
from robodress.control.controller import Controller, RunResult
from robodress.control.task_check import check_resolution, check_task
from robodress.control.ticklog import TickLog
from robodress.control.world import World, capsule_spheres
from robodress.errors import ConfigError
from robodress.model import MujocoKinematics, RigModel, load_rig
from robodress.planning import ObstacleSpheres

log = logging.getLogger(__name__)


def pose_vector(rig: RigModel, base: np.ndarray, pose: dict[str, float]) -> np.ndarray:
    """A full joint vector: ``base`` with the named joints of ``pose`` set."""
    q = base.copy()
    for name, value in pose.items():
        q[rig.joint_index(name)] = value
    return q


def build_actions(
    task: tasks.Task, rig: RigModel, solvers: SolverCache, q_start: np.ndarray
) -> list[ActionPrimitive]:
    """The task's action queue as primitives."""
    out: list[ActionPrimitive] = []
    base = q_start.copy()
    for i, a in enumerate(task.actions):
        label = f"{i}:{a.type}"
        if a.type == "grip":
            out.append(Grip(label, a.effector, a.feature))
        elif a.type == "release":
            out.append(Release(label, a.effector))
        elif a.type == "idle":
            out.append(Idle(label, a.seconds))
        elif a.type == "track":
            poses = [pose_vector(rig, base, task.poses[p]) for p in a.poses]
            moved = np.flatnonzero(np.any([np.abs(p - base) > 1e-12 for p in poses], axis=0))
            joints = np.intersect1d(moved, rig.arm_joint_indices)
            base = poses[-1]
            joints = joints if len(joints) else rig.arm_joint_indices
            out.append(Track(label, poses, joints, a.optional))
        elif a.type == "approach":
            seed = pose_vector(rig, base, task.poses[a.seed_pose])
            out.append(Approach(label, a.effector, a.feature, a.target, a.distance, seed, solvers))
        elif a.type == "align":
            out.append(
                Align(
                    label,
                    a.effector,
                    a.feature,
                    a.target,
                    a.step,
                    a.timeout,
                    a.orientation_weight,
                    solvers,
                    tie_tolerance=a.tie_tolerance,
                )
            )
        elif a.type == "stretch":
            out.append(Stretch(label, a.effector, a.anchor, a.distance, a.max_seconds, solvers))
        elif a.type == "drag":
            out.append(
                Drag(
                    label,
                    a.effector,
                    a.along,
                    np.array(a.offset),
                    a.max_seconds,
                    solvers,
                    a.offset_from,
                    a.stop_short,
                )
            )
    return out


@dataclass
class TrialMetrics:
    """What one trial measured (the field's metrics; see :mod:`robodress.control.metrics`)."""

    success: bool
    failure: metrics.Failure | None
    reason: str
    whole_arm_ratio: float
    upper_arm_ratio: float
    sleeve_on_arm_m: float
    #: The opening's loop links the limb's axis at the end (linking number +-1).
    linked: bool
    #: Where the limb's axis crosses the opening, past the shoulder [m] (< 0: below it).
    past_shoulder_m: float | None
    crossed: bool
    pierced: bool
    safety_violations: int
    max_speed_ratio: float
    safety_clips: int
    #: Largest commanded acceleration over its (scaled) limit, any joint, any tick.
    max_accel_ratio: float
    #: Joint-ticks where the safety filter's acceleration window gave way (0 expected).
    give_ways: int
    min_clearance_m: float
    min_command_clearance_m: float
    peak_contact_force_n: float
    seconds_above_2n: float
    peak_stretch_ratio: float
    sim_seconds: float
    wall_seconds: float
    actions: list[dict[str, Any]] = field(default_factory=list)
    #: ``cloth_source: camera`` only: frames read and rejected, median frame time [ms].
    camera: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


class TrialObserver:
    """Collects per-tick measurements the metrics need (contact forces, stretch, clearance)."""

    def __init__(
        self,
        backend,
        rig: RigModel,
        kin: MujocoKinematics,
        world: World,
        success: tasks.SuccessSpec,
    ) -> None:
        self.backend = backend
        self.rig = rig
        self.kin = kin
        self.world = world
        garment = world.garment
        self.edges = garment.edges
        self.rest = np.linalg.norm(
            garment.vertices[self.edges[:, 0]] - garment.vertices[self.edges[:, 1]], axis=1
        )
        self.peak_force = 0.0
        self.above_2n = 0.0
        self.peak_stretch = 1.0
        self.min_clearance = np.inf
        self.min_command_clearance = np.inf
        self.crossed = False
        self.ever_pierced = False
        self.success = success
        self.ever_linked = False

    def __call__(self, tick: int, record: dict) -> None:
        contacts = self.backend.cloth_contacts()
        force = max(contacts.per_body.values(), default=0.0)
        self.peak_force = max(self.peak_force, force)
        if force > 2.0:
            self.above_2n += self.backend.control_dt
        vertices, _ = self.backend.live_mesh()
        if tick % 5 == 0:
            lengths = np.linalg.norm(
                vertices[self.edges[:, 0]] - vertices[self.edges[:, 1]], axis=1
            )
            self.peak_stretch = max(self.peak_stretch, float(np.max(lengths / self.rest)))
            self.min_clearance = min(self.min_clearance, self._clearance(np.asarray(record["q"])))
            if not self.ever_linked:
                self.ever_linked = self.link(vertices, np.asarray(record["q"])).linked
        # Every command, not every fifth: a pose the planner or the IK did not certify may
        # last a tick or two (the hardware session's shadow refuses it beyond 2 mm).
        self.min_command_clearance = min(
            self.min_command_clearance, self._clearance(np.asarray(record["q_cmd"]))
        )
        if record.get("info", {}).get("crossed"):
            self.crossed = True
        if record.get("info", {}).get("pierced"):
            self.ever_pierced = True

    def link(self, vertices: np.ndarray, q: np.ndarray) -> LimbLink:
        """Where the success feature sits on the success limb now."""
        loop = self.world.garment.feature(self.success.feature).loop
        return limb_link(vertices[loop], limb_points(self.success.limb, self.kin, q, self.world))

    def _clearance(self, q: np.ndarray) -> float:
        obs = self.world.obstacles
        return self.kin.min_sphere_clearance(q, obs.centers, obs.radii)


def limb_points(names: list[str], kin: MujocoKinematics, q: np.ndarray, world: World) -> np.ndarray:
    """The limb's polyline: its hand tip, then the named joints or body points, in order.

    The tip is the tip site of the rig's effector that the first joint moves (the
    effector's own site without one), or the body's ``<prefix>_hand_tip`` for a body
    point ``<prefix>_<name>``. Shape (len(names) + 1, 3), world [m].
    """
    pts = []
    for name in names:
        if name in kin.rig.joint_names:
            pts.append(kin.joint_anchor(q, name))
        else:
            pts.append(world.body_point(name))
    return np.array([_hand_tip(names[0], kin, q, world), *pts])


def _hand_tip(first: str, kin: MujocoKinematics, q: np.ndarray, world: World) -> np.ndarray:
    rig = kin.rig
    if first in rig.joint_names:
        j = rig.joint_index(first)
        for name in rig.effectors:
            eff = rig.effector(name)
            if j in eff.chain:
                return kin.site_pose(q, eff.tip_site or name).p_world
        raise ConfigError(None, "success.limb", f"no effector beyond joint {first!r}")
    return world.body_point(first.rsplit("_", 1)[0] + "_hand_tip")


def final_metrics(
    task: tasks.Task,
    run: RunResult,
    observer: TrialObserver,
    ticklog: TickLog,
    backend,
    ctx: ActionContext,
) -> TrialMetrics:
    """The trial's metrics from its end state and its tick log."""
    state = backend.read_state()
    vertices, edges = backend.live_mesh()
    link = observer.link(vertices, state.q)
    capsules = [(p0, p1, r) for _, p0, p1, r in backend.capsules_world()]
    pierced_now = pierced(vertices, edges, capsules)
    was_pierced = observer.ever_pierced or pierced_now
    ticks = [r for r in ticklog.records if "q" in r]
    q_meas = np.array([r["q"] for r in ticks]) if ticks else np.zeros((0, ctx.rig.nq))
    # Against the speed scale in force at each tick (one scale for filter and metrics).
    scales = np.array([r.get("scale", 1.0) for r in ticks])
    v_max = backend.full_limits.v_max * scales[1:, None] if len(ticks) > 1 else backend.limits.v_max
    speeds = metrics.speed_report(q_meas, v_max, backend.control_dt)
    failure, reason = run.failure, run.reason
    hand_crossed = observer.crossed or not any(a.type == "align" for a in task.actions)
    if failure is None:
        failure, reason = metrics.dressing_verdict(
            link,
            observer.ever_linked,
            was_pierced,
            hand_crossed or not task.success.require_crossing,
            task.success.min_whole_arm_ratio,
            task.success.feature,
        )
    return TrialMetrics(
        success=failure is None,
        failure=failure,
        reason=reason,
        whole_arm_ratio=link.whole_arm_ratio,
        upper_arm_ratio=link.upper_arm_ratio,
        sleeve_on_arm_m=link.position if link.position is not None else 0.0,
        linked=link.linked,
        past_shoulder_m=link.past_shoulder if link.linked else None,
        crossed=observer.crossed,
        pierced=was_pierced,
        safety_violations=speeds.violations,
        max_speed_ratio=speeds.max_ratio,
        safety_clips=run.clips,
        max_accel_ratio=ticklog.check.max_accel_ratio,
        give_ways=backend.give_ways,
        min_clearance_m=float(observer.min_clearance),
        min_command_clearance_m=float(observer.min_command_clearance),
        peak_contact_force_n=observer.peak_force,
        seconds_above_2n=observer.above_2n,
        peak_stretch_ratio=observer.peak_stretch,
        sim_seconds=run.sim_seconds,
        wall_seconds=run.wall_seconds,
        actions=[asdict(o) for o in run.outcomes],
    )


@dataclass
class TrialVariation:
    """Randomised variation of a trial (the evaluation's axes).

    Attributes:
        n_vertices: Garment resolution (the task's when None).
        start_delta: Added to the start pose [rad], shape (nq,) or empty: moves the
            holding clamp, and with it the garment's initial pose.
        tilt_deg: Rotation of the held rim about the clamp's pad axis [deg].
        friction_scale: Factor on the cloth's friction.
        stiffness_scale: Factor on the cloth's edge stiffness (1 / solref time constant).
    """

    n_vertices: int | None = None
    start_delta: tuple[float, ...] = ()
    tilt_deg: float | None = None
    friction_scale: float = 1.0
    stiffness_scale: float = 1.0

    @classmethod
    def sample(
        cls,
        rng: np.random.Generator,
        rig: RigModel,
        kin: MujocoKinematics,
        q_start: np.ndarray,
        holder: str,
        resolutions: tuple[int, ...] = (528, 1020),
        shift: float = 0.02,
        tilt_deg: float = 10.0,
        scale: float = 0.2,
    ) -> TrialVariation:
        """A random variation of a trial.

        The holder moves up to ``shift`` [m], the rim tilts up to ``tilt_deg``, friction
        and stiffness vary within +-``scale``, and the resolution is one of ``resolutions``.
        """
        chain = list(rig.effector(holder).chain)
        jac, _ = kin.site_jacobian(q_start, holder)
        J = jac[:, chain]
        dp = rng.uniform(-shift, shift, 3)
        dq = np.zeros(rig.nq)
        dq[chain] = np.linalg.lstsq(J, dp, rcond=None)[0]
        return cls(
            n_vertices=int(rng.choice(resolutions)),
            start_delta=tuple(float(x) for x in dq),
            tilt_deg=float(rng.uniform(-tilt_deg, tilt_deg)),
            friction_scale=float(rng.uniform(1 - scale, 1 + scale)),
            stiffness_scale=float(rng.uniform(1 - scale, 1 + scale)),
        )


def scene_params(
    task: tasks.Task, variation: TrialVariation, q_start: np.ndarray
) -> dict[str, Any]:
    g = task.garment
    params: dict[str, Any] = {
        "scene": task.scene,
        "n_vertices": g.n_vertices if variation.n_vertices is None else variation.n_vertices,
        "radius": g.radius,
        "length": g.length,
        "mass": g.mass,
        "friction": g.friction * variation.friction_scale,
        "edge_solref": g.edge_solref / variation.stiffness_scale,
        "interior_depth": g.interior_depth,
        "q_start": tuple(float(x) for x in q_start),
    }
    if task.grips:
        params["grip_arc_deg"] = task.grips[0].arc_deg
    if task.hold.arc_in_pad_plane is not None:
        params["arc_in_pad_plane"] = task.hold.arc_in_pad_plane
    tilt = (task.hold.tilt_deg or 0.0) + (variation.tilt_deg or 0.0)
    if task.hold.tilt_deg is not None or variation.tilt_deg is not None:
        params["tilt_deg"] = tilt
    return params


def world_from_scene(scene, rig: RigModel) -> World:
    """The controller's view of a twin scene."""
    world = World(garment=scene.garment)
    world.body_points = {f"mannequin_{k}": np.asarray(v) for k, v in scene.body_points.items()}
    caps = [(c.p0, c.p1, c.radius) for c in scene.body_capsules]
    world.body_capsules = caps
    if caps:
        centers, radii = capsule_spheres(caps)
        world.obstacles = ObstacleSpheres(centers, radii)
    return world


def run_trial(
    task: tasks.Task,
    task_path: Path | None = None,
    variation: TrialVariation | None = None,
    seed: int = 0,
    run_dir: Path | None = None,
    video=None,
    realtime: bool = False,
    on_tick: Callable[[int, dict], None] | None = None,
    rig: RigModel | None = None,
    on_frame: Callable | None = None,
    state_path: Path | None = None,
) -> tuple[TrialMetrics, TickLog]:
    """Run one trial of ``task`` in the twin and measure it.

    With ``cloth_source: camera`` the actions see the garment only through the twin's
    depth camera and the perception layer's estimate (see
    :mod:`robodress.control.cloth_feed`); ``on_frame(frame, estimate, backend)`` is then
    called with every camera frame (the twin too, for comparisons with the truth). The
    metrics always use the simulator's ground truth. With ``state_path`` the end state is
    written there (see :mod:`robodress.control.end_state`).
    """
    from robodress.hal.sim import SimBackend, build_scene  # noqa: PLC0415

    variation = variation or TrialVariation()
    rig = rig or load_rig(task.rig)
    check_task(task, task_path, rig)  # before any scene is built
    check_resolution(task, variation.n_vertices, "n_vertices")
    q_start = pose_vector(rig, rig.home, task.poses[task.start_pose])
    if variation.start_delta:
        q_start = rig.clip_to_limits(q_start + np.asarray(variation.start_delta))
    scene = build_scene(scene_params(task, variation, q_start), rig=rig)
    world = world_from_scene(scene, rig)
    solvers = SolverCache(rig, max_obstacles=len(world.obstacles.radii))
    actions = build_actions(task, rig, solvers, scene.q_start)
    ticklog = TickLog(run_dir / "ticks.jsonl" if run_dir else None)
    ticklog.write(
        {
            "header": {
                "task": task.name,
                "rig": str(rig.path),
                "joints": rig.joint_names,
                "dt": rig.control_dt,
                "v_max": rig.v_max,
                "a_max": rig.a_max,
                "seed": seed,
                "variation": asdict(variation),
            }
        }
    )
    backend = SimBackend(scene, realtime=realtime, video=video)
    rng = np.random.default_rng(seed)
    kin = MujocoKinematics(rig)
    try:
        with backend:
            feed = None
            if task.cloth_source == "camera":
                # The prior knows the task's cloth, not the trial's varied one.
                g = task.garment
                nominal = {"friction": g.friction, "edge_solref": g.edge_solref}
                feed = twin_cloth_feed(
                    task.camera, backend, kin, world.body_capsules, rng, on_frame, nominal
                )
            ctx = ActionContext(backend, rig, kin, world, rng, cloth=feed)
            observer = TrialObserver(backend, rig, kin, world, task.success)

            def hook(tick: int, record: dict) -> None:
                if feed is not None:
                    state = backend.read_state()
                    estimate = feed.tick(state.stamp, state.q, backend.gripped)
                    if estimate is not None:
                        record["camera"] = {
                            "stamp": estimate.stamp,
                            "ok": estimate.ok,
                            "points": estimate.n_points,
                            "ms": round(estimate.timings["total"], 2),
                        }
                observer(tick, record)
                if on_tick is not None:
                    on_tick(tick, record)

            run = Controller(ctx, ticklog, realtime=realtime, on_tick=hook).run(actions)
            result = final_metrics(task, run, observer, ticklog, backend, ctx)
            if state_path is not None:
                vertices, _ = backend.live_mesh()
                limb = limb_points(task.success.limb, kin, backend.read_state().q, world)
                caps = [(p0, p1, r) for _, p0, p1, r in backend.capsules_world()]
                end_state.capture(vertices, world.garment, limb, caps).save(state_path)
            if feed is not None:
                result.camera = feed.stats.to_json()
    finally:
        ticklog.close()
    return result, ticklog


__all__ = [
    "TrialMetrics",
    "TrialVariation",
    "build_actions",
    "pose_vector",
    "run_trial",
]
