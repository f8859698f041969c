"""The sequencer's own CANopen identity: the SDO server of an NMT master device (issue 21).

The sequencer produces a heartbeat at 0x700 + 0x20 (the drives consume it: their 0x1016 sub
1), so canopen's `network.scanner.search()` lists node 0x20; a scan-then-read master then
reads each listed node's device type (0x1000) and identity (0x1018). With no SDO server there
that read timed out while a sequencer ran. A heartbeat is how CiA 301 tells a node's life,
and 0x1016 names its producer by node-id (1-127), so the heartbeat stays where a consumer
looks for it and the sequencer answers as the CANopen node it is: an NMT master device (CiA
302) with the objects CiA 301 makes mandatory (0x1000, 0x1001, 0x1018) and those a master
reads of one (0x1005 SYNC, 0x1017 heartbeat, 0x1F80 NMT start-up).

Expedited transfers only: every object here fits in four bytes, so CiA 301 lets the server
answer each upload expedited; what needs more (a segment outside a transfer, a block
transfer, a command specifier CiA 301 does not define) is aborted with its CiA 301 code, never
left unanswered. Nothing here touches the sequencer's per-tick path: a request is answered
from the receive loop that takes it.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import NamedTuple

import can

from lvvactl.protocol import objects
from lvvactl.protocol.enums import BASE_ID, SDO_RX_BASE, SDO_TX_BASE, FrameKind

NO_OBJECT, NO_SUB, READ_ONLY = 0x06020000, 0x06090011, 0x06010002
UNSUPPORTED, BAD_COMMAND, BAD_LENGTH = 0x06010000, 0x05040001, 0x06070010
TOO_HIGH, TOO_LOW = 0x06090031, 0x06090032
# CiA 301: bits 0-15 the device profile, 0 where the device follows none (an NMT master
# implements CiA 302, a framework, not a device profile)
DEVICE_TYPE = 0x00000000
VENDOR_ID = 0x00000000  # lvvactl has no CiA vendor-ID: 0, none assigned
PRODUCT_CODE = 0x00000020  # the sequencer (lvvactl's node 0x20), assumed
SYNC_PRODUCER = 1 << 30  # 0x1005 bit 30: the device generates SYNC
NMT_MASTER = 1 << 0  # 0x1F80 bit 0: the device is the NMT master (CiA 302-2); others 0


class Entry(NamedTuple):
    value: Callable[[], int]
    size: int  # bytes
    write: Callable[[int], int] | None = None  # takes the value, returns 0 or an abort code


class MasterIdentity:
    """The SDO server of node `node_id` (the sequencer), answering through `send`."""

    def __init__(self, node_id: int, send: Callable[[can.Message], None],
                 heartbeat_s: Callable[[], float], set_heartbeat_s: Callable[[float], None],
                 makes_sync: bool) -> None:
        self.node_id = node_id
        self.send = send
        self._heartbeat_s, self._set_heartbeat_s = heartbeat_s, set_heartbeat_s
        sync = BASE_ID[FrameKind.SYNC] | (SYNC_PRODUCER if makes_sync else 0)
        self.table: dict[tuple[int, int], Entry] = {
            (0x1000, 0): Entry(lambda: DEVICE_TYPE, 4),
            (0x1001, 0): Entry(lambda: 0, 1),  # error register: the sequencer has no errors
            (0x1005, 0): Entry(lambda: sync, 4),
            (0x1017, 0): Entry(lambda: round(self._heartbeat_s() * 1000), 2,
                               self._write_heartbeat),
            (0x1018, 0): Entry(lambda: 4, 1),
            (0x1018, 1): Entry(lambda: VENDOR_ID, 4),
            (0x1018, 2): Entry(lambda: PRODUCT_CODE, 4),
            (0x1018, 3): Entry(lambda: objects.REVISION, 4),
            (0x1018, 4): Entry(lambda: node_id, 4),  # serial: the node-id, as the drives'
            (0x1F80, 0): Entry(lambda: NMT_MASTER, 4),
        }
        self.indices = {i for i, _ in self.table}
        self.rx_id, self.tx_id = SDO_RX_BASE + node_id, SDO_TX_BASE + node_id
        self.answered = 0
        self.aborted = 0

    def _write_heartbeat(self, ms: int) -> int:
        # the drives' limits on their own 0x1017 (objects.py): under 10 ms crowds the bus, over
        # 500 ms one lost heartbeat would outlast half the drives' 1 s consumer time
        if ms > objects.HEARTBEAT_MAX_MS:
            return TOO_HIGH
        if ms < objects.HEARTBEAT_MIN_MS:
            return TOO_LOW  # 0 (none) too: the drives would lose the sequencer and fault
        self._set_heartbeat_s(ms / 1000)
        return 0

    def take(self, msg: can.Message) -> int:
        """One SDO request (8 bytes: the gate checked the length); answered at once."""
        data = bytes(msg.data)
        ccs = data[0] >> 5
        index, sub = struct.unpack_from("<HB", data, 1)
        if ccs == 4:  # the client aborts: there is never a transfer of ours open
            return 0
        if ccs not in (1, 2):  # segments outside a transfer, block transfers, ccs 7
            self._abort(index if ccs in (5, 6) else 0, sub if ccs in (5, 6) else 0,
                        BAD_COMMAND)
            return 0
        if index not in self.indices:
            self._abort(index, sub, NO_OBJECT)
            return 0
        entry = self.table.get((index, sub))
        if entry is None:
            self._abort(index, sub, NO_SUB)
            return 0
        if ccs == 2:  # initiate upload: expedited, size indicated
            cmd = 0x43 | (4 - entry.size) << 2
            self._answer(struct.pack("<BHB", cmd, index, sub) +
                         entry.value().to_bytes(4, "little"))
            return 0
        if entry.write is None:
            self._abort(index, sub, READ_ONLY)
            return 0
        if not data[0] & 0x02:  # a segmented download: every object here is expedited
            self._abort(index, sub, UNSUPPORTED)
            return 0
        size = 4 - (data[0] >> 2 & 0x03) if data[0] & 0x01 else entry.size
        if size != entry.size:
            self._abort(index, sub, BAD_LENGTH)
            return 0
        code = entry.write(int.from_bytes(data[4:4 + size], "little"))
        if code:
            self._abort(index, sub, code)
            return 0
        self._answer(struct.pack("<BHB", 0x60, index, sub) + bytes(4))
        return 0

    def _answer(self, data: bytes) -> None:
        self.answered += 1
        self.send(can.Message(arbitration_id=self.tx_id, data=data, is_extended_id=False))

    def _abort(self, index: int, sub: int, code: int) -> None:
        self.aborted += 1
        self._answer(struct.pack("<BHBL", 0x80, index, sub, code))
        self.answered -= 1

    def report(self) -> dict:
        return {"node_id": self.node_id, "sdo_answered": self.answered,
                "sdo_aborted": self.aborted}
