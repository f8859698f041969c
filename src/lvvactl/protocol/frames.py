"""Encode and decode LVVA frames as python-can messages, over the shipped DBC.

Encoding raises `FrameValueError` for a value outside the DBC's [min, max] (it never clamps
or wraps), except the counters `seq`, `cycle` and `sync_counter`, which are modular by design
and taken modulo their field (2**16 for the feedback and command `seq`, 2**8 elsewhere).
Decoding never raises: a frame that is not ours, has the wrong length, sets a bit no signal
owns or carries an out-of-range value comes back as `Rejected` with a reason, so a node can
count and drop it. Quantisation constants (`CURRENT_LSB_A`, ...) are read from the DBC on first use.

>>> kind, node, sig = decode(encode_command(1, seq=7, current_A=1.2345, enable=True))
>>> kind, node, sig["current_command"], sig["enable"]
(<FrameKind.COMMAND: 'command'>, 1, 1.234, True)
"""

from __future__ import annotations

import math
from enum import IntEnum
from functools import cache
from importlib.resources import files
from numbers import Integral
from typing import Any, NamedTuple

import can
import cantools
from cantools.database.can import Database, Signal
from cantools.database.can import Message as DbcMessage

from lvvactl.errors import LvvaError
from lvvactl.protocol.enums import (  # noqa: F401  (re-exported: frames is the protocol's face)
    BASE_ID,
    COUNTER_MODULO,
    NODE_ID_MAX,
    SEQUENCER_NODE_ID,
    TICK_MODULO,
    VALVE_NODES,
    ControllerState,
    DriveStatus,
    FrameKind,
    NmtState,
    TriggerAction,
    controller_node_id,
    drive_id,
    frame_kind_of,
    heartbeat_node,
)

_STEMS = {"SYNC": FrameKind.SYNC, "DRIVE_FEEDBACK": FrameKind.FEEDBACK,
          "CURRENT_COMMAND": FrameKind.COMMAND, "CONTROLLER_STATUS": FrameKind.STATUS,
          "LEG_TRIGGER": FrameKind.TRIGGER, "STAMPED_CONTROL": FrameKind.CONTROL,
          "STATUSWORD": FrameKind.STATUSWORD, "CONTROLWORD": FrameKind.CONTROLWORD,
          "EMCY": FrameKind.EMCY, "SDO_TX": FrameKind.SDO_TX, "SDO_RX": FrameKind.SDO_RX,
          "HEARTBEAT": FrameKind.HEARTBEAT}
_ALL_STATUS = sum(DriveStatus)


_ENUMS: dict[str, type[IntEnum]] = {"state": ControllerState, "action": TriggerAction,
                                    "nmt_state": NmtState}
_COUNTERS = ("seq", "cycle", "sync_counter", "fault_count")


class FrameValueError(LvvaError, ValueError):
    """A value cannot be put in a frame: outside the DBC range, not finite, unknown node."""


class Decoded(NamedTuple):
    kind: FrameKind
    node: int  # valve node 1..4, the node-id for a heartbeat, 0 for SYNC
    signals: dict[str, Any]  # DBC names; status bits folded into `drive_status`


class Rejected(NamedTuple):
    arbitration_id: int
    reason: str  # one of REJECT_REASONS
    detail: str


REJECT_REASONS = ("error_frame", "remote_frame", "extended_id", "fd_frame", "unknown_id",
                  "wrong_length", "out_of_range", "node_mismatch")


@cache
def database() -> Database:
    """The LVVA DBC, parsed once."""
    text = files("lvvactl.protocol").joinpath("lvva.dbc").read_text(encoding="utf-8")
    return cantools.database.load_string(text, database_format="dbc", strict=True)


@cache
def _by_id() -> dict[int, tuple[FrameKind, int, DbcMessage]]:
    table = {}
    for m in database().messages:
        # the name says the kind: SYNC, DRIVE_FEEDBACK_1, HEARTBEAT_CTRL_2, HEARTBEAT_SEQUENCER
        kind = next(k for stem, k in _STEMS.items() if m.name.split("_")[0] == stem
                    or m.name.startswith(stem + "_"))
        table[m.frame_id] = (kind, m.frame_id - BASE_ID[kind], m)
    return table


def frame_id(kind: FrameKind, node: int = 0) -> int:
    """Arbitration id of a frame; raises FrameValueError if the DBC has no such frame."""
    fid = BASE_ID[kind] + node
    if fid not in _by_id() or _by_id()[fid][0] is not kind:
        raise FrameValueError(f"no {kind} frame for node {node} in the DBC")
    return fid


def signal(kind: FrameKind, name: str) -> Signal:
    """The DBC definition of a signal (identical for every node of a kind)."""
    node = {FrameKind.SYNC: 0, FrameKind.HEARTBEAT: 1}.get(kind, VALVE_NODES[0])
    return _by_id()[frame_id(kind, node)][2].get_signal_by_name(name)


