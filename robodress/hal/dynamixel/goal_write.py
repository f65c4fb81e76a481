"""A Sync Write of one value per servo from an array, patched into the SDK's packet.

The first write goes through dynamixel-sdk 4.1's ``GroupSyncWrite`` (which builds
the packet, stuffed by :class:`~robodress.hal.dynamixel.sdk_layer.StuffingPacketHandler`
when needed); later writes patch the values and the CRC into that packet and send
it as is. A packet that would need byte stuffing goes through the SDK again.
"""

from __future__ import annotations

import numpy as np
from dynamixel_sdk import COMM_SUCCESS, GroupSyncWrite

from robodress.hal.dynamixel.crc import crc16, crc16_fixed
from robodress.hal.dynamixel.sdk_layer import DxlPort, StuffingPacketHandler


class GoalSyncWrite(GroupSyncWrite):
    """A Sync Write of one ``size``-byte value per servo of ``ids``, from an array.

    The first write goes through the SDK (which builds the packet); later writes
    patch the values and the CRC into that packet and send it. A packet that would
    need byte stuffing goes through the SDK again.
    """

    def __init__(self, port: DxlPort, ph: StuffingPacketHandler, address: int, size: int,
                 ids: list[int]) -> None:
        super().__init__(port, ph, address, size)
        self.ids = list(ids)
        # One packed record per servo, as on the wire: id, then the value (little-endian).
        self._params = np.zeros(len(ids), dtype=np.dtype([("id", "u1"), ("value", f"<u{size}")]))
        self._params["id"] = ids
        self._mask = (1 << (8 * size)) - 1
        self._template: bytearray | None = None
        self._tail = b""
        self._crc_head = 0  # CRC of the header followed by zeros in place of the parameters

    def write(self, values: np.ndarray) -> int:
        """Send ``values`` (shape (n,), in ``ids`` order); returns the SDK result."""
        raw = np.asarray(values, dtype=np.int64) & self._mask  # two's complement
        self._params["value"] = raw
        body = self._params.tobytes()
        pkt = self._template
        if pkt is None or (self._tail + body).find(b"\xff\xff\xfd") >= 0:
            return self._write_through_sdk(raw)
        pkt[12:-2] = body
        crc = self._crc_head ^ crc16_fixed(body)  # linear: CRC(head + body) splits in two
        pkt[-2], pkt[-1] = crc & 0xFF, crc >> 8
        self.port.send(pkt, flush=False)  # no reply to wait for
        return COMM_SUCCESS

    def _write_through_sdk(self, raw: np.ndarray) -> int:
        size = self.data_length
        for dxl_id, v in zip(self.ids, raw.tolist()):
            data = [(v >> (8 * b)) & 0xFF for b in range(size)]
            if dxl_id in self.data_dict:
                self.changeParam(dxl_id, data)
            else:
                self.addParam(dxl_id, data)
        result = self.txPacket()
        sent = self.ph.last_packet
        if result == COMM_SUCCESS and len(sent) == 14 + len(self.ids) * (1 + size):
            self._template = bytearray(sent)  # unstuffed: reusable
            self._tail = sent[10:12]  # the bytes before the values, for the stuffing check
            self._crc_head = crc16(bytes(len(sent) - 14), crc16(sent[:12]))
        return result
