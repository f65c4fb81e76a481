"""One control cycle's state read: retries within the tick, late replies, silent servos.

A (Fast) Sync Read of the state block from every servo; the servos whose data
is missing are read again while the tick leaves time. A reply whose Realtime
Tick lags the host clock by half a period or more is a late answer to an earlier
read and is dropped. After a failed attempt the first missing servo is pinged
once, to tell a lost reply from a servo that stopped answering.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

from robodress.hal.dynamixel.bus import DynamixelBus, GroupStateRead
from robodress.hal.dynamixel.state_block import StateLayout

log = logging.getLogger(__name__)

#: Realtime Tick wraps at this many ms.
TICK_WRAP = 32768


@dataclass(frozen=True)
class CycleRead:
    """What one cycle's read got.

    Attributes:
        values: id -> decoded state fields, for the servos with fresh data.
        started: When the read began [s].
        unresponsive: Ids that did not answer a ping this cycle.
        newly_silent: Those of them that were answering before.
    """

    values: dict[int, dict[str, int]]
    started: float
    unresponsive: tuple[int, ...] = ()
    newly_silent: tuple[int, ...] = ()


@dataclass
class StateReader:
    """Reads the state block of ``ids`` once per cycle (see the module docstring).

    Args:
        bus: The open bus.
        ids: Servo ids in q order.
        layout: Where the state lives.
        fast: Use Fast Sync Read.
        retries: Extra attempts within a tick.
        control_dt: Control period [s] (the staleness bound is half of it).
        clock: Monotonic clock [s].
    """

    bus: DynamixelBus
    ids: list[int]
    layout: StateLayout
    fast: bool
    retries: int
    control_dt: float
    clock: Callable[[], float]
    _readers: dict[tuple[int, ...], GroupStateRead] = field(default_factory=dict)
    _sampled: dict[int, tuple[float, int]] = field(default_factory=dict)
    _silent: set[int] = field(default_factory=set)

    def _reader(self, ids: tuple[int, ...]) -> GroupStateRead:
        if ids not in self._readers:
            self._readers[ids] = self.bus.group_reader(
                self.layout.address, self.layout.size, list(ids), self.fast)
        return self._readers[ids]

    def read(self, deadline: float, probe: bool = True) -> CycleRead:
        """Read every servo, retrying the missing ones until ``deadline`` [s]."""
        values: dict[int, dict[str, int]] = {}
        read_at: dict[int, float] = {}
        started = self.clock()
        unresponsive: list[int] = []
        probed: set[int] = set()
        reader = self._reader(tuple(self.ids))
        pending = list(self.ids)
        for _attempt in range(self.retries + 1):
            t0 = self.clock()
            self.bus.group_read(reader)
            for i, data in reader.received.items():
                v = self.layout.decode(data)
                if not self._is_stale(i, v["tick"], t0):
                    values[i], read_at[i] = v, t0
            pending = [i for i in self.ids if i not in values]
            if not pending:
                break
            # A servo that stops answering cuts the chain there: ping the first one missing
            # (a lost reply costs one quick ping; a silent servo is named this cycle).
            if probe and pending[0] not in probed:
                probed.add(pending[0])
                unresponsive += self._probe(pending[0])
            reader = self._reader(tuple(pending))
            if self.clock() + 1e-3 * reader.timeout_ms > deadline:
                break
        newly = tuple(i for i in unresponsive if i not in self._silent)
        self._silent.update(unresponsive)
        for i, v in values.items():
            self._silent.discard(i)
            self._sampled[i] = (read_at[i], v["tick"])
        if pending:
            log.debug("state read at %.4f: no valid data from %s", started, pending)
        return CycleRead(values, started, tuple(unresponsive), newly)

    def _is_stale(self, dxl_id: int, tick: int, t_read: float) -> bool:
        """True when a reply's Realtime Tick lags the host clock by half a period or more."""
        last = self._sampled.get(dxl_id)
        if last is None:
            return False
        t_last, tick_last = last
        advance_ms = (tick - tick_last) % TICK_WRAP
        return advance_ms < (t_read - t_last) * 1000.0 - 500.0 * self.control_dt

    def _probe(self, dxl_id: int) -> list[int]:
        return [] if self.bus.probe(dxl_id) else [dxl_id]
