"""The controller's (the emulated ACJ-055-18 firmware's) CANopen object dictionary, as data.

One table, three uses: `tools/gen_eds.py` writes the shipped EDS (`acj055.eds`) from it, the
firmware checks at start that the EDS it loads has every object here with the same type and
access (`lvvactl.controller.od_check`), and the tests check the EDS's PDO maps against the
DBC's frames bit for bit. Object numbers follow Copley's CANopen Programmer's Manual and its
EDS (`CopleyAmp.eds`) where they exist; the departures are marked `departs:` and listed in the
README's CANopen section.

PDO plan of a controller at node-id N = 0x10 + valve, every COB-ID CiA 301's default (the
plant, the drive's power stage and valve, is no CANopen node: the fast inner link to it is
the controller's RPDO4 and TPDO3; lvvactl.protocol.enums):

    RPDO1 0x200+N controlword 0x6040               TPDO1 0x180+N statusword 0x6041, 0x6061
    RPDO2 0x300+N LEG trigger 0x2400               TPDO2 0x280+N controller status 0x2402
    RPDO3 0x400+N stamped control 0x2401           TPDO3 0x380+N current command 0x2411
    RPDO4 0x500+N drive feedback 0x2410
"""

from __future__ import annotations

from typing import NamedTuple

from lvvactl.protocol.enums import BASE_ID, FrameKind

# CiA 301 data types (EDS DataType)
BOOLEAN, INTEGER8, INTEGER16, INTEGER32 = 0x01, 0x02, 0x03, 0x04
UNSIGNED8, UNSIGNED16, UNSIGNED32, VISIBLE_STRING, INTEGER24 = 0x05, 0x06, 0x07, 0x09, 0x10
TYPE_BITS = {BOOLEAN: 1, INTEGER8: 8, INTEGER16: 16, INTEGER32: 32, UNSIGNED8: 8,
             UNSIGNED16: 16, UNSIGNED32: 32, INTEGER24: 24}

VENDOR_ID = 0x000000AB  # Copley Controls (CopleyAmp.eds, CML)
# Copley's published CANopen.eds (COPLEYAMP.EDS, [1000] DefaultValue=393618): CiA 402 profile
# 0x192, type bits 0x0006 (servo and stepper drive, the two its firmware runs)
DEVICE_TYPE = 0x00060192
PRODUCT_CODE = 0x00000ACE  # assumed: no public source gives the ACJ-055-18's product code
REVISION = 0x00010000  # lvvactl's emulated firmware, revision 1.0
HEARTBEAT_MS = 100  # 0x1017 default: hil's HEARTBEAT_PERIOD_S
CONSUMER_MS = 1000  # 0x1016 default: hil's PEER_TIMEOUT_S
CONSUMERS = 2  # 0x1016's entries
MODE_PROFILE_POSITION = 1
MODE_LEG_TRIGGER = -1  # manufacturer-specific (CiA 402: negative modes are the maker's)
MODE_CSP = 8  # cyclic synchronous position (CiA 402)
MODES = (MODE_PROFILE_POSITION, MODE_LEG_TRIGGER, MODE_CSP)
# 0x6502: bit 0 PP, bit 7 CSP; bit 16 the maker's first: LEG trigger
SUPPORTED_MODES = 0x00010081
# 0x60C2 interpolation time period: value x 10^index s (CiA 402); the default one control
# period of the 1 kHz loops (a period the device's loop does not divide is refused)
INTERPOLATION_DEFAULT = (1, -3)
ERROR_HISTORY = 8  # 0x1003: the errors kept, newest first (CiA 301 allows 1-254; assumed)


class Obj(NamedTuple):
    """One object (sub 0 of a VAR) or sub-object of the dictionary."""

    index: int
    sub: int  # 0 for a VAR
    name: str
    dtype: int
    access: str  # ro, rw, const
    default: int | float | str
    low: int | float | None = None
    high: int | float | None = None
    pdo: bool = False  # may be mapped
    unit: str = ""  # and where a unit or value comes from when not the paper
    limits: str = ""  # where LowLimit/HighLimit come from (every writable object has them)