def quantize(kind: FrameKind, name: str, value: float) -> float:
    """`value` as a receiver decodes it after the round trip; raises FrameValueError if out of
    range. The in-process loop uses this to match the CAN path sample for sample."""
    sig = signal(kind, name)
    _check(sig, value)
    return sig.conversion.raw_to_scaled(sig.conversion.numeric_scaled_to_raw(value))


def quantize_current(current_A: float) -> float:
    """A current command as the drive receives it (A)."""
    return quantize(FrameKind.COMMAND, "current_command", current_A)


_CONSTANTS = {  # module attributes read from the DBC on first access (PEP 562)
    "CURRENT_LSB_A": (FrameKind.COMMAND, "current_command", "scale"),
    "CURRENT_MIN_A": (FrameKind.COMMAND, "current_command", "minimum"),
    "CURRENT_MAX_A": (FrameKind.COMMAND, "current_command", "maximum"),
    "LIFT_LSB_M": (FrameKind.TRIGGER, "lift", "scale"),
    "LIFT_MAX_M": (FrameKind.TRIGGER, "lift", "maximum"),
    "TIME_LSB_S": (FrameKind.TRIGGER, "rise_time", "scale"),
    "TIME_MAX_S": (FrameKind.TRIGGER, "rise_time", "maximum"),
    "FOLLOWING_ERROR_LSB_M": (FrameKind.STATUS, "following_error", "scale"),
    "FOLLOWING_ERROR_MIN_M": (FrameKind.STATUS, "following_error", "minimum"),
    "FOLLOWING_ERROR_MAX_M": (FrameKind.STATUS, "following_error", "maximum"),
}


def __getattr__(name: str) -> float:
    if name not in _CONSTANTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    kind, sig_name, attr = _CONSTANTS[name]
    sig = signal(kind, sig_name)
    return float(sig.scale if attr == "scale" else getattr(sig, attr))


def _check(sig: Signal, value: float) -> None:
    if not math.isfinite(value):
        raise FrameValueError(f"{sig.name} = {value} is not finite")
    tol = abs(sig.scale) * 1e-6  # the same slack as cantools' own range check
    if not sig.minimum - tol <= value <= sig.maximum + tol:
        raise FrameValueError(f"{sig.name} = {value} {sig.unit or ''} outside the DBC range "
                              f"[{sig.minimum}, {sig.maximum}]")


def _encode(kind: FrameKind, node: int, values: dict[str, Any]) -> can.Message:
    dbc_msg = _by_id()[frame_id(kind, node)][2]
    raw: dict[str, int | float] = {}
    for sig in dbc_msg.signals:
        value = values[sig.name]
        # bools, enums and numpy integers are Integral; anything else is taken as a float
        value = int(value) if isinstance(value, Integral) else float(value)
        if sig.name in _COUNTERS:
            if not isinstance(value, int) or value < 0:
                raise FrameValueError(f"{sig.name} = {value} is not a non-negative integer")
            value %= 1 << sig.length
        elif sig.choices and value not in sig.choices:
            raise FrameValueError(f"{sig.name} = {value!r} is not one of {dict(sig.choices)}")
        _check(sig, value)
        raw[sig.name] = value
    data = dbc_msg.encode(raw, scaling=True, strict=True)
    return can.Message(arbitration_id=dbc_msg.frame_id, data=data, is_extended_id=False)


def encode_sync(counter: int) -> can.Message:
    return _encode(FrameKind.SYNC, 0, {"sync_counter": counter})


def encode_feedback(node: int, seq: int, counts: int, current_A: float,
                    status: DriveStatus | int = 0) -> can.Message:
    if int(status) & ~_ALL_STATUS:
        raise FrameValueError(f"drive status {int(status):#x} has undefined bits")
    status = DriveStatus(status)
    values: dict[str, Any] = {"seq": seq, "encoder_counts": counts, "current_measured": current_A}
    values.update({f"status_{f.name.lower()}": bool(status & f) for f in DriveStatus})
    return _encode(FrameKind.FEEDBACK, node, values)


def encode_command(node: int, seq: int, current_A: float, enable: bool,
                   fault_reset: bool = False) -> can.Message:
    return _encode(FrameKind.COMMAND, node, {"seq": seq, "current_command": current_A,
                                             "enable": enable, "fault_reset": fault_reset})


def encode_status(node: int, seq: int, state: ControllerState, fault_flags: int = 0,
                  following_error_m: float = 0.0, fault_count: int = 0) -> can.Message:
    return _encode(FrameKind.STATUS, node, {"seq": seq, "state": state,
                                            "fault_flags": fault_flags,
                                            "following_error": following_error_m,
                                            "fault_count": fault_count})


