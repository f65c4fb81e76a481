"""Per-cycle cost of the Dynamixel backend vs. a bare dynamixel-sdk loop, same bus, same run.

The reference rig's 13 servos run on the emulated Protocol 2.0 bus in a separate
process (a pty). One control cycle is:

- ours: ``DynamixelBackend.wait_for_tick()`` (its sleep switched off: the state read,
  a Fast Sync Read of the 17-byte indirect state block, plus decoding and the safety
  layer) and ``send_positions(q)`` (the command filter, tick conversion and one Sync
  Write of Goal Position);
- bare: the same two transactions with the unmodified SDK (``GroupSyncRead.fastSyncRead``
  of the same 17 bytes at Indirect Data 1 and ``getData`` of every field,
  ``GroupSyncWrite`` of 13 goals), nothing else.

Blocks of cycles alternate between the two; reported are medians per cycle of wall
time and of this process's CPU time (the SDK busy-polls the port, so its CPU time
is about its wall time when it has a core to itself; ours waits in ``select``).

Two buses: first the emulator paces its replies like a 1 Mbps half-duplex wire
(the reference rig's baud; the main figures), then it answers at once, which
leaves only the software on both sides (``instant_*``). The wire-time limit of the
packet set (instruction and status packets at 10 bits per byte, plus the 2 us
Return Delay per servo) is printed for 1-4 Mbps.

Usage: python benchmarks/bus_bench.py [--quick] [--json] [--cycles N]
"""

from __future__ import annotations

import argparse
import json
import logging
import time

import numpy as np
from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, GroupSyncWrite, PacketHandler, PortHandler

from robodress.hal.dynamixel.emulator import EmulatorOptions
from robodress.hal.dynamixel.emulator.rig import emulated_backend
from robodress.hal.dynamixel.units import pack
from robodress.model import load_rig

RETURN_DELAY_S = 2e-6
BAUDS = (1_000_000, 2_000_000, 3_000_000, 4_000_000)


def wire_time_s(n_servos: int, block: int, baud: int) -> float:
    """Wire time [s] of one Fast Sync Read of ``block`` bytes and one 4-byte Sync Write."""
    read_ins = 14 + n_servos  # header(4) id len(2) inst addr(2) size(2) ids crc(2)
    read_reply = 8 + (block + 4) * n_servos  # one packet: err id data crc per servo
    write_ins = 14 + n_servos * (1 + 4)
    return (read_ins + read_reply + write_ins) * 10.0 / baud + n_servos * RETURN_DELAY_S


def run_ours(be, n: int) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    q = be.read_state().q
    wall, cpu = np.empty(n), np.empty(n)
    for k in range(n):
        t0, c0 = time.perf_counter(), time.process_time()
        be.wait_for_tick()
        be.send_positions(q)
        wall[k], cpu[k] = time.perf_counter() - t0, time.process_time() - c0
    return wall, cpu


class BareLoop:
    """The same transactions with nothing but the SDK."""

    def __init__(self, port_name: str, ids: list[int], layout) -> None:  # noqa: ANN001
        address, size = layout.address, layout.size
        self.fields = [(address + s.offset, s.size) for s in layout.slots.values()]
        self.position = address + layout.slots["position"].offset
        self.port = PortHandler(port_name)
        self.port.openPort()
        self.port.setBaudRate(1_000_000)
        self.ph = PacketHandler(2.0)
        self.ids, self.address, self.size = ids, address, size
        self.read = GroupSyncRead(self.port, self.ph, address, size)
        self.write = GroupSyncWrite(self.port, self.ph, 116, 4)
        for i in ids:
            self.read.addParam(i)
        self.goals: dict[int, int] = {}

    def start(self) -> None:
        for i in self.ids:
            self.ph.write1ByteTxRx(self.port, i, 98, 0)  # no watchdog between blocks
        assert self.read.fastSyncRead() == COMM_SUCCESS
        for i in self.ids:
            self.goals[i] = self.read.getData(i, self.position, 4)
            self.write.addParam(i, pack(self.goals[i], 4))

    def run(self, n: int) -> tuple[np.ndarray, np.ndarray, int]:
        wall, cpu = np.empty(n), np.empty(n)
        failures = 0
        for k in range(n):
            t0, c0 = time.perf_counter(), time.process_time()
            if self.read.fastSyncRead() != COMM_SUCCESS:
                failures += 1
            for i in self.ids:
                for address, size in self.fields:
                    self.read.getData(i, address, size)
                self.write.changeParam(i, pack(self.goals[i], 4))
            self.write.txPacket()
            wall[k], cpu[k] = time.perf_counter() - t0, time.process_time() - c0
        return wall, cpu, failures

    def close(self) -> None:
        self.port.closePort()