class Rec(NamedTuple):
    """An ARRAY or RECORD: its name and sub-objects (sub 0, the count, is added: read-only,
    the highest sub-index, unless `count` says otherwise)."""

    index: int
    name: str
    subs: tuple[Obj, ...]
    kind: int = 0x9  # 0x8 ARRAY, 0x9 RECORD
    count: Obj | None = None  # a sub 0 of its own (0x1003: the number of errors, writable)


def _var(index: int, name: str, dtype: int, access: str, default, low=None, high=None,  # noqa: ANN001
         pdo: bool = False, unit: str = "", limits: str = "") -> Obj:
    return Obj(index, 0, name, dtype, access, default, low, high, pdo, unit, limits)


def _rec(index: int, name: str, subs: list[tuple], kind: int = 0x9) -> Rec:
    """`subs`: (name, dtype, access, default[, low, high, pdo, unit, limits]) for sub 1, 2..."""
    return Rec(index, name, tuple(Obj(index, k, *s) for k, s in enumerate(subs, 1)), kind)


# The PDOs a master may map (CiA 301 7.5.2.35-38): the CiA 402 ones, RPDO1 (the controlword
# by default) and TPDO1 (statusword and mode), and TPDO4 (position and following error, off
# by default). The lvvactl frames' PDOs (RPDO2-4, TPDO2-3: the LEG trigger, the stamped
# control, the inner link) keep their static maps: they are decoded by the compiled codec
# bit for bit as the DBC has them, and the inner link is the drive's current loop.
REMAPPABLE = {0x1400: 0x1600, 0x1800: 0x1A00, 0x1803: 0x1A03}  # communication -> mapping
MAP_ENTRIES = 8  # mapping entries each remappable PDO has (CiA 301 allows up to 64)
PDO_BITS = 64  # a classic CAN frame's 8 bytes (CiA 301: 0x06040042 past them)
# What the firmware can map, whole objects only (Granularity=1 lets a master ask for less:
# refused 0x06040041): an RPDO's objects are written through the firmware's checks (the
# same as an SDO write), a TPDO's read live at transmission
RPDO_MAPPABLE = frozenset({(0x6040, 0), (0x6060, 0), (0x607A, 0)})
TPDO_MAPPABLE = frozenset({(0x1001, 0), (0x2183, 0), (0x6040, 0), (0x6041, 0), (0x6060, 0),
                           (0x6061, 0), (0x6064, 0), (0x607A, 0), (0x60F4, 0)})
PDO_VALID_BIT, PDO_RTR_BIT = 1 << 31, 1 << 30  # COB-ID bit 31: not valid; 30: no RTR
COB_SRC = ("CiA 301: bit 31 the PDO not valid, bit 30 no RTR (a TPDO's set: RTR is not "
           "served, clearing it is refused, 0x06090030); the CAN-ID (bits 0-10) is the "
           "id plan's, fixed: another is refused (0x06090030)")
TTYPE_SRC = ("CiA 301: 0 acyclic and 1-240 cyclic synchronous, 254/255 event-driven; 241-253 "
             "(reserved, RTR) are refused (0x06090030)")
MAP_SRC = ("CiA 301: index << 16 | sub << 8 | bits; checked against what the firmware maps "
           "(0x06040041) when written and when sub 0 is set (0x06040042 past 64 bits)")


def _pdo_comm(index: int, cob: str, ttype: int, timer_ms: int | None) -> Rec:
    # the lvvactl frames' PDOs are static (CiA 301 allows it): every parameter read-only
    if index in REMAPPABLE:
        return _pdo_comm_rw(index, cob, ttype, timer_ms)
    subs = [("COB-ID", UNSIGNED32, "ro", cob), ("Transmission type", UNSIGNED8, "ro", ttype)]
    if timer_ms is not None:  # a TPDO: inhibit time (sub 3) and event timer (sub 5)
        subs += [("Inhibit time", UNSIGNED16, "ro", 0, None, None, False, "100 us")]
    kind, first = ("T", 0x1800) if index >= 0x1800 else ("R", 0x1400)
    rec = _rec(index, f"{kind}PDO{index - first + 1} communication parameter", subs)
    if timer_ms is not None:
        rec = rec._replace(subs=(*rec.subs, Obj(index, 5, "Event timer", UNSIGNED16, "ro",
                                                timer_ms, None, None, False, "ms")))
    return rec