def encode_trigger(node: int, seq: int, action: TriggerAction, lift_m: float = 0.0,
                   rise_time_s: float = 0.0, hold_s: float = 0.0,
                   cycle: int = 0) -> can.Message:
    return _encode(FrameKind.TRIGGER, node, {"seq": seq, "cycle": cycle, "valve": node,
                                             "action": action, "lift": lift_m,
                                             "rise_time": rise_time_s, "hold": hold_s})


def trigger_as_carried(lift_m: float, rise_time_s: float, hold_s: float
                       ) -> tuple[float, float, float]:
    """(lift, rise, hold) as a trigger frame carries them to the firmware: each quantised to
    its signal's step and decoded as the controller decodes it. The in-process loop takes
    its triggers through this, so it plans from the very numbers the bus delivers (a rise of
    16.39 ms arrives as 1639 x 10 us = 0.016390000000000002 s: planned from the YAML's
    0.01639 instead, the two loops' references differed in the last bit and, at a mode
    switch, a tick apart). Values no frame can carry (a tuning proof's 1 s hold, which only
    the compiled loop runs) are returned as they are."""
    try:
        d = decode(encode_trigger(VALVE_NODES[0], 0, TriggerAction.OPEN, lift_m, rise_time_s,
                                  hold_s))
    except FrameValueError:
        return lift_m, rise_time_s, hold_s
    if isinstance(d, Rejected):
        return lift_m, rise_time_s, hold_s
    s = d.signals
    return s["lift"], s["rise_time"], s["hold"]


def encode_control(node: int, seq: int, fault_reset: bool) -> can.Message:
    """The controlword to valve `node`'s controller (bit 7: fault reset), taking effect at the
    tick `seq` names (mod 256), as a trigger does."""
    return _encode(FrameKind.CONTROL, node, {"seq": seq, "fault_reset": fault_reset})


def encode_heartbeat(node_id: int, state: NmtState) -> can.Message:
    return _encode(FrameKind.HEARTBEAT, node_id, {"nmt_state": state})


def decode(msg: can.Message) -> Decoded | Rejected:
    """Decode one frame, or say why it is not a valid LVVA frame."""
    fid = msg.arbitration_id
    for flag, reason in ((msg.is_error_frame, "error_frame"), (msg.is_remote_frame,
                         "remote_frame"), (msg.is_extended_id, "extended_id"),
                         (msg.is_fd, "fd_frame")):
        if flag:
            return Rejected(fid, reason, f"0x{fid:X}: {reason.replace('_', ' ')}")
    entry = _by_id().get(fid)
    if entry is None:
        return Rejected(fid, "unknown_id", f"0x{fid:03X} is not in the DBC")
    kind, node, dbc_msg = entry
    if len(msg.data) != dbc_msg.length:
        return Rejected(fid, "wrong_length",
                        f"{dbc_msg.name}: {len(msg.data)} bytes, expected {dbc_msg.length}")
    stray = int.from_bytes(bytes(msg.data), "little") & ~_used_bits(fid)
    if stray:
        return Rejected(fid, "out_of_range", f"{dbc_msg.name}: reserved bits {stray:#x} set")
    raw = dbc_msg.decode(bytes(msg.data), decode_choices=False, scaling=False)
    out: dict[str, Any] = {}
    for sig in dbc_msg.signals:
        value = sig.conversion.raw_to_scaled(raw[sig.name], decode_choices=False)
        try:
            _check(sig, value)
            if sig.choices and raw[sig.name] not in sig.choices:
                raise FrameValueError(f"{sig.name} = {raw[sig.name]} is not a defined choice")
        except FrameValueError as exc:
            return Rejected(fid, "out_of_range", f"{dbc_msg.name}: {exc}")
        if sig.name in _ENUMS:
            value = _ENUMS[sig.name](raw[sig.name])
        elif sig.length == 1:
            value = bool(value)
        out[sig.name] = value
    if kind is FrameKind.TRIGGER and out["valve"] != node:
        return Rejected(fid, "node_mismatch", f"{dbc_msg.name}: valve field {out['valve']}")
    if kind is FrameKind.FEEDBACK:
        status = DriveStatus(0)
        for f in DriveStatus:
            if out.pop(f"status_{f.name.lower()}"):
                status |= f
        out["drive_status"] = status
    return Decoded(kind, node, out)


@cache
def _used_bits(frame_id: int) -> int:
    """The bits of a frame some signal owns (little-endian, bit k of the data as an integer);
    the rest are reserved and must be 0."""
    mask = 0
    for sig in _by_id()[frame_id][2].signals:
        mask |= ((1 << sig.length) - 1) << sig.start
    return mask


def known_ids() -> frozenset[int]:
    """Every identifier the DBC defines."""
    return frozenset(_by_id())
