"""The topological success test on the real sleeve and the mannequin's limb polyline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from robodress.cloth import feature_crossed, limb_link, limb_radii, make_sleeve
from robodress.cloth.limb_link import FAR_EXTENSION, OFF_THE_END, extended_axis
from robodress.control.end_state import EndState
from robodress.control.metrics import Failure, dressing_verdict
from robodress.hal.sim.mannequin import Mannequin

# The sleeve's armhole is at z = 0 and its body runs down -z; this turns -z onto +y,
# the default mannequin's shoulder-to-wrist direction.
DATA = Path(__file__).parents[1] / "data"  # end states saved by dressing_eval --save-states
SLEEVE_TO_ARM = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


@pytest.fixture(scope="module")
def sleeve():
    return make_sleeve(n_vertices=528)


def on_arm(sleeve, mannequin: Mannequin, below_shoulder: float) -> np.ndarray:
    """The sleeve's rest vertices with the armhole ``below_shoulder`` [m] down the arm."""
    shoulder = np.asarray(mannequin.shoulder)
    return sleeve.vertices @ SLEEVE_TO_ARM.T + shoulder + below_shoulder * mannequin.direction


def loop(sleeve, vertices, feature="armhole"):
    return vertices[sleeve.features[feature].loop]


def test_an_arm_through_the_sleeve_is_dressed(sleeve):
    m = Mannequin()
    limb = m.limb_polyline()  # hand tip, wrist, elbow, shoulder
    v = on_arm(sleeve, m, below_shoulder=0.03)
    arm = limb_link(loop(sleeve, v), limb)
    assert arm.linked and arm.arm_length == pytest.approx(0.60)
    assert arm.position == pytest.approx(0.57, abs=1e-6)
    assert arm.whole_arm_ratio == pytest.approx(0.57 / 0.60, abs=1e-6)
    assert arm.upper_arm_ratio == pytest.approx((0.57 - 0.28) / 0.32, abs=1e-6)
    assert not arm.off_the_end
    assert dressing_verdict(arm, True, False, True, 0.8) == (None, "")
    # the cuff, 45 cm further down, is on the forearm; the sign is the sleeve's direction
    cuff = limb_link(loop(sleeve, v, "cuff"), limb)
    assert cuff.linked and cuff.linking == arm.linking
    assert cuff.position == pytest.approx(0.12, abs=1e-3)
    # half-way on: caught (ratio and threshold in the reason)
    half = limb_link(loop(sleeve, on_arm(sleeve, m, 0.30)), limb)
    failure, reason = dressing_verdict(half, True, False, True, 0.8)
    assert failure is Failure.CAUGHT and "0.50 < 0.80" in reason


def test_the_ratio_is_not_clamped_and_a_rim_past_the_shoulder_is_off_the_end(sleeve):
    m = Mannequin()
    limb = m.limb_polyline()
    for past in (0.02, 0.10, 0.40):
        link = limb_link(loop(sleeve, on_arm(sleeve, m, -past)), limb)
        assert link.linked
        assert link.whole_arm_ratio == pytest.approx((0.60 + past) / 0.60, abs=1e-6)
        assert link.off_the_end == (past > OFF_THE_END)
    link = limb_link(loop(sleeve, on_arm(sleeve, m, -0.10)), limb)
    failure, reason = dressing_verdict(link, True, False, True, 0.67)
    assert failure is Failure.OFF_THE_END and "10.0 cm past the shoulder" in reason
    # on the hand: negative, not 0
    hand = limb_link(loop(sleeve, on_arm(sleeve, m, 0.65)), limb)
    assert hand.linked and hand.whole_arm_ratio == pytest.approx(-0.05 / 0.60, abs=1e-6)


def test_a_fallen_sleeve_is_not_on_the_arm(sleeve):
    # The assist failure: the rim on the floor, its centroid projecting onto the upper arm
    # extended past the shoulder (the old centroid ratio clamped that to 1.0).
    m = Mannequin()
    v = sleeve.vertices + [0.3, -1.5, 0.0]  # upright on the floor, 1.6 m from the shoulder
    link = limb_link(loop(sleeve, v), m.limb_polyline())
    assert link.linking == 0 and link.position is None and link.whole_arm_ratio == 0.0
    assert dressing_verdict(link, True, False, True, 0.67)[0] is Failure.FOLDED
    assert dressing_verdict(link, False, False, True, 0.67)[0] is Failure.MISS


def rotate_about_line(p, origin, axis, angle):
    axis = axis / np.linalg.norm(axis)
    v = p - origin
    c, s = np.cos(angle), np.sin(angle)
    return origin + v * c + np.cross(axis, v) * s + np.outer(v @ axis, axis) * (1 - c)


def old_end_test(loop_points, limb, extension=0.08):
    """The plane test the metrics used: wrist-elbow or elbow-(shoulder + 8 cm) crosses."""
    ext = limb[1:].copy()
    last = ext[-1] - ext[-2]
    ext[-1] = ext[-1] + extension * last / np.linalg.norm(last)
    return any(feature_crossed(loop_points, a, b) for a, b in zip(ext[:-1], ext[1:]))