def _pdo_comm_rw(index: int, cob: str, ttype: int, timer_ms: int | None) -> Rec:
    """A master's PDO's communication parameter: writable (CiA 301), each in its range."""
    subs = [("COB-ID", UNSIGNED32, "rw", cob, 0, 0xFFFFFFFF, False, "", COB_SRC),
            ("Transmission type", UNSIGNED8, "rw", ttype, 0, 255, False, "", TTYPE_SRC)]
    if timer_ms is not None:
        subs += [("Inhibit time", UNSIGNED16, "rw", 0, 0, 0xFFFF, False,
                  "100 us; stored (every frame of the firmware is sent at once)",
                  "CiA 301: any; changed only with the PDO not valid")]
    kind, first = ("T", 0x1800) if index >= 0x1800 else ("R", 0x1400)
    rec = _rec(index, f"{kind}PDO{index - first + 1} communication parameter", subs)
    if timer_ms is not None:
        rec = rec._replace(subs=(*rec.subs, Obj(
            index, 5, "Event timer", UNSIGNED16, "rw", timer_ms, 0, 0xFFFF, False, "ms",
            "CiA 301: 0 (none) to 65535 ms")))
    return rec


def _pdo_map(index: int, name: str, entries: list[tuple[int, int, int]]) -> Rec:
    """`entries`: (index, sub, bits)."""
    if index - 0x200 in REMAPPABLE:  # writable: its count and MAP_ENTRIES entries
        raw = [(i << 16) | (s << 8) | b for i, s, b in entries]
        raw += [0] * (MAP_ENTRIES - len(raw))
        subs = [(f"Mapped object {k}", UNSIGNED32, "rw", r, 0, 0xFFFFFFFF, False, "", MAP_SRC)
                for k, r in enumerate(raw, 1)]
        return _rec(index, name, subs)._replace(count=Obj(
            index, 0, "Number of mapped objects", UNSIGNED8, "rw", len(entries), 0,
            MAP_ENTRIES, False, "", "CiA 301: 0 (mapping off) to the entries it has"))
    subs = [(f"Mapped object {k}", UNSIGNED32, "ro", (i << 16) | (s << 8) | b)
            for k, (i, s, b) in enumerate(entries, 1)]
    return _rec(index, name, subs)


# --- the manufacturer's frame records: each PDO's fields as objects, bit widths as the DBC's ---
TRIGGER_FIELDS = (("seq", UNSIGNED8, 8), ("cycle", UNSIGNED8, 8), ("valve", UNSIGNED8, 3),
                  ("action", BOOLEAN, 1), ("lift", UNSIGNED16, 14),
                  ("rise_time", UNSIGNED16, 15), ("hold", UNSIGNED16, 15))
CONTROL_FIELDS = (("seq", UNSIGNED8, 8), ("reserved", UNSIGNED8, 7), ("fault_reset", BOOLEAN, 1))
STATUS_FIELDS = (("seq", UNSIGNED8, 8), ("state", UNSIGNED8, 4), ("fault_count", UNSIGNED8, 4),
                 ("fault_flags", UNSIGNED16, 16), ("following_error", INTEGER16, 16))
FEEDBACK_FIELDS = (("seq", UNSIGNED16, 16), ("encoder_counts", INTEGER24, 24),
                   ("current_measured", INTEGER16, 16), ("status_enabled", BOOLEAN, 1),
                   ("status_current_limited", BOOLEAN, 1),
                   ("status_voltage_limited", BOOLEAN, 1), ("status_fault", BOOLEAN, 1),
                   ("status_timeout_disabled", BOOLEAN, 1))
COMMAND_FIELDS = (("seq", UNSIGNED16, 16), ("current_command", INTEGER16, 16),
                  ("enable", BOOLEAN, 1), ("fault_reset", BOOLEAN, 1))
FRAME_RECORDS = {0x2400: ("LEG trigger", TRIGGER_FIELDS), 0x2401: ("Stamped control",
                 CONTROL_FIELDS), 0x2402: ("Controller status", STATUS_FIELDS),
                 0x2410: ("Drive feedback", FEEDBACK_FIELDS),
                 0x2411: ("Current command", COMMAND_FIELDS)}
# which PDO carries which record (PDO number -> record index) and its COB-ID in the EDS
RPDO_RECORDS = {2: (0x2400, "$NODEID+0x300"), 3: (0x2401, "$NODEID+0x400"),
                4: (0x2410, "$NODEID+0x500")}
