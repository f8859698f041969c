"""The drive's own safety when its position loop stops answering: watchdog and safe close.

A voice-coil valve has no spring to fall back on: a drive that keeps its last current when
the position loop stops answering carries an accelerating valve into its open stop, and one
that drops to zero lets the gas slam it on the seat (both seen: 9.6-9.9 mm against a 6.24 mm
lift, 0.26-0.30 m/s on the seat, with the old 10 ms hold-then-disable). So the drive (the
plant node's power stage) watches its commands and, when they stop, takes the valve home
itself:

- **watchdog**: a drive whose commands stop for `COMMAND_WATCHDOG_S` trips, unless the valve is
  at rest on its seat with a seat-ward command no stronger than the continuous current: holding
  that is the safe state itself (a dead loop cannot open the valve, and the coil does not
  heat), so the drive stands in for as long as it takes, and a controller held while its valve
  is seated costs nothing. (A command timeout that disabled a seated drive after 10 ms made a
  starved controller's every stall a fault and a reset, and such a LEG never opened again.) A
  missing command before the trip is stood in for by the last one (a late answer is the
  common case), except where the
  watchdog's time would carry the valve onto its seat or its stop before braking could stop it
  (a fast close's last millimetre: 0.6 m/s is 1.2 mm in 2 ms): there it trips at the first
  missing command ("approach").
- **a plant stall** (the plant's own process held longer than the watchdog) is the same: the
  commands it has are stale by the time it runs again, so it trips on resume.
- **a runaway** (the commands come, but the valve opens so fast that braking at half the
  drive's current-limited deceleration could not stop it STOP_MARGIN_M short of its open
  stop): the drive takes the valve whatever its loop says ("stop"): a valve that never hits
  its stop, whatever controller is on the bus.
- **a command conflict** (two different commands for one tick: a second sender on the
  command's id, which CAN cannot tell from the loop) undoes the first and trips: a stranger
  racing the controller gets the valve closed, not its current.
- **the reaction**: the firmware's own fault close (the compiled cascade, `lvvactl.controller.
  cascade`, with the valve's gains) run by the drive on its own encoder at its own position-loop
  rate (`GUARD_RATE_HZ`, the ACJ-055-18's 3 kHz, whatever rate the CAN loop runs at): the
  velocity loop brakes at once (seat-ward current, at most the drive's limit) and the reference
  runs from where the valve is to below the seat over the fault's close time, landing as a
  normal close does; then the holding current. (At the 1 kHz CAN rate the loop's two periods of
  lag were too slow for the exhaust's cracking region, where the gas force's −71 N/mm spring
  makes the valve unstable with a 1.8 ms time constant: it landed at 0.087 m/s; at 3 kHz it
  lands within the normal bound.) The reference never rises, so the valve never goes further
  open than its braking distance. The ACJ-055-18 closes every loop in one box; the emulator
  splits them over CAN only to put the firmware in the loop, and this is the drive's side of
  the same firmware.
- **the way back**: while tripped the drive reports itself faulted and disabled by timeout
  (feedback status bits), so the controller latches DRIVE_FAULT; a command with fault reset
  hands the valve back only once the safe close has landed on the seat, and only to a
  command that holds it there (seat-ward or none); after a command conflict, only once no
  conflict has come for CONFLICT_HOLD_S (a stranger raced the loop again after each
  hand-back and pumped the valve to its stop).

The watchdog is in real time only: in lockstep the plant waits for every command.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from lvvactl.controller import cascade
from lvvactl.controller.cascade import CtrlConsts
from lvvactl.controller.pid import lowpass_alpha
from lvvactl.hil import gains_judge
from lvvactl.hil.setup import ValveSetup

# assumed: two periods of the 1 kHz loop, six of the 3 kHz one. Measured with the frozen-
# controller test (tests/hil/test_drive_guard.py): the valve then stops within 0.5 mm above
# the commanded lift wherever the loop froze (the braking distance at 15 A is ≈ 0.55 mm from
# the exhaust's 0.8 m/s); a longer watchdog lets a coasting valve run further.
COMMAND_WATCHDOG_S = 0.002
AT_REST_COUNTS = 1  # encoder counts a tick that still count as at rest
TRIPS_KEPT = 64  # the report lists the first trips (tick, reason)
REASONS = ("watchdog", "approach", "stall", "conflict", "stop")
# the stop guard's margin: braking at BRAKE_SHARE of the drive's current limit must end this
# far below the open stop, or the drive takes the valve whatever its commands say (assumed:
# below the 0.3 mm between the exhaust's 9.2 mm position limit and its 9.5 mm stop, so an
# opening to the limit, decelerating, never trips it)
STOP_MARGIN_M = 0.1e-3
# the deceleration the drive counts on when it brakes: half of what its current limit gives
# the bare mass (the rest is for the gas and friction loads and the loop's own lag), assumed
BRAKE_SHARE = 0.5
APPROACH_MARGIN_M = 0.5e-3  # distance kept from the seat or the stop when braking, assumed
# a valve closing slower than this lands as a normal close does (0.01-0.02 m/s): no hurry
APPROACH_SPEED_M_PER_S = cascade.LANDING_SPEED_M_PER_S
GUARD_RATE_HZ = 3000.0  # the drive's own position loop: Copley's 3 kHz (controller/exhaust.yaml)
# after a command conflict (a second sender on the command id) the valve is handed back only
# once no conflict has been seen for this long, whatever resets come: a stranger racing the
# loop raced it again after each hand-back and pumped the valve open 16 times in 2 s, to
# 9.49 mm against its 9.5 mm stop (outside conformance tester, helper-27). Assumed: half a
# second, five LEG cycles, far past any tick's race, short enough that a stranger gone costs
# the LEG a few openings
CONFLICT_HOLD_S = 0.5


@dataclass
class DriveGuard:
    """One drive's watchdog and safe close. `consts`: the valve's controller constants (the
    drive's own copy of its firmware's gains, close time and seat band)."""

    consts: CtrlConsts  # the valve's controller constants at the control (CAN) period
    watchdog_ticks: int
    brake_m_per_s2: float = 0.0  # 0: no approach rule
    stop_m: float = float("inf")  # the open stop
    loop: CtrlConsts | None = None  # the safe close's constants at its own rate (None: consts)
    periods: int = 0  # current-loop periods a safe-close step holds its command (0: a tick)
    # the loop's own braking once it answers again (gains_judge.proven_decel; 0: the drive's)
    loop_brake_m_per_s2: float = 0.0
    tripped: bool = False
    trips: list[tuple[int, str]] = field(default_factory=list)  # the first TRIPS_KEPT
    trip_count: int = 0
    by_reason: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REASONS, 0))
    handbacks: int = 0
    refused_resets: int = 0  # fault resets that came before the safe close had landed
    refused_opening: int = 0  # fault resets that came with an opening current
    refused_conflict: int = 0  # fault resets within CONFLICT_HOLD_S of a command conflict
    conflict_hold_ticks: int = 0  # CONFLICT_HOLD_S in control periods (0: no hold)
    last_conflict_tick: int = -(1 << 62)
    lift_at_trip_m: float = 0.0
    lift_max_since_trip_m: float = 0.0
    state: tuple[np.ndarray, np.ndarray] = field(default_factory=cascade.ctrl_state)

    @classmethod
    def for_setup(cls, setup: ValveSetup, watchdog_s: float = COMMAND_WATCHDOG_S
                  ) -> DriveGuard:
        """The guard of one valve's drive: its watchdog counted in control periods, its safe
        close at GUARD_RATE_HZ (a whole number of current-loop periods, at most a tick's)."""
        consts, plant = setup.ctrl_consts, setup.plant
        dt = consts.dt
        brake = BRAKE_SHARE * plant.lumped.force_constant_N_per_A * \
            plant.drive.current_limit_A / plant.mechanics.moving_mass_kg
        periods = max(1, min(setup.periods_per_tick,
                             round(plant.drive.current_loop_hz / GUARD_RATE_HZ)))
        loop_dt = periods / plant.drive.current_loop_hz
        loop = consts._replace(dt=loop_dt, vel_alpha=lowpass_alpha(setup.gains.vel_filter_hz,
                                                                   loop_dt))
        return cls(consts, max(1, round(watchdog_s / dt)), brake,
                   plant.mechanics.stop_position_m, loop, periods,
                   loop_brake_m_per_s2=gains_judge.proven_decel(setup),
                   conflict_hold_ticks=max(1, round(CONFLICT_HOLD_S / dt)))

    def saw_conflict(self, tick: int) -> None:
        """A second, different command for a tick, or one stamped ahead: another sender."""
        self.last_conflict_tick = tick

    def at_rest_on_seat(self, counts: int, counts_prev: int, command_A: float) -> bool:
        """Seated, still and pressed down (or not pushed up) no harder than the continuous
        current: a stand-in of the last command can neither open it nor heat the coil."""
        c = self.consts
        return (counts * c.enc_res <= c.seat_band and abs(counts - counts_prev)
                <= AT_REST_COUNTS and -c.i_cont <= command_A <= 0.0)

    def due(self, missing_ticks: int, at_rest: bool, counts: int, counts_prev: int
            ) -> str | None:
        """The reason to trip after `missing_ticks` without a fresh command, or None."""
        if at_rest:
            return None
        if missing_ticks >= self.watchdog_ticks:
            return "watchdog"
        if self.brake_m_per_s2 > 0.0 and self._approaching(missing_ticks, counts, counts_prev):
            return "approach"
        return None

    def _approaching(self, missing_ticks: int, counts: int, counts_prev: int) -> bool:
        """Would the rest of the watchdog's time, then braking, end within the margin of the
        seat (closing) or the stop (opening)? Closing, the braking counted on is the loop's
        own (`loop_brake_m_per_s2`, where it is below the drive's): a loop that answers
        again after one missing command lands the valve itself, at the decelerations it is
        proven at, not the drive's 15 A ones. Counted at the drive's, one command missing in
        the exhaust's fast close 1.9-2.7 mm above the seat (0.87-0.89 m/s) was stood in for
        by the last, the loop's braking came a period late and the valve landed at 0.12-0.27
        m/s (a real-time run on a noisy machine; tests/hil/test_drive_guard.py scans it)."""
        c = self.consts
        x, v = counts * c.enc_res, (counts - counts_prev) * c.enc_res / c.dt
        if abs(v) <= APPROACH_SPEED_M_PER_S:
            return False
        if v > 0.0 and x < APPROACH_MARGIN_M and c.dt > 1.5 * (self.loop or c).dt:
            # off the seat and moving in the gas's cracking region, under a CAN loop slower
            # than the drive's own: a command missing as the exhaust's close rebounded there
            # (0.27 mm, +0.11 m/s) was stood in for, the 1 kHz loop answered a period late in
            # a region where the gas's −71 N/mm makes it unstable within 1.8 ms, and the
            # valve landed at 0.070 m/s; the drive's 3 kHz close lands it at ≤ 0.036. (Not
            # at 3 kHz: its loop rides out a single miss there, ≤ 0.025 m/s, and the close
            # taking the intake off its seat at the first miss landed it at 0.08)
            return True
        coast = abs(v) * (self.watchdog_ticks - missing_ticks) * c.dt
        brake = self.brake_m_per_s2
        if v < 0.0 and 0.0 < self.loop_brake_m_per_s2 < brake:
            brake = self.loop_brake_m_per_s2
        reach = coast + v * v / (2.0 * brake) + APPROACH_MARGIN_M
        return x - reach < 0.0 if v < 0.0 else x + reach > self.stop_m

    def trip(self, tick: int, reason: str, counts: tuple[int, int, int], command_A: float,
             dt: float | None = None) -> None:
        """Take over: the fault close from where the valve is, with the velocity it has and
        the load it carries. `counts`: the encoder's last three samples, newest first, `dt`
        apart (default: a control period); `command_A`: the current the valve was getting."""
        if self.tripped:
            return
        c = self.consts
        dt = c.dt if dt is None else dt
        s, si = self.state = cascade.ctrl_state()
        loop = self.loop or c
        x = counts[0] * c.enc_res
        v = (counts[0] - counts[1]) * c.enc_res / dt
        a = (counts[0] - 2 * counts[1] + counts[2]) * c.enc_res / dt**2
        s[cascade.X_EST] = x
        # primed with the velocity the valve has (the step on this same sample sees it), so
        # braking starts at once, not after the estimate has caught up
        s[cascade.X_PREV] = x - v * loop.dt
        s[cascade.V_EST] = v
        si[cascade.PRIMED] = 1
        # bumpless: the integrator takes the load the valve carries (the current it was
        # getting less what accelerated it: Aff is the firmware's m/kf), so the gas force is
        # held from the first period; from zero, a valve cracking open near its seat, where
        # the gas force is largest, fell back onto it at 0.05-0.09 m/s before the integrator
        # had caught up
        # (not after a command conflict: what accelerated the valve was then a stranger's
        # current, not the load; the load is taken as the command before it)
        load = command_A if reason == "conflict" else command_A - c.acc_ff * a
        # the close, not the hold, for a valve still on its seat but driven open (the first
        # ticks of an opening, its controller gone): from a fresh state (no current) the
        # guard held it at once, the opening's +1 A still in the coil cracked it 26 µm and it
        # fell back at 0.055 m/s (outside attack, 3 kHz, a controller stopped again and again)
        s[cascade.I_CMD] = command_A
        cascade.latch_fault(s, si, loop, 0)  # FAULT, the close planned from x (no flag: ours)
        s[cascade.INTEG] = min(max(load, -c.i_peak), c.i_peak)
        self.tripped = True
        self.trip_count += 1
        self.by_reason[reason] += 1
        self.lift_at_trip_m = self.lift_max_since_trip_m = x
        if len(self.trips) < TRIPS_KEPT:
            self.trips.append((tick, reason))

    def current(self, counts: int) -> float:
        """The safe close's current command for its next step (`periods` current periods)."""
        x = counts * self.consts.enc_res
        self.lift_max_since_trip_m = max(self.lift_max_since_trip_m, x)
        return cascade.step(*self.state, self.loop or self.consts, counts, True)

    def landed(self) -> bool:
        """The safe close has run its course and the valve is on its seat."""
        s, si = self.state
        c = self.loop or self.consts
        return (si[cascade.TICK] * c.dt >= s[cascade.TJ_T0] + s[cascade.TJ_T]
                and s[cascade.X_EST] <= c.seat_band)

    def reset(self, command_A: float, tick: int | None = None) -> bool:
        """A command with fault reset: the valve is handed back once seated (True), and only
        to a command that holds it there (seat-ward or none): a loop that asks for an opening
        current with its reset has not seen that the drive closed the valve (its state is
        from before), and taking it would lift the seated valve and drop it. Not within
        CONFLICT_HOLD_S of a command conflict (`tick`: the control period it came in)."""
        if not self.tripped:
            return True
        if not self.landed():
            self.refused_resets += 1
            return False
        if tick is not None and tick - self.last_conflict_tick < self.conflict_hold_ticks:
            self.refused_conflict += 1
            return False
        if command_A > 0.0:
            self.refused_opening += 1
            return False
        self.tripped = False
        self.handbacks += 1
        return True

    def report(self) -> dict:
        return {"trips": self.trip_count, "by_reason": dict(self.by_reason),
                "first_trips": [{"tick": t, "reason": r} for t, r in self.trips],
                "handbacks": self.handbacks, "resets_before_landing": self.refused_resets,
                "resets_with_opening_current": self.refused_opening,
                "resets_after_conflict": self.refused_conflict,
                "tripped": self.tripped, "watchdog_ticks": self.watchdog_ticks}


@njit(cache=True)
def runaway_at(counts: int, counts_prev: int, enc_res: float, dt: float, brake: float,
               stop: float) -> bool:
    """The stop guard's rule ("stop"): opening so fast that braking at the drive's own
    deceleration `brake` (m/s², `DriveGuard.brake_m_per_s2`; 0: no rule) after one more
    period `dt` at this speed could no longer stop the valve STOP_MARGIN_M short of its open
    stop at `stop` (m), judged on two encoder samples `dt` apart: the drive takes the valve
    whatever its commands. The watchdog and the approach rule guard a loop that stops
    answering; this one a loop that answers with a runaway (the inner-link example woken
    from a 12-100 ms freeze mid-cycle commanded +15 A from the seat: 2 m/s into the 9.5 mm
    stop, 9.1-9.9 mm, outside attack, helper-39). Compiled: the plant node runs it inside
    its tick, after each of the guard's periods (`plant_node.advance_watched`)."""
    if brake <= 0.0 or stop == np.inf:
        return False
    v = (counts - counts_prev) * enc_res / dt
    if v <= 0.0:
        return False
    return counts * enc_res + v * dt + v * v / (2.0 * brake) + STOP_MARGIN_M > stop
