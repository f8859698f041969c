"""Triggers of a recorded log, at the ticks they took effect: what a replay plays.

A recorded trigger says its tick itself, modulo 256 (its `seq`, the tick it takes effect at);
the rest comes from where it sits in the log:
- with feedback frames in the log (a recording of the whole bus, lockstep or real time), the
  tick is the clock drive's 16-bit feedback counter just before the trigger, unwrapped, and
  the trigger's tick the one its `seq` names nearest after it (within [-128, 128): a trigger
  is sent at most 96 ticks ahead, and in real time may come a little late);
- without (a log of the triggers alone), the first trigger's tick is its `seq` (the phase of
  the first trigger within 256 ticks is kept), and each later one lies where the time stamps
  put it, refined by its `seq`; that holds for lockstep logs (simulated time) and real-time
  logs alike, whatever the format's time origin (.blf and .asc count from the first frame).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from lvvactl.errors import ConfigError
from lvvactl.hil.recorder import DecodedLog
from lvvactl.hil.scenario import Event, Scenario
from lvvactl.hil.sequencer import Trigger
from lvvactl.protocol import frames

FK = frames.FrameKind
MOD = frames.COUNTER_MODULO
TICK_MOD = frames.TICK_MODULO


def nearest(estimate: int, seq: int) -> int:
    """The tick ≡ seq (mod 256) nearest to `estimate`, within [-128, 128) of it."""
    return estimate + (seq - estimate + MOD // 2) % MOD - MOD // 2


def triggers_from_log(path: str | Path, control_dt: float) -> list[Trigger]:
    """The log's LEG triggers with the ticks they take effect at, in order."""
    clock_id: int | None = None
    tick: int | None = None  # the clock drive's last tick seen, unwrapped
    first: tuple[float, int] | None = None  # (stamp, tick) of the first trigger
    out: list[Trigger] = []
    for msg, d in DecodedLog(path):
        if d.kind is FK.FEEDBACK and clock_id in (None, msg.arbitration_id):
            clock_id = msg.arbitration_id
            seq = int(d.signals["seq"])
            ahead = (seq - (tick or 0)) % TICK_MOD
            if tick is None or ahead < TICK_MOD // 2:  # an older frame does not move it back
                tick = seq if tick is None else tick + ahead
            continue
        if d.kind is not FK.TRIGGER:
            continue
        s = d.signals
        if tick is not None:
            due = nearest(tick, s["seq"])
        elif first is None:
            due = s["seq"]
        else:
            due = nearest(first[1] + round((msg.timestamp - first[0]) / control_dt), s["seq"])
        if due < 0:  # nothing runs before tick 0: the one tick ≡ seq that can be meant
            due += MOD
        if first is None:
            first = (msg.timestamp, due)
        out.append(Trigger(due, d.node, s["action"], s["lift"], s["rise_time"], s["hold"],
                           s["cycle"]))
    if not out:
        raise ConfigError(str(path), "no LEG trigger frames in this log")
    if any(b.tick < a.tick for a, b in zip(out, out[1:], strict=False)):
        out.sort(key=lambda t: t.tick)  # stable: one tick's triggers keep their order
    return out


def replay_scenario(sc: Scenario, triggers: list[Trigger], control_dt: float) -> Scenario:
    """The scenario with its sequence replaced by `triggers` (one long 'cycle' of events at
    their ticks, so every path that runs a scenario runs the replay the same way; the cycle
    figures still fold by the scenario's period)."""
    names = {v.node: v.name for v in sc.valves}
    events = [Event(time_s=t.tick * control_dt, valve=names[t.node],
                    action="open" if t.action == frames.TriggerAction.OPEN else "close",
                    lift_m=t.lift_m, rise_time_s=t.rise_time_s, hold_s=t.hold_s)
              for t in triggers]
    seq = dataclasses.replace(sc.sequence, cycles=1, events=events)
    return dataclasses.replace(sc, sequence=seq)
