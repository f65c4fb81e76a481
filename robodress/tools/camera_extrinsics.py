"""``robodress-camera-extrinsics``: the camera's pose in the rig frame from a marker on a gripper.

The arm carrying an ArUco marker (``--effector``, default ``r_hand``) moves through a
list of poses; at each, once settled, one colour image is taken, the marker detected and
its pose solved (OpenCV, the ``camera`` extra), and the marker body's pose computed from
the *measured* joints (FK). :func:`robodress.perception.extrinsics.solve_marker_extrinsics`
then gives ``T_world_camera`` and ``T_gripper_marker`` with every pose's residual.

On hardware (``--hw``) the poses come from a plan YAML (``--poses``)::

    effector: r_hand                  # the effector whose body carries the marker
    marker: {dictionary: DICT_4X4_50, id: 7, size_m: 0.07}   # size: the black square [m]
    poses:                            # joint angles [rad]; joints not named keep theirs
      - {r_shoulder_pitch: 0.6, r_shoulder_roll: 0.3, r_elbow: 1.8, r_wrist_pitch: -0.4}

Each straight joint-space move is checked against the rig's collision spheres before the
arm moves. The result is written to ``--out`` as YAML whose ``camera`` entry is a
hw_config camera entry (``--write-hw`` also puts it into the hw_config itself, keeping
the old file as ``.bak``; comments are not kept).

``--sim`` runs the same procedure in the twin: the sleeve scene with the marker rendered
on the right paddle (:mod:`robodress.hal.sim.marker`), the arm moved by the twin's
physics, images rendered from the scene's camera; without ``--poses`` it picks poses
where the camera sees the marker. It also prints the error against the true camera pose.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from robodress.errors import ConfigError, HardwareError
from robodress.hal.base import Backend
from robodress.hal.sim.marker import MarkerSpec, require_cv2
from robodress.model import MujocoKinematics, RigModel, load_rig
from robodress.perception.extrinsics import (
    ExtrinsicsResult,
    MarkerObservations,
    make_transform,
    pose_error,
    solve_marker_extrinsics,
)
from robodress.safety import JointLimits
from robodress.tools.common import EXIT_OK, EXIT_PROBLEM, confirm, emit_json, run_tool
from robodress.yamlfile import read_yaml

#: Grabs one colour image and its intrinsics, quickly: (rgb (h, w, 3) uint8, K (3, 3)).
Grab = Callable[[], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Plan:
    """What to move and where: the effector carrying the marker, the marker, the poses."""

    effector: str
    marker: MarkerSpec
    poses: list[dict[str, float]]


@dataclass(frozen=True)
class Detection:
    """The marker in one image: corners (4, 2) [px], its pose (4, 4), the PnP error [px]."""

    corners: np.ndarray
    T_camera_marker: np.ndarray
    reprojection_px: float


@dataclass(frozen=True)
class Sample:
    """One calibration pose: measured joints (nq,), FK pose of the marker body, detection."""

    q: np.ndarray
    T_world_gripper: np.ndarray
    detection: Detection | None


def read_plan(path: str | Path, rig: RigModel) -> Plan:
    """Read a plan YAML (see the module docstring); errors name the file and the field."""
    path = Path(path)
    data = read_yaml(path, "plan")
    if not isinstance(data, dict) or not isinstance(data.get("poses"), list):
        raise ConfigError(path, "poses", "the plan needs a list of poses")
    effector = str(data.get("effector", "r_hand"))
    if effector not in rig.effectors:
        raise ConfigError(path, "effector", f"no effector {effector!r}", rig.effectors)
    m = data.get("marker") or {}
    if not isinstance(m, dict) or set(m) - {"dictionary", "id", "size_m"}:
        raise ConfigError(path, "marker", "keys are dictionary, id, size_m")
    try:
        marker = MarkerSpec(
            dictionary=str(m.get("dictionary", "DICT_4X4_50")),
            marker_id=int(m.get("id", 7)),
            size_m=float(m.get("size_m", 0.07)),
            body=rig.effector(effector).body,
        )
    except (TypeError, ValueError) as exc:
        raise ConfigError(path, "marker", str(exc)) from None
    if not marker.size_m > 0:
        raise ConfigError(path, "marker.size_m", "must be > 0 [m]")
    poses = []
    for i, pose in enumerate(data["poses"]):
        if not isinstance(pose, dict) or not pose:
            raise ConfigError(path, f"poses[{i}]", "a pose maps joint names to angles [rad]")
        out = {}
        for name, value in pose.items():
            if name not in rig.joint_names:
                raise ConfigError(path, f"poses[{i}].{name}", "no such joint", rig.joint_names)
            j = rig.joint_index(name)
            if not isinstance(value, int | float) or not rig.q_min[j] <= value <= rig.q_max[j]:
                raise ConfigError(
                    path, f"poses[{i}].{name}",
                    f"{value!r} is not in [{rig.q_min[j]:.3f}, {rig.q_max[j]:.3f}] rad",
                )
            out[name] = float(value)
        poses.append(out)
    return Plan(effector, marker, poses)


def plan_targets(plan: Plan, rig: RigModel, q_now: np.ndarray) -> list[np.ndarray]:
    """Each pose as a full q (nq,): the joints a pose does not name keep the previous value."""
    out, q = [], np.asarray(q_now, float).copy()
    for pose in plan.poses:
        q = q.copy()
        for name, value in pose.items():
            q[rig.joint_index(name)] = value
        out.append(q)
    return out


def check_targets(kin: MujocoKinematics, targets: list[np.ndarray],
                  plan_path: str | Path | None = None) -> None:
    """Raise unless the rig's collision spheres are apart at every pose."""
    for i, q in enumerate(targets):
        clearance = kin.min_sphere_clearance(q)
        if clearance < 0.0:
            raise ConfigError(
                plan_path, f"poses[{i}]",
                f"the rig collides with itself here (overlap {-100 * clearance:.1f} cm)",
            )


