"""Leaving a rest pose: a path on which the clearance never drops, or a clear refusal."""

from __future__ import annotations

import numpy as np
import pytest

from robodress.control.hil.rest import EXIT_MARGIN, RANGE_INSET, exit_path, needs_exit
from robodress.errors import SafetyError

Q_MIN, Q_MAX = np.array([0.0, -1.0, -1.0]), np.array([2.0, 1.0, 1.0])


def test_the_path_climbs_out_of_contact_and_into_range_without_dropping():
    def clearance(q):  # in contact at rest; joint 1 pulls out, joint 2 is indifferent
        return 0.5 * q[1] - 0.01 - 0.2 * max(0.0, q[1] - 0.2) ** 2

    rest = np.array([-0.03, 0.0, 0.3])  # joint 0 below its range
    assert needs_exit(rest, Q_MIN, Q_MAX, clearance(rest), 0.002)
    path = exit_path(rest, Q_MIN, Q_MAX, np.array([1, 2]), clearance)
    gaps = np.array([clearance(q) for q in path])
    assert np.all(np.diff(gaps) >= 0) and gaps[-1] >= EXIT_MARGIN
    assert np.all(np.diff(path[:, 0]) >= 0) and path[-1, 0] >= Q_MIN[0]
    assert path[-1, 0] <= Q_MIN[0] + RANGE_INSET + 1e-12
    assert np.all(path[:, 2] >= Q_MIN[2]) and np.all(path[:, 2] <= Q_MAX[2])
    assert not needs_exit(path[-1], Q_MIN, Q_MAX, gaps[-1], 0.002)


def test_a_rest_pose_with_no_way_out_is_refused_with_what_to_do():
    def clearance(q):  # every move from 0 brings the parts closer
        return -0.01 - float(np.sum(q[1:] ** 2))

    with pytest.raises(SafetyError, match="move the arms apart and into range by hand"):
        exit_path(np.array([1.0, 0.0, 0.0]), Q_MIN, Q_MAX, np.array([1, 2]), clearance)
