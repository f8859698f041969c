"""The controller as a CANopen device: canopen's LocalNode per valve, on the node's own bus.

canopen (the `canopen` package, 2.4.1) gives the SDO server, the NMT slave, the EMCY
producer and the object dictionary from the EDS. What it does not do, this module does
(research notes: /work/notes/canopen.md, pitfalls a-d):
- no Notifier reads the bus: the node's one receive loop (protocol/receive.py) sees and counts
  every frame and hands the CANopen ones (NMT 0x000, SDO 0x600+N, the controlword RPDO1
  0x200+N) to `Network.notify`; the hot path (feedback -> command) never goes through it;
- nothing reaches canopen that it cannot take (its SdoServer.on_request unpacks a first byte
  that a 0-byte request does not have, and its abort packs an index that is None before the
  first transfer: both raised out of the node): the node's gate takes an SDO request only
  with 8 bytes (CiA 301), this module answers a segment request with no transfer open and a
  command specifier CiA 301 does not define with their abort codes itself, and a write of the
  wrong length with 0x06070010; what canopen still raises is counted and logged, not fatal;
- every frame canopen sends goes out through the node's `send`, so the node's own-id check
  (OwnFrames) knows them; its periodic tasks (the heartbeat, 0x1017) are served from the
  node's loop by the wall clock, never by a python-can thread;
- NMT: boot-up, then PRE-OPERATIONAL after a gap (a heartbeat right behind the boot-up is
  missed by canopen's NmtMaster, issue #560), also after a Reset Node / Reset Communication
  from the bus (canopen leaves the state at 0 there); NMT frames of the wrong length or with
  an unknown command are counted and dropped; SDO is refused in STOPPED, PDOs and EMCY go out
  only in OPERATIONAL and are taken only there (canopen gates nothing): the LEG trigger
  (RPDO2), the stamped control (RPDO3) and the controlword (RPDO1) are counted and dropped
  outside it, and leaving OPERATIONAL (an NMT stop, pre-operational, a reset) closes the valve
  along the fault's slow profile and holds it seated; NMT start is the way back (the LEG
  resumes with the next trigger);
- limits: the SDO server does not check LowLimit/HighLimit; a write callback does, with the
  CiA 301 abort codes 0x06090031 (too high) / 0x06090032 (too low);
- the CiA 402 machine (controller/cia402.py), the profile-position handshake, the statusword
  TPDO1 (on change and every 20 ms, 0x1800 sub 5), EMCY for every fault, the consumer
  heartbeat (0x1016) with its named fault.
"""

from __future__ import annotations

import logging
import math
import struct
import time
from pathlib import Path
from typing import TYPE_CHECKING

import can
import canopen
from canopen.sdo import SdoAbortedError

from lvvactl.controller import cascade, cia402, faults, od_check, stability
from lvvactl.controller.cia402 import State
from lvvactl.controller.co_network import NodeNetwork
from lvvactl.controller.node import CSP_ACTION
from lvvactl.protocol import frames, nmt, objects
from lvvactl.protocol.enums import EMCY_BASE, NMT_ID, SDO_RX_BASE, SDO_TX_BASE, NmtState
from lvvactl.protocol.receive import Gate

if TYPE_CHECKING:
    from lvvactl.controller.node import ControllerNode, ValveController
    from lvvactl.protocol.counters import FrameCounters

FK = frames.FrameKind
BOOT_GAP_S = 0.005  # boot-up -> PRE-OPERATIONAL (pitfall b: 2 ms sufficed, 40 of 40)
TOO_HIGH, TOO_LOW, READ_ONLY, DEVICE_STATE = 0x06090031, 0x06090032, 0x06010002, 0x08000022
PARAM_INVALID = 0x06090030  # CiA 301: value range of parameter exceeded (the loop, jointly)
BAD_LENGTH = 0x06070010  # data type does not match, length of service parameter does not
BAD_COMMAND = 0x05040001  # client/server command specifier not valid or unknown
BAD_BLOCK_SIZE = 0x05040002  # invalid block size (block mode only)
NO_SUB = 0x06090011  # sub-index does not exist
MAX_BELOW_MIN = 0x06090036  # maximum value is less than minimum value
INCOMPATIBLE = 0x06040043  # general parameter incompatibility reason
SDO_TIMED_OUT = 0x05040000  # SDO protocol timed out
NO_OBJECT = 0x06020000  # object does not exist in the object dictionary
NOT_MAPPABLE = 0x06040041  # object cannot be mapped to the PDO
PDO_TOO_LONG = 0x06040042  # the number and length of the objects exceed the PDO length
SYNC_ID = 0x080  # CiA 301: SYNC, 0 bytes or 1 (the counter)
TPDO_COMMS = tuple(i for i in objects.REMAPPABLE if i >= 0x1800)  # the TPDOs the device sends
RPDO1 = 0x1400
# a segmented transfer left open this long is aborted (CiA 301 leaves the time to the device;
# canopen's client waits 0.3 s for each answer, so 1 s is three of its retries), assumed
SDO_TIMEOUT_S = 1.0
EMCY_STATES = (NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL)  # CiA 301: EMCY in both
SDO_LENGTH = 8  # CiA 301: every SDO frame carries 8 bytes
SEGMENT_CCS = (0, 3)  # download segment, upload segment: only inside a transfer
DOWNLOAD_CCS, UPLOAD_CCS, ABORT_CCS, BLOCK_UPLOAD_CCS, BLOCK_DOWNLOAD_CCS = 1, 2, 4, 5, 6
INITIATE_CCS = (DOWNLOAD_CCS, UPLOAD_CCS, BLOCK_UPLOAD_CCS, BLOCK_DOWNLOAD_CCS)
BAD_CCS = 7  # CiA 301 defines client command specifiers 0..6
LOGGED_ERRORS = 10  # the first library errors are logged, all counted
NMT_COMMANDS = {0x01: "start", 0x02: "stop", 0x80: "pre-operational", 0x81: "reset node",
                0x82: "reset communication"}
EMCY_CODE = {  # CiA 301 / CiA 402 (IEC 61800-7-201) codes for the firmware's faults
    faults.FOLLOWING_ERROR: 0x8611,  # following error
    faults.POSITION_LIMIT: 0x8612,  # reference limit
    faults.FEEDBACK_LOST: 0x7305,  # incremental sensor 1 (the encoder's feedback)
    faults.DRIVE_FAULT: 0x5400,  # power section (the drive disabled itself)
    faults.HEARTBEAT_LOST: 0x8130,  # life guard / heartbeat error
}
ERROR_REGISTER = {0x86: 0x20, 0x73: 0x20, 0x54: 0x01, 0x81: 0x10}  # code's high byte -> 0x1001
LATCHED_BITS = {faults.FOLLOWING_ERROR: 9, faults.POSITION_LIMIT: 16, faults.FEEDBACK_LOST: 17,
                faults.DRIVE_FAULT: 18, faults.HEARTBEAT_LOST: 19}  # 0x2183, objects.py
_NMT_OF = {"INITIALISING": NmtState.BOOT_UP, "PRE-OPERATIONAL": NmtState.PRE_OPERATIONAL,
           "OPERATIONAL": NmtState.OPERATIONAL, "STOPPED": NmtState.STOPPED}
log = logging.getLogger(__name__)


# real time, mode 8: the most periods a set-point waits for its slot (a master up to three
# periods late, then all at once, still has each run in its own period; a master on time
# meets no delay: the buffer fills only in a burst, and a late set-point empties it)
CSP_BUFFER_PERIODS = 3
# a CSP descent's last approach to the seat: its speed at most v_land + height / (this many
# control periods), a first-order approach the loop can follow (assumed; measured on
# exhaust-1khz and leg-10hz by tests/hil/test_valve_safety_attacks.py's descents)
SEAT_APPROACH_PERIODS = 4