def detect_marker(image: np.ndarray, K: np.ndarray, marker: MarkerSpec) -> Detection | None:
    """The marker's corners and pose in ``image`` (RGB), or None when it is not seen."""
    cv2 = require_cv2()
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, marker.dictionary))
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    gray = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    corners, ids, _ = cv2.aruco.ArucoDetector(dictionary, params).detectMarkers(gray)
    if ids is None or marker.marker_id not in ids.ravel():
        return None
    c = np.asarray(corners[list(ids.ravel()).index(marker.marker_id)], float).reshape(4, 2)
    obj = marker.corners()
    ok, rvec, tvec = cv2.solvePnP(obj, c, K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        return None
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, None)
    err = float(np.sqrt(np.mean(np.sum((proj.reshape(4, 2) - c) ** 2, axis=1))))
    return Detection(c, make_transform(cv2.Rodrigues(rvec)[0], tvec.ravel()), err)


def move_to(
    backend: Backend, q_goal: np.ndarray, joints: Sequence[int], rng: np.random.Generator,
    tol: float = 0.02, timeout_s: float = 10.0,
) -> np.ndarray:
    """Move ``joints`` to their ``q_goal`` values on a planned, timed, collision-free path.

    The other joints hold their last command. The trajectory
    (:func:`robodress.planning.planner.plan_trajectory`, within the backend's limits;
    5-12 ms for these moves, well inside the servos' 100 ms Bus Watchdog) is sent tick by
    tick; then the goal is held until every joint is within ``tol`` [rad] or
    ``timeout_s`` [s] passes. Returns the measured q.

    Raises:
        ConfigError: The goal is outside the backend's limits (the hw_config's limits
            and calibrated ranges can be tighter than the rig's).
        PlanningError: No collision-free path. HardwareError: The goal is not reached.
    """
    from robodress.planning.planner import plan_trajectory

    q_start = backend.filter.q_cmd.copy()
    joints = np.asarray(joints, dtype=int)
    goal = q_start.copy()  # the other joints hold their last command
    goal[joints] = np.asarray(q_goal, float)[joints]
    lim = backend.limits
    outside = np.flatnonzero((goal < lim.q_min) | (goal > lim.q_max))
    if len(outside):
        text = ", ".join(f"{backend.rig.joint_names[i]}={goal[i]:.3f} not in "
                         f"[{lim.q_min[i]:.3f}, {lim.q_max[i]:.3f}]" for i in outside)
        raise ConfigError(None, "poses", f"outside this backend's joint limits: {text}")
    traj, _ = plan_trajectory(backend.rig, q_start, goal, backend.limits, rng, joints=joints,
                              dt=backend.control_dt)
    for q in traj.q[1:]:
        backend.send_positions(q)
        backend.wait_for_tick()
    for _ in range(int(np.ceil(timeout_s / backend.control_dt))):
        q = backend.read_state().q
        # Reached, and the command has caught up with the goal too (a lag hold or the
        # acceleration window can leave it short while the arm passes the goal).
        if np.max(np.abs(q - goal)) < tol and np.array_equal(backend.filter.q_cmd, goal):
            return q
        backend.send_positions(goal)
        backend.wait_for_tick()
    off = np.abs(backend.read_state().q - goal)
    worst = [backend.rig.joint_names[i] for i in np.flatnonzero(off >= tol)]
    raise HardwareError(
        f"pose not reached within {timeout_s:g} s: {worst} off by {off.max():.3f} rad"
    )


