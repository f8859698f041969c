"""Fault flags the controller latches, each with its remedy (reported in the status frame)."""

from __future__ import annotations

FOLLOWING_ERROR = 1 << 0
"""|x_ref - x| exceeded following_error_limit_m. Remedy: check the gains, the current limit
and the load; lengthen the rise time. The valve is brought to its seat and held."""
FEEDBACK_LOST = 1 << 1
"""No fresh encoder feedback for feedback_timeout_s. Remedy: check the bus and the drive.
Current command is zero while there is no feedback; when it returns the valve is closed from
where it is along the fault's profile and held seated."""
POSITION_LIMIT = 1 << 2
"""Position beyond position_limit_m. Remedy: check the trigger's lift and the encoder zero."""
TRIGGER_REJECTED = 1 << 3
"""A trigger asked for a lift beyond position_limit_m or a non-positive rise time; it was
ignored. Remedy: correct the sequence."""
CURRENT_FOLDBACK = 1 << 4
"""Warning, not latched: the I²t limiter folded the current back to the continuous limit."""
DRIVE_FAULT = 1 << 5
"""The drive reports itself disabled (its command timeout: commands stopped arriving, e.g. a
restarted controller, or feedback lost so long that no command answered). The controller
re-enables a drive disabled by that timeout with its next commands (their cause is gone), so
the valve is closed along the fault's profile and held seated. Remedy: a fault reset."""
HEARTBEAT_LOST = 1 << 6
"""A peer in the consumer heartbeat list (object 0x1016: the sequencer; and the valve's drive,
whose liveness frame the firmware watches itself, the plant being no CANopen node) was
heard and then went silent for longer than its consumer time (real time; lockstep ends the run
instead). Remedy: check that node and the bus; a fault reset once it is heard again."""

LATCHING = FOLLOWING_ERROR | FEEDBACK_LOST | POSITION_LIMIT | DRIVE_FAULT | HEARTBEAT_LOST
"""Every fault ends in FAULT mode: the valve closed along the fault's slow profile
(fault_close_time_s) and held seated; only a fault reset (`cascade.reset`) clears it, once
seated. Triggers are refused in FAULT."""

NAMES = {
    FOLLOWING_ERROR: "following_error",
    FEEDBACK_LOST: "feedback_lost",
    POSITION_LIMIT: "position_limit",
    TRIGGER_REJECTED: "trigger_rejected",
    CURRENT_FOLDBACK: "current_foldback",
    DRIVE_FAULT: "drive_fault",
    HEARTBEAT_LOST: "heartbeat_lost",
}


def describe(flags: int) -> list[str]:
    """Names of the flags set in ``flags``."""
    return [name for bit, name in NAMES.items() if flags & bit]
