"""Where the per-cycle state lives in the servos' memory, so one group read fetches it (pure).

The state is Present Position, Present Velocity, Present Current (Load on the
XL430), Hardware Error Status, Present Temperature, Present Input Voltage,
Realtime Tick and Bus Watchdog (-1 once the servo's watchdog has tripped: it then
refuses goals). Hardware Error Status (70) and Bus Watchdog (98) are far from the
others (120-146), so by default each servo's Indirect Addresses map the 17 bytes
next to each other at Indirect Data 1; models without indirect addressing are read
as one contiguous block from 70 to 146 instead (77 bytes per servo).

:meth:`StateLayout.unpack_rows` decodes many servos' blocks with one precompiled
struct into an integer array, one row per servo and one column per field
(:attr:`StateLayout.columns`).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from robodress.errors import ConfigError
from robodress.hal.dynamixel.registers import ControlTable, Register

_CODES = {(1, False): "B", (1, True): "b", (2, False): "H", (2, True): "h",
          (4, False): "I", (4, True): "i"}

#: Fields of the state and the register holding each, in read order.
STATE_FIELDS: tuple[tuple[str, tuple[Register, ...]], ...] = (
    ("position", (Register.PRESENT_POSITION,)),
    ("velocity", (Register.PRESENT_VELOCITY,)),
    ("current", (Register.PRESENT_CURRENT, Register.PRESENT_LOAD)),
    ("hardware_error", (Register.HARDWARE_ERROR_STATUS,)),
    ("temperature", (Register.PRESENT_TEMPERATURE,)),
    ("voltage", (Register.PRESENT_INPUT_VOLTAGE,)),
    ("tick", (Register.REALTIME_TICK,)),
    ("bus_watchdog", (Register.BUS_WATCHDOG,)),
)


@dataclass(frozen=True)
class FieldSlot:
    """A field inside the read block: byte offset, size, signed."""

    offset: int
    size: int
    signed: bool


@dataclass(frozen=True)
class StateLayout:
    """How to read the state of every servo with one group read.

    Attributes:
        mode: ``"indirect"`` or ``"block"``.
        address: Start address of the group read.
        size: Bytes per servo.
        slots: Field name -> where it is in the block.
        indirect: (Indirect Address register, target address) pairs to write at connect.
    """

    mode: str
    address: int
    size: int
    slots: dict[str, FieldSlot]
    indirect: tuple[tuple[int, int], ...] = ()

    @cached_property
    def _struct(self) -> tuple[struct.Struct, tuple[str, ...]]:
        """One little-endian struct for the whole block (padding between the fields)."""
        fmt, pos, names = "<", 0, []
        for name, s in sorted(self.slots.items(), key=lambda kv: kv[1].offset):
            fmt += "x" * (s.offset - pos) + _CODES[(s.size, s.signed)]
            pos = s.offset + s.size
            names.append(name)
        return struct.Struct(fmt), tuple(names)

    def decode(self, data: bytes | bytearray) -> dict[str, int]:
        """Field values from one servo's block (signed where the register is)."""
        st, names = self._struct
        return dict(zip(names, st.unpack_from(data)))

    @cached_property
    def columns(self) -> dict[str, int]:
        """Field name -> its column in :meth:`unpack_rows` (fields in block order)."""
        return {name: k for k, name in enumerate(self._struct[1])}

    @cached_property
    def _rows(self) -> dict[tuple[int, int, int], struct.Struct]:
        return {}

    def unpack_rows(self, data: bytes, offset: int, stride: int, count: int) -> np.ndarray:
        """Decode ``count`` blocks, the k-th at ``offset + k * stride`` in ``data``.

        Returns:
            Field values, shape (count, len(columns)), int64 (signed where the register is).
        """
        key = (offset, stride, count)
        st = self._rows.get(key)
        if st is None:
            row_fmt = self._struct[0].format.lstrip("<")
            row = row_fmt + "x" * (self.size - struct.calcsize("<" + row_fmt))
            gap = "x" * (stride - self.size)
            fmt = "x" * offset + row + (gap + row) * (count - 1) if count else ""
            st = struct.Struct("<" + fmt)
            self._rows[key] = st
        values = np.array(st.unpack_from(data), dtype=np.int64)
        return values.reshape(count, len(self.columns))


def _field_register(table: ControlTable, candidates: tuple[Register, ...]) -> Register:
    for r in candidates:
        if table.has(r):
            return r
    raise ConfigError(None, table.model, f"the model has none of {[r.value for r in candidates]}")


def plan_state_layout(tables: list[ControlTable], mode: str = "auto") -> StateLayout:
    """The layout for a bus of these models (``mode``: auto, indirect or block).

    Raises:
        ConfigError: The models disagree on an address, or ``indirect`` was asked of a
            model without indirect addressing.
    """
    first = tables[0]
    regs = [(name, _field_register(first, c)) for name, c in STATE_FIELDS]
    for t in tables[1:]:
        for (name, r), (_, c) in zip(regs, STATE_FIELDS):
            other = _field_register(t, c)
            if t.spec(other).address != first.spec(r).address:
                raise ConfigError(None, t.model, f"{name} is not where {first.model} has it")
    can_indirect = all(t.indirect_banks for t in tables) and len(
        {t.indirect_banks[0] for t in tables}
    ) == 1
    if mode == "indirect" and not can_indirect:
        raise ConfigError(None, "state_read", "a model on this bus has no indirect addressing")
    if mode in ("auto", "indirect") and can_indirect:
        adr0, data0, _count = first.indirect_banks[0]
        slots, pairs, offset = {}, [], 0
        for name, r in regs:
            spec = first.spec(r)
            slots[name] = FieldSlot(offset, spec.size, spec.signed)
            for b in range(spec.size):
                pairs.append((adr0 + 2 * (offset + b), spec.address + b))
            offset += spec.size
        return StateLayout("indirect", data0, offset, slots, tuple(pairs))
    specs = [first.spec(r) for _, r in regs]
    start = min(s.address for s in specs)
    end = max(s.address + s.size for s in specs)
    slots = {name: FieldSlot(s.address - start, s.size, s.signed)
             for (name, _), s in zip(regs, specs)}
    return StateLayout("block", start, end - start, slots)