def settle(
    backend: Backend, hold_s: float, tol: float = 0.02, still: float = 0.02,
    timeout_s: float = 5.0,
) -> np.ndarray:
    """Hold the last command until the arm has been at it and still for ``hold_s`` [s].

    At it: every joint within ``tol`` [rad]; still: every speed below ``still`` [rad/s].
    Returns the measured q.

    Raises:
        HardwareError: The arm does not come to rest within ``timeout_s`` [s].
    """
    goal = backend.filter.q_cmd.copy()
    need = max(1, int(round(hold_s / backend.control_dt)))
    calm = 0
    for _ in range(need + int(np.ceil(timeout_s / backend.control_dt))):
        backend.send_positions(goal)
        backend.wait_for_tick()
        state = backend.read_state()
        ok = np.max(np.abs(state.q - goal)) < tol and np.max(np.abs(state.qd)) < still
        calm = calm + 1 if ok else 0
        if calm >= need:
            return state.q
    raise HardwareError(f"the arm did not come to rest at the pose within {timeout_s:g} s")


def take_samples(
    backend: Backend,
    grab: Grab,
    targets: list[np.ndarray],
    kin: MujocoKinematics,
    effector: str,
    marker: MarkerSpec,
    rng: np.random.Generator,
    settle_s: float = 0.5,
    say: Callable[[str], None] = lambda _: None,
) -> tuple[list[Sample], np.ndarray]:
    """Visit every target, wait until the arm rests (:func:`settle`), grab; then detect.

    ``grab`` runs between two ticks and must return well within the servos' Bus Watchdog
    (a queued camera frame); the detections (tens of ms each) wait until the arm has
    visited every pose. Returns the samples and the last image's K.
    """
    shots = []
    chain = backend.rig.effector(effector).chain
    for i, q_goal in enumerate(targets):
        move_to(backend, q_goal, chain, rng)
        q = settle(backend, settle_s)
        image, K = grab()
        shots.append((q, image, K))
        say(f"  pose {i} reached")
    samples = []
    for i, (q, image, K) in enumerate(shots):
        det = detect_marker(image, K, marker)
        fk = kin.body_pose(q, marker.body)
        samples.append(Sample(q, make_transform(fk.R_world_site, fk.p_world), det))
        say(f"  pose {i}: " + (f"marker seen, PnP {det.reprojection_px:.2f} px"
                               if det else "marker NOT seen"))
    return samples, (shots[-1][2] if shots else np.eye(3))


@dataclass(frozen=True)
class Solution:
    """The solve and which samples it used.

    Attributes:
        result: Transforms and residuals (residuals in the order of ``used``).
        used: Indices of the samples used.
        rejected: Why each other sample was left out, by index.
    """

    result: ExtrinsicsResult
    used: list[int]
    rejected: dict[int, str]


