"""The camera cloth feed: depth frames in, a fresh cloth estimate out, for alignment.

With ``cloth_source: camera`` alignment does not see the simulator's vertices: a depth
camera looks at the garment and :class:`~robodress.perception.estimator.ClothEstimator`
fits the garment's template to each frame. This feed is the glue between the
controller's tick loop and the estimator:

- every tick it learns the joint state and which effectors hold the garment (grips and
  releases pin and unpin the template's vertices to the grippers' poses);
- once per camera period it reads a frame and runs the estimator with the robot's and
  the body's capsules at that time (to cut them out of the cloud and keep the estimate
  out of them);
- the actions read it as ``ActionContext.cloth``: the latest estimate, or
  :class:`~robodress.perception.estimator.StaleEstimateError` when it is older than
  one camera period plus one tick (never silently used).

In the twin the camera is read synchronously at the tick it is due (deterministic for
a seed); its stamp is the simulation time.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Self

import numpy as np

from robodress.hal.base import ClothObservation
from robodress.model import MujocoKinematics
from robodress.perception.camera import CameraSource, DepthFrame
from robodress.perception.cloth_prior import ClothPrior
from robodress.perception.estimator import ClothEstimator, Estimate
from robodress.perception.markers import MarkerLayout, marker_layout

log = logging.getLogger(__name__)

#: (effector, feature) -> gripped template vertex ids, shape (k,).
GripVertices = Callable[[str, str], np.ndarray]
#: [s] The physics prior's step: twice the twin's, still clear of tunnelling (4 ms).
PRIOR_TIMESTEP = 0.004
#: Called with every frame and its estimate (benchmarks, recorders).
FrameHook = Callable[[DepthFrame, Estimate], None]


@dataclass
class FeedStats:
    """What the feed did (for the run summary).

    Attributes:
        frames: Frames read.
        rejected: Frames the estimator refused.
        frame_ms: Time from the raw frame to the estimate, per accepted frame [ms].
        prior_ms: Time the physics prior took per accepted frame (its steps since the
            last accepted frame and its correction) [ms]; empty without a prior.
    """

    frames: int = 0
    rejected: int = 0
    frame_ms: list[float] = field(default_factory=list)
    prior_ms: list[float] = field(default_factory=list)

    def to_json(self) -> dict:
        """Counts and the median frame time [ms]."""
        ms = float(np.median(self.frame_ms)) if self.frame_ms else None
        out = {"frames": self.frames, "rejected": self.rejected, "frame_ms_median": ms}
        if self.prior_ms:
            out["prior_ms_median"] = float(np.median(self.prior_ms))
        return out


class CameraClothFeed:
    """Keeps a cloth estimate fresh from a camera for the controller's actions.

    Args:
        camera: The depth camera (the twin's, with noise, or a device).
        estimator: The garment's estimator, initialised at the task's initial pose.
        kin: Numeric FK of the rig (capsules and gripper poses at the frame's time).
        body_capsules: Static body parts (p0, p1, radius) in the world [m].
        grip_vertices: The template vertices an effector holds of a feature.
        period: Camera period [s] (e.g. 1 / 30).
        tick: Control period [s]; estimates older than ``period + tick`` are stale.
        on_frame: Optional hook called with every frame and its estimate.
        prior: Optional physics prior (:class:`~robodress.perception.cloth_prior.ClothPrior`)
            stepped with the joint state; its motion is the fit's warm start and each
            fit corrects it by ``prior_gain``.
        prior_gain: Share of the gap between the prior and each fit closed, in [0, 1].
    """

    def __init__(
        self,
        camera: CameraSource,
        estimator: ClothEstimator,
        kin: MujocoKinematics,
        body_capsules: list[tuple[np.ndarray, np.ndarray, float]],
        grip_vertices: GripVertices,
        period: float,
        tick: float,
        on_frame: FrameHook | None = None,
        prior: ClothPrior | None = None,
        prior_gain: float = 1.0,
    ) -> None:
        if not period > 0 or not tick > 0:
            raise ValueError(f"camera period and tick must be > 0, got {period}, {tick}")
        if not 0.0 <= prior_gain <= 1.0:
            raise ValueError(f"prior gain must be in [0, 1], got {prior_gain}")
        self.camera = camera
        self.estimator = estimator
        self.kin = kin
        self.body_capsules = list(body_capsules)
        self.grip_vertices = grip_vertices
        self.period = float(period)
        self.max_age = float(period) + float(tick)
        self.on_frame = on_frame
        self.prior = prior
        self.prior_gain = float(prior_gain)
        self._prior_s = 0.0  # prior time since the last frame [s]
        self.stats = FeedStats()
        self.last: Estimate | None = None
        self._now = estimator.stamp
        self._next = estimator.stamp
        self._held: dict[str, str] = {}

    @classmethod
    def for_scene(
        cls,
        camera: CameraSource,
        scene: Any,
        start_vertices: np.ndarray,
        stamp: float,
        spec: Any,
        kin: MujocoKinematics,
        body_capsules: list[tuple[np.ndarray, np.ndarray, float]],
        tick: float,
        q: np.ndarray | None = None,
        nominal: Mapping[str, float] | None = None,
        markers: MarkerLayout | None = None,
        **kwargs: Any,
    ) -> Self:
        """A feed whose estimator starts from a twin scene's garment (its initial pose).

        Args:
            camera: The depth camera.
            scene: The task's :class:`~robodress.hal.sim.SimScene` (garment and grips).
            start_vertices: The settled garment's vertices [m], shape (n, 3).
            stamp: Time those vertices describe, on the camera's clock [s].
            spec: The task's :class:`~robodress.control.tasks.CameraSpec` (fps, stride,
                the estimator's options, the physics prior).
            kin: Numeric FK of the rig.
            body_capsules: Static body parts (p0, p1, radius) [m].
            tick: Control period [s].
            q: Joint positions at ``stamp`` [rad]; needed when ``spec`` asks for a prior.
            nominal: Garment parameters of the prior's scene that differ from
                ``scene``'s (e.g. the task's friction where the twin varied it).
            markers: The garment's dot layout, if already built from ``spec`` (default:
                built here).
            **kwargs: Passed to the constructor (``on_frame``, ``clock``).

        Raises:
            ValueError: ``spec`` asks for a physics prior and ``q`` is missing.
        """
        from robodress.perception.estimator import EstimatorSettings  # noqa: PLC0415

        settings = EstimatorSettings(stride=spec.stride, grip_follow=spec.grip_follow)
        if markers is None:
            markers = garment_markers(spec, scene.garment)
        estimator = ClothEstimator(scene.garment, start_vertices, settings, stamp, markers)
        prior = None
        if spec.prior_vertices:
            if q is None:
                raise ValueError("a physics prior needs the joint positions at the start (q)")
            prior = scene_prior(
                scene, start_vertices, q, stamp, spec.prior_vertices, nominal or {}
            )
        return cls(
            camera,
            estimator,
            kin,
            body_capsules,
            lambda effector, feature: scene.grip(effector, feature).vertices,
            1.0 / spec.fps,
            tick,
            prior=prior,
            prior_gain=spec.prior_gain,
            **kwargs,
        )

    def tick(self, now: float, q: np.ndarray, gripped: Mapping[str, str]) -> Estimate | None:
        """Advance to ``now``: follow grips and releases, read and fit a frame when due.

        Args:
            now: Current time on the camera's clock [s].
            q: Joint positions now [rad], shape (nq,).
            gripped: Effector -> feature of every grip held now.

        Returns:
            The new estimate when a frame was read this tick, else None.
        """
        self._now = float(now)
        self._follow_grips(q, gripped)
        self._advance_prior(now, q)
        if now + 1e-9 < self._next:
            return None
        while self._next <= now + 1e-9:
            self._next += self.period
        frame = self.camera.read()
        estimate = self._fit(frame, q)
        self.last = estimate
        if self.on_frame is not None:
            self.on_frame(frame, estimate)
        return estimate

    def __call__(self) -> ClothObservation:
        """The latest estimate as a cloth observation.

        Raises:
            StaleEstimateError: It is older than one camera period plus one tick.
        """
        return self.estimator.observation(self._now, self.max_age)

    def _fit(self, frame: DepthFrame, q: np.ndarray) -> Estimate:
        """Run the estimator on ``frame`` with the robot at ``q`` and count the result."""
        occluders = [(p0, p1, r) for _, p0, p1, r in self.kin.capsules_world(q)]
        occluders += self.body_capsules
        poses = {eff: self._pose(q, eff) for eff in self.estimator.gripping}
        motion = None
        if self.prior is not None:
            self._advance_prior(frame.stamp, q)
            motion = self.prior.motion()
        estimate = self.estimator.update(frame, occluders, poses, motion)
        self.stats.frames += 1
        if estimate.ok:
            self.stats.frame_ms.append(estimate.timings["total"])
            if self.prior is not None:
                t0 = time.perf_counter()
                self.prior.correct(estimate.vertices, self.prior_gain)
                prior_ms = (self._prior_s + time.perf_counter() - t0) * 1e3
                self._prior_s = 0.0
                self.stats.prior_ms.append(prior_ms)
                estimate = replace(estimate, timings={**estimate.timings, "prior": prior_ms})
        else:
            self.stats.rejected += 1
        return estimate

    def _advance_prior(self, stamp: float, q: np.ndarray) -> None:
        """Step the physics prior (if any) to ``stamp`` with the robot at ``q``."""
        if self.prior is None or stamp - self.prior.stamp < self.prior.dt * (1 - 1e-6):
            return  # no step due (e.g. the frame of a tick that already stepped)
        t0 = time.perf_counter()
        poses = {eff: self._pose(q, eff) for eff in self.prior.gripping}
        self.prior.advance(stamp, q, poses)
        self._prior_s += time.perf_counter() - t0

    def _pose(self, q: np.ndarray, effector: str) -> np.ndarray:
        fk = self.kin.site_pose(q, effector)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = fk.R_world_site, fk.p_world
        return T

    def _follow_grips(self, q: np.ndarray, gripped: Mapping[str, str]) -> None:
        for eff in [e for e in self._held if e not in gripped]:
            self.estimator.release(eff)
            if self.prior is not None:
                self.prior.release(eff)
            del self._held[eff]
            log.info("camera feed: %s released", eff)
        for eff, feature in gripped.items():
            if self._held.get(eff) == feature:
                continue
            ids = np.asarray(self.grip_vertices(eff, feature), dtype=np.int64)
            self.estimator.grip(eff, ids, self._pose(q, eff))
            if self.prior is not None:
                self.prior.grip(eff, ids, self._pose(q, eff))
            self._held[eff] = feature
            log.info("camera feed: %s holds %s (%d vertices)", eff, feature, len(ids))


class ThreadedCameraClothFeed(CameraClothFeed):
    """The feed on hardware: frames are read and fitted on a worker thread.

    A real camera delivers frames on its own clock and a fit takes about a control
    period, so the tick only hands over the joint state and the grips; the worker
    fits each frame with the latest of both and publishes the estimate. Actions read
    the published estimate without waiting; one older than a camera period plus a tick
    raises :class:`~robodress.perception.estimator.StaleEstimateError`. The estimator
    is only touched by the worker. Use as a context manager (or :meth:`start` and
    :meth:`close`); a camera error ends the worker and every later read is stale.

    Args:
        clock: The clock of the frames' stamps and the ticks' ``now`` (monotonic).
        See :class:`CameraClothFeed` for the others.
    """

    def __init__(self, *args: Any, clock: Callable[[], float] | None = None, **kwargs: Any) -> None:
        import threading  # noqa: PLC0415

        super().__init__(*args, **kwargs)
        # Its own kinematics: MujocoKinematics keeps one MjData, and the control thread
        # (the actions, a session's shadow check) uses the caller's at the same time.
        self.kin = MujocoKinematics(self.kin.rig)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._q: np.ndarray | None = None
        self._gripped: dict[str, str] = {}
        self._published: ClothObservation | None = None
        self.error: BaseException | None = None
        self.clock = clock or time.monotonic

    def start(self) -> ThreadedCameraClothFeed:
        """Start the worker (it fits frames once the first tick gave a joint state)."""
        import threading  # noqa: PLC0415

        self._thread = threading.Thread(target=self._work, name="camera-feed", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop the worker and close the camera."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.camera.close()

    def __enter__(self) -> ThreadedCameraClothFeed:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def tick(self, now: float, q: np.ndarray, gripped: Mapping[str, str]) -> Estimate | None:
        """Hand the worker the joint state and grips of this tick; never blocks on a fit."""
        with self._lock:
            self._now = float(now)
            self._q = np.array(q, dtype=float)
            self._gripped = dict(gripped)
        return None

    def __call__(self) -> ClothObservation:
        """The latest published estimate, if fresh.

        Raises:
            StaleEstimateError: No estimate yet, or one older than a period plus a tick.
        """
        from robodress.perception.estimator import StaleEstimateError  # noqa: PLC0415

        with self._lock:
            obs, now = self._published, self.clock()
        reason = f"camera feed stopped: {self.error}" if self.error is not None else ""
        if obs is None:
            raise StaleEstimateError(float("inf"), self.max_age, reason or "no frame yet")
        age = now - obs.stamp
        if age > self.max_age or self.error is not None:
            raise StaleEstimateError(age, self.max_age, reason)
        return obs

    def _work(self) -> None:
        try:
            while not self._stop.is_set():
                frame = self.camera.read()
                with self._lock:
                    q, gripped = self._q, dict(self._gripped)
                if q is None:
                    continue
                self._follow_grips(q, gripped)
                estimate = self._fit(frame, q)
                if not estimate.ok:
                    continue
                obs = ClothObservation(
                    estimate.vertices,
                    self.estimator.garment.faces,
                    estimate.stamp,
                    "camera",
                    estimate.confidence,
                )
                with self._lock:
                    self._published, self.last = obs, estimate
                if self.on_frame is not None:
                    self.on_frame(frame, estimate)
        except Exception as exc:  # noqa: BLE001 - any camera or fit error stops the feed
            log.error("camera feed stopped: %s", exc)
            self.error = exc


def twin_cloth_feed(
    task_camera,  # noqa: ANN001 - robodress.control.tasks.CameraSpec
    backend,  # noqa: ANN001 - robodress.hal.sim.SimBackend (connected)
    kin: MujocoKinematics,
    body_capsules: list[tuple[np.ndarray, np.ndarray, float]],
    rng: np.random.Generator,
    on_frame: Callable[[DepthFrame, Estimate, object], None] | None = None,
    nominal: Mapping[str, float] | None = None,
) -> CameraClothFeed:
    """The feed of the twin's depth camera (with OAK-like noise unless switched off).

    The estimator starts from the settled garment (the task's initial pose) and the
    grips the scene was built with; after that it sees only depth frames.
    ``on_frame(frame, estimate, backend)`` gets the twin too, so a benchmark can compare
    the estimate with the ground truth at the frame's time.

    With ``prior_vertices`` set, the feed steps a physics prior: a coarse flex of the
    garment in its own copy of the scene with a 4 ms step. Pass the task's garment as
    ``nominal`` (e.g. ``{"friction": 0.5, "edge_solref": 0.01}``); without it the prior
    takes the twin's own parameters, which a trial may have varied: the true cloth's.
    """
    from robodress.perception.noise import NoisyCamera, OakNoise  # noqa: PLC0415

    markers = garment_markers(task_camera, backend.scene.garment)
    render = "cpu" if markers is not None else task_camera.render
    scale = task_camera.markers.image_scale if markers is not None else 1
    camera: CameraSource = backend.depth_camera(mode=render, markers=markers, image_scale=scale)
    if task_camera.noise:
        camera = NoisyCamera(camera, OakNoise(), rng)
    start = backend.cloth_observation()
    hook = None if on_frame is None else lambda f, e: on_frame(f, e, backend)
    return CameraClothFeed.for_scene(
        camera,
        backend.scene,
        start.vertices,
        start.stamp,
        task_camera,
        kin,
        body_capsules,
        backend.control_dt,
        q=backend.read_state().q,
        nominal=nominal,
        markers=markers,
        on_frame=hook,
    )


def garment_markers(spec: Any, garment: Any) -> MarkerLayout | None:
    """The dot layout a task's camera spec asks for on ``garment``, or None.

    Args:
        spec: The task's :class:`~robodress.control.tasks.CameraSpec`.
        garment: The template (:class:`~robodress.cloth.garment.Garment`).
    """
    m = spec.markers
    if m is None:
        return None
    return marker_layout(garment.vertices, m.spacing, m.radius, m.colours)


def scene_prior(
    scene: Any,
    start_vertices: np.ndarray,
    q: np.ndarray,
    stamp: float,
    n_vertices: int,
    nominal: Mapping[str, float],
    timestep: float = PRIOR_TIMESTEP,
) -> ClothPrior:
    """A physics prior for a twin scene's garment, starting from ``start_vertices``.

    Args:
        scene: The task's :class:`~robodress.hal.sim.SimScene`; the prior is its copy at
            ``n_vertices``, with ``nominal`` parameters and a ``timestep`` step.
        start_vertices: The garment's vertices at ``stamp`` [m], template order.
        q: Joint positions at ``stamp`` [rad].
        stamp: Time on the camera's clock [s].
        n_vertices: The prior's resolution.
        nominal: Scene parameters to override (``friction``, ``edge_solref``, ...).
        timestep: The prior's physics step [s].
    """
    from robodress.hal.sim import build_scene  # noqa: PLC0415

    params = scene.params.replace(
        n_vertices=int(n_vertices), timestep=timestep, settle_time=0.0, cache=False, **nominal
    )
    coarse = build_scene(params, rig=scene.rig)
    garment = scene.garment
    return ClothPrior(coarse, garment.vertices, garment.faces, start_vertices, q, stamp)
