"""Dressing metrics on hand-made geometry."""

from __future__ import annotations

import numpy as np

from robodress.control import metrics


def ring(center, radius=0.06, n=24, axis=2, wobble=0.0):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pts = np.zeros((n, 3))
    others = [i for i in range(3) if i != axis]
    pts[:, others[0]] = radius * np.cos(t)
    pts[:, others[1]] = radius * np.sin(t)
    pts[:, axis] = wobble * np.sin(3 * t)
    return pts + np.asarray(center)


POLY = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.22], [0.0, 0.0, 0.47]])  # wrist, elbow, shoulder


def test_ratios_along_the_arm():
    assert metrics.whole_arm_ratio(ring([0, 0, 0.47]), POLY) == 1.0
    assert abs(metrics.whole_arm_ratio(ring([0, 0, 0.235]), POLY) - 0.5) < 1e-9
    assert metrics.whole_arm_ratio(ring([0, 0, -0.1]), POLY) == 0.0
    assert abs(metrics.upper_arm_ratio(ring([0, 0, 0.345]), POLY) - 0.5) < 1e-9
    assert abs(metrics.sleeve_on_arm(ring([0, 0, 0.3]), POLY) - 0.3) < 1e-9


def test_a_crumpled_ring_around_the_arm_encircles_it():
    a, b = POLY[1], POLY[2]
    crumpled = ring([0.01, 0.0, 0.3], wobble=0.04)
    assert abs(metrics.loop_winding(crumpled, a, b)) > 0.99
    assert metrics.encircles(crumpled, a, b)
    beside = ring([0.2, 0.0, 0.3])  # the same ring next to the arm
    assert abs(metrics.loop_winding(beside, a, b)) < 0.01
    assert not metrics.encircles(beside, a, b)
    assert not metrics.encircles(ring([0, 0, 0.6]), a, b)  # around the line, past the segment


def test_speed_report_counts_ticks_over_102_percent():
    dt = 0.02
    v_max = np.array([1.0, 2.0])
    q = np.cumsum(np.array([[0.0, 0.0], [0.02, 0.0], [0.0202, 0.0], [0.021, 0.0]]), axis=0)
    rep = metrics.speed_report(q, v_max, dt)
    assert rep.violations == 1 and rep.worst_joint == 0
    assert abs(rep.max_ratio - 1.05) < 1e-9