def solve(
    samples: list[Sample], K: np.ndarray, marker: MarkerSpec, max_reprojection_px: float = 1.5
) -> Solution:
    """Solve from the samples where the marker was seen well (reprojection-refined).

    A detection whose own PnP leaves more than ``max_reprojection_px`` is dropped (a
    corner hidden by the arm, a blurred frame); then, while the worst pose's reprojection
    error after the solve exceeds the same bound and three times the median, that pose
    is dropped and the solve repeated (at least four poses are kept).

    Raises:
        DegeneratePosesError: Too few good poses, or poses that do not determine the answer.
    """
    rejected: dict[int, str] = {}
    used = []
    for i, smp in enumerate(samples):
        if smp.detection is None:
            rejected[i] = "marker not seen"
        elif smp.detection.reprojection_px > max_reprojection_px:
            rejected[i] = f"marker pose fits its corners to {smp.detection.reprojection_px:.1f} px"
        else:
            used.append(i)
    while True:
        dets = [samples[i].detection for i in used]
        A = np.array([samples[i].T_world_gripper for i in used]).reshape(-1, 4, 4)
        B = np.array([d.T_camera_marker for d in dets if d]).reshape(-1, 4, 4)
        px = np.array([d.corners for d in dets if d]).reshape(-1, 4, 2)
        result = solve_marker_extrinsics(A, B, MarkerObservations(K, marker.corners(), px))
        err = result.reprojection_px
        if err is None or len(used) <= 4:
            break
        worst = int(np.argmax(err))
        if err[worst] <= max(max_reprojection_px, 3.0 * float(np.median(err))):
            break
        rejected[used.pop(worst)] = f"disagrees with the others by {err[worst]:.1f} px"
    return Solution(result, used, dict(sorted(rejected.items())))


def suggest_targets(
    kin: MujocoKinematics, q_start: np.ndarray, effector: str, marker: MarkerSpec,
    T_world_camera: np.ndarray, K: np.ndarray, size: tuple[int, int], n: int,
    rng: np.random.Generator, avoid: np.ndarray | None = None, max_tilt_deg: float = 45.0,
    limits: JointLimits | None = None,
) -> list[np.ndarray]:
    """``n`` poses of ``effector``'s arm where the camera sees the marker face-on enough.

    The marker must project inside the image (40 px margin) facing the camera within
    ``max_tilt_deg``, the spheres stay 1 cm apart, and the marker body keeps 12 cm from
    the ``avoid`` points (e.g. the cloth, shape (k, 3)). Joints are drawn within
    ``limits`` (a backend's, which the hw_config may tighten; default the rig's).
    """
    rig = kin.rig
    lim = JointLimits.from_rig(rig) if limits is None else limits
    chain = list(rig.effector(effector).chain)
    T_cw = np.linalg.inv(T_world_camera)
    w, h = size
    out: list[np.ndarray] = []
    for _ in range(200 * n):
        if len(out) == n:
            break
        q = q_start.copy()
        q[chain] = rng.uniform(lim.q_min[chain], lim.q_max[chain])
        fk = kin.body_pose(q, marker.body)
        T_cm = T_cw @ make_transform(fk.R_world_site, fk.p_world) @ marker.T_body_marker
        p = T_cm[:3, 3]
        if p[2] < 0.25 or -T_cm[:3, 2] @ p / np.linalg.norm(p) < np.cos(np.radians(max_tilt_deg)):
            continue
        c = marker.corners() @ T_cm[:3, :3].T + p
        uv = (c[:, :2] / c[:, 2:]) * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
        if np.any(uv < 40) or np.any(uv > [w - 40, h - 40]) or kin.min_sphere_clearance(q) < 0.01:
            continue
        if avoid is not None and np.min(np.linalg.norm(avoid - fk.p_world, axis=1)) < 0.12:
            continue
        out.append(q)
    return out


