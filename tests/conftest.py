"""Shared fixtures: the reference rig is loaded once per test session."""

from __future__ import annotations

import pytest

from robodress.model import RigModel, load_rig


@pytest.fixture(scope="session")
def rig() -> RigModel:
    return load_rig()


@pytest.fixture(autouse=True)
def every_tick_log_keeps_the_limits(monkeypatch):
    """Every tick log a test writes is checked: q_cmd inside the scaled v_max and a_max.

    The check runs in ``TickLog.write`` (before rounding); here every log made during the
    test is closed (if the test did not) and its check must hold, so no test can write an
    unchecked one.
    """
    from robodress.control.ticklog import TickLog

    made: list[TickLog] = []
    init = TickLog.__init__

    def tracked(self, *args, **kwargs):
        init(self, *args, **kwargs)
        made.append(self)

    monkeypatch.setattr(TickLog, "__init__", tracked)
    yield made
    bad = []
    for log in made:
        if not log.closed:
            log.close()
        if log.check.unchecked:
            bad.append(f"{log.path or 'in-memory log'}: {log.check.unchecked} commands logged "
                       "with no limits to check them against")
        if not log.check.ok:
            bad.append(f"{log.path or 'in-memory log'}: {log.check.count} ticks over a limit: "
                       + "; ".join(log.check.violations[:3]))
    if bad:
        pytest.fail("tick logs break the speed or acceleration limits:\n" + "\n".join(bad))
