"""The LVVA bus protocol: one DBC (`lvva.dbc`), typed frames over it, sequence tracking.

The controller and the plant meet only here. Import what you need from the submodules:
`lvvactl.protocol.frames` (encode/decode, quantisation constants) and
`lvvactl.protocol.sequence` (lost / repeated / stale counters).
"""

from lvvactl.protocol.frames import (
    ControllerState,
    Decoded,
    DriveStatus,
    FrameKind,
    FrameValueError,
    NmtState,
    Rejected,
    TriggerAction,
    decode,
    encode_command,
    encode_feedback,
    encode_heartbeat,
    encode_status,
    encode_sync,
    encode_trigger,
    quantize,
    quantize_current,
)
from lvvactl.protocol.sequence import SeqResult, SequenceTracker, SeqVerdict

__all__ = [
    "ControllerState", "Decoded", "DriveStatus", "FrameKind", "FrameValueError", "NmtState",
    "Rejected", "SeqResult", "SeqVerdict", "SequenceTracker", "TriggerAction", "decode",
    "encode_command", "encode_feedback", "encode_heartbeat", "encode_status", "encode_sync",
    "encode_trigger", "quantize", "quantize_current",
]