def result_document(
    sol: Solution, plan: Plan, kind: str, serial: str | None
) -> dict[str, Any]:
    """The YAML document written by the tool: a hw_config ``camera`` entry and the details."""
    result = sol.result

    def rows(T: np.ndarray) -> list[list[float]]:
        return [[round(float(x), 6) for x in row] for row in T]

    return {
        "camera": {"kind": kind, "serial": serial, "T_world_camera": rows(result.T_world_camera)},
        "extrinsics": {
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "effector": plan.effector,
            "body": plan.marker.body,
            "marker": {"dictionary": plan.marker.dictionary, "id": plan.marker.marker_id,
                       "size_m": plan.marker.size_m},
            "T_gripper_marker": rows(result.T_gripper_marker),
            "poses_used": sol.used,
            "poses_rejected": sol.rejected,
            "residual_mm": [round(float(x), 2) for x in result.residual_mm],
            "residual_deg": [round(float(x), 3) for x in result.residual_deg],
            "reprojection_px": [] if result.reprojection_px is None
            else [round(float(x), 3) for x in result.reprojection_px],
        },
    }


def write_result(path: Path, document: dict[str, Any]) -> Path:
    """Write the result YAML (the ``camera`` entry is checked against the hw_config schema)."""
    from robodress.hal.dynamixel.config import CameraEntry

    CameraEntry(**document["camera"])
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        "# robodress-camera-extrinsics: copy 'camera' into the hw_config\n"
        + yaml.safe_dump(document, sort_keys=False, default_flow_style=None)
    )
    return path


def write_into_hw_config(hw: Path, document: dict[str, Any]) -> None:
    """Replace the hw_config's ``camera`` entry (the old file is kept as ``.bak``)."""
    from robodress.hal.dynamixel.config import CameraEntry, read_hw_config_file, write_hw_config

    file = read_hw_config_file(hw)
    bak = hw.with_name(hw.name + ".bak")
    bak.write_text(hw.read_text())
    write_hw_config(hw, file.model_copy(update={"camera": CameraEntry(**document["camera"])}))


def _summary(sol: Solution, samples: list[Sample]) -> dict[str, Any]:
    result = sol.result
    return {
        "poses": len(samples),
        "detected": int(sum(s.detection is not None for s in samples)),
        "used": sol.used,
        "rejected": {str(k): v for k, v in sol.rejected.items()},
        "residual_mm": result.residual_mm.round(2).tolist(),
        "residual_deg": result.residual_deg.round(3).tolist(),
        "residual_mm_median": float(np.median(result.residual_mm)),
        "residual_mm_max": float(np.max(result.residual_mm)),
        "residual_deg_max": float(np.max(result.residual_deg)),
        "T_world_camera": result.T_world_camera.round(6).tolist(),
    }


def run_sim(args: argparse.Namespace, say: Callable[[str], None]) -> dict[str, Any]:
    """The procedure in the twin (see the module docstring); the report."""
    from robodress.hal.sim import SceneParams, SimBackend, build_scene
    from robodress.hal.sim.camera import MJ_TO_OPTICAL
    from robodress.hal.sim.gl import OffscreenRenderer
    from robodress.hal.sim.marker import add_marker
    from robodress.perception.camera import intrinsics_from_fovy

    rig = load_rig(args.rig)
    plan = read_plan(args.poses, rig) if args.poses else Plan(args.effector, MarkerSpec(), [])
    if not args.poses:
        plan = Plan(plan.effector, MarkerSpec(body=rig.effector(plan.effector).body), [])
    w, h = args.size
    params = SceneParams(scene=args.scene, n_vertices=args.sim_vertices)
    if w > 1280 or h > 720:  # the scene's offscreen buffer is at least 1280x720
        params = SceneParams(scene=args.scene, n_vertices=args.sim_vertices,
                             camera_width=w, camera_height=h)
    ms = add_marker(build_scene(params, rig=rig), plan.marker)
    backend = SimBackend(ms.scene, speed_scale=args.speed)
    renderer = OffscreenRenderer(ms.scene.model, w, h)
    cam = ms.scene.model.camera(ms.scene.camera).id
    K = intrinsics_from_fovy(w, h, float(ms.scene.model.cam_fovy[cam]))
    kin = MujocoKinematics(rig)
    rng = np.random.default_rng(args.seed)
    with backend:
        d = backend.data
        T_true = make_transform(d.cam_xmat[cam].reshape(3, 3) @ MJ_TO_OPTICAL, d.cam_xpos[cam])
        q0 = backend.read_state().q
        if plan.poses:
            targets = plan_targets(plan, rig, q0)
        else:
            targets = suggest_targets(kin, q0, plan.effector, plan.marker, T_true, K, (w, h),
                                      args.n_poses, rng, avoid=ms.scene.vertices(d),
                                      limits=backend.limits)
        check_targets(kin, targets, args.poses)
        say(f"twin: {len(targets)} poses of {plan.effector}, images {w}x{h}")
        samples, K = take_samples(backend, lambda: (renderer.rgb(d, cam), K), targets, kin,
                                  plan.effector, plan.marker, rng, args.settle, say=say)
    renderer.close()
    sol = solve(samples, K, plan.marker, args.max_reprojection_px)
    dt, dr = pose_error(sol.result.T_world_camera, T_true)
    dtm, drm = pose_error(sol.result.T_gripper_marker, plan.marker.T_body_marker)
    report = _summary(sol, samples) | {
        "mode": "sim", "error_mm": float(1000 * dt), "error_deg": float(dr),
        "marker_error_mm": float(1000 * dtm), "marker_error_deg": float(drm),
    }
    return report | {"document": result_document(sol, plan, "sim", None)}


