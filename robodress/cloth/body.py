"""The torso part of vests and jackets: a tube from hem to collar with armholes cut out.

Frame: z up, the hem ring in z = 0 centred on the origin, +x toward the wearer's left,
+y toward the back. The body's cross-section is an ellipse of half-width
``width / 2`` (x) and half-depth ``depth / 2`` (y) up to the shoulders, tapering to the
neck ellipse at the top (the collar). Armholes are cut from the side walls below the
shoulders; an interior target ring runs around each at ``interior_depth``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robodress.cloth.mesh_ops import boundary_loops
from robodress.cloth.tube import stitch_stack
from robodress.errors import ConfigError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class BodySpec:
    """Sizes of the torso [m].

    Attributes:
        width: Chest width, side to side.
        depth: Chest depth, front to back.
        length: Hem to collar height.
        neck_radius: Radius of the collar opening.
        shoulder_height: Height over which the body tapers to the neck.
        armhole_radius: Radius of the armholes (circumference / 2 pi).
        interior_depth: Distance of each armhole's target ring from its rim.
    """

    width: float = 0.34
    depth: float = 0.22
    length: float = 0.55
    neck_radius: float = 0.075
    shoulder_height: float = 0.08
    armhole_radius: float = 0.08
    interior_depth: float = 0.05

    def check(self) -> None:
        """Raise ConfigError on sizes that cannot make a body."""
        for key in self.__dataclass_fields__:
            if not getattr(self, key) > 0.0:
                raise ConfigError(None, key, f"must be > 0, got {getattr(self, key)}")
        if self.neck_radius >= 0.5 * min(self.width, self.depth):
            raise ConfigError(None, "neck_radius", "must be smaller than the body")
        if 2.0 * (self.armhole_radius + self.interior_depth) + self.shoulder_height > self.length:
            raise ConfigError(None, "armhole_radius", "armholes and targets do not fit the length")
        if self.armhole_radius + self.interior_depth > 0.45 * self.depth * math.pi:
            raise ConfigError(None, "armhole_radius", "armholes and targets too wide for the body")

    @property
    def area(self) -> float:
        """Approximate body surface [m^2]."""
        a, b = 0.5 * self.width, 0.5 * self.depth
        perimeter = math.pi * (3 * (a + b) - math.sqrt((3 * a + b) * (a + 3 * b)))
        return perimeter * self.length - 2.0 * math.pi * self.armhole_radius**2

    def armhole_center_z(self) -> float:
        """Height of the armholes' centres [m]."""
        return self.length - self.shoulder_height - 1.1 * self.armhole_radius


@dataclass(frozen=True)
class BodyMesh:
    """A body with its loops, vertex order hem ring first.

    Attributes:
        vertices: Shape (n, 3) [m].
        faces: Oriented outward. Shape (m, 3).
        loops: ``hem``, ``collar``, ``left_armhole``, ``right_armhole`` (boundary) and
            ``left_armhole_target``, ``right_armhole_target`` (interior).
    """

    vertices: FloatArray
    faces: IntArray
    loops: dict[str, IntArray]


def make_body(spec: BodySpec, spacing: float) -> BodyMesh:
    """Mesh the body with near-equilateral triangles of about ``spacing`` edges [m]."""
    spec.check()
    a, b = 0.5 * spec.width, 0.5 * spec.depth
    perimeter = math.pi * (3 * (a + b) - math.sqrt((3 * a + b) * (a + 3 * b)))
    k = max(12, 2 * round(perimeter / spacing / 2))  # even: both sides get the same lattice
    h = math.sqrt(3.0) / 2.0 * perimeter / k
    z = np.linspace(0.0, spec.length, max(4, round(spec.length / h)) + 1)
    taper = np.clip((z - (spec.length - spec.shoulder_height)) / spec.shoulder_height, 0.0, 1.0)
    ax = a + (spec.neck_radius - a) * taper
    by = b + (spec.neck_radius - b) * taper
    offsets = 0.5 * (np.arange(len(z)) % 2)
    theta = 2.0 * np.pi * (np.arange(k)[None, :] + offsets[:, None]) / k
    full_v = np.stack(
        [
            ax[:, None] * np.cos(theta),
            by[:, None] * np.sin(theta),
            np.broadcast_to(z[:, None], theta.shape),
        ],
        axis=-1,
    ).reshape(-1, 3)
    rings = np.arange(len(z) * k).reshape(len(z), k)
    # the lattice runs counter-clockwise about +z going up: flip to point outward
    full_f = stitch_stack(rings, offsets)[:, ::-1]
    # side-wall coordinates: arc length from each side line, height from the armhole centre
    arc_from_left = _arc_from(theta, 0.0, ax, by)
    arc_from_right = _arc_from(theta, np.pi, ax, by)
    dz = (np.broadcast_to(z[:, None], theta.shape) - spec.armhole_center_z()).reshape(-1)
    r_hole = spec.armhole_radius
    r_target = spec.armhole_radius + spec.interior_depth
    hole = {}
    target = {}
    for side, arc in (("left", arc_from_left), ("right", arc_from_right)):
        dist = np.hypot(arc.reshape(-1), dz)
        hole[side] = dist < r_hole
        target[side] = dist < r_target
    removed = hole["left"] | hole["right"]
    keep_face = ~removed[full_f].any(axis=1)
    # target rings: the rim of the hole a bigger cut would leave
    loops: dict[str, IntArray] = {}
    for side in ("left", "right"):
        big = removed | target[side]
        rims = boundary_loops(full_f[~big[full_f].any(axis=1)], len(full_v))
        loops[f"{side}_armhole_target"] = _loop_near(rims, full_v, side, spec)
    new_index = np.cumsum(~removed) - 1
    vertices = full_v[~removed]
    faces = new_index[full_f[keep_face]]
    rims = boundary_loops(faces, len(vertices))
    for side in ("left", "right"):
        loops[f"{side}_armhole"] = _loop_near(rims, vertices, side, spec)
        loops[f"{side}_armhole_target"] = new_index[loops[f"{side}_armhole_target"]]
    loops["hem"] = new_index[rings[0]]
    loops["collar"] = new_index[rings[-1]]
    return BodyMesh(vertices, faces, loops)


def _arc_from(theta: FloatArray, theta0: float, ax: FloatArray, by: FloatArray) -> FloatArray:
    """Arc length along each ring's ellipse from angle theta0 to theta [m], signed."""
    d = (theta - theta0 + np.pi) % (2.0 * np.pi) - np.pi
    # local radius of the ellipse's arc, averaged between the two angles
    mid = theta0 + 0.5 * d
    speed = np.hypot(ax[:, None] * np.sin(mid), by[:, None] * np.cos(mid))
    return speed * d


def _loop_near(loops: list[IntArray], vertices: FloatArray, side: str, spec: BodySpec) -> IntArray:
    """The loop whose centroid is nearest the armhole centre on ``side``."""
    x = 0.5 * spec.width * (1.0 if side == "left" else -1.0)
    centre = np.array([x, 0.0, spec.armhole_center_z()])
    dist = [np.linalg.norm(vertices[lp].mean(axis=0) - centre) for lp in loops]
    return loops[int(np.argmin(dist))]