def test_a_folded_rim_the_plane_test_accepted_is_folded(sleeve):
    # The armhole dragged 6.8 cm past the shoulder, where no arm holds it open, its far
    # side folded back 132 degrees over a chord 1.2 cm from its centre: the limb's axis
    # passes beside the rim (1.8 cm from it, through no part of it), but the best-fit
    # plane's outline still lets the upper arm (run on 8 cm past the shoulder) through.
    rim = sleeve.vertices[sleeve.features["armhole"].loop]
    n = np.array([np.cos(2.8184), np.sin(2.8184), 0.0])
    chord = -0.0124
    side = rim @ n > chord
    folded = rim.copy()
    folded[side] = rotate_about_line(rim[side], chord * n, np.cross([0, 0, 1], n), 2.2999)
    m = Mannequin(shoulder=(0.0321, -0.0273, -0.0683), arm_dir=(0.0, 0.0, -1.0))
    limb = m.limb_polyline()
    axis_gap = min(np.linalg.norm(np.cross(p - limb[-1], [0, 0, 1])) for p in folded)
    assert axis_gap > 0.015
    assert old_end_test(folded, limb)  # the old test called this dressed
    link = limb_link(folded, limb)
    assert link.linking == 0 and not link.linked
    assert dressing_verdict(link, True, False, True, 0.8)[0] is Failure.FOLDED
    # unfolded, the same rim goes around the axis 6.8 cm past the shoulder: off the end
    flat = limb_link(rim, limb)
    assert flat.linked and flat.past_shoulder == pytest.approx(0.0683, abs=1e-6)
    assert dressing_verdict(flat, True, False, True, 0.8)[0] is Failure.OFF_THE_END


def test_a_rim_hooked_over_a_bent_elbow_does_not_link():
    # forearm and upper arm both pass through one big loop, in opposite directions
    m = Mannequin()
    tip, wrist, elbow, shoulder = m.limb_polyline()
    bent = np.array([elbow + [0.0, -0.1, 0.25], elbow + [0.0, -0.1, 0.16], elbow, shoulder])
    a = np.linspace(0, 6.2, 40)[:, None]
    ring = elbow + np.hstack([0.05 * np.cos(a), np.full_like(a, -0.06), 0.18 * np.sin(a) + 0.08])
    link = limb_link(ring, bent)
    assert len(link.crossings) == 2 and link.linking == 0


def test_the_axis_runs_on_two_metres_and_radii_come_from_the_capsules():
    m = Mannequin()
    limb = m.limb_polyline()
    axis = extended_axis(limb)
    assert np.linalg.norm(axis[0] - limb[0]) == pytest.approx(FAR_EXTENSION)
    assert np.linalg.norm(axis[-1] - limb[-1]) == pytest.approx(FAR_EXTENSION)
    caps = [(c.p0, c.p1, c.radius) for c in m.capsules()]
    np.testing.assert_allclose(limb_radii(limb, caps), [m.r_hand, m.r_fore, m.r_upper])


def test_a_saved_twin_end_state_is_dressed():
    # benchmarks/dressing_eval.py --task sleeve --seed 0 --save-states: the rig's right
    # arm through the 513-vertex sleeve, whole-arm ratio 0.970 in its summary.json
    state = EndState.load(DATA / "sleeve_seed0_final.npz")
    rim = state.cloth_vertices[state.loops["armhole"]]
    link = limb_link(rim, state.limb)
    assert link.linked and len(link.crossings) == 1
    assert link.whole_arm_ratio == pytest.approx(0.96995, abs=1e-4)
    assert -0.05 < link.past_shoulder < 0.0
    # the cuff is on the forearm, the target ring inside the sleeve between them
    cuff = limb_link(state.cloth_vertices[state.loops["cuff"]], state.limb)
    ring = limb_link(state.cloth_vertices[state.loops["armhole_target"]], state.limb)
    assert cuff.linked and ring.linked and cuff.position < ring.position < link.position


def test_a_rim_dragged_past_the_shoulder_in_the_twin_is_folded():
    # The sleeve task with its drag planned 15 cm past the shoulder (528 vertices, seed 0):
    # the rim came off the end of the arm and lies crumpled by the shoulder, 12.6 cm from
    # it. The old centroid ratio called it 0.988 of the arm (a pass where no crossing is
    # required, as in `assist`); it goes around nothing.
    state = EndState.load(DATA / "sleeve_dragged_15cm_past_shoulder_final.npz")
    rim = state.cloth_vertices[state.loops["armhole"]]
    link = limb_link(rim, state.limb)
    assert link.linking == 0 and link.whole_arm_ratio == 0.0
    assert dressing_verdict(link, True, False, True, 0.8)[0] is Failure.FOLDED
    assert np.linalg.norm(rim.mean(axis=0) - state.limb[-1]) > 0.1


def test_a_sleeve_dropped_in_the_twin_is_not_on_the_arm():
    # `assist` with the mannequin moved (1, 3.6, -2.8 cm) and turned 9 degrees: the held rim
    # slid along beside the arm and fell 3.7 m when released. The old centroid ratio,
    # clamped, called that 1.0 (a success); the loop never went around the arm.
    state = EndState.load(DATA / "assist_moved_mannequin_fallen_final.npz")
    rim = state.cloth_vertices[state.loops["armhole"]]
    assert np.linalg.norm(rim.mean(axis=0) - state.limb[-1]) > 3.0
    link = limb_link(rim, state.limb)
    assert link.linking == 0 and link.crossings == () and link.whole_arm_ratio == 0.0
    assert dressing_verdict(link, False, False, True, 0.67)[0] is Failure.MISS