def measure(rig, realtime: bool, per_block: int, blocks: int) -> dict:  # noqa: ANN001
    """Alternate blocks of our cycle and the bare loop on one emulated bus."""
    be, emu = emulated_backend(rig, mode="process", options=EmulatorOptions(
        log_goals=False, realtime=realtime), slack_ms=4.0, sleep=lambda s: None)
    ours_w, ours_c, bare_w, bare_c = [], [], [], []
    bare_fail = 0
    bare = None
    try:
        for _ in range(blocks):
            with be:
                w, c = run_ours(be, per_block)
                ours_w.append(w)
                ours_c.append(c)
                layout, ids = be.layout, be.ids
            if bare is None:
                bare = BareLoop(emu.port, ids, layout)
            bare.start()
            w, c, f = bare.run(per_block)
            bare_w.append(w)
            bare_c.append(c)
            bare_fail += f
        bare.close()
    finally:
        emu.stop()
    return {
        "ours_w": np.concatenate(ours_w), "ours_c": np.concatenate(ours_c),
        "bare_w": np.concatenate(bare_w), "bare_c": np.concatenate(bare_c),
        "bare_fail": bare_fail, "layout": layout, "ids": ids,
    }


def report(name: str, r: dict) -> tuple[float, float]:
    ours, bare = float(np.median(r["ours_w"]) * 1e6), float(np.median(r["bare_w"]) * 1e6)
    print(f"{name}: {len(r['ours_w'])} cycles each")
    print(f"  {'':20s}{'wall median':>12s}{'wall p95':>10s}{'cpu median':>12s}")
    print(f"  {'ours (read+write)':20s}{ours:10.0f}us{np.percentile(r['ours_w'], 95) * 1e6:8.0f}us"
          f"{np.median(r['ours_c']) * 1e6:10.0f}us")
    print(f"  {'bare dynamixel-sdk':20s}{bare:10.0f}us{np.percentile(r['bare_w'], 95) * 1e6:8.0f}us"
          f"{np.median(r['bare_c']) * 1e6:10.0f}us   (failed reads: {r['bare_fail']})")
    print(f"  wall-time ratio ours / bare: {ours / bare:.2f}")
    return ours, bare


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer cycles (< 60 s)")
    ap.add_argument("--json", action="store_true", help="print one JSON object last")
    ap.add_argument("--cycles", type=int, default=None, help="cycles per method and bus")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    n_total = args.cycles or (1500 if args.quick else 6000)
    blocks = 10
    per_block = max(1, n_total // blocks)

    rig = load_rig()
    wired = measure(rig, True, per_block, blocks)
    instant = measure(rig, False, per_block, blocks)
    layout, ids = wired["layout"], wired["ids"]
    wire = {b: wire_time_s(len(ids), layout.size, b) * 1e6 for b in BAUDS}
    print(f"reference rig, {len(ids)} servos, {layout.size}-byte state block ({layout.mode}), "
          "Fast Sync Read + Sync Write per cycle, emulator in its own process")
    cycle_us, bare_us = report("bus paced like a 1 Mbps wire", wired)
    inst_us, inst_bare_us = report("emulator answering at once (software overhead only)", instant)
    print("wire-time limit of the same packets: "
          + ", ".join(f"{b // 1_000_000} Mbps {wire[b]:.0f} us" for b in BAUDS))
    if args.json:
        print(json.dumps({
            "cycle_us": round(cycle_us, 1),
            "bare_sdk_cycle_us": round(bare_us, 1),
            "ratio": round(cycle_us / bare_us, 3),
            "cpu_us": round(float(np.median(wired["ours_c"]) * 1e6), 1),
            "bare_sdk_cpu_us": round(float(np.median(wired["bare_c"]) * 1e6), 1),
            "instant_cycle_us": round(inst_us, 1),
            "instant_bare_sdk_cycle_us": round(inst_bare_us, 1),
            "instant_ratio": round(inst_us / inst_bare_us, 3),
            "instant_cpu_us": round(float(np.median(instant["ours_c"]) * 1e6), 1),
            "wire_us_1mbps": round(wire[1_000_000], 1),
            "wire_us_2mbps": round(wire[2_000_000], 1),
            "wire_us_3mbps": round(wire[3_000_000], 1),
            "wire_us_4mbps": round(wire[4_000_000], 1),
            "cycles": int(len(wired["ours_w"])),
        }))


if __name__ == "__main__":
    main()