class Device:
    """One valve's controller as a CiA 402 device (node-id 0x10 + valve)."""

    def __init__(self, side: CanopenSide, v: ValveController, od: canopen.ObjectDictionary,
                 enabled: bool) -> None:
        self.side = side
        self.v = v
        self.node_id = frames.controller_node_id(v.node)
        self.local = canopen.LocalNode(self.node_id, od)
        self.machine = cia402.Machine(enabled)
        self.i_peak_max = v.consts.i_peak  # the valve setup's clamp: 0x2110 may not exceed it
        self.target = 0  # 0x607A latched by the last new set-point (counts)
        self.setpoint_ack = False
        self.moving_pp = False
        self.halted = False  # profile position: controlword bit 8 stopped the move
        self.settled_from: int | None = None  # tick since which it is inside 0x6067
        self.follow_out_from: int | None = None  # tick since which it is outside 0x6065
        self.sw_sent: int | None = None
        self.tpdos_due = False  # the statusword changed this tick: its TPDOs wait
        self.tpdo_due = dict.fromkeys(TPDO_COMMS, 0.0)  # each event-driven TPDO's timer
        self.tpdo_last: dict[int, bytes] = {}  # acyclic synchronous TPDOs: the last sent
        self.rpdo_sync: bytes | None = None  # a synchronous RPDO's data, actuated at SYNC
        self.syncs = 0  # SYNCs taken in OPERATIONAL (the cyclic TPDOs count them)
        # cyclic synchronous position: the last set-point taken (m) and its segment's speed
        # (m/s); lockstep: the tick the next SYNC's set-point is due at (the loop waits there)
        self.csp_last: tuple[float, float] | None = None
        self.csp_until: int | None = None
        # real time: the tick the last set-point's segment started at (the drive's own
        # rhythm, one set-point a period: a burst's second takes the next period's slot)
        self.csp_slot: int | None = None
        self.csp_target = 0.0  # the master's last set-point (m), clipped to 0x607D only
        self.csp_jumps = 0  # set-points refused as a following error (a jump too large)
        self.csp_braked = 0  # set-points slowed on a descent too fast to land from
        # computed here, not at the first descent: 401 profile samples took a real-time
        # controller 2-3 ms there, and the drive's watchdog took the valve (EMCY 0x5400)
        self._proven_decel: tuple[cascade.CtrlConsts, float] | None = None
        self.proven_decel()
        # lockstep, mode 8: SYNCs that came before the period of the last one had run, each
        # with its synchronous RPDO's data (or None) and 0x607A as they were then; taken one a
        # period, each when its period starts (CanopenSide.after_step)
        self.syncs_waiting: list[tuple[bytes | None, int]] = []
        self.syncs_deferred = 0
        self.boot_at: float | None = None  # a boot-up was sent: PRE-OPERATIONAL at this time
        self.consumer_lost: set[int] = set()
        self.emcys = 0
        self.cache: dict[tuple[int, int], int] = {}
        self.refused_gains = 0  # gain and limit writes the valve's model refused (_judged)
        self.sdo_open_at: float | None = None  # a segmented transfer open since (perf_counter)
        server = self.local.sdo
        library_abort = server.abort

        def abort(code: int = 0x08000000) -> None:
            # an aborted transfer is over: canopen kept its buffer, and a segment request
            # after it continued the aborted transfer
            server._buffer = None
            library_abort(code)

        server.abort = abort

    # --- object dictionary ---
    def initial_values(self) -> None:
        """The values the firmware starts with, from the gains record (not the EDS's 0s)."""
        c, put = self.v.consts, self.put
        put(0x1018, 4, self.node_id)
        put(0x2110, 0, round(c.i_peak * 100))
        put(0x2111, 0, round(c.i_cont * 100))
        put(0x2112, 0, round(1000 * c.i2t_budget / max(c.i_peak**2 - c.i_cont**2, 1e-12)))
        put(0x2120, 0, round(c.follow_limit / c.enc_res))
        put(0x607D, 2, self.stroke_max)
        for (index, sub), (const, _) in objects.GAIN_OBJECTS.items():
            put(index, sub, round(getattr(c, const) / objects.SCALE[(index, sub)]))
        self.saved = {i: dict(subs) for i, subs in self.local.data_store.items()}

    def put(self, index: int, sub: int, value: int) -> None:
        """Store a value without firing the write callbacks (they are for the master's)."""
        self.local.data_store.setdefault(index, {})[sub] = self._var(index, sub).encode_raw(value)
        self.cache[(index, sub)] = value

    def _var(self, index: int, sub: int) -> canopen.objectdictionary.ODVariable:
        var = self.local.object_dictionary[index]
        return var if isinstance(var, canopen.objectdictionary.ODVariable) else var[sub]

    def get(self, index: int, sub: int = 0) -> int:
        """A stored value (not a live one: those come from `on_read`), cached: the statusword
        reads some every tick."""
        key = (index, sub)
        if key not in self.cache:
            raw = self.local.data_store.get(index, {}).get(sub)
            var = self._var(index, sub)
            self.cache[key] = var.default if raw is None else var.decode_raw(raw)
        return self.cache[key]

    def on_read(self, index: int, subindex: int, od: canopen.objectdictionary.ODVariable
                ) -> int | None:
        v = self.v
        if index == 0x6041:
            return self.statusword()
        if index == 0x6064:
            return v.last_counts
        if index == 0x60F4:
            return round(v.state[0][cascade.FOLLOW] / v.consts.enc_res)
        if index == 0x2183:
            return sum(1 << b for f, b in LATCHED_BITS.items() if v.flags & f)
        if index in objects.FRAME_RECORDS and subindex:
            # a PDO's mapped objects are its data (CiA 301): the feedback stepped on (RPDO4),
            # the command sent (TPDO3), the status as TPDO2 would send it now, the last LEG
            # trigger or stamped control taken (RPDO2/3). Before, an SDO read of each gave 0
            data = self._record_data(index)
            return objects.record_field(index, subindex, data) if data else None
        return None

    def _record_data(self, index: int) -> bytes:
        v = self.v
        if index == 0x2410:
            return v.feedback_data
        if index == 0x2411:
            return bytes(v.command_data)
        if index == 0x2402:
            return bytes(self.side.node.status(v, max(v.tick, 0)).data) if v.tick >= 0 else b""
        return v.pdo_data.get(index, b"")

    def on_write(self, index: int, subindex: int, od: canopen.objectdictionary.ODVariable,
                 data: bytes) -> None:
        """A master's SDO (or RPDO) write: check, then act; raising SdoAbortedError sends
        that abort code and leaves the value unchanged."""
        if self.side.nmt_state(self) is NmtState.STOPPED:
            raise SdoAbortedError(DEVICE_STATE)
        if not od.writable:
            raise SdoAbortedError(READ_ONLY)
        if od.fixed_size and len(data) != len(od) // 8:
            raise SdoAbortedError(BAD_LENGTH)  # canopen would raise struct.error decoding it
        if od.data_type == canopen.objectdictionary.BOOLEAN and data[0] > 1:
            # CiA 301: a BOOLEAN is 0 or 1 (canopen decodes any byte as True: 2 was taken,
            # expedited, then by a segmented download once the initiate checked it; here
            # every download and RPDO write passes)
            raise SdoAbortedError(PARAM_INVALID)
        value = od.decode_raw(data)
        if od.min is not None and value < od.min:
            raise SdoAbortedError(TOO_LOW)
        if od.max is not None and value > od.max:
            raise SdoAbortedError(TOO_HIGH)
        if index == 0x1003 and subindex == 0:
            if value != 0:
                raise SdoAbortedError(PARAM_INVALID)  # CiA 301: only 0, which clears the field
            self._clear_errors()
            return
        c = self.v.consts
        self.cache.pop((index, subindex), None)  # stored after the callbacks: read it again
        if 0x1400 <= index < 0x1C00:
            try:
                self._pdo_parameter(index, subindex, int(value))
            finally:  # the checks read the old value: it is stored after this callback
                self.cache.pop((index, subindex), None)
            self.side.dirty = True
            return
        if index in self.v.pdo_data:  # an SDO write: the record holds it until the next PDO
            data = self.v.pdo_data.pop(index)
            for k in range(1, len(objects.FRAME_RECORDS[index][1]) + 1):
                self.put(index, k, objects.record_field(index, k, data))
        if 0x2000 <= index < 0x6000 and \
                self.local.data_store.get(index, {}).get(subindex) == bytes(data):
            return  # a configuration write of the value held: nothing changes (CME2-style)
        if index == 0x1016 and subindex >= 1:
            self._consumer_entry(subindex, int(value))
        if index == 0x6040:
            self.controlword(int(value))
        elif index == 0x6060:
            if int(value) not in objects.MODES:
                raise SdoAbortedError(PARAM_INVALID)  # not a mode 0x6502 lists (CiA 402)
            was_csp = self.mode == objects.MODE_CSP
            self.put(0x6061, 0, int(value))  # the mode applies at once: display = mode
            self.csp_stop()
            if was_csp and int(value) != objects.MODE_CSP:
                # leaving mode 8 on the way: no more set-points come, so the valve is held
                # where its reference is, as a halt holds it. Before (helper-38), the
                # set-points waiting for their slots and the late one's extrapolation ran on:
                # 1.4 mm past where the valve was when the mode changed at 0.6 m/s
                self.stop_here()
            if self.machine.enabled:
                self.csp_hold_here()
            self.side.dirty = True
        elif index == 0x60C2:
            other = self.get(0x60C2, 2 if subindex == 1 else 1)
            period = value * 10.0**other if subindex == 1 else other * 10.0**value
            ticks = period / c.dt
            if ticks < 1 - 1e-9 or abs(ticks - round(ticks)) > 1e-6:
                raise SdoAbortedError(PARAM_INVALID)  # not a whole number of control periods
        elif index == 0x607D and subindex == 2:
            if value > self.stroke_max:
                raise SdoAbortedError(TOO_HIGH)  # past the valve's own position limit
            if value < self.get(0x607D, 1):
                raise SdoAbortedError(MAX_BELOW_MIN)
        elif index == 0x607D and subindex == 1 and value > self.get(0x607D, 2):
            raise SdoAbortedError(MAX_BELOW_MIN)
        elif index == 0x607D and subindex == 1 and value > 0:
            # a minimum above the seat: the seat is the valve's closed state and its home,
            # and a limit it could never close to clipped every set-point above it, so the
            # first from the seat was a jump, a following error each time (helper-39: the
            # valve never opened in mode 8 again)
            raise SdoAbortedError(TOO_HIGH)
        elif index == 0x605A and int(value) not in objects.QUICK_STOP_OPTIONS:
            raise SdoAbortedError(PARAM_INVALID)  # a reaction the firmware does not have
        elif index == 0x2120:
            if value * c.enc_res >= c.pos_limit:
                raise SdoAbortedError(TOO_HIGH)  # a following error past the position limit
            self._judged(c._replace(follow_limit=value * c.enc_res), faults_allowed=True)
        elif index == 0x2110:
            if value / 100 > self.i_peak_max + 1e-9:
                raise SdoAbortedError(TOO_HIGH)  # the drive's and the frame's current range
            if value < self.get(0x2111):
                raise SdoAbortedError(TOO_LOW)  # peak below continuous (as 0x2111 above it)
            self._judged(self._i2t(c._replace(i_peak=value / 100)))
        elif index == 0x2111:
            if value > self.get(0x2110):
                raise SdoAbortedError(TOO_HIGH)  # continuous above peak
            self._judged(self._i2t(c._replace(i_cont=value / 100)))
        elif index == 0x2112:
            self._judged(self._i2t(c, value / 1000))
        elif (index, subindex) in objects.GAIN_OBJECTS:
            const, _ = objects.GAIN_OBJECTS[(index, subindex)]
            new = c._replace(**{const: value * objects.SCALE[(index, subindex)]})
            if self._seated() and self.v.motor_gain > 0.0 and \
                    stability.unstable_reason(new, self.v.motor_gain):
                # each value in its range, the loop they make with the others not stable
                # (issue 18: Pp 1e9 or Vi 3e9 by SDO slammed the valve on its stop and seat)
                raise SdoAbortedError(PARAM_INVALID)
            self._judged(new)

    # --- PDOs (CiA 301 7.2.2, 7.5.2.35-38) ---
    def pdo_valid(self, comm: int) -> bool:
        return not self.get(comm, 1) & objects.PDO_VALID_BIT

    def pdo_map(self, comm: int) -> list[tuple[int, int, int]]:
        """The PDO's mapped objects (index, sub, bits), in frame order."""
        m = objects.REMAPPABLE[comm]
        raws = (self.get(m, k) for k in range(1, self.get(m, 0) + 1))
        return [(r >> 16, r >> 8 & 0xFF, r & 0xFF) for r in raws]

    def pdo_bytes(self, comm: int) -> int:
        return -(-sum(bits for _, _, bits in self.pdo_map(comm)) // 8)

    def _mappable(self, comm: int, raw: int) -> int:
        """0, or the CiA 301 abort code for mapping entry `raw` in the PDO `comm`."""
        index, sub, bits = raw >> 16, raw >> 8 & 0xFF, raw & 0xFF
        od = self.local.object_dictionary
        if index not in od:
            return NO_OBJECT
        obj = od[index]
        var = obj if isinstance(obj, canopen.objectdictionary.ODVariable) else (
            obj.get(sub) if sub in obj.subindices else None)
        if var is None or (isinstance(obj, canopen.objectdictionary.ODVariable) and sub):
            return NO_SUB
        table = objects.RPDO_MAPPABLE if comm < 0x1800 else objects.TPDO_MAPPABLE
        # whole objects only: the firmware packs and unpacks an object's own width
        if (index, sub) not in table or not var.fixed_size or bits != len(var):
            return NOT_MAPPABLE
        return 0

    def _pdo_parameter(self, index: int, sub: int, value: int) -> None:
        """A write of a remappable PDO's communication or mapping parameter, checked as CiA
        301 has it: the mapping only with the PDO not valid (COB-ID bit 31) and its sub 0 at
        0 (0x06090030 else), and not in OPERATIONAL (0x08000022: the frames on the bus
        would change under the master's feet); each entry an object the firmware maps, whole
        (0x06020000, 0x06090011, 0x06040041); sub 0 set to n: the first n entries valid and
        within 8 bytes (0x06040042). The COB-ID keeps the id plan's CAN-ID."""
        if index - 0x200 in objects.REMAPPABLE:  # a mapping parameter
            comm = index - 0x200
            if self.side.nmt_state(self) is NmtState.OPERATIONAL:
                raise SdoAbortedError(DEVICE_STATE)
            if self.pdo_valid(comm):
                raise SdoAbortedError(PARAM_INVALID)  # disable it first (bit 31)
            if sub:
                if self.get(index, 0):
                    raise SdoAbortedError(PARAM_INVALID)  # sub 0 to 0 first
                if value and (code := self._mappable(comm, value)):
                    raise SdoAbortedError(code)
                return
            raws = [self.get(index, k) for k in range(1, value + 1)]
            for raw in raws:
                if code := (self._mappable(comm, raw) if raw else NOT_MAPPABLE):
                    raise SdoAbortedError(code)
            if sum(r & 0xFF for r in raws) > objects.PDO_BITS:
                raise SdoAbortedError(PDO_TOO_LONG)
            return
        if sub == 1:
            default = self._var(index, 1).default
            if value & 0x3FFFFFFF != default & 0x7FF:
                raise SdoAbortedError(PARAM_INVALID)  # another CAN-ID, or an extended one
            if index >= 0x1800 and not value & objects.PDO_RTR_BIT:
                raise SdoAbortedError(PARAM_INVALID)  # RTR allowed: the device serves none
        elif sub == 2 and 240 < value < 254:
            raise SdoAbortedError(PARAM_INVALID)  # reserved, or RTR (not served)
        elif sub == 3 and self.pdo_valid(index):
            raise SdoAbortedError(PARAM_INVALID)  # CiA 301: only with the PDO not valid

    def live(self, index: int, sub: int) -> int:
        value = self.on_read(index, sub, None)  # type: ignore[arg-type]
        return self.get(index, sub) if value is None else value

    def tpdo(self, comm: int) -> can.Message:
        """The TPDO `comm` as mapped now, its objects' values now."""
        data = b"".join(self._var(i, s).encode_raw(self.live(i, s))
                        for i, s, _ in self.pdo_map(comm))
        return can.Message(arbitration_id=self.get(comm, 1) & 0x7FF, data=data,
                           is_extended_id=False)

    def take_rpdo(self, data: bytes) -> None:
        """RPDO1's data, actuated: each mapped object written through the firmware's checks
        (refused as an SDO write would be: that object changes nothing), the controlword
        last (CiA 402: a new set-point's target and mode in the same PDO are taken first)."""
        pos, writes = 0, []
        for index, sub, bits in self.pdo_map(RPDO1):
            writes.append((index, sub, data[pos // 8:(pos + bits) // 8]))
            pos += bits
        writes.sort(key=lambda w: w[0] == 0x6040)
        for index, sub, chunk in writes:
            var = self._var(index, sub)
            try:
                self.on_write(index, sub, var, chunk)
                self.put(index, sub, var.decode_raw(chunk))
            except SdoAbortedError:
                pass

    def _judged(self, new: cascade.CtrlConsts, faults_allowed: bool = False) -> None:
        """A write of the loop's gains or limits: taken with the valve at rest on its seat
        only (else 0x08000022: the master writes again), and there judged on the valve's
        model (hil.gains_judge: one standard opening, 2-6 ms the drive stands in for a valve
        at rest) before it is taken (0x06090030 and the reason logged if it lands hard,
        overshoots or faults). Each value in its range, sets that are not: an acceleration
        feed-forward of 0 opened 7.21 mm against 6.24 and landed at 0.68 m/s; a time at peak
        of 1 ms with a continuous current of 0.1 A folded the braking current back and landed
        every opening at 0.75 m/s; a following-error window of 18 counts faulted each crack
        and landed at 0.081 m/s; 0.1 A peak written to an open valve dropped it at 0.07-0.10
        m/s (outside attacks, issue 18)."""
        if not self._seated():
            raise SdoAbortedError(DEVICE_STATE)
        why = self.v.judge(new, faults_allowed) if self.v.judge is not None else None
        if why:
            log.warning("valve %d: gains or limits refused: %s", self.v.node, why)
            self.refused_gains += 1
            raise SdoAbortedError(PARAM_INVALID)
        # new gains are proven at the judge's standard opening only: no shorter rise
        self.v.consts = new._replace(rise_min=max(new.rise_min, self.v.rise_judged))
        self.proven_decel()  # for the new constants, now (seated), not in the next descent

    def _consumer_entry(self, sub: int, value: int) -> None:
        """0x1016 sub `sub` = `value` (node-id in bits 16-23, time in ms below): a peer
        monitored twice, or one whose heartbeat this firmware does not consume, is refused
        (CiA 301: 0x06040043), rather than taken and never monitored."""
        peer, ms = value >> 16 & 0xFF, value & 0xFFFF
        if not peer or not ms:
            return  # an entry switched off
        watch = self.side.node.watch
        if watch is not None and peer not in watch.peers:
            raise SdoAbortedError(INCOMPATIBLE)
        count = self.get(0x1016, 0)
        for other in range(1, count + 1):
            if other != sub:
                entry = self.get(0x1016, other)
                if entry >> 16 & 0xFF == peer and entry & 0xFFFF:
                    raise SdoAbortedError(INCOMPATIBLE)

    def _seat_reach(self, x0: float, t_seg: float) -> float:
        """How far one CSP segment of `t_seg` from `x0` may head for the seat [m]: the
        longest whose speed the envelope min(sqrt(v_land² + 2·b·h), v_land + h/τ) allows at
        its end, h its height above the seat band, b the firmware's own close's peak
        deceleration (`proven_decel`), v_land the landing speed, τ SEAT_APPROACH_PERIODS
        control periods. Before (outside attack, helper-38): a master's constant descent onto
        the seat was followed to it, 0.1 m/s landed at 0.06, 0.3 at 0.25, 0.5 at 0.44 m/s,
        no EMCY. Unjudged gains (no brake): unbounded."""
        b, c = self.proven_decel(), self.v.consts
        if not math.isfinite(b):
            return math.inf
        vl, k = cascade.LANDING_SPEED_M_PER_S, b * t_seg * t_seg
        h = max(x0 - c.seat_band, 0.0)
        braked = -k + math.sqrt(k * k + t_seg * t_seg * (vl * vl + 2.0 * b * h))
        # and near the seat no faster than v_land + height / SEAT_APPROACH_PERIODS loop
        # periods: the last of the braking is spread over periods the loop can follow. At
        # the proven deceleration alone, on exhaust-1khz (the 1 kHz loop, a third of the
        # drive's rate, in the gas's -71 N/mm cracking region), a 0.1 m/s descent from a
        # hold at 0.5 mm was braked to the landing speed within one period and landed at
        # 0.14 m/s, 0.6 m/s from 2 mm at 0.38 (outside attack, helper-39)
        tau = SEAT_APPROACH_PERIODS * c.dt
        eased = (vl + h / tau) / (1.0 / t_seg + 1.0 / tau)
        return min(braked, eased)

    def proven_decel(self) -> float:
        """The deceleration [m/s²] the loop is proven to follow: the peak of the firmware's
        own standard move (the judged opening's lift, `move_speed_max` · `rise_judged`, over
        `rise_judged`, shaped as the trajectory generator shapes it), which the gains judge
        proved this valve opens and lands with (hil/gains_judge.py). A CSP descent onto the
        seat is braked at it, and a segment heading for the position limit faster than it
        can stop is a following error. Unjudged (no rise): none (inf)."""
        v, c = self.v, self.v.consts
        if v.rise_judged <= 0.0 or not math.isfinite(v.move_speed_max):
            return math.inf
        if self._proven_decel is None or self._proven_decel[0] is not c:
            peak = cascade.shaped_peak_decel(c, v.move_speed_max * v.rise_judged,
                                             v.rise_judged)
            self._proven_decel = (c, peak)
        return self._proven_decel[1]

    def _seated(self) -> bool:
        """At rest on its seat: seated, or faulted with the fault's close landed (a master
        fixing a fault's cause writes its limits before the reset)."""
        v = self.v
        return (v.mode == cascade.SEATED or v.fault_closed) and \
            v.last_counts * v.consts.enc_res <= v.consts.seat_band

    def _i2t(self, c: cascade.CtrlConsts, t_peak: float | None = None) -> cascade.CtrlConsts:
        """`c` with the I²t budget its peak and continuous currents give over the time at
        peak (0x2112, or `t_peak`)."""
        t = self.get(0x2112) / 1000 if t_peak is None else t_peak
        return c._replace(i2t_budget=max(c.i_peak**2 - c.i_cont**2, 0.0) * t)

    # --- CiA 402 ---
    @property
    def mode(self) -> int:
        return self.get(0x6061)

    @property
    def stroke_max(self) -> int:
        """The valve's position limit (its gains), counts: the most 0x607D sub 2 may be."""
        c = self.v.consts
        return round(c.pos_limit / c.enc_res)

    def controlword(self, cw: int) -> None:
        m, v = self.machine, self.v
        before = m.state
        new_setpoint = cw & cia402.CW_NEW_SETPOINT and not m.last_cw & cia402.CW_NEW_SETPOINT
        rising_reset = cw & cia402.CW_FAULT_RESET and not m.last_cw & cia402.CW_FAULT_RESET
        halt_on = cw & cia402.CW_HALT and not m.last_cw & cia402.CW_HALT
        halt_off = m.last_cw & cia402.CW_HALT and not cw & cia402.CW_HALT
        if rising_reset and before is State.FAULT:
            self.side.node.request_reset(v)  # the cascade's reset: the valve is seated by now
        m.quick_stop_option = self.get(0x605A)
        m.controlword(cw)
        if before is State.OPERATION_ENABLED and m.state is not before:
            self.side.close(v)  # out of operation enabled: the valve is closed and held
            self.csp_stop()
        if m.state is State.OPERATION_ENABLED and before is not m.state:
            self.csp_hold_here()
        if not cw & cia402.CW_NEW_SETPOINT:
            self.setpoint_ack = False
        pp = m.enabled and self.mode == objects.MODE_PROFILE_POSITION
        if new_setpoint and pp:
            self.start_move(self.get(0x607A), go=not cw & cia402.CW_HALT)
        elif halt_on and pp:
            self.halt()
        elif halt_off and pp and self.halted:
            self.halted = False
            self.plan_move(self.target)  # CiA 402: halt cleared, the move goes on
        self.side.dirty = True

    # --- cyclic synchronous position (CiA 402 mode 8) ---
    def csp_ticks(self) -> int:
        """The interpolation period 0x60C2 in control ticks (a whole number: checked when
        written)."""
        return max(1, round(self.get(0x60C2, 1) * 10.0**self.get(0x60C2, 2) / self.v.consts.dt))

    def csp_hold_here(self) -> None:
        """Entering mode 8 operation enabled: the target 0x607A is where the valve is (inside
        0x607D), so a SYNC before the master's first set-point holds it there. Before
        (outside attack, helper-38): the target the master had left before a disable (5.1 mm)
        was taken at the first SYNC after the re-enable, a jump from the seat: a following
        error, 10 of 10 runs."""
        if self.mode == objects.MODE_CSP:
            lo, hi = self.get(0x607D, 1), self.get(0x607D, 2)
            self.put(0x607A, 0, min(max(int(self.v.last_counts), lo), hi))

    def csp_stop(self) -> None:
        self.csp_last = None
        self.csp_until = None
        self.csp_slot = None

    def _csp_start(self, period: int) -> int:
        """The tick a real-time set-point's segment starts at: the next, unless the last
        started less than a period before it; then that one's next slot, one period after
        it, and at most `CSP_BUFFER_PERIODS` later than the next tick (the drive keeps its
        own rhythm through the SYNCs' jitter, as a drive locked to SYNC does; a master whose
        clock runs fast is not queued without bound). Before, each set-point started at the
        tick after its SYNC came: a master on a loaded machine (SYNC gaps 1.75, 0.25, 1 ms)
        had two segments run in one period and none in the next, and the valve overshot the
        lift by 45-107 counts (a CI run: 107 against the 100 allowed); with a buffer of one
        period, a master 3 ms late and then four at once still had three run in one period
        (122 counts past)."""
        start = self.v.tick + 1
        if self.csp_slot is not None:
            start = min(max(start, self.csp_slot + period),
                        self.v.tick + 1 + CSP_BUFFER_PERIODS * period)
        self.csp_slot = start
        return start

    def csp_sync(self, target: int | None = None) -> None:
        """A SYNC in mode 8, operation enabled: the target 0x607A (the master's RPDO, actuated
        at this SYNC) is the set-point of the period that starts at the next tick. Through the
        gates of profile position: clipped to the software limits 0x607D; refused in a fault
        (its reaction runs). A set-point further from the last than the valve can follow in
        one period (more than the tracking window 0x2120, or faster than twice the mean speed
        the loop is proven at: an S-curve's peak, `move_speed_max`) is a following error (CiA
        402): latched, and the valve closed along the fault's slow profile, never driven at
        the jump. A set-point on the seat (within the seat band) is the landing: the firmware
        closes the valve itself from the reference, at most at the landing speed (a master's
        profile or step into the seat does not slam it). The interpolation is timed by the
        drive's clock from this SYNC's arrival, from where the reference is, and a late
        set-point is extrapolated for at most a period (cascade.csp). Lockstep: the loop waits
        for the next SYNC one period on (`csp_until`), so each set-point lands on its tick."""
        v, c, node = self.v, self.v.consts, self.side.node
        period = self.csp_ticks()
        if node.lockstep:
            self.csp_until = v.tick + 1 + period
        if v.mode == cascade.FAULT:
            self.csp_stop() if not node.lockstep else setattr(self, "csp_last", None)
            return
        lo, hi = self.get(0x607D, 1), self.get(0x607D, 2)
        x1 = min(max(self.get(0x607A) if target is None else target, lo), hi) * c.enc_res
        s, si = v.state
        if x1 <= c.seat_band and (v.mode == cascade.CLOSING or any(
                p[1] == cascade.CLOSE_ACTION for p in v.pending)):
            # the landing is the firmware's already (queued, or a close under way: the one
            # leaving operation enabled made, re-enabled before it landed): the master's
            # set-points on the seat are its own (judged as a jump from a reference still
            # periods behind, or from the close's, one was a following error: a master 5 %
            # fast, helper-38; a re-enable mid-close, helper-39)
            return
        # on the way: opening or open, or a set-point of this move still waiting for its slot
        # (the valve not yet off its seat: judged from the seat, each later set-point of a
        # burst looked like a jump from it, and a burst of 6 after 5 ms was a following
        # error before the valve moved; helper-38, 5 of 6 runs at 5, 3 of 3 at 6)
        moving = v.mode in (cascade.OPENING, cascade.OPEN) or any(
            p[1] == CSP_ACTION for p in v.pending)
        if self.csp_last is not None and moving:
            x0, v0 = self.csp_last
        else:
            x0, v0 = (max(s[cascade.X_EST], 0.0) if v.mode == cascade.SEATED
                      else s[cascade.X_REF]), 0.0
        t_seg = period * c.dt
        # the jump is judged between the master's own set-points (a braked one, below, is
        # not the master's: the next would look like a jump from it)
        xg = self.csp_target if self.csp_last is not None and moving else x0
        target = x1
        # the fastest a segment is followed (the gate's own bound on the master's set-points),
        # for the reference catching up on two set-points in one period (cascade.csp)
        v_max = min(2 * v.move_speed_max, c.follow_limit / t_seg)
        if abs(x1 - xg) > c.follow_limit or abs(x1 - xg) / t_seg > 2 * v.move_speed_max:
            self.csp_jumps += 1
            self.csp_last = None
            node.latch(v, faults.FOLLOWING_ERROR)
            return
        # the approach envelope: no segment heads for the position limit faster than the loop
        # can brake from, at the deceleration it is proven at (`proven_decel`). Before
        # (outside attack): a 0.6 m/s ramp up reached the open stop (9.53 mm) with no EMCY
        # before it. (At the standard opening's mean deceleration, 43 m/s² on exhaust-1khz,
        # 7 of 19 minimum-jerk openings of 6-9 mm in 16-30 ms slower than the jump gate were
        # refused as following errors, one landing at 0.13 m/s along the fault's close;
        # helper-38 saw 7 of 191. At the peak, 101 m/s², none.)
        speed = (x1 - x0) / t_seg
        brake = self.proven_decel()
        top = hi * c.enc_res
        # the reference brought to rest at 0x607D is slowed at the mean deceleration: at the
        # peak it stopped at 2.0 mm and the valve ran on to 2.17 (limit 2 mm; 2.0005 at the mean)
        rest = (2.0 * v.move_speed_max / v.rise_judged if v.rise_judged > 0.0
                else math.inf)
        if speed > 0.0 and top < c.pos_limit and math.isfinite(rest):
            # the software limit 0x607D below the stroke's: the set-points are clipped to it
            # (CiA 402) and, on the way, slowed so the reference can brake to it at the
            # proven deceleration (the longest segment from x0 whose speed is brakeable in
            # what is left): it comes to rest at the limit. Clipped only, the reference
            # stopped dead there and the valve ran on (outside attack, helper-38: 0x607D at
            # 2 mm, a 0.3 m/s ramp: 2.33-2.90 mm, no EMCY, then the seat at 0.25-0.31 m/s)
            k = rest * t_seg * t_seg
            reach = -k + math.sqrt(k * k + 2.0 * k * max(top - x0, 0.0))
            if x1 - x0 > reach:
                x1 = x0 + reach if top - (x0 + reach) > c.enc_res else top
                speed = (x1 - x0) / t_seg
        if speed < 0.0 and moving and x1 > c.seat_band:
            # seat-ward: the set-points are slowed so the reference reaches the seat band's
            # top no faster than a landing (`_seat_reach`); the master's later set-points are
            # judged from its own (`csp_target`), as on the way up
            reach = self._seat_reach(x0, t_seg)
            if x0 - x1 > reach + c.enc_res:
                x1 = x0 - reach
                speed = (x1 - x0) / t_seg
                self.csp_braked += 1
        # (arriving at the limit no faster than a landing is allowed: with none, a master
        # creeping at 0.02 m/s onto 0x607D max = the stroke's limit was a following error at
        # its last set-point, helper-38)
        vl = cascade.LANDING_SPEED_M_PER_S * (1.0 + 1e-6)  # (a count a period's rounding)
        if speed > vl and speed > math.sqrt(vl * vl + 2.0 * brake * max(c.pos_limit - x1, 0.0)):
            self.csp_jumps += 1
            self.csp_last = None
            node.latch(v, faults.FOLLOWING_ERROR)  # closed along the fault's slow profile
            return
        if x1 <= c.seat_band:
            self.csp_last = None
            if moving:  # (a landing already queued returned above)
                # the landing: the firmware's own close, slowly. In real time the master's
                # descent first runs on to the seat band's top, in its slot after the
                # set-points still waiting for theirs, and the close starts a period later
                # from there. Closed at once, it started from a reference up to three periods
                # behind the set-points (0.6 mm up) at the landing speed, and the valve, still
                # coming down at the master's speed, was braked so hard it rose 0.6 mm back
                # up: a following error, EMCY 0x8611 (2 real-time runs in 3)
                # The way down is braked as any descent (`_seat_reach`): the segments to the
                # seat band are queued now, one a period, so the landing comes whether or not
                # the master sends more SYNCs (a master's step onto the seat from 0.3 mm
                # would otherwise be followed at 0.3 m/s)
                chain, xa = [], x0
                while xa - c.seat_band > self._seat_reach(xa, t_seg) + c.enc_res:
                    xa -= self._seat_reach(xa, t_seg)
                    chain.append(xa)
                self.csp_braked += len(chain)
                top_m = min(hi * c.enc_res, c.pos_limit)
                slot = v.tick + 1 if node.lockstep else self._csp_start(period)
                x_from = max(x0, 0.0)
                if not node.lockstep:
                    chain.append(c.seat_band)  # then on to the seat band's top in its slot
                x_prev, v_prev = x0, v0
                for x_seg in chain:
                    v_seg = (x_seg - x_prev) / t_seg
                    v.pending.append((slot, CSP_ACTION, x_seg, t_seg,
                                      (v_max, v_seg, (v_seg - v_prev) / t_seg,
                                       min(c.seat_band, x_seg), top_m)))
                    x_prev, v_prev, x_from = x_seg, v_seg, x_seg
                    slot += period
                start = slot
                rise = (x_from + c.landing_depth) / cascade.LANDING_SPEED_M_PER_S
                v.pending.append((start, cascade.CLOSE_ACTION, 0.0,
                                  min(max(rise, t_seg), c.fault_close_time), None))
                v.pending.sort(key=lambda p: p[0])
            self.csp_slot = None
            return
        # a late set-point's extrapolation stays inside the software limits and off the seat
        # (only a set-point on the seat lands the valve, and then slowly: above)
        bounds = (v_max, speed, (speed - v0) / t_seg, max(lo * c.enc_res, c.seat_band),
                  min(hi * c.enc_res, c.pos_limit))
        start = v.tick + 1 if node.lockstep else self._csp_start(period)
        v.pending.append((start, CSP_ACTION, x1, t_seg, bounds))
        v.pending.sort(key=lambda p: p[0])
        self.csp_last = (x1, speed)
        self.csp_target = target

    def start_move(self, target: int, go: bool = True) -> None:
        """Profile position: latch the set-point (bit 12), clipped to the software position
        limits (0x607D: CiA 402 clips a target beyond them), and move there unless halted
        (`go`: controlword bit 8 clear; a halted move starts when the halt is cleared)."""
        lo, hi = self.get(0x607D, 1), self.get(0x607D, 2)
        self.target = min(max(int(target), lo), hi)
        self.setpoint_ack = True
        self.halted = not go
        if go:
            self.plan_move(self.target)
        else:
            self.moving_pp = False

    def halt(self) -> None:
        """Controlword bit 8 in profile position: the move stops and the valve is held where
        the reference is when the stop takes effect (the next tick's), by the position loop:
        never dropped, never left to the gas. The reference stops at once, not along 0x6084
        (the firmware does not use it): the loop brakes the valve to it within its current
        limit. A reference on the seat already closes as before (the seat is the safe
        state)."""
        self.halted = True
        self.stop_here()

    def stop_here(self) -> None:
        """The move stops: the valve held by the position loop where the reference is next
        tick (a halt; leaving mode 8 on the way). On or into the seat: closed as before."""
        v, c = self.v, self.v.consts
        s = v.state[0]
        v.pending.clear()  # a move the set-point queued for the next tick is not made
        self.moving_pp = False
        x = s[cascade.X_REF] + s[cascade.V_REF] * c.dt  # where the reference is next tick
        # in the cracking region (within one decay length of the gas force above the seat,
        # `gas_ff_decay`) the valve is not held: the gas's steep force there let a halted
        # valve held at 0.14-0.26 mm fall back onto its seat at 0.051 m/s, and a halt the
        # tick after the move began (the reference still on the seat) was not made at all:
        # the valve opened to its target. There a halt closes it (the seat is the safe
        # state); a close under way goes on
        crack = max(c.seat_band, c.gas_ff_decay)
        if v.mode in (cascade.OPENING, cascade.OPEN) and x <= crack:
            self.side.node.queue_now(v, cascade.CLOSE_ACTION, 0.0, max(5 * c.dt, c.rise_min))
        elif v.mode in (cascade.OPENING, cascade.OPEN, cascade.CLOSING) and x > crack:
            # the cascade takes no opening faster than the gains are proven at (c.rise_min)
            self.side.node.queue_now(v, cascade.OPEN_ACTION, min(x, c.pos_limit),
                                     max(5 * c.dt, c.rise_min))

    def plan_move(self, target: int) -> None:
        """Plan the cascade's S-curve from here to `target` (counts): its mean speed is
        0x6081 (0.1 counts/s)."""
        v, c = self.v, self.v.consts
        # at most the speed the loop in force is proven to follow (its model's standard
        # opening): 0x6081 at its EDS maximum planned a 6 mm move in a few ticks, and the
        # valve went to 9.85 mm and landed at 0.54 m/s (outside attack)
        speed = min(self.get(0x6081) * 0.1, v.move_speed_max / c.enc_res)  # counts/s
        # and never in less than the shortest rise its gains are proven at (a 3 mm move at
        # the proven mean speed took 8.7 ms: the model's valve overshot 0.8 mm and landed at
        # 0.88 m/s; hil.gains_judge.shortest_rise)
        rise = max(abs(target - v.last_counts) / speed, 5 * c.dt, c.rise_min)
        if target * c.enc_res <= c.seat_band:
            self.side.node.queue_now(v, cascade.CLOSE_ACTION, 0.0, rise)
        else:
            self.side.node.queue_now(v, cascade.OPEN_ACTION, target * c.enc_res, rise)
        self.moving_pp = True

    def statusword(self) -> int:
        v, extra = self.v, 0
        moving = v.mode in (cascade.OPENING, cascade.CLOSING) or any(
            p[0] > v.tick for p in v.pending)
        window = self.get(0x6067)
        if self.mode == objects.MODE_PROFILE_POSITION:
            if self.setpoint_ack:
                extra |= cia402.SW_SETPOINT_ACK
            if self.halted and not moving:
                extra |= cia402.SW_TARGET_REACHED  # CiA 402: halted, the axis at rest
            inside = not moving and abs(v.last_counts - max(self.target, 0)) <= window
            if not inside:
                self.settled_from = None
            elif self.settled_from is None:
                self.settled_from = v.tick
            # Copley's move done: inside the window (0x6067) for the window time (0x6068)
            if inside and (v.tick - self.settled_from) * v.consts.dt * 1000 >= self.get(0x6068):
                extra |= cia402.SW_TARGET_REACHED
        elif self.mode == objects.MODE_CSP:
            if self.machine.enabled and v.mode != cascade.FAULT:
                extra |= cia402.SW_SETPOINT_ACK  # CiA 402 mode 8: follows the command value
        elif not moving:
            extra |= cia402.SW_TARGET_REACHED
        # CiA 402: bit 13 once outside the window 0x6065 for longer than the time out 0x6066
        if abs(v.state[0][cascade.FOLLOW]) > self.get(0x6065) * v.consts.enc_res:
            if self.follow_out_from is None:
                self.follow_out_from = v.tick
            if (v.tick - self.follow_out_from) * v.consts.dt * 1000 >= self.get(0x6066):
                extra |= cia402.SW_FOLLOWING_ERROR
        else:
            self.follow_out_from = None
        return self.machine.statusword(extra)

    def after_step(self) -> None:
        """Each control tick: the fault reaction, a reset that failed, the statusword."""
        v, m = self.v, self.machine
        if v.in_fault and not v.reset_ticks and \
                m.state not in (State.FAULT_REACTION_ACTIVE, State.FAULT):
            self.fault(v.flags)
        if m.state is State.FAULT_REACTION_ACTIVE and v.fault_closed:
            # the safe close is over: the valve is on its seat and a reset can be taken (in
            # the seat band alone, a master's reset 0-4 ms after the fault was taken by the
            # state machine, refused by the loop still closing, and the fault came back with
            # a second EMCY 20 ms later, 3 of 3: conformance tester)
            m.reaction_done()
            self.side.dirty = True
        if m.state is State.QUICK_STOP_ACTIVE and v.mode == cascade.SEATED:
            # the quick stop's ramp (the valve's close) has landed it: 0x605A says where to
            m.quick_stop_option = self.get(0x605A)
            if m.quick_stop_done() is not State.QUICK_STOP_ACTIVE:
                self.side.dirty = True

    def fault(self, flags: int) -> None:
        """A fault latched: FAULT_REACTION_ACTIVE, and an EMCY with its code."""
        self.machine.fault()
        self.moving_pp = False
        code = next((c for f, c in EMCY_CODE.items() if flags & f), 0x1000)
        reg = 0x01 | ERROR_REGISTER.get(code >> 8, 0)
        self.put(0x1001, 0, reg)
        self._record_error(code, flags)
        if self.side.nmt_state(self) in EMCY_STATES:
            self.local.emcy.send(code, reg, struct.pack("<I", flags)[:4])
            self.emcys += 1
        self.side.dirty = True

    def _record_error(self, code: int, flags: int) -> None:
        """0x1003, newest first: the error code, the firmware's fault flags above it (CiA 301:
        bits 16-31 the maker's additional information); at most ERROR_HISTORY kept."""
        n = self.get(0x1003, 0)
        for sub in range(min(n + 1, objects.ERROR_HISTORY), 1, -1):
            self.put(0x1003, sub, self.get(0x1003, sub - 1))
        self.put(0x1003, 1, (flags & 0xFFFF) << 16 | code)
        self.put(0x1003, 0, min(n + 1, objects.ERROR_HISTORY))

    def _clear_errors(self) -> None:
        for sub in range(1, objects.ERROR_HISTORY + 1):
            self.put(0x1003, sub, 0)
        self.put(0x1003, 0, 0)

    def reset_taken(self) -> None:
        """The cascade took a fault reset. From a master's controlword the machine is in
        SWITCH_ON_DISABLED already; from lvvactl's stamped control (RPDO3) it is still in
        (reaction to) FAULT: that reset restores the state the run started in (operation
        enabled for lvvactl's sequencer), at the same tick as the in-process loop's."""
        m = self.machine
        if m.state in (State.FAULT_REACTION_ACTIVE, State.FAULT):
            m.reaction_done()
            m.controlword(0)
            m.controlword(cia402.CW_FAULT_RESET)
            if self.side.start_enabled:
                m.controlword(0x06)
                m.controlword(0x0F)
        self.reset_done()

    def reset_done(self) -> None:
        """Clear the error register, EMCY 'no error'."""
        self.put(0x1001, 0, 0)
        # a peer still lost stays lost (its event is told once, until it is heard again;
        # cleared here, every reset latched the fault again at once)
        if self.side.nmt_state(self) in EMCY_STATES:
            self.local.emcy.reset()
        self.side.dirty = True

    def tpdo1(self) -> can.Message:
        return self.tpdo(0x1800)

    def boot(self, now: float) -> None:
        """Boot-up (NMT state 0 and its frame), PRE-OPERATIONAL after BOOT_GAP_S."""
        self.local.nmt.state = "INITIALISING"
        self.boot_at = now + BOOT_GAP_S

    def reset_communication(self) -> None:
        """NMT Reset Communication: the communication objects (0x1000-0x1FFF) back to their
        start values (a changed heartbeat time included), the heartbeat consumers re-armed;
        the application's values are kept."""
        for index in [i for i in self.local.data_store if i < 0x2000]:
            if index in self.saved:
                self.local.data_store[index] = dict(self.saved[index])
            else:
                del self.local.data_store[index]
        for key in [k for k in self.cache if k[0] < 0x2000]:
            del self.cache[key]
        self.consumer_lost.clear()

    def reset_node(self) -> None:
        """NMT Reset Node: the application's values (and the gains they set) back to their
        start, the CiA 402 machine to its power-on state (switch-on disabled, the valve closed
        and held; or, started enabled for lvvactl's sequencer, operation enabled)."""
        self.local.data_store = {i: dict(s) for i, s in self.saved.items()}
        self.cache.clear()
        self.v.consts = self.v.consts._replace(**self.side.start_consts[self.v.node])
        if self.machine.state not in (State.FAULT, State.FAULT_REACTION_ACTIVE):
            if self.machine.enabled and not self.side.start_enabled:
                self.side.close(self.v)
            self.machine = cia402.Machine(self.side.start_enabled)  # as at power-on


class CanopenSide:
    """The CANopen devices of a ControllerNode, one per valve, on one canopen Network."""

    def __init__(self, node: ControllerNode, eds: Path | None = None,
                 enabled: bool = True) -> None:
        self.node = node
        self.start_enabled = enabled
        self.network = NodeNetwork(node.send, node.bus)
        self.devices: dict[int, Device] = {}
        for n, v in node.valves.items():
            od = od_check.load(frames.controller_node_id(n), eds)
            dev = Device(self, v, od, enabled)
            self.network.add_node(dev.local)
            dev.local.add_read_callback(dev.on_read)
            # the firmware's check first: canopen's own NMT slave acts on a 0x1017 write in its
            # callback, and a period the check then refused (600 ms, past the EDS's 500) had
            # restarted the heartbeat at 600 ms all the same (conformance tester)
            dev.local._write_callbacks.insert(0, dev.on_write)
            dev.initial_values()
            self.devices[n] = dev
        self.by_id = {d.node_id: d for d in self.devices.values()}
        self.start_consts = {n: v.consts._asdict() for n, v in node.valves.items()}
        self.rx_ids = {NMT_ID, SYNC_ID} | {SDO_RX_BASE + i for i in self.by_id} | {
            frames.frame_id(FK.CONTROLWORD, n) for n in self.devices}
        self.own_ids = {SDO_TX_BASE + i for i in self.by_id} | {
            EMCY_BASE + i for i in self.by_id} | {
            frames.frame_id(FK.STATUSWORD, n) for n in self.devices} | {
            0x480 + i for i in self.by_id}  # TPDO4 (off unless a master enables it)
        self.dirty = False
        self.nmt_frames = 0  # every frame on 0x000
        self.nmt_ignored = 0  # NMT frames dropped: wrong length, unknown command
        self.sdo_refused = 0  # SDO requests in STOPPED
        self.sdo_aborted = 0  # SDO requests answered with an abort here (before canopen)
        self.pdos_ignored = 0  # RPDOs outside OPERATIONAL (CiA 301)
        self.pdo_stops = 0  # times the devices left OPERATIONAL: the valve closed and held
        self.library_errors = 0  # what canopen raised on a frame anyway (logged, not fatal)

    def nmt_state(self, dev: Device) -> NmtState:
        return _NMT_OF.get(dev.local.nmt.state, NmtState.PRE_OPERATIONAL)

    def close(self, v: ValveController) -> None:
        """Close the valve along the fault's slow profile and hold it (leaving operation
        enabled, quick stop): the firmware never drops an open valve."""
        self.node.queue_now(v, cascade.CLOSE_ACTION, 0.0, v.consts.fault_close_time)

    def reset_taken(self, valve: int) -> None:
        """The node's cascade took a fault reset for `valve`: its CiA 402 machine follows."""
        self.devices[valve].reset_taken()

    def pdo_allowed(self, valve: int) -> bool:
        """CiA 301: PDOs are processed in OPERATIONAL only."""
        return self.nmt_state(self.devices[valve]) is NmtState.OPERATIONAL

    def pdo_ignored(self) -> None:
        self.pdos_ignored += 1

    def leg_enabled(self, valve: int) -> bool:
        """LEG triggers move the valve only in OPERATION_ENABLED and mode -1."""
        d = self.devices[valve]
        return d.machine.enabled and d.mode == objects.MODE_LEG_TRIGGER

    # --- frames in (from the node's gate: kind, id and length checked) ---
    def listen(self, gate: Gate) -> None:
        """What the devices take from the bus; their own ids (SDO responses, EMCY, the
        statusword) are the node's own, which the gate knows from the node."""
        gate.listen([NMT_ID], None, self._take_nmt)  # its length counted in nmt_ignored too
        gate.listen([SDO_RX_BASE + i for i in self.by_id], SDO_LENGTH, self._take_sdo)
        # RPDO1's length is its mapping's (checked on arrival: a master may remap it)
        gate.listen([frames.frame_id(FK.CONTROLWORD, n) for n in self.devices], None,
                    self._take_rpdo1)
        gate.listen([SYNC_ID], None, self._take_sync)

    def _take_sdo(self, msg: can.Message) -> int:
        c, data = self.node.counters, bytes(msg.data)
        dev = self.by_id[msg.arbitration_id - SDO_RX_BASE]
        if self.nmt_state(dev) is NmtState.STOPPED:
            self.sdo_refused += 1  # CiA 301: no SDO in STOPPED
            c.ignored += 1
            return 0
        server, ccs = dev.local.sdo, data[0] >> 5
        if ccs == BAD_CCS or (ccs in SEGMENT_CCS and server._buffer is None):
            # canopen would abort naming an index it has not got yet (None): its own
            # struct.error. Answered here, for the multiplexer the request names, if any
            index, sub = (0, 0) if ccs in SEGMENT_CCS else struct.unpack_from("<HB", data, 1)
            self._sdo_abort(dev, index, sub, BAD_COMMAND)
            c.reject("out_of_range")
            return 0
        if ccs in INITIATE_CCS:
            index, sub = struct.unpack_from("<HB", data, 1)
            server._buffer = None  # a new transfer ends any the client left open
            dev.sdo_open_at = None
            code, data = self._sdo_initiate(dev, ccs, data, index, sub)
            if code:
                self._sdo_abort(dev, index, sub, code)
                c.reject("out_of_range")
                return 0
            msg = can.Message(arbitration_id=msg.arbitration_id, data=data,
                              timestamp=msg.timestamp, is_extended_id=False)
        self._notify(msg, c)
        if ccs == ABORT_CCS:
            server._buffer = None  # the client ended it
        if server._buffer is None:
            dev.sdo_open_at = None
        elif dev.sdo_open_at is None:
            dev.sdo_open_at = time.perf_counter()
        self.serve_dirty()
        return 0

    @staticmethod
    def _sdo_initiate(dev: Device, ccs: int, data: bytes, index: int, sub: int
                      ) -> tuple[int, bytes]:
        """An initiate request checked where canopen does not (abort code, or 0 and the
        request to pass on): a sub-index of a plain variable (canopen answered 0x1000 sub 5
        and took 0x1017 sub 3); an expedited download without its size (CiA 301: the
        object's own; canopen took four bytes and the length check refused them); a block
        upload, which canopen may answer as a plain upload only where the client allows the
        switch (its threshold at least the object's size; CiA 301), a block download."""
        if ccs == BLOCK_DOWNLOAD_CCS:   # not served (CiA 301: command not valid); answered
            return BAD_COMMAND, data    # here, not by canopen, which logs it as its error
        od = dev.local.object_dictionary
        obj = od.get(index) if hasattr(od, "get") else None
        if isinstance(obj, canopen.objectdictionary.ODVariable) and sub != 0:
            return NO_SUB, data
        if isinstance(obj, canopen.objectdictionary.ODArray) and sub not in obj.subindices:
            return NO_SUB, data  # canopen makes up any sub-index of an array from its first
        var = obj if isinstance(obj, canopen.objectdictionary.ODVariable) else (
            obj.get(sub) if obj is not None and hasattr(obj, "get") else None)
        # expedited, size not indicated
        if ccs == DOWNLOAD_CCS and data[0] & 0x03 == 0x02 and var is not None \
                and var.fixed_size and len(var) // 8 < 4:
            n = len(var) // 8
            data = bytes([0x23 | (4 - n) << 2]) + data[1:]
        if ccs == BLOCK_UPLOAD_CCS:
            if data[0] & 0x03 == 0 and not 0 < data[4] < 128:
                return BAD_BLOCK_SIZE, data   # an initiate's blksize: 1-127 (CiA 301)
            pst = data[5]
            try:  # the object's size now (a string's is its text's)
                size = len(dev.local.get_data(index, sub, check_readable=True))
            except Exception:  # noqa: BLE001 (no such object, not readable: canopen answers)
                size = None
            if data[0] & 0x03 != 0 or not pst or (size is not None and size > pst):
                return BAD_COMMAND, data
        return 0, data

    def _sdo_abort(self, dev: Device, index: int, sub: int, code: int) -> None:
        self.sdo_aborted += 1
        self.node.send(can.Message(arbitration_id=SDO_TX_BASE + dev.node_id,
                                   data=struct.pack("<BHBL", 0x80, index, sub, code),
                                   is_extended_id=False))

    def _notify(self, msg: can.Message, c: FrameCounters) -> bool:
        """Hand a checked frame to canopen; counted accepted, or, should canopen raise on it
        all the same, rejected (`out_of_range`) and logged: a library's error on one frame
        does not end the firmware."""
        try:
            self.network.notify(msg.arbitration_id, bytes(msg.data), msg.timestamp)
        except Exception as exc:  # noqa: BLE001 (canopen's own, on a frame we passed)
            self.library_errors += 1
            c.reject("out_of_range")
            if self.library_errors <= LOGGED_ERRORS:
                log.warning("canopen raised on 0x%03X %s: %s: %s", msg.arbitration_id,
                            bytes(msg.data).hex(), type(exc).__name__, exc)
            return False
        c.accepted += 1
        return True

    def _take_rpdo1(self, msg: can.Message) -> int:
        """RPDO1 (the controlword by default, or what a master mapped): its mapping's length
        (CiA 301: a PDO of another length is not processed), in OPERATIONAL only, valid;
        event-driven (254/255) actuated at once, synchronous (0-240) at the next SYNC."""
        c, data = self.node.counters, bytes(msg.data)
        n = msg.arbitration_id - frames.BASE_ID[FK.CONTROLWORD]
        dev = self.devices[n]
        if len(data) != dev.pdo_bytes(RPDO1):
            c.reject("wrong_length")
            return 0
        if self.nmt_state(dev) is not NmtState.OPERATIONAL or not dev.pdo_valid(RPDO1):
            self.pdos_ignored += 1
            c.ignored += 1  # PDOs only in OPERATIONAL, and only a valid one
            return 0
        c.accepted += 1
        if dev.get(RPDO1, 2) <= 240:
            dev.rpdo_sync = data  # the last one before the SYNC counts (CiA 301)
        else:
            dev.take_rpdo(data)
        self.serve_dirty()
        return 0

    def _sync_driven(self, dev: Device) -> bool:
        if dev.mode == objects.MODE_CSP and dev.machine.enabled:
            return True
        return (dev.pdo_valid(RPDO1) and dev.get(RPDO1, 2) <= 240) or any(
            dev.pdo_valid(t) and dev.get(t, 2) <= 240 for t in TPDO_COMMS)

    def _take_sync(self, msg: can.Message) -> int:
        """SYNC (CiA 301 7.2.5): the synchronous TPDOs sampled and sent (type n: every n-th
        SYNC; 0: when their data changed), then the synchronous RPDO's data actuated. A
        device with no synchronous PDO takes nothing from it (as before: counted ignored;
        lvvactl's own lockstep sequencer paces its plant with SYNC)."""
        c = self.node.counters
        if len(msg.data) > 1:
            c.reject("wrong_length")
            return 0
        devices = [d for d in self.devices.values()
                   if self.nmt_state(d) is NmtState.OPERATIONAL and self._sync_driven(d)]
        if not devices:
            c.ignored += 1
            return 0
        c.accepted += 1
        for dev in devices:
            if self._paced(dev) and (dev.syncs_waiting or dev.v.tick + 1 < dev.csp_until):
                # lockstep, mode 8: the last SYNC's period has not run yet (a master that
                # sends faster than the plant and controller step: its TPDO4 comes back at
                # once). Taken when its period starts, with its own set-point: taken now,
                # several landed on one tick, the reference jumped to the last and the valve
                # tripped its following error (a lockstep CSP run that never opened, 1 of 2)
                dev.syncs_waiting.append((dev.rpdo_sync, dev.get(0x607A)))
                dev.rpdo_sync = None
                dev.syncs_deferred += 1
                continue
            self._sync(dev, dev.rpdo_sync)
        self.serve_dirty()
        return 0

    def _paced(self, dev: Device) -> bool:
        """Lockstep, mode 8, operation enabled: one SYNC a period, the drive's clock."""
        return self.node.lockstep and dev.mode == objects.MODE_CSP and dev.machine.enabled \
            and dev.csp_until is not None

    def _sync(self, dev: Device, data: bytes | None, target: int | None = None) -> None:
        """One SYNC for `dev`: its synchronous TPDOs sampled and sent, the synchronous
        RPDO's `data` actuated, mode 8's set-point (`target`: 0x607A as it was when a waiting
        SYNC came, if no RPDO brought one) taken."""
        dev.rpdo_sync = None
        dev.syncs += 1
        for comm in TPDO_COMMS:
            ttype = dev.get(comm, 2)
            if not dev.pdo_valid(comm) or ttype > 240:
                continue
            frame = dev.tpdo(comm)
            if ttype == 0 and dev.tpdo_last.get(comm) == bytes(frame.data):
                continue  # acyclic: only when it changed
            if ttype and dev.syncs % ttype:
                continue
            dev.tpdo_last[comm] = bytes(frame.data)
            self.node.send(frame)
        if data is not None:
            dev.take_rpdo(data)
            target = None
        if dev.mode == objects.MODE_CSP and dev.machine.enabled:
            dev.csp_sync(target)
            self.node.release(dev.v)  # lockstep: the tick that waited for this SYNC

    def _take_waiting(self, dev: Device) -> None:
        """A SYNC that waited for its period (lockstep, mode 8): taken when the period starts;
        out of mode 8 (or no longer enabled) all at once, as SYNCs are."""
        paced = self._paced(dev)
        while dev.syncs_waiting and (not paced or dev.v.tick + 1 >= dev.csp_until):
            data, target = dev.syncs_waiting.pop(0)
            self._sync(dev, data, target)
            if paced:
                break  # one a period

    def holds(self, v: ValveController) -> bool:
        """Lockstep, mode 8: the valve's next tick waits for the SYNC that brings its
        set-point (the master's SYNC is the drive's clock; its plant waits with it)."""
        if not self.node.lockstep:
            return False
        dev = self.devices[v.node]
        return dev.csp_until is not None and v.tick + 1 >= dev.csp_until and \
            dev.mode == objects.MODE_CSP and dev.machine.enabled and \
            self.nmt_state(dev) is NmtState.OPERATIONAL

    def _take_nmt(self, msg: can.Message) -> int:
        c, data = self.node.counters, bytes(msg.data)
        self.nmt_frames += 1
        if len(data) != 2:
            c.reject("wrong_length")
            self.nmt_ignored += 1
            return 0
        cmd, target = data
        if cmd not in NMT_COMMANDS:
            c.reject("out_of_range")
            self.nmt_ignored += 1
            return 0
        if target != 0 and target not in self.by_id:
            c.ignored += 1  # another node's
            return 0
        devices = list(self.by_id.values()) if target == 0 else [self.by_id[target]]
        for dev in devices:
            if dev.boot_at is not None:
                # its boot-up is out: CiA 301's PRE-OPERATIONAL, which the device holds back
                # BOOT_GAP_S only for a master waiting for the boot-up (issue #560); a master
                # that saw it and commands at once is answered. Before, the command was
                # dropped: canopen's reset, wait_for_bootup, start left it PRE-OPERATIONAL
                self.serve_boot(dev)
        before = {d.node_id: self.nmt_state(d) for d in devices}
        if not self._notify(msg, c):
            return 0
        now = time.perf_counter()
        for dev in devices:
            if cmd in (0x81, 0x82) and dev.boot_at is None:
                # canopen leaves the state at 0 and sends nothing (pitfall a): boot again
                if cmd == 0x81:
                    dev.reset_node()
                dev.reset_communication()
                dev.boot(now)
            if before[dev.node_id] is NmtState.OPERATIONAL and \
                    self.nmt_state(dev) is not NmtState.OPERATIONAL:
                self._pdos_stop(dev)
        self.dirty = True
        return 0

    def _pdos_stop(self, dev: Device) -> None:
        """The device left OPERATIONAL: no PDO moves the valve any more, so it is closed along
        the fault's slow profile and held seated; what triggers had queued is dropped (they
        came by PDO). NMT start is the way back: the LEG resumes with the next trigger."""
        self.pdo_stops += 1
        dev.v.pending.clear()
        dev.moving_pp = False
        self.close(dev.v)

    # --- the node's loop ---
    @staticmethod
    def serve_boot(dev: Device) -> None:
        """The boot-up's gap is over: PRE-OPERATIONAL."""
        dev.boot_at = None
        dev.local.nmt.state = "PRE-OPERATIONAL"  # starts the heartbeat (0x1017)

    def serve(self, now: float) -> None:
        """From the node's loop: boot-ups that are due, periodic frames, the statusword's
        event timer, the consumer heartbeats."""
        for dev in self.devices.values():
            if dev.boot_at is not None and now >= dev.boot_at:
                self.serve_boot(dev)
            if dev.sdo_open_at is not None and now - dev.sdo_open_at > SDO_TIMEOUT_S:
                server = dev.local.sdo
                self._sdo_abort(dev, server._index or 0, server._subindex or 0, SDO_TIMED_OUT)
                server._buffer = None
                dev.sdo_open_at = None
        self.network.serve(now)
        for dev in self.devices.values():  # a tick held for a SYNC that no longer comes
            if dev.syncs_waiting and not self._paced(dev):
                self._take_waiting(dev)  # out of mode 8: the waiting SYNCs are plain ones
            if dev.v.held is not None and not self.holds(dev.v):
                dev.csp_stop()
                self.node.release(dev.v)
        operational = [d for d in self.devices.values()
                       if self.nmt_state(d) is NmtState.OPERATIONAL]
        for dev in operational:
            for comm in self._event_tpdos(dev):
                timer = dev.get(comm, 5) / 1000
                if self.dirty or (timer and now >= dev.tpdo_due[comm]):
                    self._tpdo(dev, comm, now)
        self.dirty = False
        self._consumers(now)

    def serve_dirty(self) -> None:
        if self.dirty:
            now = time.perf_counter()
            for dev in self.devices.values():
                if self.nmt_state(dev) is NmtState.OPERATIONAL:
                    self._tpdos(dev, now)
            self.dirty = False

    @staticmethod
    def _event_tpdos(dev: Device) -> list[int]:
        """The valid event-driven TPDOs (254/255): sent when the statusword changes (the
        firmware's event) and on their event timer (sub 5)."""
        return [t for t in TPDO_COMMS if dev.pdo_valid(t) and dev.get(t, 2) >= 254]

    def _tpdos(self, dev: Device, now: float) -> None:
        for comm in self._event_tpdos(dev):
            self._tpdo(dev, comm, now)

    def _tpdo(self, dev: Device, comm: int, now: float) -> None:
        self.node.send(dev.tpdo(comm))
        dev.tpdo_due[comm] = now + dev.get(comm, 5) / 1000

    def after_step(self, v: ValveController) -> None:
        dev = self.devices[v.node]
        dev.after_step()
        sw = dev.statusword()  # each tick: the settling time (0x6068) counts ticks
        if sw != dev.sw_sent and self.nmt_state(dev) is NmtState.OPERATIONAL:
            dev.sw_sent = sw
            dev.tpdos_due = True  # sent once the tick's command is out (after_command)
        if dev.syncs_waiting:
            self._take_waiting(dev)  # its period starts with the next tick

    def after_command(self, v: ValveController) -> None:
        """The statusword's event TPDOs of the tick just answered, after its command: the
        command is what the drive's next period waits for. Sent before it, at every change of
        the statusword (each trigger, landing and fault), they held the answer back by
        0.1-0.2 ms of sends (after_step's p99 116 µs, max 214 µs in a real-time run; such
        answers, at up to 1.0-1.5 ms of their own CPU on a host running at half speed, were
        the loop's late commands)."""
        dev = self.devices[v.node]
        if dev.tpdos_due:
            dev.tpdos_due = False
            self._tpdos(dev, time.perf_counter())

    def _consumers(self, now: float) -> None:
        """0x1016: a peer heard and then silent beyond its consumer time latches
        HEARTBEAT_LOST on the valves it serves (its drive, which the firmware watches
        itself; the peers of 0x1016, the sequencer's by default: all)."""
        watch = self.node.watch
        if watch is None or self.node.lockstep:
            return  # lockstep: the loop ends the run on a silent peer (PeerSilent)
        for dev in self.devices.values():
            # the valve's drive is no CANopen node (its liveness frame is off the heartbeat
            # ids, enums.drive_id): watched as an entry of the firmware's own, not of 0x1016
            entries = [(frames.drive_id(dev.v.node), objects.CONSUMER_MS)]
            entries += [(e >> 16 & 0x7F, e & 0xFFFF) for e in
                        (dev.get(0x1016, sub) for sub in range(1, objects.CONSUMERS + 1))]
            for peer, ms in entries:
                if not peer or not ms or peer not in watch.last:
                    continue
                # silent as far as the node has heard: not over its own stall's backlog
                silent = watch.states.get(peer) is not NmtState.STOPPED and \
                    watch.quiet(peer, now) > ms / 1000
                if silent and peer not in dev.consumer_lost:
                    dev.consumer_lost.add(peer)
                    log.warning("valve %d: heartbeat of 0x%02X lost", dev.v.node, peer)
                    self.node.latch(dev.v, faults.HEARTBEAT_LOST)
                elif not silent:
                    dev.consumer_lost.discard(peer)

    # --- NMT for the node's loop (the producer interface of hil.node_loops) ---
    def producer(self) -> Heartbeats:
        return Heartbeats(self)


class Heartbeats:
    """What hil.node_loops asks of a heartbeat producer (boot, operational, tick, stop), done
    by the devices' NMT slaves: a self-starting device (CiA 302: NMT start-up by itself) goes
    OPERATIONAL when the node is ready; after an NMT reset it waits for a master's start."""

    SERVE_EVERY_S = 0.001  # the loop spins far faster: serving the devices each ms is enough

    def __init__(self, side: CanopenSide) -> None:
        self.side = side
        self._next = 0.0

    def boot(self) -> None:
        now = time.perf_counter()
        for dev in self.side.devices.values():
            dev.boot(now)
        time.sleep(2 * BOOT_GAP_S)
        self.tick(time.perf_counter())

    def operational(self) -> None:
        for dev in self.side.devices.values():
            dev.local.nmt.state = "OPERATIONAL"
            self.side.network.send_message(0x700 + dev.node_id, [int(NmtState.OPERATIONAL)])
        self.side.dirty = True
        self.tick(time.perf_counter())

    def tick(self, now: float) -> None:
        if now >= self._next:
            self._next = now + self.SERVE_EVERY_S
            self.side.serve(now)

    def stop(self) -> None:
        for dev in self.side.devices.values():
            dev.local.nmt.state = "STOPPED"


__all__ = ["CanopenSide", "Device", "Heartbeats", "nmt"]


def attach(node: ControllerNode, eds: Path | None = None, enabled: bool = True) -> CanopenSide:
    """Make each valve's controller of `node` a CANopen device from `eds` (default: the
    shipped one; ConfigError naming the object if it does not fit) and attach them to the
    node's loop. `enabled`: start in operation enabled, LEG-trigger mode (what lvvactl's
    sequencer expects); else switch-on disabled, for a master to walk."""
    return node.attach_canopen(CanopenSide(node, eds, enabled))
