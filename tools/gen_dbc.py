"""Write src/lvvactl/protocol/lvva.dbc from the frame table below.

The committed DBC is the source of truth; this script only saves typing the four copies of each
per-node message. Edit the table, run `python tools/gen_dbc.py`, and commit both. `--check`
exits 1 when the committed file differs from what the table gives (tests/test_protocol.py runs
it).
"""

from __future__ import annotations

import sys
from pathlib import Path

from generated_file import generator_main  # tools/, beside this script

from lvvactl.protocol.enums import (
    BASE_ID,
    SEQUENCER_NODE_ID,
    controller_node_id,
    drive_id,
)
from lvvactl.protocol.enums import FrameKind as FK

DBC_PATH = Path(__file__).resolve().parents[1] / "src" / "lvvactl" / "protocol" / "lvva.dbc"
VALVES = (1, 2, 3, 4)
VALVE_NAMES = {1: "intake-A", 2: "exhaust-A", 3: "intake-B", 4: "exhaust-B"}
NODES = ["DRIVE_1", "DRIVE_2", "DRIVE_3", "DRIVE_4", "CTRL_1", "CTRL_2", "CTRL_3", "CTRL_4",
         "SEQUENCER", "HARNESS", "RECORDER"]

# (name, start, length, signed, scale, min, max, unit, comment, choices)
Sig = tuple[str, int, int, bool, str, str, str, str, str, dict[int, str] | None]

SEQ: Sig = ("seq", 0, 8, False, "1", "0", "255", "",
            "Sender's frame counter, modulo 256.", None)
# The cyclic pair carries a 16-bit counter: the control tick modulo 65536. A command echoes the
# feedback's, and a drive takes a command only for the tick it answers, so a replayed command
# matches only 65536 ticks later (22 s at 3 kHz, not the 85 ms an 8-bit counter gives).
SEQ16: Sig = ("seq", 0, 16, False, "1", "0", "65535", "",
              "Control tick modulo 65536 (a command echoes the seq of the feedback it answers).",
              None)
NMT = {0: "boot_up", 4: "stopped", 5: "operational", 127: "pre_operational"}