# a TPDO's COB-ID has bit 30 set: no remote request (RTR) for it, which the device does not
# serve (CiA 301 7.5.2.36; with it clear, a master's RTR for TPDO1 went unanswered)
TPDO_RECORDS = {2: (0x2402, "$NODEID+0x40000280"), 3: (0x2411, "$NODEID+0x40000380")}


def _field_range(dtype: int, bits: int) -> tuple[int, int]:
    """What a field of `bits` bits holds (signed types two's complement)."""
    if dtype in (INTEGER8, INTEGER16, INTEGER24, INTEGER32):
        return -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    return 0, (1 << bits) - 1


def _frame_record(index: int) -> Rec:
    name, fields = FRAME_RECORDS[index]
    writable = index in (0x2400, 0x2401, 0x2410)
    subs = []
    for f, t, bits in fields:
        low, high = _field_range(t, bits) if writable else (None, None)
        if f == "reserved":  # bits no signal owns must be 0 (the DBC's rule)
            low = high = 0
        subs.append((f, t, "rw" if writable else "ro", 0, low, high, True,
                     "raw field, as the DBC signal of this name",
                     f"the field's {bits} bits in lvva.dbc" if writable else ""))
    return _rec(index, name, subs)


def record_field(index: int, sub: int, data: bytes) -> int:
    """Sub-object `sub` of frame record `index` as its PDO `data` carries it: the fields
    packed in sub order from bit 0 (CiA 301 PDO mapping, `_record_map`), a signed type's
    sign-extended."""
    at = 0
    for k, (_, dtype, bits) in enumerate(FRAME_RECORDS[index][1], 1):
        if k == sub:
            value = int.from_bytes(data, "little") >> at & ((1 << bits) - 1)
            signed = dtype in (INTEGER8, INTEGER16, INTEGER24, INTEGER32)
            return value - (1 << bits) if signed and value >> (bits - 1) else value
        at += bits
    raise KeyError((index, sub))


def _record_map(index: int) -> list[tuple[int, int, int]]:
    return [(index, k, bits) for k, (_, _, bits) in enumerate(FRAME_RECORDS[index][1], 1)]


class SiRange(NamedTuple):
    """What a drive accepts for one of its settings, in SI units, and why."""

    low: float
    high: float
    source: str


