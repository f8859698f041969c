"""The physical range of every numeric flag, each with its source: one table the parsers use.

A flag's value outside its range is refused at parse time with one line naming the flag, the
range and why (exit 2). Where a flag sets what a parameter file, the DBC or another module
also holds, the number is typed here (this module is imported by `lvvactl --help`, which must
not load numba or the DBC) and `tests/test_flag_ranges.py` holds it equal to its origin;
checks that need the scenario (a timeout against the control period, a cut-off against a
record's rate) are made once it is loaded, before any work.
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable
from dataclasses import dataclass

# their origins (tests/test_flag_ranges.py holds them equal)
MAX_DURATION_S = 3600.0  # hil.scenario.Scenario.duration_s
HEARTBEAT_PERIOD_S = 0.1  # protocol.nmt.HEARTBEAT_PERIOD_S
REJOIN_WAIT_S = 30.0  # protocol.nmt.REJOIN_WAIT_S
RECORD_EVERY_MAX = 10**6  # hil.scenario.Scenario.record_every
STEP_S = (1e-7, 1e-3)  # plant.params.Numerics.step_s
CURRENT_LOOP_MAX_HZ = 1e5  # plant.drive.Drive.current_loop_hz
CONTROL_RATE_MAX_HZ = 20000.0  # controller.gains.ControllerGains.control_rate_hz
VEL_FILTER_HZ = (10.0, 10000.0)  # controller.gains.ControllerGains.vel_filter_hz
MAX_DELAY_TICKS = 16  # tuning.batch.MAX_DELAY_TICKS
CURRENT_MAX_A = 20.0  # protocol.frames.CURRENT_MAX_A (lvva.dbc current_command)
SUPPLY_MAX_V = 100.0  # plant.drive.Drive.supply_V
STOP_MAX_MM = 50.0  # plant.mechanics.Mechanics.stop_position_m, in mm
TIME_MAX_S = 0.32767  # protocol.frames.TIME_MAX_S (lvva.dbc rise_time)


@dataclass(frozen=True)
class Range:
    """[lo, hi] in `unit` (an end open where asked), whole numbers only with `whole`."""

    lo: float
    hi: float
    unit: str
    source: str
    lo_open: bool = False
    hi_open: bool = False
    whole: bool = False

    def __str__(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        return (f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}"
                f"{')' if self.hi_open else ']'}{unit}")

    def holds(self, v: float) -> bool:
        above = v > self.lo if self.lo_open else v >= self.lo
        below = v < self.hi if self.hi_open else v <= self.hi
        return above and below and (not self.whole or v == int(v))

    def parse(self, text: str) -> float:
        """The value of `text`, or ArgumentTypeError naming the range and its source."""
        value = _number(text, self.whole)
        if not self.holds(value):
            raise argparse.ArgumentTypeError(f"{text} is outside {self} ({self.source})")
        return value

    def type(self) -> Callable[[str], float]:
        """The argparse `type=` of a flag with this range."""
        def number(text: str) -> float:  # argparse names the type by its __name__
            return self.parse(text)
        return number

    def pair(self) -> Callable[[str], tuple]:
        """argparse `type=` of LO:HI, both inside, LO <= HI."""
        def parse(text: str) -> tuple:
            lo_text, sep, hi_text = text.partition(":")
            if not sep or ":" in hi_text:
                raise argparse.ArgumentTypeError(f"{text!r}: give LO:HI, each in {self}")
            try:
                lo, hi = self.parse(lo_text), self.parse(hi_text)
            except argparse.ArgumentTypeError as exc:
                raise argparse.ArgumentTypeError(f"LO:HI {text!r}: {exc}") from None
            if lo > hi:
                raise argparse.ArgumentTypeError(f"LO:HI {text}: LO must not exceed HI")
            return lo, hi
        parse.__name__ = "range"
        return parse


# a number as people type one, in ASCII: Python's own float() also takes 1_0, Unicode digits
# (٥) and surrounding blanks, which the outside attack got accepted (issue 18)
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|[+-]?(nan|inf|infinity)",
                     re.ASCII | re.IGNORECASE)


def _number(text: str, whole: bool) -> float:
    s = text
    if not _NUMBER.fullmatch(s):
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (ASCII digits, one point, "
                                         "an exponent: 1.5e-3)")
    try:
        value: float = int(s) if whole else float(s)
    except ValueError:
        try:  # 1e3 as a whole number
            value = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a{' whole' if whole else ''} "
                                             "number") from None
        if whole and math.isfinite(value) and value != int(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if whole and math.isfinite(value):
            value = int(value)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not finite")
    return value


SECOND_HOUR = "at most an hour, as a scenario's duration_s (longer runs are split)"

# bus nodes
DURATION = Range(0.0, MAX_DURATION_S, "s", SECOND_HOUR, lo_open=True)
WAIT = Range(0.0, 3600.0, "s", "0 (do not wait) to an hour")
PLANT_WAIT = Range(2 * HEARTBEAT_PERIOD_S, 3600.0, "s", "two heartbeat periods (a plant "
                   "announces itself every one) to an hour")
PEER_TIMEOUT = Range(2 * HEARTBEAT_PERIOD_S, 3600.0, "s", "CiA 301: a consumer heartbeat "
                     "time must exceed the producer's (100 ms, 0x1017); twice it, so one late "
                     "heartbeat does not end the run; at most an hour")
REJOIN_WAIT = Range(2 * HEARTBEAT_PERIOD_S, 3600.0, "s", "as --peer-timeout: more than a "
                    "heartbeat period (100 ms) twice over; at most an hour")
RT_PRIORITY = Range(1, 99, "", "Linux SCHED_FIFO priorities (sched_get_priority_min/max)",
                    whole=True)
COMMAND_WATCHDOG = Range(0.0, 1.0, "s", "above 0 (and at least two control ticks, checked "
                         "with the scenario); at most 1 s, hil/drive_guard's bound: a valve "
                         "unheld that long is a lost link", lo_open=True)
RECEIVE_BUFFER = Range(4096, 1 << 30, "bytes", "a page (4 KiB) to 1 GiB, what a kernel grants a "
                       "socket (net.core.rmem_max, SO_RCVBUFFORCE as root); 64 MiB the default",
                       whole=True)
RECORD_EVERY = Range(1, RECORD_EVERY_MAX, "", "as a scenario's record_every: 10^6 keeps a "
                     "sample every 67 s at 15 kHz", whole=True)
STEP = Range(*STEP_S, "s", "as a plant file's numerics.step_s: 0.1 us (ten times finer than "
             "the convergence test's 1.04 us reference) to 1 ms")

# tune: targets and constraints
CURRENT_BW = Range(0.0, CURRENT_LOOP_MAX_HZ / 2, "Hz", "below the Nyquist "
                   "rate of the fastest current loop a plant may have (drive.current_loop_hz "
                   "<= 100 kHz); the design refuses what its own drive cannot", lo_open=True)
VELOCITY_BW = Range(0.0, CONTROL_RATE_MAX_HZ / 2, "Hz",
                    "below the Nyquist rate of the fastest control rate (20 kHz); the design "
                    "refuses what its own rate cannot", lo_open=True)
RATIO = Range(1.0, 100.0, "", "1 puts it at the velocity loop's crossover; 100 makes it too "
              "slow to act within a 100 ms cycle")
FILTER = Range(*VEL_FILTER_HZ, "Hz", "as a gains file's vel_filter_hz: from the velocity "
               "loop's slowest crossover to the fastest control rate's Nyquist rate")
EXCHANGE_DELAY = Range(0, MAX_DELAY_TICKS, "ticks", "whole ticks; beyond 16 a 'delay' is a "
                       "lost bus, which the fault path handles (tuning/batch.py)", whole=True)
PM = Range(0.0, 90.0, "deg", "a phase margin of 90 deg or more leaves no loop to tune",
           lo_open=True, hi_open=True)
GM = Range(0.0, 60.0, "dB", "60 dB is a factor 1000 either way: no loop has it", lo_open=True)
MAX_CURRENT = Range(0.0, CURRENT_MAX_A, "A", "the command frame's range (lvva.dbc "
                    "current_command); the drive's own 15 A", lo_open=True)
MAX_VOLTAGE = Range(0.0, SUPPLY_MAX_V, "V", "the largest supply a plant may "
                    "have (drive.supply_V)", lo_open=True)
MAX_MM = Range(0.0, STOP_MAX_MM, "mm", "the longest stop a plant may have "
               "(mechanics.stop_position_m < 50 mm)", lo_open=True)
MAX_SEATING_VELOCITY = Range(0.0, 1.0, "m/s", "cam valve trains seat at 0.3-0.5 m/s (their wear "
                             "limit), the paper's valves at 0.02", lo_open=True)
MAX_LIFT_TIME = Range(0.0, 1e3 * TIME_MAX_S, "ms", "the longest rise a trigger frame "
                      "carries (lvva.dbc rise_time): the lift time lies within it", lo_open=True)
MAX_ENERGY = Range(0.0, 2000.0, "J", "100 V x 20 A over a whole second, the most any drive a "
                   "plant may have delivers in a cycle", lo_open=True)
# tune and sweep: the spread
TUNE_SAMPLES = Range(200, 100_000, "", "a pass rate over fewer than 200 draws says little; "
                     "at 1e5 its 95 % interval is +-0.06 %, and every candidate runs them",
                     whole=True)
VALIDATION_SAMPLES = Range(2000, 1_000_000, "", "fresh draws confirming a pass rate: below "
                           "2000 a 99 % rate is pinned only to about +-0.5 % (issue 22); 10^6 "
                           "runs take minutes", whole=True)
MAX_MS = Range(1.0, 10.0, "", "a peak sensitivity |S| is at least 1 (Ms = 1 is no feedback at "
               "all); at 10 a loop amplifies disturbances twentyfold", lo_open=True)
SWEEP_SAMPLES = Range(1, 1_000_000, "", "10^6 one-cycle runs (a table of about 300 MB)",
                      whole=True)
PASS_RATE = Range(0.0, 1.0, "", "a share of the draws", lo_open=True)
LIMIT_MARGIN = Range(0.0, 0.5, "", "a share of each limit; half of it leaves nothing",
                     hi_open=True)
SHARE = Range(0.0, 0.5, "", "a relative sd or +- share; half the value is no spread but another "
              "plant", hi_open=True)
TEMP = Range(-40.0, 180.0, "C", "a coil from a -40 C cold start to 180 C (IEC 60085 class H, "
             "the hottest usual VCM insulation)")
DELAY = Range(0, MAX_DELAY_TICKS, "ticks", "as --exchange-delay", whole=True)
BITRATE = Range(5_000, 1_000_000, "bit/s", "classic CAN, ISO 11898: up to 1 Mbit/s (the drive "
                "bus runs at 1 Mbit/s)", whole=True)
SEED = Range(0, 2**63 - 1, "", "numpy's seeds are non-negative; 2^63-1 keeps one a C long",
             whole=True)
WORKERS = Range(1, 1024, "", "processes or threads; 1024 is past any machine's cores here",
                whole=True)
CHUNK = Range(1, 1_000_000, "", "runs a task, at most the most samples a sweep has",
              whole=True)
# validate
CUTOFF = Range(0.0, 1e6, "Hz", "above 0 (and below the record's Nyquist rate, checked with "
               "the record)", lo_open=True)
DECIMATE = Range(1, 10_000, "", "keep one sample in N: 10^4 leaves 2 of the EMPS record's "
                 "24 841", whole=True)
FOLDS = Range(3, 1000, "", "held-out segments: three at least to hold one out of two; 1000 "
              "leaves a few samples each", whole=True)
MIN_GAIN = Range(0.0, 1.0, "", "a share of a balance's held-out residual", lo_open=True,
                 hi_open=True)
MAX_EFFECTS = Range(1, 100, "", "effects chosen: more than the catalogue has is none more",
                    whole=True)
SCALE = Range(1e-12, 1e12, "", "|factor| from 1e-12 to 1e12 (a column in pA or TN is still "
              "one); 0 erases the column")
NOISE = Range(0.0, 1e9, "SI", "a channel's RMS noise in its SI unit: above 0 (no noise would make "
              "every residual significant), 1e9 past any channel's full scale (10 kbar)",
              lo_open=True)

# `lvvactl new-rig`'s datasheet: each number within the plant (or gains) file's own bound for
# the key it sets, typed here so that `--help` loads no numba (tests/test_flag_ranges.py holds
# each equal to the schema field named beside it, ends and openness)
_FILE = "the plant file's bound ({}: `lvvactl new-rig` writes it there)"
NEW_RIG = {
    "resistance": Range(0.05, 200.0, "ohm", _FILE.format("plant.coil.CoilBranch.resistance_ohm")),
    "inductance": Range(1e-5, 0.1, "H", _FILE.format("plant.coil.CoilBranch.inductance_H")),
    "force_constant": Range(0.5, 500.0, "N/A",
                            _FILE.format("plant.coil.CoilBranch.force_constant_N_per_A")),
    "back_emf": Range(0.5, 500.0, "V s/m", "as the force constant (kb = kf in SI)"),
    "mass": Range(1e-3, 10.0, "kg", _FILE.format("plant.mechanics.Mechanics.moving_mass_kg")),
    "stroke": Range(5e-4, 0.05, "m", _FILE.format("plant.mechanics.Mechanics.stop_position_m"),
                    hi_open=True),
    "supply": Range(5.0, 100.0, "V", _FILE.format("plant.drive.Drive.supply_V")),
    "current_limit": Range(0.1, 20.0, "A", _FILE.format("plant.drive.Drive.current_limit_A")),
    "continuous_current": Range(0.1, 100.0, "A", _FILE.format(
        "controller.gains.ControllerGains.continuous_current_A") + "; at most the peak"),
    "encoder": Range(1e-9, 1e-4, "m", _FILE.format("plant.encoder.Encoder.resolution_m")),
    "valve_area": Range(1e-6, 0.01, "m2", _FILE.format("plant.params.PlantParams.valve_area_m2"),
                        hi_open=True),
    "pressure": Range(1e3, 2e6, "Pa", _FILE.format("plant.gas.GasLoad.pressure_difference_Pa")),
    "control_rate": Range(100.0, 20000.0, "Hz", _FILE.format(
        "controller.gains.ControllerGains.control_rate_hz")),
    "spring": Range(0.0, 1e6, "N/m", _FILE.format("plant.effects.ExtraForces.spring_N_per_m")
                    + "; a return spring, not negative"),
    "preload": Range(-1e3, 1e3, "N", _FILE.format("plant.effects.ExtraForces.constant_N")),
    "rise_time": Range(1e-3, 0.3, "s", "1 ms to what a trigger frame carries (0.327 s)"),
    "lift": Range(1e-5, 0.05, "m", "10 um to the longest stroke; the rig's own position limit "
                  "is checked with its gains"),
}