def run_hardware(args: argparse.Namespace, say: Callable[[str], None]) -> dict[str, Any]:
    """The procedure on the rig with an OAK; the report."""
    from robodress.hal.dynamixel import DynamixelBackend, DynamixelBus
    from robodress.hal.dynamixel.config import load_hw_config
    from robodress.perception.depthai_source import DepthaiCamera

    if not args.poses:
        raise ConfigError(None, "poses", "on hardware the poses come from a plan: pass --poses")
    rig = load_rig(args.rig)
    config = load_hw_config(args.hw, rig)
    plan = read_plan(args.poses, rig)
    entry = config.file.camera
    serial = args.serial or (entry.serial if entry else None)
    kin = MujocoKinematics(rig)
    camera = DepthaiCamera(np.eye(4), size=tuple(args.size), serial=serial)
    port = args.port or config.file.port
    bus = DynamixelBus(port, config.file.baud, config.file.latency_ms)
    backend = DynamixelBackend(rig, config, bus=bus, speed_scale=args.speed)

    def grab() -> tuple[np.ndarray, np.ndarray]:
        camera.read()  # a frame exposed while the arm was still settling
        frame = camera.read()
        if frame.image is None:
            raise HardwareError("the OAK gave no colour image")
        return frame.image, frame.image_K()

    with camera, backend:
        q0 = backend.read_state().q
        targets = plan_targets(plan, rig, q0)
        check_targets(kin, targets, args.poses)
        if not confirm(f"the {plan.effector} arm moves through {len(targets)} poses; "
                       "keep clear. Start?", args.yes):
            raise HardwareError("aborted: nothing moved")
        rng = np.random.default_rng(args.seed)
        samples, K = take_samples(backend, grab, targets, kin, plan.effector, plan.marker, rng,
                                  args.settle, say=say)
        move_to(backend, q0, rig.effector(plan.effector).chain, rng, tol=0.03)
    sol = solve(samples, K, plan.marker, args.max_reprojection_px)
    return _summary(sol, samples) | {
        "mode": "hardware",
        "document": result_document(sol, plan, entry.kind if entry else "oak-d", serial),
    }