# The loop gains and current limits a drive takes, in SI: one table for the EDS's LowLimit
# and HighLimit (raw = SI / SCALE, below) and the gains file's bounds (controller/gains.py),
# which the master downloads into it (hil/canopen_master.py), so a file that loads is a
# configuration the drive takes. The velocity-loop design rule (tuning/design.py) is
# Vp = wv*m/kf, Vi = Vp*wv/r, Pp = wv/p, Aff = m/kf, with wv the velocity loop's crossover,
# r the PI zero ratio and p the position ratio (each 1-100); the actuators this drive runs
# reach 50-1e5 m/s^2 at 15 A (a valve slower than 50 m/s^2 cannot open 5 mm in 20 ms,
# bang-bang 4x/t^2), so m/kf = 1.5e-4-0.3 A s^2/m (the paper's 0.0084 and 0.0203); and wv lies
# between 2 pi 10 Hz (slower cannot follow a 10 ms opening) and 2 pi 500 Hz (a 3 kHz loop's
# delay and filter leave no phase beyond).
GAIN_RULE = "Vp = wv*m/kf with wv 2 pi (10-500) Hz, m/kf 1.5e-4-0.3 A s^2/m (objects.py)"
DRIVE_PEAK_A = 15.0  # the drive's clamp: the paper's 15 A supply (plant/drive.py, hil/setup.py)
LIMITS: dict[tuple[int, int], SiRange] = {
    (0x2110, 0): SiRange(0.1, DRIVE_PEAK_A, "0.1 A (the paper's holding currents are "
                         "0.04-0.1 A) to the drive's own clamp, 15 A (the paper's supply, to "
                         "which every valve setup clamps its peak: hil/setup.py), which the "
                         "firmware refuses more than (controller/device.py)"),
    (0x2111, 0): SiRange(0.1, DRIVE_PEAK_A, "as 0x2110, and at most the peak "
                         "(controller/device.py)"),
    (0x2112, 0): SiRange(1e-3, 60.0, "1 ms to a minute at the peak before the I2t fold-back "
                         "(Copley's I2t time; the shipped 1 s)"),
    (0x2381, 1): SiRange(5e-3, 1000.0, "Vp: " + GAIN_RULE + " gives 0.0094-940 A s/m; 0 is "
                         "no velocity loop (the valve sat at its stop), and above 1000 one "
                         "encoder count per tick is 3 A of noise: the valve chatters"),
    (0x2381, 2): SiRange(0.0, 3e6, "Vi = Vp*wv/r: 0 (no integrator) to 940 A s/m x 3142 /s"),
    (0x2382, 1): SiRange(0.5, 4000.0, "Pp = wv/p: 0.6-3142 1/s; 0 is no position loop; the "
                         "loop at its rate also needs Pp*T < 1 (controller/gains.py): 3000 1/s "
                         "at 3 kHz"),
    (0x2382, 2): SiRange(0.0, 2.0, "Vff: Copley's scale 16384 = 100 %; 0-200 %"),
    (0x2382, 3): SiRange(0.0, 0.3, "Aff = m/kf: 0 (none) to 0.3 A s^2/m (" + GAIN_RULE + ")"),
}
# EDS defaults inside the limits (the firmware puts its gains file's at start): the shipped
# exhaust gains' (controller/exhaust.yaml: Vp 7.93 A s/m, Pp 200 1/s)
SHIPPED_VP, SHIPPED_PP = 7_930_000, 200_000_000
CONSUMER_MAX = (0x7F << 16) | 0xFFFF
CONSUMER_SRC = "node-id 0-127 in bits 16-23 and 0-65535 ms (CiA 301; 0 ms: not consumed)"
HEARTBEAT_MIN_MS, HEARTBEAT_MAX_MS = 10, 500
WINDOW_SRC = "0-16383 counts: the trigger frame's largest lift (14 bits, 16.383 mm at 1 um)"
STROKE_SRC = ("the seat to the trigger frame's largest lift (14 bits, 16.383 mm); the maximum "
              "at most the valve's own position limit (its gains), which the firmware sets "
              "at start: more is refused (0x06090031), a minimum above the maximum too "
              "(0x06090036)")
# CiA 402 0x605A: 2 slow down on the quick stop ramp, then switch on disabled; 6 the same and
# stay in quick stop active. The ramp is the valve's close to its seat (the fault's slow
# profile), the safe state of a valve without a spring. Not: 0 (coast: the valve falls or is
# blown open), 1/5 (the slow-down ramp, 0x6084, which the firmware does not use), 3/7 and 4/8
# (at the current or voltage limit: lands the valve at full current)
QUICK_STOP_OPTIONS = (2, 6)
QUICK_STOP_DEFAULT = 6  # the firmware's reaction before 0x605A: held in quick stop active
SHIPPED_STROKE = 9200  # 0x607D sub 2 default: the shipped exhaust's position limit, counts


def _raw(key: tuple[int, int]) -> tuple[int, int]:
    """LowLimit, HighLimit of a scaled object: its SI range in raw units."""
    r = LIMITS[key]
    return round(r.low / SCALE[key]), round(r.high / SCALE[key])


