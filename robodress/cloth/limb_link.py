"""Is an opening on a limb? The topological test, and how far along the limb it sits.

An opening (a feature's vertex loop) is on a limb only if the loop *links* the limb's
axis: the polyline hand tip - wrist - elbow - shoulder, closed far away by extending it
:data:`FAR_EXTENSION` beyond the hand tip (along wrist -> tip) and beyond the shoulder
(along elbow -> shoulder). The linking number is the sum of the signed crossings of that
line through a spanning surface of the loop, here the fan of triangles from the loop's
centroid: +1 or -1 when the loop goes once around the limb, 0 when it lies beside it,
folded over or off its end, whatever its shape. A best-fit plane cannot tell these
apart: a crumpled rim projects onto its plane as an outline the arm seems to pass.

Where the line crosses the fan is where the opening sits on the limb: the dressed ratios
are arc lengths from the wrist to that crossing, unclamped (negative on the hand, above 1
past the shoulder).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FAR_EXTENSION = 2.0  # [m] the limb's axis runs on this far past the hand tip and the shoulder
OFF_THE_END = 0.05  # [m] a crossing further than this past the shoulder is off the limb's end
_APEX_CLEARANCE = 1e-7  # [m] the fan's apex is moved when the axis passes this close to it


@dataclass(frozen=True)
class LimbLink:
    """Where a loop sits on a limb.

    Attributes:
        linking: Sum of the signed crossings of the limb's axis through the loop's fan.
        crossings: Arc length from the wrist [m] and sign (+1 / -1) of each crossing,
            in order along the axis (hand end first).
        position: Arc length from the wrist [m] of the crossing the ratios use (of the
            linking number's sign, the nearest the loop's centroid), or None when the
            loop does not link the limb.
        forearm: Wrist to elbow along the polyline [m] (every segment but the last
            after the wrist).
        upper_arm: Elbow to shoulder [m] (the last segment).
    """

    linking: int
    crossings: tuple[tuple[float, int], ...]
    position: float | None
    forearm: float
    upper_arm: float

    @property
    def linked(self) -> bool:
        """The loop goes once around the limb."""
        return abs(self.linking) == 1

    @property
    def arm_length(self) -> float:
        """Wrist to shoulder along the polyline [m]."""
        return self.forearm + self.upper_arm

    @property
    def whole_arm_ratio(self) -> float:
        """Wrist-to-crossing over wrist-to-shoulder; 0 when not linked (nothing is dressed)."""
        if self.position is None or self.arm_length <= 0.0:
            return 0.0
        return self.position / self.arm_length

    @property
    def upper_arm_ratio(self) -> float:
        """Elbow-to-crossing over elbow-to-shoulder; 0 when not linked."""
        if self.position is None or self.upper_arm <= 0.0:
            return 0.0
        return (self.position - self.forearm) / self.upper_arm

    @property
    def past_shoulder(self) -> float:
        """How far the crossing lies past the shoulder [m] (< 0: below it); -inf unlinked."""
        return -np.inf if self.position is None else self.position - self.arm_length

    @property
    def off_the_end(self) -> bool:
        """The crossing lies more than :data:`OFF_THE_END` past the shoulder."""
        return self.past_shoulder > OFF_THE_END


def extended_axis(limb: ArrayLike, extension: float = FAR_EXTENSION) -> NDArray[np.float64]:
    """The limb polyline with its two far extensions.

    Args:
        limb: Hand tip, wrist, (elbow, ...), shoulder, world [m]. Shape (k, 3), k >= 3.
        extension: How far the ends run on [m].

    Returns:
        Far point past the tip, the limb's points, far point past the shoulder. (k+2, 3).
    """
    pts = np.asarray(limb, dtype=np.float64).reshape(-1, 3)
    if len(pts) < 3:
        raise ValueError(f"a limb needs a hand tip, a wrist and a shoulder, got {len(pts)} points")
    tip_far = _run_on(pts[1], pts[0], extension)
    return np.vstack([tip_far, pts, _run_on(pts[-2], pts[-1], extension)])


def _run_on(a: NDArray[np.float64], b: NDArray[np.float64], extension: float) -> NDArray:
    d = b - a
    n = np.linalg.norm(d)
    return b + (extension * d / n if n > 0.0 else np.zeros(3))


def limb_link(
    loop_points: ArrayLike, limb: ArrayLike, extension: float = FAR_EXTENSION
) -> LimbLink:
    """Whether and where a loop links a limb (see the module docstring).

    Args:
        loop_points: The opening's vertices in loop order, world [m]. Shape (m, 3), m >= 3.
        limb: Hand tip, wrist, elbow, shoulder (more joints allowed between the wrist and
            the elbow), world [m]. Shape (k, 3), k >= 3.
        extension: How far the axis runs on past both ends [m].
    """
    loop = np.asarray(loop_points, dtype=np.float64).reshape(-1, 3)
    pts = np.asarray(limb, dtype=np.float64).reshape(-1, 3)
    axis = extended_axis(pts, extension)
    seg_len = np.linalg.norm(np.diff(axis, axis=0), axis=1)
    # arc length at each axis point, 0 at the wrist (axis index 2)
    s_nodes = np.concatenate([[0.0], np.cumsum(seg_len)])
    s_nodes -= s_nodes[2]
    apex = _fan_apex(loop, axis)
    hits = fan_crossings(loop, apex, axis)
    crossings = sorted(
        ((float(s_nodes[i] + t * seg_len[i]), sign, dist) for i, t, sign, dist in hits),
        key=lambda c: c[0],
    )
    linking = int(sum(c[1] for c in crossings))
    position = None
    if abs(linking) == 1:
        position = min((c for c in crossings if c[1] == linking), key=lambda c: c[2])[0]
    forearm = float(s_nodes[-3])  # wrist to elbow
    upper = float(s_nodes[-2] - s_nodes[-3])  # elbow to shoulder
    return LimbLink(linking, tuple((s, sign) for s, sign, _ in crossings), position, forearm, upper)


def _fan_apex(loop: NDArray[np.float64], axis: NDArray[np.float64]) -> NDArray[np.float64]:
    """The loop's centroid, nudged toward a loop vertex if the axis passes through it.

    Any apex spans the loop; one on the axis would put the crossing on every triangle's
    shared corner, where the edge tests cannot count it once.
    """
    apex = loop.mean(axis=0)
    for k in range(len(loop)):
        if _polyline_distance(apex, axis) > _APEX_CLEARANCE:
            return apex
        apex = apex + 1e-3 * (loop[k] - apex)
    return apex


def _polyline_distance(p: NDArray[np.float64], line: NDArray[np.float64]) -> float:
    a, d = line[:-1], np.diff(line, axis=0)
    dd = np.einsum("ij,ij->i", d, d)
    t = np.clip(np.einsum("ij,ij->i", p - a, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + t[:, None] * d - p, axis=1)))


def fan_crossings(
    loop: NDArray[np.float64], apex: NDArray[np.float64], polyline: NDArray[np.float64]
) -> list[tuple[int, float, int, float]]:
    """Signed crossings of a polyline through the fan of triangles (apex, l_i, l_i+1).

    A segment crosses a triangle when its ends lie on opposite sides of the triangle's
    plane (an end on the plane counts with the negative side, so a polyline point on the
    fan is counted once) and the line passes inside all three edges (Pluecker side
    tests; a spoke apex -> l_i shared by two triangles is tie-broken by its direction,
    so a line through a spoke counts in one of them). The sign is that of the segment's
    direction on the triangle's normal (l_i - apex) x (l_i+1 - apex).

    Args:
        loop: Loop vertices in order [m]. Shape (m, 3).
        apex: The fan's apex [m]. Shape (3,).
        polyline: The line's points [m]. Shape (p, 3).

    Returns:
        (segment index, parameter in [0, 1) along it, sign, distance of the crossing
        from the apex [m]) per crossing.
    """
    a = polyline[:-1]  # (s, 3)
    d = np.diff(polyline, axis=0)  # (s, 3)
    nxt = np.roll(loop, -1, axis=0)
    normal = np.cross(loop - apex, nxt - apex)  # (m, 3)
    side_a = (a - apex) @ normal.T  # (s, m)
    side_b = (a + d - apex) @ normal.T
    straddle = (side_a > 0.0) != (side_b > 0.0)

    def plucker(p: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
        """Side products d . ((p - a) x (q - a)): segments (rows) by edges p -> q (columns)."""
        pa = p[None] - a[:, None]
        qa = q[None] - a[:, None]
        return np.einsum("sk,smk->sm", d, np.cross(pa, qa))

    spokes = plucker(np.broadcast_to(apex, loop.shape), loop)  # apex -> l_i
    spoke_sign = np.where(spokes >= 0.0, 1, -1)
    rim_sign = np.sign(plucker(loop, nxt))  # l_i -> l_i+1 (a line through the rim: none)
    inside = (spoke_sign == rim_sign) & (rim_sign == -np.roll(spoke_sign, -1, axis=1))
    hits = []
    for s, m in zip(*np.nonzero(straddle & inside)):
        t = float(side_a[s, m] / (side_a[s, m] - side_b[s, m]))
        point = a[s] + t * d[s]
        sign = 1 if float(d[s] @ normal[m]) > 0.0 else -1
        hits.append((int(s), t, sign, float(np.linalg.norm(point - apex))))
    return hits


def limb_radii(limb: ArrayLike, capsules: list[tuple[ArrayLike, ArrayLike, float]]) -> NDArray:
    """The limb's radius on each polyline segment [m]: the largest capsule holding its middle.

    Args:
        limb: Hand tip, wrist, elbow, shoulder [m]. Shape (k, 3).
        capsules: (p0 (3,), p1 (3,), radius [m]) of the body's and the rig's limbs.

    Returns:
        Shape (k - 1,); 0 for a segment whose middle no capsule holds.
    """
    pts = np.asarray(limb, dtype=np.float64).reshape(-1, 3)
    mid = 0.5 * (pts[:-1] + pts[1:])
    out = np.zeros(len(mid))
    for p0, p1, radius in capsules:
        seg = np.array([p0, p1], dtype=np.float64)
        for i, m in enumerate(mid):
            if _polyline_distance(m, seg) <= radius:
                out[i] = max(out[i], float(radius))
    return out
