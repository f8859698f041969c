"""What a real classic CAN bus could carry: frame bit lengths, bus load, loop-rate limit.

Neither the virtual bus nor vcan model bit time, so the harness reports these numbers instead.

Frame length, data frame with an 11-bit id and d data bytes (ISO 11898-1):
SOF 1 + id 11 + RTR 1 + IDE 1 + r0 1 + DLC 4 + data 8d + CRC 15 = 34 + 8d bits are subject to
bit stuffing; CRC delimiter 1 + ACK 2 + EOF 7 + interframe space 3 = 13 bits are not. Unstuffed:
47 + 8d (111 for d = 8). A stuff bit follows every 5 equal bits, and a stuff bit can itself
start the next run, so the worst case adds floor((34 + 8d - 1) / 4) bits (Davis, Burns, Bril
and Lukkien, "Controller Area Network (CAN) schedulability analysis: refuted, revisited and
revised", Real-Time Systems 35, 2007, eq. 1; Tindell's earlier floor((34 + 8d) / 5) is an
under-estimate): 135 bits for d = 8. A 29-bit id adds 20 stuffable bits (g = 54 instead of 34).

>>> frame_bits(8), frame_bits(8, stuffing=False), frame_bits(0)
(135, 111, 55)
>>> round(max_loop_rate(2, 8))
3704
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import can

from lvvactl.protocol.frames import BASE_ID, FrameKind, controller_node_id, database, drive_id

DEFAULT_BITRATE = 1_000_000
Schedule = Mapping[int, tuple[int, float]]  # frame id -> (dlc, rate in Hz)


def frame_bits(dlc: int, *, extended: bool = False, stuffing: bool = True) -> int:
    """Bits on the wire for one classic data frame, interframe space included."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN dlc must be 0..8, got {dlc}")
    stuffable = (54 if extended else 34) + 8 * dlc
    return stuffable + 13 + ((stuffable - 1) // 4 if stuffing else 0)


def max_loop_rate(frames_per_cycle: int, dlc: int = 8, bitrate: float = DEFAULT_BITRATE,
                  load: float = 1.0, *, stuffing: bool = True) -> float:
    """Highest exchange rate (Hz) if each cycle sends `frames_per_cycle` frames of `dlc` bytes
    and the bus may be busy a fraction `load` of the time."""
    if frames_per_cycle < 1 or not 0 < load <= 1:
        raise ValueError("need frames_per_cycle >= 1 and 0 < load <= 1")
    return load * bitrate / (frames_per_cycle * frame_bits(dlc, stuffing=stuffing))


@dataclass(frozen=True)
class IdLoad:
    frame_id: int
    name: str
    dlc: int
    rate_hz: float
    bits: int  # worst-case stuffed
    load: float  # fraction of the bus


@dataclass(frozen=True)
class LoadReport:
    """Bus load of a schedule at a bitrate; `load` is worst case, `load_unstuffed` best case."""

    bitrate: float
    rows: tuple[IdLoad, ...]
    load: float
    load_unstuffed: float

    @property
    def frames_per_s(self) -> float:
        return sum(r.rate_hz for r in self.rows)

    def warning(self, max_load: float = 0.7) -> str | None:
        """A one-line warning if the worst-case load exceeds `max_load`, else None."""
        if self.load <= max_load:
            return None
        return (f"bus load {self.load:.0%} (worst-case stuffing; {self.load_unstuffed:.0%} "
                f"unstuffed) exceeds {max_load:.0%} at {self.bitrate / 1e3:g} kbit/s: "
                "lower the loop rate or the number of frames per period")

    def format(self) -> str:
        """A text table: one line per id, then the totals."""
        lines = [f"{'id':>5}  {'frame':<22} {'dlc':>3} {'rate/Hz':>9} {'bits':>4} {'load':>7}"]
        for r in self.rows:
            lines.append(f"0x{r.frame_id:03X}  {r.name:<22} {r.dlc:>3} {r.rate_hz:>9.1f} "
                         f"{r.bits:>4} {r.load:>7.2%}")
        lines.append(f"total {self.frames_per_s:.1f} frames/s, load {self.load:.2%} worst case, "
                     f"{self.load_unstuffed:.2%} unstuffed, at {self.bitrate / 1e3:g} kbit/s")
        return "\n".join(lines)


def _name(frame_id: int) -> str:
    try:
        return database().get_message_by_frame_id(frame_id).name
    except KeyError:
        return "?"


def bus_load(schedule: Schedule, bitrate: float = DEFAULT_BITRATE) -> LoadReport:
    """Load of a schedule {frame id: (dlc, rate Hz)}; ids above 0x7FF count as 29-bit."""
    rows, unstuffed = [], 0.0
    for fid, (dlc, rate) in sorted(schedule.items()):
        ext = fid > 0x7FF
        bits = frame_bits(dlc, extended=ext)
        rows.append(IdLoad(fid, _name(fid), dlc, rate, bits, rate * bits / bitrate))
        unstuffed += rate * frame_bits(dlc, extended=ext, stuffing=False) / bitrate
    return LoadReport(bitrate, tuple(rows), sum(r.load for r in rows), unstuffed)


def loop_schedule(valves: Iterable[int], loop_hz: float, *, status_hz: float = 0.0,
                  heartbeat_hz: float = 1.0, sync: bool = False) -> dict[int, tuple[int, float]]:
    """The LVVA traffic for `valves` exchanging feedback and command at `loop_hz` (DLCs from the
    DBC); optional controller status, heartbeats of drives and controllers, and SYNC."""
    db = database()

    def dlc(fid: int) -> int:
        return int(db.get_message_by_frame_id(fid).length)

    out: dict[int, tuple[int, float]] = {}
    for n in valves:
        for kind, rate in ((FrameKind.FEEDBACK, loop_hz), (FrameKind.COMMAND, loop_hz),
                           (FrameKind.STATUS, status_hz)):
            if rate > 0:
                out[BASE_ID[kind] + n] = (dlc(BASE_ID[kind] + n), rate)
        if heartbeat_hz > 0:
            for node_id in (drive_id(n), controller_node_id(n)):
                out[BASE_ID[FrameKind.HEARTBEAT] + node_id] = (1, heartbeat_hz)
    if sync:
        out[BASE_ID[FrameKind.SYNC]] = (dlc(BASE_ID[FrameKind.SYNC]), loop_hz)
    return out


def schedule_from_frames(frames: Iterable[can.Message],
                         duration_s: float | None = None) -> dict[int, tuple[int, float]]:
    """Observed schedule {id: (largest dlc, frames/s)} of recorded traffic.

    With `duration_s`, rate = count / duration. Without it, each id's rate comes from its own
    first and last stamps, (count - 1) / span, which is exact for a periodic stream.
    """
    seen: dict[int, list[float]] = {}  # id -> [count, first, last, dlc]
    for msg in frames:
        row = seen.setdefault(msg.arbitration_id, [0, msg.timestamp, msg.timestamp, 0])
        row[0] += 1
        row[2] = msg.timestamp
        row[3] = max(row[3], msg.dlc)
    out = {}
    for fid, (count, first, last, dlc) in sorted(seen.items()):
        if duration_s is not None:
            rate = count / duration_s
        elif count >= 2 and last > first:
            rate = (count - 1) / (last - first)
        else:
            raise ValueError(f"0x{fid:X}: one frame or no time span; give duration_s")
        out[fid] = (int(dlc), rate)
    return out