FEEDBACK: list[Sig] = [
    SEQ16,
    ("encoder_counts", 16, 24, True, "1", "-8388608", "8388607", "counts",
     "Linear encoder position, counts from the seat.", None),
    ("current_measured", 40, 16, True, "0.001", "-20", "20", "A",
     "Coil current measured by the drive (ACJ-055-18 peak 18 A).", None),
    ("status_enabled", 56, 1, False, "1", "0", "1", "", "Power stage enabled.", None),
    ("status_current_limited", 57, 1, False, "1", "0", "1", "",
     "Current limiter active this period.", None),
    ("status_voltage_limited", 58, 1, False, "1", "0", "1", "",
     "Output voltage at the supply rail this period.", None),
    ("status_fault", 59, 1, False, "1", "0", "1", "", "Drive fault latched.", None),
    ("status_timeout_disabled", 60, 1, False, "1", "0", "1", "",
     "Drive disabled itself: commands stopped arriving.", None),
]
COMMAND: list[Sig] = [
    SEQ16,
    ("current_command", 16, 16, True, "0.001", "-20", "20", "A",
     "Current set-point for the drive's current loop.", None),
    ("enable", 32, 1, False, "1", "0", "1", "", "Enable the power stage.", None),
    ("fault_reset", 33, 1, False, "1", "0", "1", "",
     "Clear a latched drive fault (like CiA 402 controlword bit 7).", None),
]
STATUS: list[Sig] = [
    SEQ,
    ("state", 8, 4, False, "1", "0", "4", "", "Valve state machine.",
     {0: "seated", 1: "opening", 2: "open", 3: "closing", 4: "fault"}),
    ("fault_count", 12, 4, False, "1", "0", "15", "",
     "Faults latched so far, modulo 16: a fault shows even if the status between was missed.",
     None),
    ("fault_flags", 16, 16, False, "1", "0", "65535", "",
     "Controller fault bits; meaning documented in lvvactl.controller.", None),
    ("following_error", 32, 16, True, "1e-06", "-0.032768", "0.032767", "m",
     "Position set-point minus measured position.", None),
]
TRIGGER: list[Sig] = [
    SEQ,
    ("cycle", 8, 8, False, "1", "0", "255", "", "Engine cycle number, modulo 256.", None),
    ("valve", 16, 3, False, "1", "1", "4", "", "Valve node; must equal the id's node.", None),
    ("action", 19, 1, False, "1", "0", "1", "", "Open or close the valve.",
     {0: "close", 1: "open"}),
    ("lift", 20, 14, False, "1e-06", "0", "0.016383", "m", "Target lift of an opening.", None),
    ("rise_time", 34, 15, False, "1e-05", "0", "0.32767", "s",
     "Duration of the opening (or closing) ramp.", None),
    ("hold", 49, 15, False, "1e-05", "0", "0.32767", "s",
     "Time held open before closing by itself; 0: stay open until a close trigger.", None),
]
CONTROL: list[Sig] = [
    ("seq", 0, 8, False, "1", "0", "255", "",
     "Control tick (mod 256) at which it takes effect, as a trigger's.", None),
    ("fault_reset", 15, 1, False, "1", "0", "1", "",
     "Controlword bit 7 (CiA 402 fault reset): clear the controller's latched faults once the "
     "valve is seated, and the drive's.", None),
]
STATUSWORD: list[Sig] = [
    ("statusword", 0, 16, False, "1", "0", "65535", "", "CiA 402 statusword (0x6041).", None),
    ("mode_display", 16, 8, True, "1", "-128", "127", "",
     "Modes of operation display (0x6061): 1 profile position, -1 LEG trigger.", None),
]
CONTROLWORD402: list[Sig] = [
    ("controlword", 0, 16, False, "1", "0", "65535", "", "CiA 402 controlword (0x6040).", None),
]
EMCY: list[Sig] = [
    ("error_code", 0, 16, False, "1", "0", "65535", "",
     "CiA 301/402 error code (0x8611 following error, 0x0000 error reset, ...).", None),
    ("error_register", 16, 8, False, "1", "0", "255", "", "Object 0x1001.", None),
    ("manufacturer_data", 24, 40, False, "1", "0", "1099511627775", "",
     "The controller's fault flags (low 32 bits).", None),
]
SDO: list[Sig] = [
    ("command", 0, 8, False, "1", "0", "255", "", "SDO command specifier byte.", None),
    ("index", 8, 16, False, "1", "0", "65535", "", "Object index (initiate frames).", None),
    ("subindex", 24, 8, False, "1", "0", "255", "", "Sub-index (initiate frames).", None),
    ("data", 32, 32, False, "1", "0", "4294967295", "",
     "Expedited data or abort code (segments: bytes 1-7 are data).", None),
]
HEARTBEAT: list[Sig] = [
    ("nmt_state", 0, 8, False, "1", "0", "127", "", "CANopen NMT state of the node.", NMT),
]

# (frame id, name, dlc, sender, receivers, signals, comment)
Msg = tuple[int, str, int, str, str, list[Sig], str]


