"""The CiA 402 drive state machine (IEC 61800-7-201), pure: controlword in, state out.

No bus, no time: the node (controller/device.py) feeds it the controlword a master writes
and the firmware's own events (a fault latched, the fault reaction done), and reads back the
state and the statusword. The valve moves only in OPERATION_ENABLED.

>>> m = Machine()
>>> m.state.name
'SWITCH_ON_DISABLED'
>>> [m.controlword(cw).name for cw in (0x06, 0x07, 0x0F)]
['READY_TO_SWITCH_ON', 'SWITCHED_ON', 'OPERATION_ENABLED']
>>> hex(m.statusword())
'0x237'
>>> m.fault().name, m.reaction_done().name, m.controlword(0x00).name, m.controlword(0x80).name
('FAULT_REACTION_ACTIVE', 'FAULT', 'FAULT', 'SWITCH_ON_DISABLED')
"""

from __future__ import annotations

from enum import IntEnum


class State(IntEnum):
    NOT_READY_TO_SWITCH_ON = 0
    SWITCH_ON_DISABLED = 1
    READY_TO_SWITCH_ON = 2
    SWITCHED_ON = 3
    OPERATION_ENABLED = 4
    QUICK_STOP_ACTIVE = 5
    FAULT_REACTION_ACTIVE = 6
    FAULT = 7


# statusword bits 0-6 of each state (CiA 402 table; bit 4 "voltage enabled" where the power
# stage is on, bit 5 "quick stop" = 1 when no quick stop is active)
_SW = {State.NOT_READY_TO_SWITCH_ON: 0x0000, State.SWITCH_ON_DISABLED: 0x0040,
       State.READY_TO_SWITCH_ON: 0x0021, State.SWITCHED_ON: 0x0033,
       State.OPERATION_ENABLED: 0x0037, State.QUICK_STOP_ACTIVE: 0x0017,
       State.FAULT_REACTION_ACTIVE: 0x001F, State.FAULT: 0x0008}
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_SETPOINT_ACK = 1 << 12
SW_FOLLOWING_ERROR = 1 << 13
CW_NEW_SETPOINT = 1 << 4
CW_FAULT_RESET = 1 << 7
CW_HALT = 1 << 8

_S = State


def command(cw: int) -> str | None:
    """The device control command a controlword encodes (CiA 402 table), bit 7 aside."""
    if cw & 0x82 == 0x00:
        return "disable_voltage"
    if cw & 0x86 == 0x02:
        return "quick_stop"
    if cw & 0x87 == 0x06:
        return "shutdown"
    if cw & 0x8F == 0x07:
        return "switch_on"
    if cw & 0x8F == 0x0F:
        return "enable_operation"
    return None  # bit 7 set: a fault reset, handled on its edge


_NEXT = {  # (state, command) -> state: the transitions 2-12 and 16 of CiA 402
    (_S.SWITCH_ON_DISABLED, "shutdown"): _S.READY_TO_SWITCH_ON,  # 2
    (_S.READY_TO_SWITCH_ON, "switch_on"): _S.SWITCHED_ON,  # 3
    (_S.READY_TO_SWITCH_ON, "enable_operation"): _S.OPERATION_ENABLED,  # 3 + 4
    (_S.SWITCHED_ON, "enable_operation"): _S.OPERATION_ENABLED,  # 4
    (_S.OPERATION_ENABLED, "switch_on"): _S.SWITCHED_ON,  # 5
    (_S.SWITCHED_ON, "shutdown"): _S.READY_TO_SWITCH_ON,  # 6
    (_S.READY_TO_SWITCH_ON, "disable_voltage"): _S.SWITCH_ON_DISABLED,  # 7
    (_S.READY_TO_SWITCH_ON, "quick_stop"): _S.SWITCH_ON_DISABLED,  # 7
    (_S.OPERATION_ENABLED, "shutdown"): _S.READY_TO_SWITCH_ON,  # 8
    (_S.OPERATION_ENABLED, "disable_voltage"): _S.SWITCH_ON_DISABLED,  # 9
    (_S.SWITCHED_ON, "disable_voltage"): _S.SWITCH_ON_DISABLED,  # 10
    (_S.SWITCHED_ON, "quick_stop"): _S.SWITCH_ON_DISABLED,  # 10
    (_S.OPERATION_ENABLED, "quick_stop"): _S.QUICK_STOP_ACTIVE,  # 11
    (_S.QUICK_STOP_ACTIVE, "disable_voltage"): _S.SWITCH_ON_DISABLED,  # 12
    (_S.QUICK_STOP_ACTIVE, "enable_operation"): _S.OPERATION_ENABLED,  # 16 (option code 5-8)
}
STAY_IN_QUICK_STOP = frozenset({5, 6, 7, 8})  # 0x605A codes that stay in quick stop active


