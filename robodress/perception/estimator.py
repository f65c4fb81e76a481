"""The cloth estimator: depth frames in, the garment's mesh (template order) out.

One :class:`ClothEstimator` per garment holds the estimate between frames. Each
:meth:`~ClothEstimator.update` runs, on one frame: validation
(:func:`~robodress.perception.pointcloud.check_frame`), back-projection, segmentation
(robot and body capsules at the frame's time, workspace box), and the registration
warm-started from the last estimate with the gripped vertices pinned to the grippers'
poses (:mod:`robodress.perception.registration`). A rejected frame leaves the estimate
as it was and says why.

Staleness is never silent: :meth:`~ClothEstimator.observation` raises
:class:`StaleEstimateError` when the estimate is older than ``max_age`` (use one camera
period plus one control tick), and :meth:`~ClothEstimator.age` lets a caller check
first. The estimator reads no clock: times are the frames' stamps and the ``now`` the
caller passes, on the same clock.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from robodress.cloth.garment import Garment
from robodress.errors import ConfigError, RobodressError, UnknownNameError
from robodress.hal.base import ClothObservation
from robodress.perception.camera import DepthFrame
from robodress.perception.markers import (
    MarkerLayout,
    detect_markers,
    match_markers,
    neighbour_shift,
)
from robodress.perception.pointcloud import check_frame, frame_cloud
from robodress.perception.registration import RegistrationSettings, TemplateRegistration
from robodress.perception.segmentation import Capsule, segment_cloth
from robodress.perception.visibility import CameraView, empty_pixels, project

log = logging.getLogger(__name__)


class StaleEstimateError(RobodressError):
    """The cloth estimate is older than the caller allows.

    Attributes:
        age: Age of the estimate [s].
        max_age: The allowed age [s].
    """

    def __init__(self, age: float, max_age: float, reason: str = "") -> None:
        self.age, self.max_age = age, max_age
        extra = f" (last frame rejected: {reason})" if reason else ""
        super().__init__(
            f"cloth estimate is {age * 1e3:.0f} ms old, more than the allowed "
            f"{max_age * 1e3:.0f} ms{extra}"
        )


@dataclass(frozen=True)
class EstimatorSettings:
    """How frames become estimates.

    Attributes:
        registration: Weights and gates of the template fit.
        workspace: (lo (3,), hi (3,)) world box holding the cloth [m], or None.
        margin: Points closer than this to a robot or body capsule are not cloth [m].
        margin_per_m2: Extra margin per squared metre of depth [1/m]: a stereo camera's
            depth error grows as ``z^2 sigma_d / (f b)`` (about 0.013 z^2 for an OAK-D
            at 160 x 120 px); 0.02 keeps most noisy limb points out of the cloth and
            loses less cloth near the limbs than three sigma (measured in the twin).
        stride: Use every ``stride``-th pixel row and column.
        max_depth: Ignore depth beyond this [m].
        expected_shape: (height, width) [px] of the camera's frames, or None to accept
            any size (the first accepted frame then fixes it).
        min_points: Fewer cloth points than this: the frame is used for the pins only
            (the cloth is out of view or occluded) and flagged in the reason.
        push_out: Keep estimated vertices out of the occluders' capsules (see the
            registration's ``w_limb``).
        prediction: Fraction of the last velocity (between the last two accepted
            frames) used to predict the warm start of the next frame (0 = start from
            the last estimate; 0.5 made the twin's sleeve estimate worse: the
            estimate's own velocity is mostly its slide along the cloth).
        max_prediction: Largest predicted step of a vertex [m].
        hole_px: Pixels without depth within this of a measurement are holes (stereo
            edges, grazing surfaces), not empty space [px].
        marker_gate: A detected dot is its colour's nearest dot in the warm start if
            that is within this share of the layout's same-colour separation.
        marker_occlusion_tol: A dot whose predicted place is behind the measured depth by
            more than this is hidden: no detection is matched to it [m].
        marker_rematch: Match the dots twice: the second time with the prediction
            corrected by the first matches' (held-out seeds 100-119, track weight 2:
            1.52 cm on the seen vertices against 1.62 cm matching once,
            `benchmarks/README.md`).
        grip_follow: Length [m] over which the cloth follows a moving grip in the warm
            start: between frames each vertex moves by the grip's translation times
            ``exp(-d / grip_follow)``, ``d`` its rest-shape distance from the gripped
            vertices (0 = off). Depth shows a sleeve's surface but not its slide along
            the arm it is dragged up; this predicts that slide from the known grip.
    """

    registration: RegistrationSettings = field(default_factory=RegistrationSettings)
    workspace: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    margin: float = 0.005
    margin_per_m2: float = 0.02
    stride: int = 1
    max_depth: float = 3.0
    expected_shape: tuple[int, int] | None = None
    min_points: int = 20
    push_out: bool = True
    prediction: float = 0.0
    max_prediction: float = 0.03
    hole_px: int = 3
    marker_gate: float = 0.45
    marker_occlusion_tol: float = 0.012
    marker_rematch: bool = True
    grip_follow: float = 0.0

    def __post_init__(self) -> None:
        if self.stride < 1:
            raise ConfigError(None, "stride", f"must be >= 1, got {self.stride}")
        if self.margin < 0 or self.max_depth <= 0:
            raise ConfigError(None, "margin/max_depth", "margin >= 0 and max_depth > 0 [m]")


@dataclass(frozen=True)
class Estimate:
    """The result of one frame.

    Attributes:
        vertices: Estimated positions [m], shape (n, 3), template order (the held
            estimate when the frame was rejected).
        confidence: Per vertex in [0, 1], shape (n,) (1 = observed or pinned).
        stamp: Time the estimate describes [s] (the frame's stamp when accepted).
        ok: Whether the frame was used.
        reason: Why it was rejected, or a note on a thin frame; "" otherwise.
        n_points: Cloth points used.
        timings: Stage times [ms]: ``points``, ``segmentation``, ``registration``, ``total``.
    """

    vertices: np.ndarray
    confidence: np.ndarray
    stamp: float
    ok: bool
    reason: str
    n_points: int
    timings: dict[str, float]


@dataclass
class _Grip:
    vertex_ids: np.ndarray
    local: np.ndarray  # offsets in the body frame, shape (k, 3)
    follow: np.ndarray  # per-vertex share of the grip's motion in the warm start, (n,)
    last_centre: np.ndarray | None = None  # the pins' centre at the last accepted frame


class ClothEstimator:
    """Tracks one garment through depth frames.

    Args:
        garment: The template (topology, rest shape, features).
        initial_vertices: The garment's world positions at ``stamp`` [m], shape (n, 3)
            (the task's initial pose, e.g. the settled scene).
        settings: See :class:`EstimatorSettings`.
        stamp: Time ``initial_vertices`` describe [s].
        markers: Dots on the garment (:mod:`robodress.perception.markers`): in frames
            with a colour image, each dot seen pins its vertex, which depth alone cannot
            place along the cloth's surface. None: depth only.
    """

    def __init__(
        self,
        garment: Garment,
        initial_vertices: np.ndarray,
        settings: EstimatorSettings | None = None,
        stamp: float = 0.0,
        markers: MarkerLayout | None = None,
    ) -> None:
        self.garment = garment
        if markers is not None and (
            markers.n_markers == 0 or markers.vertex_ids.max() >= garment.n_vertices
        ):
            raise ConfigError(
                None, "markers", f"dots must sit on the template's {garment.n_vertices} vertices"
            )
        self.markers = markers
        self.settings = settings or EstimatorSettings()
        v = np.asarray(initial_vertices, dtype=float)
        if v.shape != (garment.n_vertices, 3) or not np.all(np.isfinite(v)):
            raise ConfigError(
                None,
                "initial_vertices",
                f"need finite ({garment.n_vertices}, 3) positions, got shape {v.shape}",
            )
        self.registration = TemplateRegistration(
            garment.vertices, garment.faces, self.settings.registration
        )
        self.vertices = v.copy()
        self.confidence = np.full(
            garment.n_vertices, self.settings.registration.inferred_confidence
        )
        self.stamp = float(stamp)
        self.last_reason = ""
        self._shape = self.settings.expected_shape
        self._grips: dict[str, _Grip] = {}
        self._velocity = np.zeros_like(self.vertices)  # [m/s]
        self.last_dots = (0, 0)  # dots found and matched in the last frame

    # --- grips ---------------------------------------------------------------------------
    def grip(
        self,
        effector: str,
        vertex_ids: np.ndarray,
        T_world_body: np.ndarray,
        positions: np.ndarray | None = None,
    ) -> None:
        """Pin vertices to a gripper body from now on.

        Args:
            effector: Name the poses in :meth:`update` are keyed by.
            vertex_ids: Gripped vertices, shape (k,).
            T_world_body: The gripper body's pose now, shape (4, 4).
            positions: The vertices' world positions now [m], shape (k, 3) (default:
                the current estimate).
        """
        ids = np.asarray(vertex_ids, dtype=np.int64).reshape(-1)
        if ids.size and (ids.min() < 0 or ids.max() >= self.garment.n_vertices):
            raise ConfigError(None, "vertex_ids", "vertex index outside the template")
        pos = self.vertices[ids] if positions is None else np.asarray(positions, float)
        T = np.asarray(T_world_body, dtype=float)
        local = (pos.reshape(-1, 3) - T[:3, 3]) @ T[:3, :3]
        follow = np.zeros(self.garment.n_vertices)
        if self.settings.grip_follow > 0 and ids.size:
            rest = self.garment.vertices
            d = np.min(np.linalg.norm(rest[:, None, :] - rest[None, ids, :], axis=2), axis=1)
            follow = np.exp(-d / self.settings.grip_follow)
        self._grips[effector] = _Grip(ids, local, follow, pos.reshape(-1, 3).mean(axis=0))

    def release(self, effector: str) -> None:
        """Unpin ``effector``'s vertices (no-op when it holds nothing)."""
        self._grips.pop(effector, None)

    @property
    def gripping(self) -> list[str]:
        """Effectors holding the garment."""
        return list(self._grips)

    def pins(self, body_poses: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Gripped vertex ids (p,) and their world positions (p, 3) [m] at these poses.

        Raises:
            UnknownNameError: A gripping effector has no pose in ``body_poses``.
        """
        ids, pos = [], []
        for eff, g in self._grips.items():
            if eff not in body_poses:
                raise UnknownNameError("body pose", eff, list(body_poses))
            T = np.asarray(body_poses[eff], dtype=float)
            ids.append(g.vertex_ids)
            pos.append(g.local @ T[:3, :3].T + T[:3, 3])
        if not ids:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
        return np.concatenate(ids), np.concatenate(pos)

    # --- frames --------------------------------------------------------------------------
    def update(
        self,
        frame: DepthFrame,
        occluders: Sequence[Capsule],
        body_poses: Mapping[str, np.ndarray],
        motion: np.ndarray | None = None,
        tracks: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> Estimate:
        """Fit the garment to one frame.

        Args:
            frame: The depth frame.
            occluders: Robot and body capsules (p0, p1, radius) at the frame's time [m].
            body_poses: Pose (4, 4) of each gripping effector's body at the frame's time.
            motion: The cloth's predicted motion since the last accepted frame [m],
                shape (n, 3) (e.g. :meth:`~robodress.perception.cloth_prior.ClothPrior.motion`);
                it replaces ``grip_follow``'s in the warm start.
            tracks: Vertices seen in the image: (ids, world targets [m], weights), see
                :meth:`~robodress.perception.registration.TemplateRegistration.fit`.

        Returns:
            The estimate; ``ok`` False (and the held estimate) for a rejected frame.
        """
        s = self.settings
        t0 = time.perf_counter()
        reason = check_frame(frame, self._shape)
        if reason is None and frame.stamp < self.stamp:
            reason = f"frame at {frame.stamp:.3f} s is older than the estimate ({self.stamp:.3f} s)"
        if reason is not None:
            log.warning("camera %s: frame rejected: %s", frame.frame_id, reason)
            self.last_reason = reason
            ms = (time.perf_counter() - t0) * 1e3
            return Estimate(
                self.vertices.copy(),
                self.confidence.copy(),
                self.stamp,
                False,
                reason,
                0,
                {"points": 0.0, "segmentation": 0.0, "registration": 0.0, "total": ms},
            )
        self._shape = frame.shape
        points, pixels = frame_cloud(frame, s.stride, s.max_depth)
        t1 = time.perf_counter()
        margin: float | np.ndarray = s.margin
        if s.margin_per_m2 > 0:
            z = frame.depth_m().reshape(-1)[pixels]
            margin = s.margin + s.margin_per_m2 * z**2
        box = _workspace(s.workspace)
        keep = segment_cloth(points, occluders, box, margin)
        cloud = points[keep]
        t2 = time.perf_counter()
        note = ""
        if len(cloud) < s.min_points:
            note = f"only {len(cloud)} cloth points: estimate follows the grips"
            cloud = np.zeros((0, 3))
        pins = self.pins(body_poses)
        depth = frame.depth_m()
        cloth = np.zeros(depth.size, dtype=bool)
        if len(cloud):
            cloth[pixels[keep]] = True
        cloth = cloth.reshape(depth.shape)
        if s.stride > 1:
            depth = depth[:: s.stride, :: s.stride]
            cloth = cloth[:: s.stride, :: s.stride]
        empty = empty_pixels(depth, max(1, -(-s.hole_px // s.stride)))
        view = CameraView(_strided_K(frame.K, s.stride), frame.T_world_camera, depth, cloth, empty)
        limbs = occluders if s.push_out else ()
        carried = self._grip_motion(body_poses)
        if motion is not None:
            carried = np.asarray(motion, dtype=float)
            if carried.shape != self.vertices.shape or not np.all(np.isfinite(carried)):
                raise ValueError(
                    f"motion must be finite {self.vertices.shape} displacements, "
                    f"got shape {carried.shape}"
                )
        start = self._predict(frame.stamp) + carried
        t_dots = time.perf_counter()
        if tracks is None and self.markers is not None and frame.image is not None:
            tracks = self._dot_tracks(frame, start, view)
        t_dots = time.perf_counter() - t_dots
        fit = self.registration.fit(start, cloud, view, pins, limbs, tracks)
        t3 = time.perf_counter()
        dt = frame.stamp - self.stamp
        if dt > 0:
            self._velocity = (fit.vertices - self.vertices) / dt
        self.vertices = fit.vertices
        self.confidence = fit.confidence
        self.stamp = float(frame.stamp)
        self.last_reason = note
        timings = {
            "points": (t1 - t0) * 1e3,
            "segmentation": (t2 - t1) * 1e3,
            "registration": (t3 - t2) * 1e3,
            "total": (t3 - t0) * 1e3,
        }
        if self.markers is not None:
            timings["markers"] = t_dots * 1e3
        return Estimate(
            fit.vertices.copy(), fit.confidence.copy(), self.stamp, True, note, len(cloud), timings
        )

    def _dot_tracks(
        self, frame: DepthFrame, predicted: np.ndarray, view: CameraView
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Tracks of the dots seen in ``frame``: each matched to its vertex near ``predicted``.

        Only dots the prediction does not put behind a nearer measurement (by more than
        ``marker_occlusion_tol``) are candidates: a flattened sleeve's back layer lies a
        centimetre or two behind its front, where the same colour may be.
        """
        layout = self.markers
        assert layout is not None and frame.image is not None
        found = detect_markers(
            frame.image, frame.depth_m(), frame.K, frame.T_world_camera, layout.palette
        )
        gate = self.settings.marker_gate * layout.separation
        visible = project(predicted[layout.vertex_ids], view, self.settings.marker_occlusion_tol)
        ids, points = match_markers(found, layout, predicted, gate, visible[0])
        if self.settings.marker_rematch and len(ids) >= 3:
            # the dots matched say how far the prediction slid: move every dot by its
            # nearest matched ones' correction, and match again (dots the prediction had
            # carried beyond the gate are found; the first matches mostly stay)
            shifted = predicted.copy()
            dots = layout.vertex_ids
            rest = self.garment.vertices
            shifted[dots] += neighbour_shift(rest[ids], points - predicted[ids], rest[dots])
            ids, points = match_markers(found, layout, shifted, gate, visible[0])
        self.last_dots = (len(found), len(ids))
        return ids, points, np.ones(len(ids))

    def _predict(self, stamp: float) -> np.ndarray:
        """The warm start for a frame at ``stamp``: the estimate moved on by its velocity."""
        s = self.settings
        if s.prediction <= 0:
            return self.vertices
        step = s.prediction * self._velocity * max(stamp - self.stamp, 0.0)
        norm = np.linalg.norm(step, axis=1, keepdims=True)
        step *= np.minimum(1.0, s.max_prediction / np.maximum(norm, 1e-12))
        return self.vertices + step

    def _grip_motion(self, body_poses: Mapping[str, np.ndarray]) -> np.ndarray:
        """How far the cloth moved with its grips since the last frame (``grip_follow``).

        Also records the grips' centres for the next frame.
        """
        motion = np.zeros_like(self.vertices)
        for eff, g in self._grips.items():
            T = np.asarray(body_poses[eff], dtype=float)
            centre = (g.local @ T[:3, :3].T + T[:3, 3]).mean(axis=0)
            if g.last_centre is not None:
                motion += g.follow[:, None] * (centre - g.last_centre)
            g.last_centre = centre
        return motion

    # --- output --------------------------------------------------------------------------
    def age(self, now: float) -> float:
        """Age of the estimate at ``now`` [s] (same clock as the frames' stamps)."""
        return float(now) - self.stamp

    def observation(self, now: float, max_age: float) -> ClothObservation:
        """The estimate as a cloth observation (source ``"camera"``), if fresh enough.

        Args:
            now: Current time [s] on the frames' clock.
            max_age: Oldest acceptable estimate [s] (one camera period plus one tick).

        Raises:
            StaleEstimateError: The estimate is older than ``max_age``.
        """
        age = self.age(now)
        if age > max_age:
            raise StaleEstimateError(age, max_age, self.last_reason)
        return ClothObservation(
            self.vertices.copy(), self.garment.faces, self.stamp, "camera", self.confidence.copy()
        )


def _workspace(
    ws: tuple[tuple[float, float, float], tuple[float, float, float]] | None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """The workspace box as arrays (lo, hi), or None."""
    if ws is None:
        return None
    return np.asarray(ws[0], dtype=float), np.asarray(ws[1], dtype=float)


def _strided_K(K: np.ndarray, stride: int) -> np.ndarray:
    """Intrinsics of an image subsampled by ``stride`` (pixel centres kept)."""
    if stride == 1:
        return K
    out = np.array(K, dtype=float)
    out[:2] /= stride
    return out
