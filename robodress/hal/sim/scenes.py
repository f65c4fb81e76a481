"""The twin's scenes as data: start poses, the held grip, the camera, body parts.

``sleeve``: the reference torso's left clamp holds a sleeve by a 120-degree arc of its
armhole rim: the arc's chord (10.4 cm) lies along the clamp's 12 cm pad and the arc
keeps its rest curvature in the pad's face plane, as a flat pad pinches it. The left
arm's ``sleeve_start`` pose (:data:`SLEEVE_START_LEFT`) puts the pad's centre at
(0.35, -0.10, 1.10) m, in front of the right shoulder (0, -0.18, 1.25) and 15 cm below
it, the pad horizontal at 34 degrees from the y axis (the left arm cannot hold it
square to the body that far across), the clamp's tip pointing forward-right-down. The
opening therefore lies just beyond the pad: settled (500 vertices), its centre is at
about (0.40, -0.13, 1.06) m, facing up and forward-right (normal about (0.52, -0.36,
0.77)), the sleeve hanging below it to about z = 0.61 m. The right hand (0.44 m away
from its shoulder) reaches it from above and outside, clear of the left hand; the
right arm starts lowered (:data:`RIGHT_ARM_REST`), clear of the cloth.

``assist``: the same rig dresses a static adult mannequin (see
:mod:`robodress.hal.sim.mannequin`) standing in front of it with its right arm held
out along +y at x = 0.38 m, z = 1.04 m, wrist at y = 0.50 m, shoulder at y = -0.10 m.
The left clamp (``assist_start``: pad along x, above the wrist) holds the sleeve by the
top of its armhole around the wrist, the sleeve over the fist, its opening facing the
shoulder; dragging the clamp along the arm to the shoulder dresses it (the rig's left
arm reaches the whole way, within about 1 cm at the shoulder).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Left-arm joints of ``sleeve_start`` [rad] (l_shoulder_pitch ... l_wrist_roll).
SLEEVE_START_LEFT = (0.97, -0.126, -1.26, 1.202, -0.75, 0.962)
#: Right arm lowered and slightly forward, clear of the hanging sleeve [rad].
RIGHT_ARM_REST = (0.0, 0.2, 0.0, 0.3, 0.0, 0.0)
#: Left-arm joints of ``assist_start`` [rad]: the clamp above the mannequin's wrist.
ASSIST_START_LEFT = (1.202, 0.697, -0.866, 0.365, -1.169, 1.458)
CLAMP_CLOSED = 0.0


@dataclass(frozen=True)
class SceneLayout:
    """Where things are in one scene.

    Attributes:
        name: Scene name.
        q_start: Start pose of the rig, shape (nq,) [rad].
        effector: The effector holding the garment at the start.
        feature: The garment feature it holds.
        center_dir_local: Middle of the grip arc in the garment frame, shape (3,).
        opening_toward: Rough world direction the opening faces, shape (3,).
        grip_offset: Grip line distance from the effector site along its tip axis [m]
            (just below the pad's collision capsule).
        pad_half_width: Half the clamp pad's width [m].
        tilt_deg: How far the built sleeve's axis points below horizontal [deg].
        camera_pos: Depth camera position [m], shape (3,).
        camera_target: Point the camera looks at [m], shape (3,).
        has_mannequin: Whether the scene holds the static mannequin.
        arc_in_pad_plane: The held arc curves in the pad's face plane (the opening lies
            beyond the pad along the clamp's tip); else the rim hangs in a vertical plane
            with its opening facing ``opening_toward``.
    """

    name: str
    q_start: np.ndarray
    effector: str
    feature: str
    center_dir_local: np.ndarray
    opening_toward: np.ndarray
    grip_offset: float
    pad_half_width: float
    tilt_deg: float
    camera_pos: np.ndarray
    camera_target: np.ndarray
    has_mannequin: bool
    arc_in_pad_plane: bool


ARM_JOINTS = (
    "shoulder_pitch",
    "shoulder_roll",
    "shoulder_yaw",
    "elbow",
    "wrist_pitch",
    "wrist_roll",
)


def named_poses() -> dict[str, dict[str, float]]:
    """The scenes' start poses by name, as joint name -> angle [rad] (for task files).

    ``sleeve_start``: left arm holding the sleeve in front of the right shoulder, right
    arm lowered. ``assist_start``: left arm holding the sleeve over the mannequin's fist.
    """
    out = {}
    for name, left in (("sleeve_start", SLEEVE_START_LEFT), ("assist_start", ASSIST_START_LEFT)):
        pose = {f"l_{j}": float(v) for j, v in zip(ARM_JOINTS, left)}
        pose["l_clamp"] = CLAMP_CLOSED
        pose.update({f"r_{j}": float(v) for j, v in zip(ARM_JOINTS, RIGHT_ARM_REST)})
        out[name] = pose
    return out


def _q(left: tuple[float, ...], right: tuple[float, ...]) -> np.ndarray:
    return np.array([*left, CLAMP_CLOSED, *right], dtype=float)


def layout(name: str) -> SceneLayout:
    """The layout of scene ``name`` (validated by :class:`SceneParams`)."""
    if name == "sleeve":
        return SceneLayout(
            name="sleeve",
            q_start=_q(SLEEVE_START_LEFT, RIGHT_ARM_REST),
            effector="l_clamp",
            feature="armhole",
            center_dir_local=np.array([1.0, 0.0, 0.0]),
            opening_toward=np.array([-1.0, 0.0, 0.0]),
            grip_offset=0.015,
            pad_half_width=0.06,
            tilt_deg=0.0,
            camera_pos=np.array([0.05, -0.5, 1.45]),
            camera_target=np.array([0.37, -0.1, 0.95]),
            has_mannequin=False,
            arc_in_pad_plane=True,
        )
    return SceneLayout(
        name="assist",
        q_start=_q(ASSIST_START_LEFT, RIGHT_ARM_REST),
        effector="l_clamp",
        feature="armhole",
        center_dir_local=np.array([1.0, 0.0, 0.0]),
        opening_toward=np.array([0.0, -1.0, 0.0]),
        grip_offset=0.015,
        pad_half_width=0.06,
        tilt_deg=0.0,
        camera_pos=np.array([0.1, 0.75, 1.5]),
        camera_target=np.array([0.38, 0.3, 1.0]),
        has_mannequin=True,
        arc_in_pad_plane=False,
    )
