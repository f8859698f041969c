"""Run a valve in one process: its set-up fed its triggers, its trace collected (a whole
scenario: `hil.assemble.run_scenario`, which judges the gains first)."""

from __future__ import annotations

import numpy as np

from lvvactl.controller import cascade
from lvvactl.controller.cascade import CLOSE_ACTION, OPEN_ACTION
from lvvactl.hil.inprocess import run_loop
from lvvactl.hil.scenario import Event
from lvvactl.hil.setup import Timebase, ValveSetup, drive_limits
from lvvactl.hil.trace import CHANNELS, Trace, record_skews
from lvvactl.plant import model
from lvvactl.protocol import frames
from lvvactl.protocol.frames import CURRENT_LSB_A


def trigger_arrays(events: list[Event], tb: Timebase) -> tuple[np.ndarray, ...]:
    """Events as the compiled loop takes them: due tick, action, lift, rise, hold."""
    tick = np.array([tb.tick_of(ev.time_s) for ev in events], np.int64)
    action = np.array([OPEN_ACTION if ev.action == "open" else CLOSE_ACTION for ev in events],
                      np.int64)
    # as the trigger frame carries them: the same numbers a bus run's firmware plans from
    carried = np.array([frames.trigger_as_carried(ev.lift_m, ev.rise_time_s, ev.hold_s)
                        for ev in events], float).reshape(-1, 3)
    return tick, action, carried[:, 0].copy(), carried[:, 1].copy(), carried[:, 2].copy()


def run_setup(setup: ValveSetup, events: list[Event], duration_s: float,
              record_every: int = 1) -> Trace:
    """Run one valve in closed loop for duration_s; the trace is preallocated to fit."""
    cc, pc, tb = setup.ctrl_consts, setup.plant_consts, setup.timebase
    n_ticks = tb.ticks(duration_s)
    n_periods = n_ticks * tb.periods_per_tick
    out = np.zeros(((n_periods + record_every - 1) // record_every, len(CHANNELS)))
    ps, pe, pcnt = model.plant_state()
    cs, csi = cascade.ctrl_state()
    rows = run_loop(pc, cc, ps, pe, pcnt, cs, csi, n_ticks, tb.periods_per_tick,
                    *trigger_arrays(events, tb), out, record_every, CURRENT_LSB_A)
    meta = {"valve": setup.valve.name, "plant": setup.plant.name, "dt_current": pc.dt_current,
            "step_s": pc.h, "control_dt": cc.dt, "seatings": int(pcnt[model.SEATINGS]),
            "branches": pc.nb, "events": events, "notes": list(setup.notes),
            **drive_limits(setup)}
    return Trace(record_skews(out[:rows], setup.plant.sensors), meta)
