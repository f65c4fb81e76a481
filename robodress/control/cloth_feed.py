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
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Self

import numpy as np

from robodress.hal.base import ClothObservation
from robodress.model import MujocoKinematics
from robodress.perception.camera import CameraSource, DepthFrame
from robodress.perception.estimator import ClothEstimator, Estimate

log = logging.getLogger(__name__)

#: (effector, feature) -> gripped template vertex ids, shape (k,).
GripVertices = Callable[[str, str], np.ndarray]
#: Called with every frame and its estimate (benchmarks, recorders).
FrameHook = Callable[[DepthFrame, Estimate], None]


@dataclass
class FeedStats:
    """What the feed did (for the run summary).

    Attributes:
        frames: Frames read.
        rejected: Frames the estimator refused.
        frame_ms: Time from the raw frame to the estimate, per accepted frame [ms].
    """

    frames: int = 0
    rejected: int = 0
    frame_ms: list[float] = field(default_factory=list)

    def to_json(self) -> dict:
        """Counts and the median frame time [ms]."""
        ms = float(np.median(self.frame_ms)) if self.frame_ms else None
        return {"frames": self.frames, "rejected": self.rejected, "frame_ms_median": ms}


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
    ) -> None:
        if not period > 0 or not tick > 0:
            raise ValueError(f"camera period and tick must be > 0, got {period}, {tick}")
        self.camera = camera
        self.estimator = estimator
        self.kin = kin
        self.body_capsules = list(body_capsules)
        self.grip_vertices = grip_vertices
        self.period = float(period)
        self.max_age = float(period) + float(tick)
        self.on_frame = on_frame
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
        **kwargs: Any,
    ) -> Self:
        """A feed whose estimator starts from a twin scene's garment (its initial pose).

        Args:
            camera: The depth camera.
            scene: The task's :class:`~robodress.hal.sim.SimScene` (garment and grips).
            start_vertices: The settled garment's vertices [m], shape (n, 3).
            stamp: Time those vertices describe, on the camera's clock [s].
            spec: The task's :class:`~robodress.control.tasks.CameraSpec` (fps, stride).
            kin: Numeric FK of the rig.
            body_capsules: Static body parts (p0, p1, radius) [m].
            tick: Control period [s].
            **kwargs: Passed to the constructor (``on_frame``, ``clock``).
        """
        from robodress.perception.estimator import EstimatorSettings  # noqa: PLC0415

        settings = EstimatorSettings(stride=spec.stride, grip_follow=spec.grip_follow)
        estimator = ClothEstimator(scene.garment, start_vertices, settings, stamp=stamp)
        return cls(
            camera,
            estimator,
            kin,
            body_capsules,
            lambda effector, feature: scene.grip(effector, feature).vertices,
            1.0 / spec.fps,
            tick,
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
        estimate = self.estimator.update(frame, occluders, poses)
        self.stats.frames += 1
        if estimate.ok:
            self.stats.frame_ms.append(estimate.timings["total"])
        else:
            self.stats.rejected += 1
        return estimate

    def _pose(self, q: np.ndarray, effector: str) -> np.ndarray:
        fk = self.kin.site_pose(q, effector)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = fk.R_world_site, fk.p_world
        return T

    def _follow_grips(self, q: np.ndarray, gripped: Mapping[str, str]) -> None:
        for eff in [e for e in self._held if e not in gripped]:
            self.estimator.release(eff)
            del self._held[eff]
            log.info("camera feed: %s released", eff)
        for eff, feature in gripped.items():
            if self._held.get(eff) == feature:
                continue
            ids = np.asarray(self.grip_vertices(eff, feature), dtype=np.int64)
            self.estimator.grip(eff, ids, self._pose(q, eff))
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
        import time  # noqa: PLC0415

        super().__init__(*args, **kwargs)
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
) -> CameraClothFeed:
    """The feed of the twin's depth camera (with OAK-like noise unless switched off).

    The estimator starts from the settled garment (the task's initial pose) and the
    grips the scene was built with; after that it sees only depth frames.
    ``on_frame(frame, estimate, backend)`` gets the twin too, so a benchmark can compare
    the estimate with the ground truth at the frame's time.
    """
    from robodress.perception.noise import NoisyCamera, OakNoise  # noqa: PLC0415

    camera: CameraSource = backend.depth_camera(mode=task_camera.render)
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
        on_frame=hook,
    )
