"""Is a reply fresh? Each servo's Realtime Tick against the host clock (pure).

A reply whose Realtime Tick lags the host clock by half a control period or more
is a late answer to an earlier read. To tell, each servo keeps a reference: the
offset between its tick and the host clock. A reply's offset is its tick minus
the host time [ms] of the read it may answer; fresh replies have an offset at or
above the reference (the servo answered as soon as it could, or later), a stale
one falls below it by the age of the read it answers.

The reference is a minimum filter of the offsets of the replies taken, as NTP
keeps its best sample: a reply the servo (or an emulator, or the host) handled
late has a high offset, and taking it as the reference made every prompt reply
after it look stale; nothing was then taken again, and three failed cycles
stopped the rig. So a higher offset raises the reference only by ``drift`` of the
time since the last reply taken (a servo clock that runs faster than the host's),
and a lower one sets it. A fresh reply was made between the read's sending and
its receipt, so an offset further above the reference than that span (and the
drift) is a new clock, a servo that rebooted, and is taken as it is; so is any
reply when the last one taken is older than the tick's wrap.

Arrays are per servo, in the reader's id order; ``where`` picks rows.
"""

from __future__ import annotations

import numpy as np

#: Realtime Tick wraps at this many ms.
TICK_WRAP = 32768
#: A reference older than this is dropped: the tick has wrapped since [ms].
WRAP_MS = 0.9 * TICK_WRAP
#: How much faster than the host clock a servo's tick may run [share of elapsed time].
TICK_DRIFT = 0.01


class TickReference:
    """Per-servo tick references (see the module docstring).

    Args:
        n: Number of servos.
        stale_ms: A reply whose offset is this far below the reference is stale [ms].
        drift: How fast the reference may rise [ms per ms elapsed].
    """

    def __init__(self, n: int, stale_ms: float, drift: float = TICK_DRIFT) -> None:
        if stale_ms <= 0 or drift < 0:
            raise ValueError(f"need stale_ms > 0 and drift >= 0, got {stale_ms}, {drift}")
        self.stale_ms, self.drift = stale_ms, drift
        self.tick = np.zeros(n, dtype=np.int64)  # the reference's tick [ms]
        # The host time [ms] that goes with it: the reference offset is tick - at_ms.
        # +inf: no reply taken yet (nothing is stale).
        self.at_ms = np.full(n, np.inf)
        self.taken_ms = np.full(n, np.inf)  # when the last reply was taken [ms]
        self._oldest_ms = np.inf  # the least of taken_ms

    def offsets_above(self, where: np.ndarray | slice, ticks: np.ndarray,
                      t_read: float) -> np.ndarray:
        """Each reply's offset minus its servo's reference [ms]; +inf without a reference.

        A reply to a read sent at ``t_read`` [s] is stale where this is below
        ``-stale_ms``; pass it on to :meth:`take` to spare computing it again.
        """
        t_ms = 1000.0 * t_read
        above = (ticks - self.tick[where]) % TICK_WRAP - (t_ms - self.at_ms[where])
        if t_ms - self._oldest_ms > WRAP_MS:  # some tick has wrapped since: no reference
            above = np.where(t_ms - self.taken_ms[where] > WRAP_MS, np.inf, above)
        return above

    def stale(self, where: np.ndarray | slice, ticks: np.ndarray, t_read: float) -> np.ndarray:
        """True where a reply to a read sent at ``t_read`` [s] answers an earlier read."""
        return self.offsets_above(where, ticks, t_read) < -self.stale_ms

    def take(self, where: np.ndarray | slice, ticks: np.ndarray, t_read: float,
             t_received: float, above: np.ndarray | None = None) -> None:
        """Take fresh replies into the references.

        Args:
            where: Their rows.
            ticks: Their Realtime Ticks.
            t_read: When the first read they may answer was sent [s].
            t_received: When they were received [s].
            above: Their :meth:`offsets_above` at ``t_read``, if already known.
        """
        if above is None:
            above = self.offsets_above(where, ticks, t_read)
        t_ms = 1000.0 * t_read
        # The rise allowed since the last reply taken (-inf before the first: none).
        rise = np.maximum(t_ms - self.taken_ms[where], 0.0)
        rise *= self.drift
        excess = above - rise
        span_ms = 1000.0 * (t_received - t_read) + self.stale_ms
        # Unless a reply was handled late (the reference keeps its offset, risen by the
        # drift allowed), it is the reference: the first one, a lower offset, a new clock.
        self.at_ms[where] = t_ms + np.where(excess <= span_ms, np.maximum(excess, 0.0), 0.0)
        self.tick[where] = ticks
        self.taken_ms[where] = t_ms
        self._oldest_ms = float(self.taken_ms.min())
