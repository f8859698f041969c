"""The protocol's names and numbers: frame kinds and ids, node ids, states, actions.

The one place each is defined. It imports nothing heavy (no cantools), so the compiled
controller can take its mode and action numbers from here; `frames` re-exports all of it.

>>> frame_kind_of(0x512), frame_kind_of(0x192), heartbeat_node(0x711), heartbeat_node(0x782)
(<FrameKind.FEEDBACK: 'feedback'>, <FrameKind.STATUSWORD: 'statusword'>, 17, 130)
"""

from __future__ import annotations

from enum import IntEnum, IntFlag, StrEnum

VALVE_NODES = (1, 2, 3, 4)  # 1 intake-A, 2 exhaust-A, 3 intake-B, 4 exhaust-B
SEQUENCER_NODE_ID = 0x20
NODE_ID_MAX = 0x7F  # CANopen node ids are 1..127
COUNTER_MODULO = 256  # the 8-bit counters: status and trigger seq, cycle, sync
# Feedback and command carry the control tick modulo 65536 (their 16-bit seq): the freshness
# window a drive checks a command against, 256 times longer than an 8-bit counter's.
TICK_MODULO = 1 << 16


class FrameKind(StrEnum):
    SYNC = "sync"
    FEEDBACK = "feedback"  # plant's drive -> controller N: its RPDO4, 0x500 + N
    COMMAND = "command"  # controller N -> plant's drive: its TPDO3, 0x380 + N
    STATUSWORD = "statusword"  # controller node N: TPDO1 0x180 + N, CiA 402 statusword, mode
    CONTROLWORD = "controlword"  # master -> controller: RPDO1 0x200 + N, CiA 402 controlword
    STATUS = "status"  # controller -> sequencer: TPDO2 0x280 + N
    TRIGGER = "trigger"  # sequencer -> controller: RPDO2 0x300 + N
    CONTROL = "control"  # sequencer -> controller: RPDO3 0x400 + N, stamped fault reset
    EMCY = "emcy"  # controller -> any: 0x080 + N, CiA 301 emergency
    SDO_TX = "sdo_tx"  # controller (SDO server) -> client: 0x580 + N
    SDO_RX = "sdo_rx"  # client -> controller: 0x600 + N
    HEARTBEAT = "heartbeat"  # a CANopen node, 0x700 + node-id; a plant's drive, 0x780 + valve


# The id plan. The valve's controller (the drive firmware lvvactl emulates) is CANopen node
# N = 0x10 + n and every frame it sends or takes is on its own node-id's slots, the fast inner
# link to the plant too: the feedback is its RPDO4, the current command its TPDO3, both at
# their CiA 301 default COB-IDs. The plant (the drive's power stage and the valve) is no
# CANopen node (issue 21: posing as node n with a heartbeat and a TPDO1 but no NMT slave and
# no SDO server, canopen's scanner listed it first and a master's identity read of it timed
# out), so it sends nothing a scanner reads as a node's (heartbeats 0x701-0x77F, SDO answers,
# TPDOs, EMCY): its liveness frame, the heartbeat's layout, is on 0x780 + valve, which CiA
# 301 keeps out of every node's use. BASE_ID[kind] + valve is a frame's id.
CONTROLLER_OFFSET = 0x10
# A plant's drive's id in the heartbeat consumers (nmt.PeerWatch) and on the bus (0x700 + it):
# past the CANopen node-ids 1..127, so no node's heartbeat is ever taken for a drive's
DRIVE_OFFSET = 0x80
VALVE_MAX = 0x0F  # valve numbers 1..15 keep the controllers' ids 0x11..0x1F below the sequencer
_FUNCTION = {FrameKind.SYNC: 0x080, FrameKind.FEEDBACK: 0x500, FrameKind.COMMAND: 0x380,
             FrameKind.STATUSWORD: 0x180, FrameKind.CONTROLWORD: 0x200,
             FrameKind.STATUS: 0x280, FrameKind.TRIGGER: 0x300, FrameKind.CONTROL: 0x400,
             FrameKind.EMCY: 0x080, FrameKind.SDO_TX: 0x580, FrameKind.SDO_RX: 0x600,
             FrameKind.HEARTBEAT: 0x700}
# every kind but SYNC (the master's) and the heartbeats (each sender's own) is on a
# controller's node-id
CONTROLLER_KINDS = frozenset(FrameKind) - {FrameKind.SYNC, FrameKind.HEARTBEAT}
BASE_ID = {k: f + (CONTROLLER_OFFSET if k in CONTROLLER_KINDS else 0)
           for k, f in _FUNCTION.items()}
EMCY_BASE = 0x080  # EMCY 0x080 + node-id (CiA 301)
SDO_TX_BASE, SDO_RX_BASE = 0x580, 0x600  # server -> client, client -> server
NMT_ID = 0x000


def controller_node_id(valve: int) -> int:
    """CANopen node-id of the controller of `valve` (its heartbeat id is 0x700 + this)."""
    return CONTROLLER_OFFSET + valve


def drive_id(valve: int) -> int:
    """The id of `valve`'s drive in the plant (its liveness frame is 0x700 + this): not a
    CANopen node-id, which the plant is not."""
    return DRIVE_OFFSET + valve


def _heartbeat_key(n: int) -> bool:
    return 1 <= n <= NODE_ID_MAX or DRIVE_OFFSET < n <= DRIVE_OFFSET + VALVE_MAX


def frame_kind_of(frame_id: int) -> FrameKind | None:
    """The kind an 11-bit id falls in by the id plan, or None."""
    for kind in sorted(BASE_ID, key=BASE_ID.get, reverse=True):
        n = frame_id - BASE_ID[kind]
        if kind is FrameKind.HEARTBEAT and _heartbeat_key(n):
            return kind
        if kind not in (FrameKind.HEARTBEAT, FrameKind.SYNC) and 0 < n <= VALVE_MAX:
            return kind
    return FrameKind.SYNC if frame_id == BASE_ID[FrameKind.SYNC] else None


def heartbeat_node(frame_id: int) -> int | None:
    """The node id a heartbeat id belongs to (0x701..0x77F; a plant's drive's, 0x781..0x78F),
    or None for any other id."""
    n = frame_id - BASE_ID[FrameKind.HEARTBEAT]
    return n if _heartbeat_key(n) else None


class DriveStatus(IntFlag):
    """Drive status bits; bit k is DBC signal `status_<name>` at start bit 56 + k."""

    ENABLED = 1
    CURRENT_LIMITED = 2
    VOLTAGE_LIMITED = 4
    FAULT = 8
    TIMEOUT_DISABLED = 16


class ControllerState(IntEnum):
    """The valve controller's mode: the status frame's `state` and the controller's MODE."""

    SEATED = 0  # idle, valve on its seat
    OPENING = 1
    OPEN = 2
    CLOSING = 3
    FAULT = 4


class TriggerAction(IntEnum):
    """A LEG trigger's `action`, on the bus and inside the controller alike."""

    CLOSE = 0
    OPEN = 1


class NmtState(IntEnum):
    BOOT_UP = 0
    STOPPED = 4
    OPERATIONAL = 5
    PRE_OPERATIONAL = 0x7F
