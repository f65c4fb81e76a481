"""A static adult mannequin for assisted dressing: one arm of capsules and a torso.

The default stands in front of the rig facing it (toward -x) with its right arm held
out horizontally toward the rig's left (+y), so the rig's left arm can drag a sleeve
from the wrist to the shoulder inside its reach. Wrist to shoulder is 0.6 m (upper arm
0.32 m, forearm 0.28 m), radii of an adult arm. All points are world-frame [m].
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from robodress.errors import ConfigError


@dataclass(frozen=True)
class BodyCapsule:
    """A capsule of the body being dressed, world frame; a sphere has ``p0 == p1``."""

    name: str
    p0: np.ndarray
    p1: np.ndarray
    radius: float


@dataclass(frozen=True)
class Mannequin:
    """The mannequin's shape and placement.

    Attributes:
        shoulder: Shoulder joint centre [m], shape (3,).
        arm_dir: Direction from shoulder to wrist (normalised), shape (3,).
        upper_arm: Shoulder to elbow [m].
        forearm: Elbow to wrist [m].
        hand: Wrist to the end of the fist [m].
        r_upper: Upper-arm radius [m].
        r_fore: Forearm radius [m].
        r_hand: Fist radius [m].
        torso_offset: Torso axis relative to the shoulder [m], shape (3,).
        torso_half_height: Half length of the torso capsule [m].
        r_torso: Torso radius [m].
    """

    shoulder: tuple[float, float, float] = (0.38, -0.10, 1.04)
    arm_dir: tuple[float, float, float] = (0.0, 1.0, 0.0)
    upper_arm: float = 0.32
    forearm: float = 0.28
    hand: float = 0.09
    r_upper: float = 0.05
    r_fore: float = 0.04
    r_hand: float = 0.035
    torso_offset: tuple[float, float, float] = (0.02, -0.19, -0.25)
    torso_half_height: float = 0.18
    r_torso: float = 0.13

    def __post_init__(self) -> None:
        d = np.asarray(self.arm_dir, dtype=float)
        if d.shape != (3,) or np.linalg.norm(d) < 1e-9:
            raise ConfigError(None, "mannequin.arm_dir", "must be a non-zero 3-vector")
        for name in ("upper_arm", "forearm", "hand", "r_upper", "r_fore", "r_hand", "r_torso"):
            if not getattr(self, name) > 0:
                raise ConfigError(None, f"mannequin.{name}", "must be > 0")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> Mannequin:
        """A mannequin with some fields overridden (unknown keys are an error)."""
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise ConfigError(None, f"mannequin.{unknown[0]}", "unknown field", names)
        vals = {
            k: tuple(v) if isinstance(v, list | tuple | np.ndarray) else v
            for k, v in values.items()
        }
        return cls(**vals)  # type: ignore[arg-type]

    @property
    def direction(self) -> np.ndarray:
        d = np.asarray(self.arm_dir, dtype=float)
        return d / np.linalg.norm(d)

    def points(self) -> dict[str, np.ndarray]:
        """The arm's landmarks: ``shoulder``, ``elbow``, ``wrist``, ``hand_tip`` [m]."""
        s = np.asarray(self.shoulder, dtype=float)
        e = s + self.direction * self.upper_arm
        w = e + self.direction * self.forearm
        return {"shoulder": s, "elbow": e, "wrist": w, "hand_tip": w + self.direction * self.hand}

    def capsules(self) -> list[BodyCapsule]:
        """Capsules and spheres of the mannequin (arm first, then torso and head)."""
        p = self.points()
        r_hand_end = p["hand_tip"] - self.direction * self.r_hand
        torso_c = p["shoulder"] + np.asarray(self.torso_offset, dtype=float)
        half = np.array([0.0, 0.0, self.torso_half_height])
        across = p["shoulder"] + 2.0 * np.array([0.0, self.torso_offset[1], 0.0])
        head = p["shoulder"] + np.array([self.torso_offset[0], self.torso_offset[1], 0.25])
        return [
            BodyCapsule("upper_arm", p["shoulder"], p["elbow"], self.r_upper),
            BodyCapsule("forearm", p["elbow"], p["wrist"], self.r_fore),
            BodyCapsule("hand", p["wrist"], r_hand_end, self.r_hand),
            BodyCapsule("shoulders", p["shoulder"], across, self.r_upper + 0.01),
            BodyCapsule("torso", torso_c - half, torso_c + half, self.r_torso),
            BodyCapsule("head", head, head.copy(), 0.1),
        ]

    def limb_polyline(self) -> np.ndarray:
        """Hand tip, wrist, elbow, shoulder: the path a sleeve travels [m]. Shape (4, 3)."""
        p = self.points()
        return np.stack([p["hand_tip"], p["wrist"], p["elbow"], p["shoulder"]])