def dictionary() -> list[Obj | Rec]:
    """Every object the firmware implements, in index order."""
    od: list[Obj | Rec] = [
        _var(0x1000, "Device type", UNSIGNED32, "ro", DEVICE_TYPE),
        _var(0x1001, "Error register", UNSIGNED8, "ro", 0, pdo=True),
        _rec(0x1003, "Pre-defined error field",
             [("Standard error field", UNSIGNED32, "ro", 0)] * ERROR_HISTORY, kind=0x8
             )._replace(count=Obj(
                 0x1003, 0, "Number of errors", UNSIGNED8, "rw", 0, 0, ERROR_HISTORY, False,
                 "errors in the field", "CiA 301: the count of errors kept (at most "
                 f"ERROR_HISTORY, {ERROR_HISTORY}); only 0 may be written, which clears it")),
        # CiA 301 mandatory where PDOs are synchronous: the SYNC the device consumes (0x80,
        # bit 30 clear: it produces none; read-only, the firmware's SYNC id is fixed).
        # Absent, a conformance tester's read got 0x06020000 (helper-40)
        _var(0x1005, "COB-ID SYNC", UNSIGNED32, "ro", BASE_ID[FrameKind.SYNC]),
        _var(0x1008, "Manufacturer device name", VISIBLE_STRING, "const",
             "ACJ-055-18 (lvvactl)"),
        # CiA 301 mandatory where EMCY is produced: its COB-ID (0x80 + node-id, valid; the
        # firmware's EMCY is always on, so read-only). Absent, a conformance tester's read
        # got 0x06020000 while EMCY went out on 0x92
        _var(0x1014, "COB-ID EMCY", UNSIGNED32, "ro", "$NODEID+0x80"),
        # the sequencer's heartbeat, and a free entry; not the drive's: the plant is no
        # CANopen node (its liveness frame is off the heartbeat ids), the firmware watches it
        # itself (controller/device.py)
        _rec(0x1016, "Consumer heartbeat time", [
            ("Consumer heartbeat time sequencer", UNSIGNED32, "rw", 0x20 << 16 | CONSUMER_MS,
             0, CONSUMER_MAX, False, "node-id << 16 | ms: node 0x20, 1000 ms", CONSUMER_SRC),
            ("Consumer heartbeat time 2", UNSIGNED32, "rw", 0, 0, CONSUMER_MAX, False,
             "node-id << 16 | ms; 0: none", CONSUMER_SRC)], kind=0x8),
        _var(0x1017, "Producer heartbeat time", UNSIGNED16, "rw", HEARTBEAT_MS,
             HEARTBEAT_MIN_MS, HEARTBEAT_MAX_MS, unit="ms",
             limits=f"{HEARTBEAT_MIN_MS} ms (a heartbeat every few control ticks would crowd "
             f"the bus) to {HEARTBEAT_MAX_MS} ms, half the peers' 1 s consumer time "
             "(PEER_TIMEOUT_S): one lost heartbeat does not end a run; 0 (none) would end it"),
        _rec(0x1018, "Identity object", [
            ("Vendor-ID", UNSIGNED32, "ro", VENDOR_ID),
            ("Product code", UNSIGNED32, "ro", PRODUCT_CODE),
            ("Revision number", UNSIGNED32, "ro", REVISION),
            ("Serial number", UNSIGNED32, "ro", 0, None, None, False, "the node-id, at start")]),
        _pdo_comm(0x1400, "$NODEID+0x200", 255, None),
        _pdo_comm(0x1401, RPDO_RECORDS[2][1], 255, None),
        _pdo_comm(0x1402, RPDO_RECORDS[3][1], 255, None),
        _pdo_comm(0x1403, RPDO_RECORDS[4][1], 255, None),
        _pdo_map(0x1600, "RPDO1 mapping parameter", [(0x6040, 0, 16)]),
        _pdo_map(0x1601, "RPDO2 mapping parameter", _record_map(0x2400)),
        _pdo_map(0x1602, "RPDO3 mapping parameter", _record_map(0x2401)),
        _pdo_map(0x1603, "RPDO4 mapping parameter", _record_map(0x2410)),
        _pdo_comm(0x1800, "$NODEID+0x40000180", 255, 20),
        _pdo_comm(0x1801, TPDO_RECORDS[2][1], 255, 0),
        _pdo_comm(0x1802, TPDO_RECORDS[3][1], 255, 0),
        _pdo_comm(0x1803, "$NODEID+0xC0000480", 255, 0),  # off until a master enables it
        _pdo_map(0x1A00, "TPDO1 mapping parameter", [(0x6041, 0, 16), (0x6061, 0, 8)]),
        _pdo_map(0x1A03, "TPDO4 mapping parameter", [(0x6064, 0, 32), (0x60F4, 0, 32)]),
        _pdo_map(0x1A01, "TPDO2 mapping parameter", _record_map(0x2402)),
        _pdo_map(0x1A02, "TPDO3 mapping parameter", _record_map(0x2411)),
        _var(0x2110, "User peak current limit", INTEGER16, "rw", 1500, *_raw((0x2110, 0)),
             unit="0.01 A", limits=LIMITS[(0x2110, 0)].source),
        _var(0x2111, "User continuous current limit", INTEGER16, "rw", 600,
             *_raw((0x2111, 0)), unit="0.01 A", limits=LIMITS[(0x2111, 0)].source),
        _var(0x2112, "Time at peak current", UNSIGNED16, "rw", 1000, *_raw((0x2112, 0)),
             unit="ms", limits=LIMITS[(0x2112, 0)].source),
        _var(0x2120, "Tracking error window", INTEGER32, "rw", 1000, 1, 16383,
             unit="counts; |following error| beyond it is the latched tracking-error fault",
             limits=WINDOW_SRC),
        _var(0x2183, "Latched faults", UNSIGNED32, "ro", 0, pdo=True,
             unit="bit 9 tracking error (Copley); 16 position limit, 17 feedback lost, "
             "18 drive fault, 19 heartbeat lost (departs: lvvactl's)"),
        _rec(0x2381, "Velocity loop gains", [
            ("Vp", UNSIGNED32, "rw", SHIPPED_VP, *_raw((0x2381, 1)), False,
             "1e-6 A s/m (departs: Copley's I16 has no SI scale); from the gains at start",
             LIMITS[(0x2381, 1)].source),
            ("Vi", UNSIGNED32, "rw", 0, *_raw((0x2381, 2)), False, "1e-3 A/m (departs, as Vp)",
             LIMITS[(0x2381, 2)].source)]),
        _rec(0x2382, "Position loop gains", [
            ("Pp", UNSIGNED32, "rw", SHIPPED_PP, *_raw((0x2382, 1)), False,
             "1e-6 1/s (departs, as Vp)",
             LIMITS[(0x2382, 1)].source),
            ("Vff", UNSIGNED32, "rw", 0, *_raw((0x2382, 2)), False,
             "1/16384 = 100 % (Copley's scale)", LIMITS[(0x2382, 2)].source),
            ("Aff", UNSIGNED32, "rw", 0, *_raw((0x2382, 3)), False,
             "1e-9 A s^2/m (departs, as Vp)", LIMITS[(0x2382, 3)].source)]),
        *(_frame_record(i) for i in sorted(FRAME_RECORDS)),
        _var(0x6040, "Controlword", UNSIGNED16, "rw", 0, 0, 0xFFFF, pdo=True,
             limits="any bit pattern: CiA 402's machine takes the commands it knows and "
             "ignores the rest"),
        _var(0x6041, "Statusword", UNSIGNED16, "ro", 0, pdo=True),
        _var(0x605A, "Quick stop option code", INTEGER16, "rw", QUICK_STOP_DEFAULT,
             min(QUICK_STOP_OPTIONS), max(QUICK_STOP_OPTIONS),
             unit="2: to switch on disabled once the valve is closed; 6: stay in quick stop "
             "active (the ramp: the valve's close to its seat)",
             limits="the codes the firmware has; 3-5 refused (0x06090030)"),
        _var(0x6060, "Modes of operation", INTEGER8, "rw", MODE_LEG_TRIGGER, -1, MODE_CSP,
             pdo=True, unit="1 profile position, 8 cyclic synchronous position, -1 LEG "
             "trigger (manufacturer-specific)",
             limits="the modes 0x6502 names (0 and 2-7 refused, 0x06090030: the firmware "
             "has no others)"),
        _var(0x6061, "Modes of operation display", INTEGER8, "ro", MODE_LEG_TRIGGER, pdo=True),
        _var(0x6064, "Position actual value", INTEGER32, "ro", 0, pdo=True,
             unit="encoder counts"),
        _var(0x6065, "Following error window", UNSIGNED32, "rw", 500, 0, 16383,
             unit="counts; beyond it statusword bit 13 (a warning, as on Copley drives)",
             limits=WINDOW_SRC),
        _var(0x6067, "Position window", UNSIGNED32, "rw", 20, 0, 16383,
             unit="counts; target reached inside it", limits=WINDOW_SRC),
        _var(0x6066, "Following error time out", UNSIGNED16, "rw", 0, 0, 60000,
             unit="ms; statusword bit 13 once outside 0x6065 longer than this",
             limits="0 (at once) to a minute, as 0x6068"),
        _var(0x6068, "Position window time", UNSIGNED16, "rw", 10, 0, 60000,
             unit="ms; target reached once inside 0x6067 this long (Copley's move done); "
             "10 ms assumed", limits="0 (at once) to a minute, as 0x2112"),
        _var(0x607A, "Target position", INTEGER32, "rw", 0, -16383, 16383, pdo=True,
             unit="encoder counts from the seat; a move goes at most to the software limits "
             "(0x607D), a target beyond them is clipped (CiA 402)",
             limits="the trigger frame's largest lift (14 bits, 16.383 mm) either side of the "
             "seat: below it, as a valve pressed into its seat reads (0x6064 -8), clipped to "
             "0x607D's minimum (a master's target = position actual was refused, helper-38)"),
        _rec(0x607D, "Software position limit", [
            ("Min position limit", INTEGER32, "rw", 0, 0, 16383, False, "encoder counts",
             STROKE_SRC),
            ("Max position limit", INTEGER32, "rw", SHIPPED_STROKE, 0, 16383, False,
             "encoder counts; at start the valve's position limit", STROKE_SRC)], kind=0x8),
        _var(0x6081, "Profile velocity", UNSIGNED32, "rw", 1000000, 1000, 100000000,
             unit="0.1 counts/s (Copley); the move's mean speed (departs: see README)",
             limits="0.1 mm/s (a 6 mm move in a minute) to 10 m/s (past any valve's speed; "
             "the paper's peak 0.86 m/s), at 1 um a count"),
        _var(0x6083, "Profile acceleration", UNSIGNED32, "rw", 100000, 1, 100000000,
             unit="10 counts/s^2 (Copley); stored, checked, unused (departs)",
             limits="1e-5 to 1000 m/s^2 at 1 um a count (an intake valve at 15 A: 740 m/s^2)"),
        _var(0x6084, "Profile deceleration", UNSIGNED32, "rw", 100000, 1, 100000000,
             unit="10 counts/s^2 (Copley); stored, checked, unused (departs)",
             limits="as 0x6083, the profile acceleration"),
        _var(0x60F4, "Following error actual value", INTEGER32, "ro", 0, pdo=True,
             unit="counts"),
        _rec(0x60C2, "Interpolation time period", [
            ("Interpolation time period value", UNSIGNED8, "rw", INTERPOLATION_DEFAULT[0], 1,
             255, False, "x 10^index s", "CiA 402: 1-255; the period a whole number of the "
             "loop's control periods (else 0x06090030)"),
            ("Interpolation time index", INTEGER8, "rw", INTERPOLATION_DEFAULT[1], -6, 0,
             False, "power of ten", "CiA 402: -128..63; -6 (us) to 0 (s) here: a period "
             "between one control period and 255 s")]),
        _var(0x6502, "Supported drive modes", UNSIGNED32, "ro", SUPPORTED_MODES),
    ]
    return sorted(od, key=lambda o: o.index)


