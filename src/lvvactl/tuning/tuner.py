"""`lvvactl tune` for one valve, start to finish: checks, linear design, robust search, proof.

1. refuse what no design can reach (a bandwidth beyond the loop rate and delays allow, a
   lift time or a supply the 15 A / 60 V limits forbid), naming the option and the value;
2. the linear design at the asked targets (the highest velocity crossover the margins allow
   when none is asked; the current loop as the drive's auto-tune);
3. the search (`search`): shapes screened by every loop break's margins, run on the nominal
   plant, judged over the spread of plants (`robust`); asked targets are held fixed. When
   nothing holds, the refusal names what binds and the values that would let gains hold;
4. proof (`proof`): the starting and the tuned gains each run in closed loop through the
   ordinary harness, their margins, linear predictions, steps and spread verdicts; and what
   the gain change and the rise-time change each bring (`breakdown`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from lvvactl.controller.gains import ControllerGains, load_gains
from lvvactl.errors import ConfigError
from lvvactl.hil.scenario import load_scenario
from lvvactl.plant.params import PlantParams, load_plant
from lvvactl.tuning import remedies
from lvvactl.tuning.batch import Base, base_from_scenario, run_case
from lvvactl.tuning.breaks import loop_margins
from lvvactl.tuning.constraints import Constraints
from lvvactl.tuning.design import Targets, check_targets, design, with_current_gains
from lvvactl.tuning.limits import RiseLimits, check_lift_time, check_supply, rise_limits
from lvvactl.tuning.linear import OperatingPoint, operating_points
from lvvactl.tuning.loops import build_loops
from lvvactl.tuning.margins import Margins
from lvvactl.tuning.proof import Proof, prove
from lvvactl.tuning.robust import Robustness, SpreadCheck, Verdict, replace_spread
from lvvactl.tuning.search import (
    GAIN_FIELDS,
    Run,
    SearchResult,
    gains_case,
    round_sig,
    search,
)
from lvvactl.tuning.spread import Declared

DIAGNOSTIC_ROUNDS = ((64, 10, None), (32, 8, 0.35))  # the refusal's search without margins
BREAKDOWN = ("lift_time_s", "energy_cycle_J", "peak_current_A", "peak_voltage_V",
             "seating_velocity_m_per_s")


@dataclass(frozen=True)
class TuneOptions:
    valve: str
    scenario: str = "leg-10hz"
    plant: str | None = None
    gains: str | None = None
    objective: str = "lift-time"
    targets: Targets = field(default_factory=Targets)
    constraints: Constraints = field(default_factory=Constraints)
    robustness: Robustness = field(default_factory=Robustness)
    seed: int = 0
    search: bool = True


@dataclass
class TuneResult:
    options: TuneOptions
    base: Base
    limits: RiseLimits
    points: dict[str, OperatingPoint]
    linear_design: tuple[PlantParams, ControllerGains]
    linear_velocity_hz: float
    linear_margins: dict[str, Margins]
    search: SearchResult | None
    before: Proof
    after: Proof | None
    breakdown: dict[str, dict[str, float]]  # what the gain and the rise change each bring
    wall_s: dict[str, float]
    spread_declared: Declared | None = None  # the spread judged over, entry by entry
    spread_required: int = 0  # passes the search asked of its draw
    validations: int = 0  # candidates the search validated on the fresh draw


def _tuned_gains(best: Run, start: ControllerGains, how: str) -> ControllerGains:
    prov = dict(start.provenance.entries)
    tuned = {}
    for k in GAIN_FIELDS:
        prov[k] = ("source", how)
        tuned[k] = round_sig(getattr(best.gains, k))
    g = dataclasses.replace(best.gains, sources={**start.sources, "tune": how}, **tuned)
    object.__setattr__(g, "provenance", dataclasses.replace(start.provenance, entries=prov))
    return g


def breakdown(base: Base, base_d: Base, start: ControllerGains, tuned: ControllerGains,
              rise: float, hold: float) -> dict[str, dict[str, float]]:
    """Nominal figures of the four combinations (starting/tuned gains × starting/tuned
    rise): what each change brings on its own and together."""
    out = {}
    for key, b, g, T, H in (("start", base, start, base.rise_time_s, base.hold_s),
                            ("gains only", base_d, tuned, base.rise_time_s, base.hold_s),
                            ("rise only", base, start, rise, hold),
                            ("both", base_d, tuned, rise, hold)):
        f = run_case(b, gains_case(g, T, H))
        out[key] = {k: f[k] for k in BREAKDOWN} | {"rise_time_s": T}
    return out


def _by_delay(chk: SpreadCheck, v: Verdict) -> str:
    return ", ".join(f"{d} tick(s) {p}/{n}" for d, (p, n) in chk.by_delay(v).items())


def _refusal(res: SearchResult, check: SpreadCheck, base_d: Base, o: TuneOptions,
             say: Callable[[str], None]) -> ConfigError:
    """One line: what binds (on which draw, by exchange delay) and the ways out, each one
    complete and checked on the closest candidate's own figures (`remedies`): the shorter
    delay range, the limits and margins together, or the pass rate its draws support."""
    c, rob = o.constraints, o.robustness
    ways: list[str] = []
    close = res.closest
    what = "no candidate met every limit on the nominal plant"
    if close is not None:
        case = gains_case(close.gains, close.rise_time_s, close.hold_s)
        say("  nothing holds: judging the closest candidate on every draw of both draws, "
            "for the ways out")
        v = check.judge(case, stop_early=False, validate=True, tally=False, run_all=True)
        fresh, second = v.validation, v.second
        if v.holds_here and second is not None and not second.holds_here:
            what = (f"the closest holds on the search's draw ({v.passed}/{v.total}) but not on "
                    f"its second: {second.passed}/{second.total} (needs {second.required}; "
                    f"binding: {second.binding}; by exchange delay: "
                    f"{_by_delay(check.second, second)})")
        elif v.holds_here and fresh is not None:
            lo, hi = fresh.interval
            what = (f"the closest holds on the search's draws ({v.passed}/{v.total}"
                    + (f", {second.passed}/{second.total}" if second is not None else "")
                    + f") but not on the fresh one: {fresh.passed}/{fresh.total} pass, "
                    f"{100 * fresh.confidence:g} % Clopper-Pearson interval "
                    f"{100 * lo:.2f}-{100 * hi:.2f} % does not clear {rob.pass_rate:g} "
                    f"(binding: {fresh.binding}; by exchange delay: "
                    f"{_by_delay(check.validation, fresh)})")
        else:
            what = (f"the closest passes {v.passed}/{v.total} of the search's draw (needs "
                    f"{v.required}; binding: {v.binding}; by exchange delay: "
                    f"{_by_delay(check, v)})")
        d = remedies.delay_range(v, check, case)
        if d is not None:
            ways.append(f"--delay {d[0]}:{d[1]}")
    lo, hi = check.declared.delay_ticks
    if hi > lo and not any(w.startswith("--delay") for w in ways):
        # the top tick of delay may be what binds: search again without it
        say(f"  searching again with --delay {lo}:{hi - 1}, for whether that would hold")
        shorter = SpreadCheck(base_d, replace_spread(rob, delay_ticks=(lo, hi - 1)), c)
        pts = o_points(base_d)
        if search(base_d, pts["hold"], pts["crack"], o.objective, c, *_rises(base_d, o),
                  shorter, delay=o.targets.delay_ticks, fixed=_fixed(o.targets), seed=o.seed,
                  rounds=DIAGNOSTIC_ROUNDS).best is not None:
            ways.insert(0, f"--delay {lo}:{hi - 1}")
    if close is not None:
        lm = remedies.limits_and_margins(v, check)
        if lm is not None and remedies.holds_with(
                v, check, remedies.constraints_with(c, lm[0]), rob.pass_rate):
            ways.append(lm[1])
        r = remedies.pass_rate(v, check)
        if r is not None:
            ways.append(f"--pass-rate {r:g}")
    if not any("--pm" in w or "--gm" in w for w in ways):
        # the margins over the spread may be what binds: the best gains that hold without
        # them, and the margins those keep on the draws they need
        say("  searching again without the margins, for the margins that would hold")
        free = dataclasses.replace(c, pm_deg=0.0, gm_db=-math.inf)
        pts = o_points(base_d)
        free_check = SpreadCheck(base_d, rob, free)
        loose = search(base_d, pts["hold"], pts["crack"], o.objective, free, *_rises(base_d, o),
                       free_check, delay=o.targets.delay_ticks, fixed=_fixed(o.targets),
                       seed=o.seed, rounds=DIAGNOSTIC_ROUNDS)
        if loose.best is not None:
            b = loose.best
            v2 = free_check.judge(gains_case(b.gains, b.rise_time_s, b.hold_s),
                                  stop_early=False, validate=True, tally=False, run_all=True)
            lm = remedies.limits_and_margins(v2, free_check, c)
            if lm is not None and remedies.holds_with(
                    v2, free_check, remedies.constraints_with(c, lm[0]), rob.pass_rate):
                ways.append(lm[1])
    fresh_n = len(check.validation.cases) if check.validation is not None else 0
    return ConfigError("spread", f"no gains hold over the spread ({len(check.cases)} "
                       f"{rob.mode}s and {fresh_n} fresh draws, pass rate {rob.pass_rate:g}, "
                       f"limits less {rob.limit_margin:g}) with PM >= {c.pm_deg:g} deg and "
                       f"GM >= {c.gm_db:g} dB at every loop break on each draw (its own plant "
                       f"and exchange delay): {what}; would hold with: "
                       f"{' | or | '.join(ways) or 'none found'}")


def o_points(b: Base) -> dict[str, OperatingPoint]:
    return operating_points(b.plant, b.gas, b.lift_m)


def _fixed(t: Targets) -> dict[str, float]:
    return {k: v for k, v in t.shape().items() if k in t.asked and v is not None}


def _rises(b: Base, o: TuneOptions) -> tuple[float, float]:
    c = o.constraints
    lim = rise_limits(b.plant, b.gas, b.gains, b.lift_m, c.max_current_A, c.max_voltage_V)
    return lim.shortest_s, b.rise_time_s + b.hold_s


def drive_defaults(c: Constraints, plant: PlantParams) -> Constraints:
    """A current or voltage limit not given (NaN) is the valve's own drive's: its current
    limit and supply (a 24 V / 5 A rig was judged against the paper's 60 V / 15 A)."""
    d = plant.drive
    return dataclasses.replace(
        c, max_current_A=d.current_limit_A if math.isnan(c.max_current_A) else c.max_current_A,
        max_voltage_V=d.supply_V if math.isnan(c.max_voltage_V) else c.max_voltage_V)


def tune(opts: TuneOptions, say: Callable[[str], None] = lambda _m: None) -> TuneResult:
    t_start = time.perf_counter()
    walls: dict[str, float] = {}
    sc = load_scenario(opts.scenario)
    plant = load_plant(opts.plant) if opts.plant else None
    gains = load_gains(opts.gains) if opts.gains else None
    base = base_from_scenario(sc, opts.valve, plant, gains)
    opts = dataclasses.replace(opts, constraints=drive_defaults(opts.constraints, base.plant))
    c, t, rob = opts.constraints, opts.targets, opts.robustness
    rob.check()
    if base.lift_m > base.gains.position_limit_m:
        raise ConfigError(f"{sc.path}: lift_m", f"{base.lift_m:g} m beyond the gains' position "
                          f"limit {base.gains.position_limit_m:g} m")
    points = operating_points(base.plant, base.gas, base.lift_m)
    duration = base.rise_time_s + base.hold_s
    lim = rise_limits(base.plant, base.gas, base.gains, base.lift_m, c.max_current_A,
                      c.max_voltage_V)
    check_supply(base.plant, base.gas, base.gains, base.lift_m, lim, duration,
                 c.max_current_A, c.max_voltage_V)
    if math.isfinite(c.max_lift_time_s):
        check_lift_time(lim, c.max_lift_time_s, base.lift_m, base.gas, c.max_current_A,
                        c.max_voltage_V)
    say(f"{opts.valve}: checking targets ({t.delay_ticks} tick(s) of exchange delay in every "
        f"margin; PM >= {t.pm_deg:g} deg, GM >= {t.gm_db:g} dB at every loop break)")
    f_v = check_targets(base.plant, base.gains, points["hold"], t)
    plant_d, g_lin = design(base.plant, base.gains, points["hold"], t, f_v)
    plant_d = with_current_gains(plant_d, round_sig(plant_d.drive.current_kp_V_per_A),
                                 round_sig(plant_d.drive.current_ki_V_per_A_s))
    base_d = dataclasses.replace(base, plant=plant_d)
    lin_margins = loop_margins(build_loops(plant_d, g_lin, points["hold"], t.delay_ticks),
                               plant_d)
    walls["design_s"] = time.perf_counter() - t_start
    check_start = SpreadCheck(base, rob, c)
    check = SpreadCheck(base_d, rob, c)
    result, best = None, None
    if opts.search:
        if opts.objective == "energy" and not math.isfinite(c.max_lift_time_s):
            cap = run_case(base)["lift_time_s"]
            c = dataclasses.replace(c, max_lift_time_s=cap)
            opts = dataclasses.replace(opts, constraints=c)
            check, check_start = SpreadCheck(base_d, rob, c), SpreadCheck(base, rob, c)
            say(f"  energy objective: lift time capped at the starting gains' {cap * 1e3:.2f} ms")
        say(f"  searching ({opts.objective}) over rise times {lim.shortest_s * 1e3:.2f}-"
            f"{duration * 1e3:.2f} ms, each candidate judged over {len(check.cases)} "
            f"{rob.mode}s of the spread (pass rate {rob.pass_rate:g})")
        t0 = time.perf_counter()
        shape = {**t.shape(), "velocity_hz": f_v}
        result = search(base_d, points["hold"], points["crack"], opts.objective, c,
                        lim.shortest_s, duration, check, delay=t.delay_ticks,
                        fixed=_fixed(t), seed=opts.seed, say=say, seeds=[(g_lin, shape)],
                        box={"velocity_hz": (20.0, max(40.0, 2.5 * f_v))})
        walls["search_s"] = time.perf_counter() - t0
        best = result.best
        if best is None:
            raise _refusal(result, check, base_d, opts, say)
    t0 = time.perf_counter()
    say("  proving the starting and the tuned gains (harness, margins, steps, spread)")
    before = prove("before", base, base.plant, base.gains, base.rise_time_s, base.hold_s,
                   points, t.delay_ticks, check_start)
    after, parts = None, {}
    if best is not None:
        how = (f"lvvactl tune ({opts.objective}, robust: {rob.mode} {len(check.cases)}, pass "
               f"rate {rob.pass_rate:g}), {opts.scenario}/{opts.valve}, seed {opts.seed}")
        g_t = _tuned_gains(best, base.gains, how)
        after = prove("after", base, plant_d, g_t, best.rise_time_s, best.hold_s, points,
                      t.delay_ticks, check)
        parts = breakdown(base, base_d, base.gains, g_t, best.rise_time_s, best.hold_s)
    elif not opts.search:
        how = f"lvvactl tune --no-search (linear design), {opts.scenario}/{opts.valve}"
        lin_run = Run(g_lin, base.rise_time_s, base.hold_s, {}, [])
        after = prove("linear design", base, plant_d, _tuned_gains(lin_run, base.gains, how),
                      base.rise_time_s, base.hold_s, points, t.delay_ticks, check)
    walls["proof_s"] = time.perf_counter() - t0
    walls["total_s"] = time.perf_counter() - t_start
    return TuneResult(opts, base, lim, points, (plant_d, g_lin), f_v, lin_margins, result,
                      before, after, parts, walls, check.declared, check.required,
                      check.validation.validated if check.validation is not None else 0)