PLAN_HELP = """plan YAML (--poses):
  effector: r_hand                  # the effector whose body carries the marker
  marker: {dictionary: DICT_4X4_50, id: 7, size_m: 0.07}   # size_m: the black square
  poses:                            # joint angles [rad]; joints not named keep theirs
    - {r_shoulder_pitch: 0.6, r_shoulder_roll: 0.3, r_elbow: 1.8, r_wrist_pitch: -0.4}

examples:
  robodress-camera-extrinsics --sim --out /tmp/camera.yaml
  robodress-camera-extrinsics --hw hw_config/reference_rig.yaml --poses plan.yaml \\
      --out hw_config/camera_extrinsics.yaml
"""


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a size WxH: {text!r}") from None
    return w, h


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="robodress-camera-extrinsics",
        description="The camera's pose in the rig frame from a marker held at known poses.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=PLAN_HELP,
    )
    parser.add_argument("--sim", action="store_true", help="run in the twin (rendered marker)")
    parser.add_argument("--hw", help="hardware config (the rig and its camera entry)")
    parser.add_argument("--rig", help="rig MJCF (default: the reference rig)")
    parser.add_argument("--port", help="serial port (overrides the hw_config's)")
    parser.add_argument("--poses", help="plan YAML: effector, marker, poses (format below)")
    parser.add_argument("--out", type=Path, help="write the result YAML here")
    parser.add_argument("--write-hw", action="store_true",
                        help="also put the camera entry into the hw_config (.bak kept)")
    parser.add_argument("--serial", help="the OAK's serial (default: the hw_config's, else any)")
    parser.add_argument("--size", type=_size, default=(1280, 720), help="image size WxH [px]")
    parser.add_argument("--speed", type=float, default=0.3, help="fraction of the speed limits")
    parser.add_argument("--settle", type=float, default=0.5, help="wait at each pose [s]")
    parser.add_argument("--effector", default="r_hand", help="--sim without --poses: the arm")
    parser.add_argument("--scene", default="sleeve", help="--sim: the twin scene")
    parser.add_argument("--sim-vertices", type=int, default=200, help="--sim: garment size")
    parser.add_argument("--n-poses", type=int, default=8, help="--sim without --poses")
    parser.add_argument("--seed", type=int, default=0, help="--sim: pose choice")
    parser.add_argument("--max-reprojection-px", type=float, default=1.5,
                        help="poses whose marker fits worse are left out [px]")
    parser.add_argument("--max-residual-mm", type=float, default=10.0,
                        help="a larger residual at any pose is reported as a problem")
    parser.add_argument("--yes", action="store_true", help="ask nothing")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``robodress-camera-extrinsics``."""

    def body(args: argparse.Namespace) -> int:
        if args.sim == bool(args.hw):
            raise ConfigError(None, "hw", "pass either --sim or --hw FILE")
        say = (lambda _: None) if args.json else print
        report = run_sim(args, say) if args.sim else run_hardware(args, say)
        doc = report.pop("document")
        if args.out:
            report["written"] = str(write_result(args.out, doc))
        if args.write_hw and args.hw:
            write_into_hw_config(Path(args.hw), doc)
            report["hw_config_updated"] = args.hw
        problems = []
        if report["residual_mm_max"] > args.max_residual_mm:
            worst = report["used"][int(np.argmax(report["residual_mm"]))]
            problems.append(f"residual {report['residual_mm_max']:.1f} mm at pose {worst} "
                            f"exceeds {args.max_residual_mm:g} mm")
        report["problems"] = problems
        if args.json:
            emit_json(report)
        else:
            _print(report)
        return EXIT_OK if not problems else EXIT_PROBLEM

    return run_tool("robodress-camera-extrinsics", build_parser(), body, argv)


def _print(r: dict[str, Any]) -> None:
    print(f"{r['detected']}/{r['poses']} poses with the marker seen, {len(r['used'])} used")
    for i, mm, deg in zip(r["used"], r["residual_mm"], r["residual_deg"]):
        print(f"  pose {i}: residual {mm:6.2f} mm {deg:6.3f} deg")
    for i, why in r["rejected"].items():
        print(f"  pose {i}: left out ({why})")
    print("T_world_camera:")
    for row in r["T_world_camera"]:
        print("  [" + ", ".join(f"{x:+.5f}" for x in row) + "]")
    if r["mode"] == "sim":
        print(f"error vs the twin's camera: {r['error_mm']:.2f} mm, {r['error_deg']:.3f} deg")
    if "written" in r:
        print(f"wrote {r['written']}")
    for p in r["problems"]:
        print(f"! {p}")


__all__ = [
    "Solution", "detect_marker", "main", "read_plan", "solve", "suggest_targets", "take_samples"
]


if __name__ == "__main__":
    raise SystemExit(main())