def flat() -> dict[tuple[int, int], Obj]:
    """Every (index, sub) the firmware needs, sub 0 of arrays/records excluded (but a sub 0
    of its own, `Rec.count`)."""
    out: dict[tuple[int, int], Obj] = {}
    for o in dictionary():
        subs = (o.subs if o.count is None else (o.count, *o.subs)) if isinstance(o, Rec) \
            else (o,)
        for s in subs:
            out[(s.index, s.sub)] = s
    return out


# The loop gains the EDS serves, one place for the firmware, the master and the tuning sheet:
# (index, sub) -> (the controller's constant, the gains file's key)
GAIN_OBJECTS = {(0x2381, 1): ("vel_gain", "vel_gain_A_s_per_m"),
                (0x2381, 2): ("vel_int_gain", "vel_integrator_gain_A_per_m"),
                (0x2382, 1): ("pos_gain", "pos_gain_1_per_s"),
                (0x2382, 2): ("vel_ff", "vel_ff"),
                (0x2382, 3): ("acc_ff", "acc_ff_A_s2_per_m")}

# SI value of one raw unit of each scaled object (the firmware's and the master's conversion)
SCALE = {(0x2110, 0): 0.01, (0x2111, 0): 0.01, (0x2112, 0): 1e-3, (0x2381, 1): 1e-6,
         (0x2381, 2): 1e-3, (0x2382, 1): 1e-6, (0x2382, 2): 1 / 16384, (0x2382, 3): 1e-9}