def messages() -> list[Msg]:
    """The frame table, in id order."""
    out: list[Msg] = [(0x080, "SYNC", 1, "SEQUENCER", "DRIVE_1,DRIVE_2,DRIVE_3,DRIVE_4",
                       [("sync_counter", 0, 8, False, "1", "0", "255", "",
                         "The sequencer's clock tick over 16, modulo 256.", None)],
                       "CANopen SYNC from the sequencer, the master: in lockstep across "
                       "processes one every 16 control ticks, the pace the plant keeps to "
                       "(it publishes no tick more than 64 past it).")]
    # the id plan is lvvactl.protocol.enums' (BASE_ID): every per-valve frame on its
    # controller's node-id 0x10 + n, the inner link too; the plant's drives only on 0x780 + n
    for kind, stem, dlc, sigs, tx, rx, what in (
        (FK.FEEDBACK, "DRIVE_FEEDBACK", 8, FEEDBACK, "DRIVE_{n}", "CTRL_{n}",
         "Drive feedback (controller RPDO4; the plant is no CANopen node)"),
        (FK.COMMAND, "CURRENT_COMMAND", 5, COMMAND, "CTRL_{n}", "DRIVE_{n}",
         "Current command (controller TPDO3)"),
        (FK.STATUSWORD, "STATUSWORD", 3, STATUSWORD, "CTRL_{n}", "SEQUENCER",
         "CiA 402 statusword (controller TPDO1)"),
        (FK.CONTROLWORD, "CONTROLWORD", 2, CONTROLWORD402, "SEQUENCER", "CTRL_{n}",
         "CiA 402 controlword (controller RPDO1)"),
        (FK.STATUS, "CONTROLLER_STATUS", 6, STATUS, "CTRL_{n}", "SEQUENCER",
         "Controller status (controller TPDO2)"),
        (FK.TRIGGER, "LEG_TRIGGER", 8, TRIGGER, "SEQUENCER", "CTRL_{n}",
         "LEG trigger (controller RPDO2)"),
        (FK.CONTROL, "STAMPED_CONTROL", 2, CONTROL, "SEQUENCER", "CTRL_{n}",
         "Stamped control (controller RPDO3; bits other than 7 reserved, 0)"),
        (FK.EMCY, "EMCY", 8, EMCY, "CTRL_{n}", "SEQUENCER", "Emergency of the controller"),
        (FK.SDO_TX, "SDO_TX", 8, SDO, "CTRL_{n}", "SEQUENCER",
         "SDO server -> client, the controller"),
        (FK.SDO_RX, "SDO_RX", 8, SDO, "SEQUENCER", "CTRL_{n}",
         "SDO client -> server, the controller"),
    ):
        for n in VALVES:
            out.append((BASE_ID[kind] + n, f"{stem}_{n}", dlc, tx.format(n=n), rx.format(n=n),
                        sigs, f"{what}, valve {n} ({VALVE_NAMES[n]})."))
    hb = BASE_ID[FK.HEARTBEAT]
    for n in VALVES:
        out.append((hb + drive_id(n), f"HEARTBEAT_DRIVE_{n}", 1, f"DRIVE_{n}", "Vector__XXX",
                    HEARTBEAT, f"Liveness of the plant's drive {n}, a heartbeat's layout "
                    "outside the CANopen heartbeats (0x701-0x77F): the plant is no CANopen "
                    "node."))
    for node_id, node in [(controller_node_id(n), f"CTRL_{n}") for n in VALVES] + \
            [(SEQUENCER_NODE_ID, "SEQUENCER")]:
        out.append((hb + node_id, f"HEARTBEAT_{node}", 1, node, "Vector__XXX", HEARTBEAT,
                    f"Heartbeat of {node} (CANopen node-id 0x{node_id:02X})."))
    return sorted(out)


def render() -> str:
    """The DBC text for the frame table."""
    lines = ['VERSION "lvvactl 1"', "", "NS_ :", "", "BS_:", "", "BU_: " + " ".join(NODES), ""]
    comments, values = [], []
    for fid, name, dlc, tx, rx, sigs, comment in messages():
        lines.append(f"BO_ {fid} {name}: {dlc} {tx}")
        for s_name, start, length, signed, scale, lo, hi, unit, s_comment, choices in sigs:
            sign = "-" if signed else "+"
            lines.append(f' SG_ {s_name} : {start}|{length}@1{sign} ({scale},0) [{lo}|{hi}] '
                         f'"{unit}" {rx}')
            comments.append(f'CM_ SG_ {fid} {s_name} "{s_comment}";')
            if choices:
                pairs = " ".join(f'{k} "{v}"' for k, v in sorted(choices.items()))
                values.append(f"VAL_ {fid} {s_name} {pairs} ;")
        lines.append("")
        comments.insert(len(comments) - len(sigs), f'CM_ BO_ {fid} "{comment}";')
    header = ('CM_ "LVVA valve actuator bus: CANopen-style ids, classic CAN, little-endian. '
              'Generated by tools/gen_dbc.py; this file is the source of truth.";')
    return "\n".join([*lines, header, *comments, "", *values, ""])


def main(argv: list[str] | None = None) -> int:
    return generator_main(DBC_PATH, render, __doc__, "tools/gen_dbc.py", argv)


if __name__ == "__main__":
    sys.exit(main())
