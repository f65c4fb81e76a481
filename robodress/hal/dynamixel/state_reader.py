"""One control cycle's state read: retries within the tick, late replies, silent servos, alerts.

A (Fast) Sync Read of the state block from every servo; the servos whose data
is missing are read again (up to ``retries`` times) while the tick leaves time
for one more group read. A reply whose Realtime Tick lags the host clock by half
a period or more (against the cycle's first read: a retry may get that read's
late reply, which is fresh) is a late answer to an earlier cycle's read and is
dropped (:mod:`~robodress.hal.dynamixel.tick_reference`).

A silent servo cuts a Fast Sync Read reply where it sits in the chain, so when a
reply stops part-way, when two attempts in a row stop at the same servo, or when
no attempt is left, the first missing servo is pinged once, to tell a lost reply
from a servo that stopped answering. A reply lost whole is not probed at once: it
is far more often just that, and the retry is the better use of the time. A servo
found silent is left out of the retries, so the servos behind it in the chain are
still read (their state, their hardware errors).

When the group reads are spent and servos are still missing, the time left before
the deadline goes to cheaper transactions that still reveal a hardware error: one
group read of the 1-byte Hardware Error Status of the missing servos, then pings
of those still unheard (every status packet carries the Alert bit, 0x80, of a
servo with a hardware error), and a 1-byte read of the Hardware Error Status of a
servo that showed the Alert bit, right after the ping that showed it (pings and
these reads are repeated while time allows when their reply is lost). So a
hardware error is seen, and named, in the cycle it happened even when no state
came through.

Timeouts follow the reply times measured on this bus: once enough group reads have
completed, every packet timeout is capped at twice the 90th percentile of the
recent reply times plus 0.5 ms, or four times their median plus 1 ms when that is
less (a loaded host whose replies now and then come late), never above the timeout
computed from the wire and the port's latency; so a lost reply costs a few times
what an answered one takes instead of the worst case. A
reply slower than that counts as lost; if it lands during the retry it is taken
there (it is fresh), so a false loss costs one instruction. Only the probe that
names a servo unresponsive waits the full timeout, so a slow reply is never
reported as a silent servo.

A cap learnt on a fast bus must not lock a slower one out: once replies take longer
than the cap, no read would complete and no new reply time would ever raise it. So,
as TCP backs off its retransmission timer, a cycle that fails with reads that ran out
the cap raises it to its limit, ``MAX_CAP_SHARE`` of the control period (so a retry
always fits after a lost reply); that raised floor decays by ``FLOOR_DECAY`` per read
answered at the first attempt, while the reply times measured under it catch up. A
read completed by a retry is timed from its first attempt: the retry has often got
that attempt's late reply. Replies later than about twice the limit (most of the
tick) fail every cycle, and three failed cycles stop the rig: such a bus cannot run
at this rate.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from robodress.hal.dynamixel.bus import DynamixelBus, GroupStateRead
from robodress.hal.dynamixel.registers import ALERT_BIT
from robodress.hal.dynamixel.state_block import StateLayout
from robodress.hal.dynamixel.tick_reference import TickReference

log = logging.getLogger(__name__)

#: Completed group reads needed before their times cap the timeouts.
MIN_LATENCY_SAMPLES = 8
#: New reply times after which the timeout cap is recomputed.
CAP_REFRESH = 20
#: The cap is at most this share of the control period, so that after a lost reply a
#: retry still fits in the tick's time for reads (0.9 of the period).
MAX_CAP_SHARE = 0.35
#: Factor on the cap's raised floor per read answered at the first attempt (it halves
#: in about 35 reads).
FLOOR_DECAY = 0.98


@dataclass(slots=True)
class CycleRead:
    """What one cycle's read got.

    Attributes:
        values: Decoded state fields, shape (n, len(layout.columns)), int64, rows in the
            reader's id order; rows without fresh data are zero.
        valid: Rows with fresh data, shape (n,) bool.
        started: When the read began [s].
        alerts: Id -> Hardware Error Status (None when it could not be read) of servos
            without fresh data whose status packet showed the Alert bit.
        unresponsive: Ids that did not answer a ping this cycle.
        newly_silent: Those of them that were answering before.
        complete: Every servo has fresh data (``valid.all()``).
    """

    values: np.ndarray
    valid: np.ndarray
    started: float
    alerts: dict[int, int | None] = field(default_factory=dict)
    unresponsive: tuple[int, ...] = ()
    newly_silent: tuple[int, ...] = ()
    complete: bool = False


class StateReader:
    """Reads the state block of ``ids`` once per cycle (see the module docstring).

    Args:
        bus: The open bus.
        ids: Servo ids in q order.
        layout: Where the state lives.
        fast: Use Fast Sync Read.
        retries: Extra group reads within a tick.
        control_dt: Control period [s] (the staleness bound is half of it).
        clock: Monotonic clock [s].
        hardware_error_address: Address of Hardware Error Status (read after an alert).
        trace: Where to keep the traces of failed cycles (a new deque when None).
        latencies_ms: Reply times measured so far on this bus [ms] (kept across readers).
    """

    def __init__(
        self,
        bus: DynamixelBus,
        ids: list[int],
        layout: StateLayout,
        fast: bool,
        retries: int,
        control_dt: float,
        clock: Callable[[], float],
        hardware_error_address: int = 70,
        trace: deque | None = None,
        latencies_ms: deque | None = None,
    ) -> None:
        self.bus, self.ids, self.layout, self.fast = bus, list(ids), layout, fast
        self.retries, self.control_dt, self.clock = retries, control_dt, clock
        self.hardware_error_address = hardware_error_address
        n = len(self.ids)
        self._position = {i: k for k, i in enumerate(self.ids)}
        self._readers: dict[tuple, tuple[GroupStateRead, np.ndarray]] = {}
        self._ticks = TickReference(n, stale_ms=500.0 * control_dt)
        self._tick_col = layout.columns["tick"]
        self._silent: set[int] = set()
        self.latencies_ms: deque[float] = (deque(maxlen=100) if latencies_ms is None
                                           else latencies_ms)
        #: The transactions of recent cycles whose first group read failed: dicts with
        #: ``started``, ``deadline`` [s], ``cap_ms``, ``steps`` [(t0, t1, what, ids,
        #: outcome)], and at the end ``complete`` (all state read), ``alerts`` and
        #: ``next_cap_ms`` (the cap for the next read, raised if this one failed).
        self.trace: deque[dict] = deque(maxlen=200) if trace is None else trace
        self._steps: list | None = None
        self._all = tuple(self.ids)
        self._full: tuple[GroupStateRead, np.ndarray] | None = None
        self._all_valid = np.ones(n, dtype=bool)
        self._all_valid.flags.writeable = False
        self._cap: float | None = None
        self._cap_age = 0
        self._floor_ms = 0.0
        self._cap_limit_ms = MAX_CAP_SHARE * 1e3 * control_dt
        #: Failed cycles whose group reads ran out the timeout cap (each raised it to its limit).
        self.backoffs = 0

    def _reader(self, ids: tuple[int, ...]) -> tuple[GroupStateRead, np.ndarray]:
        entry = self._readers.get(ids)
        if entry is None:
            reader = self.bus.group_reader(self.layout.address, self.layout.size, list(ids),
                                           self.fast)
            entry = reader, np.array([self._position[i] for i in ids], dtype=np.intp)
            self._readers[ids] = entry
        return entry

    def _note_latency(self, ms: float) -> None:
        self.latencies_ms.append(ms)
        self._cap_age += 1

    def timeout_cap_ms(self) -> float | None:
        """The measured bound on packet timeouts [ms], or None before enough replies."""
        n = len(self.latencies_ms)
        if n < MIN_LATENCY_SAMPLES:
            return None
        if self._cap is None or self._cap_age >= CAP_REFRESH:
            ordered = sorted(self.latencies_ms)
            p50, p90 = ordered[(n - 1) // 2], ordered[int(0.9 * (n - 1))]
            self._cap = max(2.0 * self.bus.port.latency_ms, min(2.0 * p90 + 0.5, 4.0 * p50 + 1.0))
            self._cap_age = 0
        return min(max(self._cap, self._floor_ms), self._cap_limit_ms)

    def _back_off(self) -> None:
        """A cycle failed with reads that ran out the timeout cap: raise it to its limit.

        Lost and late replies look alike when the timeout ends. At the limit
        (``MAX_CAP_SHARE`` of the period) a reply up to about twice that late is heard,
        by the first attempt or by the retry, and is timed again, while a lost reply
        still leaves time for the retry. The raised floor decays by ``FLOOR_DECAY`` per
        read answered at the first attempt. Doubling the cap instead was too slow: a
        cap learnt at 3 ms took three failed cycles, a safe stop, to reach a 12 ms
        reply. Within a cycle the cap stays: a retry often gets the first attempt's
        late reply.
        """
        self.backoffs += 1
        self._floor_ms = self._cap_limit_ms

    def read(self, deadline: float, probe: bool = True,
             while_waiting: Callable[[], None] | None = None) -> CycleRead:
        """Read every servo, retrying the missing ones until ``deadline`` [s].

        ``while_waiting`` runs once, while the first group read's reply is on its way.
        """
        started = self.clock()
        port = self.bus.port
        reader, where = self._full or self._reader(self._all)
        self._full = reader, where
        port.cap_ms = cap = self.timeout_cap_ms()
        t0 = self.clock()
        try:
            self.bus.group_read(reader, while_waiting)
        except BaseException:
            port.cap_ms = None
            raise
        if reader.fast and not reader.missing:  # the usual cycle: everything, first time
            rows = self.layout.unpack_rows(reader.reply, 10, reader.stride, len(self.ids))
            ticks = rows[:, self._tick_col]
            above = self._ticks.offsets_above(slice(None), ticks, t0)
            if not np.count_nonzero(above < -self._ticks.stale_ms):
                port.cap_ms = None
                t1 = self.clock()
                self._note_latency((t1 - t0) * 1e3)
                if self._floor_ms:
                    self._floor_ms *= FLOOR_DECAY
                self._ticks.take(slice(None), ticks, t0, t1, above)
                if self._silent:
                    self._silent.clear()
                return CycleRead(rows, self._all_valid, started, {}, (), (), True)
        return self._read_rest(started, deadline, probe, cap, reader, where, t0)

    def _read_rest(self, started: float, deadline: float, probe: bool, cap: float | None,
                   reader: GroupStateRead, where: np.ndarray, t0: float) -> CycleRead:
        """The rest of a read whose first group read did not bring everything fresh."""
        n = len(self.ids)
        values = np.zeros((n, len(self.layout.columns)), dtype=np.int64)
        valid = np.zeros(n, dtype=bool)
        port = self.bus.port
        unresponsive: list[int] = []
        alerts: dict[int, int | None] = {}
        answered: set[int] = set()
        pending = self.ids
        last_break = None
        t_first, ran_out_cap = t0, False
        try:
            asked = self.ids
            for attempt in range(self.retries + 1):
                if attempt:
                    # A servo found silent this cycle is left out: the ones behind it in
                    # the chain can still answer (their state and hardware errors).
                    asked = [i for i in pending if i not in unresponsive]
                    if not asked:
                        break
                    reader, where = self._reader(tuple(asked))
                    t0 = self.clock()
                    self.bus.group_read(reader)
                t1 = self.clock()
                rows, got = self._decode(reader, where)
                stale = 0
                if len(got):
                    fresh = ~self._ticks.stale(got, rows[:, self._tick_col], t_first)
                    stale = len(got) - int(np.count_nonzero(fresh))
                    if stale == len(asked) and reader.fast and not reader.missing:
                        # An earlier read's late reply: this one's is right behind it.
                        self._start_trace(started, deadline, cap)
                        self._steps.append((t0, t1, "group read", tuple(asked),
                                            f"{len(asked)} answered, {stale} stale"))
                        reader.read_again()
                        t1 = self.clock()
                        rows, got = self._decode(reader, where)
                        fresh = ~self._ticks.stale(got, rows[:, self._tick_col], t_first)
                        stale = len(got) - int(np.count_nonzero(fresh))
                    got, rows = got[fresh], rows[fresh]
                    values[got], valid[got] = rows, True
                if not reader.missing and not stale:
                    if len(asked) == n:  # timed from the first attempt: it may be its reply
                        self._note_latency((t1 - t_first) * 1e3)
                else:  # a failure: trace this cycle's transactions
                    self._start_trace(started, deadline, cap)
                if self._steps is not None:
                    outcome = f"{len(asked) - len(reader.missing)} answered"
                    self._steps.append((t0, t1, "group read", tuple(asked),
                                        outcome + (f", {stale} stale" if stale else "")))
                ran_out_cap |= bool(reader.missing) and cap is not None and (
                    t1 - t0) * 1e3 >= cap
                if valid.all():
                    break
                pending = [self.ids[k] for k in np.flatnonzero(~valid)]
                readable = [i for i in pending if i not in unresponsive]
                if not readable:
                    break
                timeout = self._reader(tuple(readable))[0].timeout_ms
                last = (attempt == self.retries or self.clock() + 1e-3 * (
                    timeout if cap is None else min(timeout, cap)) > deadline)
                # A silent servo cuts the chain where it is: probe a cut chain, a break
                # point that repeats, or the last one (a reply lost whole is mostly just
                # that: the retry is the better use of the time).
                first = readable[0]
                cut = 0 < len(reader.ids) - len(reader.missing)
                if probe and (cut or first == last_break or last) and first not in answered:
                    self._ping(first, answered, alerts, unresponsive, mark_silent=True)
                last_break = first
                if last:
                    break
            if probe and not valid.all():
                self._check_alerts(pending, deadline, answered, alerts, unresponsive)
        finally:
            port.cap_ms = None
            if ran_out_cap and not valid.all():
                self._back_off()
            if self._steps is not None:
                self.trace[-1].update(complete=bool(valid.all()), alerts=dict(alerts),
                                      next_cap_ms=self.timeout_cap_ms())
            self._steps = None
        newly = tuple(i for i in unresponsive if i not in self._silent)
        self._silent.update(unresponsive)
        if self._silent:
            self._silent.difference_update(self.ids[k] for k in np.flatnonzero(valid))
        took = np.flatnonzero(valid)
        self._ticks.take(took, values[took, self._tick_col], t_first, self.clock())
        if not valid.all():
            log.debug("state read at %.4f: no valid data from %s", started, pending)
        return CycleRead(values, valid, started, alerts, tuple(unresponsive), newly,
                         bool(valid.all()))

    def _start_trace(self, started: float, deadline: float, cap: float | None) -> None:
        """Begin tracing this cycle's transactions (once per cycle)."""
        if self._steps is None:
            self._steps = []
            self.trace.append({"started": started, "deadline": deadline, "cap_ms": cap,
                               "steps": self._steps})

    def _decode(self, reader: GroupStateRead, where: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rows, their positions in q order) of the servos ``reader`` got data from."""
        if reader.fast:
            m = reader.n_valid
            return self.layout.unpack_rows(reader.reply, 10, reader.stride, m), where[:m]
        received = reader.received
        got = [k for k, i in enumerate(reader.ids) if i in received]
        data = b"".join(received[reader.ids[k]] for k in got)
        size = self.layout.size
        return self.layout.unpack_rows(data, 0, size, len(got)), where[got]

    def _ping(self, dxl_id: int, answered: set[int], alerts: dict[int, int | None],
              unresponsive: list[int], mark_silent: bool = False) -> bool:
        """Ping one servo; note an answer, an alert or (``mark_silent``) the silence.

        Returns:
            True if it answered.
        """
        t0 = self.clock()
        port = self.bus.port
        cap, port.cap_ms = port.cap_ms, None if mark_silent else port.cap_ms
        try:  # a probe that names a silent servo waits the full timeout: no false reports
            status = self.bus.ping_status(dxl_id)
        finally:
            port.cap_ms = cap
        if self._steps is not None:
            self._steps.append((t0, self.clock(), "ping", (dxl_id,),
                                "lost" if status is None else f"status 0x{status:02x}"))
        if status is None:
            if mark_silent:
                unresponsive.append(dxl_id)
            return False
        answered.add(dxl_id)
        if status & ALERT_BIT:
            alerts.setdefault(dxl_id, None)
        return True

    def _ping_cost_s(self) -> float:
        port = self.bus.port
        model = 14 * port.tx_time_per_byte + 2.0 * port.latency_ms + port.slack_ms
        return 1e-3 * (model if port.cap_ms is None else min(model, port.cap_ms))

    def _status_reader(self, ids: tuple[int, ...]) -> GroupStateRead:
        key = ("status",) + ids
        entry = self._readers.get(key)
        if entry is None:
            reader = self.bus.group_reader(self.hardware_error_address, 1, list(ids), self.fast)
            entry = reader, np.empty(0, dtype=np.intp)
            self._readers[key] = entry
        return entry[0]

    def _check_alerts(self, pending: list[int], deadline: float, answered: set[int],
                      alerts: dict[int, int | None], unresponsive: list[int]) -> None:
        """Look for hardware errors among the servos still missing, while time allows."""
        todo = [i for i in pending if i not in answered and i not in unresponsive]
        if not todo:
            return
        reader = self._status_reader(tuple(todo))
        if self.clock() + 1e-3 * reader.capped_timeout_ms <= deadline:
            t0 = self.clock()
            self.bus.group_read(reader)
            for i, data in reader.received.items():
                answered.add(i)
                if data[0]:
                    alerts[i] = data[0]
            if self._steps is not None:
                self._steps.append((t0, self.clock(), "group read Hardware Error Status",
                                    tuple(todo), f"{len(reader.received)} answered"))
            todo = [i for i in todo if i not in answered]
        cost = self._ping_cost_s()
        unread = [i for i, bits in alerts.items() if bits is None]
        while (unread or todo) and self.clock() + cost <= deadline:
            if unread:  # an Alert bit seen: which error it is comes before the other pings
                i = unread.pop(0)
                if not self._read_error_status(i, alerts):
                    unread.append(i)  # lost: read it again while time allows
                continue
            i = todo.pop(0)
            if not self._ping(i, answered, alerts, unresponsive):
                todo.append(i)  # a lost reply: ask again later while time allows
            elif i in alerts and alerts[i] is None:
                unread.append(i)

    def _read_error_status(self, dxl_id: int, alerts: dict[int, int | None]) -> bool:
        """Read one servo's Hardware Error Status into ``alerts``; False if the reply was lost."""
        t0 = self.clock()
        data = self.bus.read_once(dxl_id, self.hardware_error_address, 1)
        if self._steps is not None:
            self._steps.append((t0, self.clock(), "read Hardware Error Status", (dxl_id,),
                                "lost" if data is None else f"0x{data[0]:02x}"))
        if data is None:
            return False
        alerts[dxl_id] = data[0]
        return True