class Machine:
    """One drive's state. `controlword()` applies a master's write; `fault()` and
    `reaction_done()` are the firmware's events (a latched fault; the valve is seated)."""

    def __init__(self, enabled: bool = False) -> None:
        """`enabled`: start in OPERATION_ENABLED (as if a master had walked it there before
        the run: what lvvactl's own sequencer expects); else SWITCH_ON_DISABLED (after the
        automatic transition 1 from NOT_READY_TO_SWITCH_ON at power-on)."""
        self.state = _S.OPERATION_ENABLED if enabled else _S.SWITCH_ON_DISABLED
        self.last_cw = 0x0F if enabled else 0
        self.resets = 0  # fault resets taken (bit 7 edges in FAULT)
        self.quick_stop_option = 6  # 0x605A, as the device last set it

    def controlword(self, cw: int) -> State:
        """Apply a written controlword; returns the new state. A fault reset is the rising
        edge of bit 7 in FAULT (transition 15); in FAULT_REACTION_ACTIVE nothing is taken."""
        rising = cw & CW_FAULT_RESET and not self.last_cw & CW_FAULT_RESET
        self.last_cw = cw
        if self.state is _S.FAULT:
            if rising:
                self.state = _S.SWITCH_ON_DISABLED
                self.resets += 1
            return self.state
        if self.state is _S.FAULT_REACTION_ACTIVE:
            return self.state
        cmd = command(cw)
        if self.state is _S.QUICK_STOP_ACTIVE and cmd == "enable_operation" and \
                self.quick_stop_option not in STAY_IN_QUICK_STOP:
            return self.state  # transition 16 exists only for the codes that stay there
        if cmd is not None:
            self.state = _NEXT.get((self.state, cmd), self.state)
        return self.state

    def quick_stop_done(self) -> State:
        """The quick stop's ramp is over (the valve closed on its seat): with an option code
        that does not stay in QUICK_STOP_ACTIVE, SWITCH_ON_DISABLED (transition 12)."""
        if self.state is _S.QUICK_STOP_ACTIVE and \
                self.quick_stop_option not in STAY_IN_QUICK_STOP:
            self.state = _S.SWITCH_ON_DISABLED
        return self.state

    def fault(self) -> State:
        """A fault was latched: FAULT_REACTION_ACTIVE (transition 13) from any state."""
        if self.state is not _S.FAULT:
            self.state = _S.FAULT_REACTION_ACTIVE
        return self.state

    def reaction_done(self) -> State:
        """The fault reaction (the safe close) is over: FAULT (transition 14)."""
        if self.state is _S.FAULT_REACTION_ACTIVE:
            self.state = _S.FAULT
        return self.state

    @property
    def enabled(self) -> bool:
        """The valve may move (only in OPERATION_ENABLED)."""
        return self.state is _S.OPERATION_ENABLED

    def statusword(self, extra: int = 0) -> int:
        """Bits 0-6 of the state, remote (bit 9, the drive is run over CAN), and `extra`
        (the mode-specific bits 10, 12, 13)."""
        return _SW[self.state] | SW_REMOTE | extra
