"""The paper's bench: the emulator's figures beside the paper's, with the misses explained.

Parts: the operating-point table (per valve and figure: paper, emulated, difference, target),
the stroke sweep and the pressure comparison (energy per cycle), the peak-current bound any
profile needs (`lvvactl.hil.least_current`, from the plant and gas profile that run), and the
best explanation `lvvactl fit-paper` found for the misses (its cached report, when it was made
from these files), beside the paper's model, with what it leaves unexplained.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from lvvactl.controller import cascade, faults
from lvvactl.hil.least_current import CurrentBound, least_peak_current
from lvvactl.hil.metrics import CycleMetrics, valve_cycles
from lvvactl.hil.run import run_setup
from lvvactl.hil.scenario import Event, Scenario, Valve
from lvvactl.hil.setup import ValveSetup, check_events, setup_valve
from lvvactl.hil.trace import Trace
from lvvactl.plant.gas import GasLoad

PAPER_FILE = Path(__file__).resolve().parent / "paper.yaml"

# figure -> (display scale, display unit, SI unit, label)
DISPLAY = {
    "lift_m": (1e3, "mm", "m", "lift"), "lift_time_s": (1e3, "ms", "s", "lift time"),
    "opening_duration_s": (1e3, "ms", "s", "opening duration"),
    "peak_velocity_m_per_s": (1.0, "m/s", "m/s", "peak velocity"),
    "peak_current_A": (1.0, "A", "A", "peak current"),
    "peak_voltage_V": (1.0, "V", "V", "peak drive voltage"),
    "holding_current_A": (1.0, "A", "A", "holding current"),
    "response_time_s": (1e3, "ms", "s", "response time"),
    "position_error_m": (1e3, "mm", "m", "position error"),
    "seating_velocity_m_per_s": (1.0, "m/s", "m/s", "seating velocity"),
    "energy_cycle_J": (1.0, "J", "J", "energy per cycle"),
    "electrical_share_pct": (1.0, "%", "%", "electrical loss share"),
    "gas_share_pct": (1.0, "%", "%", "gas-force loss share"),
}


@dataclass
class Row:
    valve: str
    figure: str
    paper: float
    emulated: float
    tolerance_pct: float | None = None
    note: str = ""
    set_by: str = ""  # a figure the scenario's trigger sets: shown, not judged

    @property
    def diff_pct(self) -> float:
        return 100.0 * (self.emulated / self.paper - 1.0) if self.paper else math.nan

    @property
    def within(self) -> bool | None:
        if self.tolerance_pct is None or self.set_by:
            return None
        return abs(self.diff_pct) <= self.tolerance_pct

    def as_dict(self) -> dict:
        def finite(x: float) -> float | None:  # JSON has no NaN: no paper figure is null
            return None if x is None or math.isnan(x) else x
        return {"paper": finite(self.paper), "emulated": finite(self.emulated),
                "unit": DISPLAY[self.figure][2], "diff_pct": finite(self.diff_pct),
                "tolerance_pct": self.tolerance_pct, "within": self.within, "note": self.note,
                "set_by": self.set_by or None}


@dataclass
class BenchReport:
    rows: list[Row]
    sweep: list[dict] = field(default_factory=list)
    pressure: list[dict] = field(default_factory=list)
    fit: dict | None = None     # what `lvvactl fit-paper` found (load_fit)
    notes: list[str] = field(default_factory=list)
    cycles: dict[str, list[CycleMetrics]] = field(default_factory=dict)
    current_bounds: dict[str, dict] = field(default_factory=dict)


def paper_figures() -> dict:
    return yaml.safe_load(PAPER_FILE.read_text())


def mean_metrics(cycles: list[CycleMetrics]) -> dict[str, float]:
    """Mean of each figure over the cycles after the first (which starts from rest)."""
    use = cycles[1:] if len(cycles) > 1 else cycles
    keys = DISPLAY.keys()
    return {k: sum(c.as_dict()[k] for c in use) / len(use) for k in keys}


def paper_spec(valve: Valve, operating_point: dict) -> tuple[dict | None, str]:
    """The paper's figures for a valve: its own name's, else its plant's when that is one of
    the paper's (a rig's `intake-a` on the shipped intake plant); (None, "") where the paper
    has none (a user's own valve: its figures are shown emulated only, nothing judged)."""
    for key in (valve.name, valve.plant):
        if key in operating_point:
            return operating_point[key], key
    return None, ""


def emulated_rows(valve: str, cycles: list[CycleMetrics]) -> list[Row]:
    """A valve the paper has no figures for: every figure emulated, nothing to judge."""
    got = mean_metrics(cycles)
    return [Row(valve, fig, math.nan, got[fig]) for fig in DISPLAY]


def operating_rows(valve: str, cycles: list[CycleMetrics], paper: dict) -> list[Row]:
    got = mean_metrics(cycles)
    rows = []
    for fig, spec in paper.items():
        rows.append(Row(valve, fig, float(spec["value"]), got[fig], spec.get("tolerance_pct"),
                        spec.get("note", ""), spec.get("set_by", "")))
    return rows


def current_bound(setup: ValveSetup, paper: dict, gas: GasLoad) -> CurrentBound:
    """The least peak current with which any profile reaches the paper's peak velocity within
    its lift and stops there, against the gas profile the scenario runs and the plant's loads
    (`lvvactl.hil.least_current`: the gas force decays with lift, so it need not act while the
    valve accelerates hardest)."""
    return least_peak_current(setup.plant, gas, paper["lift_m"]["value"],
                              paper["peak_velocity_m_per_s"]["value"])


def peak_current_instant(tr: Trace, event: Event, period_s: float, setup: ValveSetup) -> dict:
    """Where the emulated opening's peak current comes (the second cycle's: the bench's
    figures are the mean after the first): time after the trigger, lift, gas force there,
    position lag behind the reference."""
    t0 = event.time_s % period_s + period_s
    if t0 + event.rise_time_s + 0.002 > float(tr["t"][-1]):
        t0 -= period_s  # a run of one cycle: its own (the second's window was empty: a crash)
    w = tr.window(t0, t0 + event.rise_time_s + 0.002)
    k = int(np.argmax(np.abs(w["i"])))
    return {"time_after_trigger_s": float(w["t"][k] - t0), "x_m": float(w["x"][k]),
            "current_A": float(abs(w["i"][k])),
            "gas_force_N": float(w["p_dif"][k] * setup.plant.valve_area_m2),
            "lag_m": float(w["x_ref"][k] - w["x"][k])}


def _current_note(valve: str, spec: dict, bound: CurrentBound, emulated: float,
                  at: dict) -> str:
    paper = spec["peak_current_A"]["value"]
    v, lift = spec["peak_velocity_m_per_s"]["value"], spec["lift_m"]["value"]
    head = (f"{valve}: any profile that reaches {v} m/s within {lift * 1e3:.2f} mm and stops "
            f"there needs a peak current of at least {bound.explanation()}.")
    if paper < bound.current_A:
        return (head + f" The paper's {paper:.2f} A is below it: its figures are not all "
                "consistent with this plant and gas profile, so a miss is expected.")
    where = (f"the emulated peak {at['current_A']:.2f} A comes "
             f"{at['time_after_trigger_s'] * 1e3:.1f} ms after the trigger at "
             f"{at['x_m'] * 1e3:.3f} mm lift, where the gas force is still "
             f"{at['gas_force_N']:.1f} N and the valve lags its reference by "
             f"{at['lag_m'] * 1e6:.0f} um")
    if emulated <= paper * 1.15:
        return head + f" The paper's {paper:.2f} A is above it; {where}."
    return (head + f" The paper's {paper:.2f} A is above it, so the paper is consistent here "
            f"and the miss is the emulated trajectory's: {where} (the S-curve accelerates "
            "while the gas force acts, and the position loop adds a transient at cracking).")


def _cycles(setup: ValveSetup, events: list[Event], sc: Scenario, cycles: int = 2
            ) -> tuple[list[CycleMetrics], Trace, list[Event]]:
    """The valve's first opening repeated `cycles` periods: metrics, trace and events."""
    period = sc.sequence.period_s
    evs = [dataclasses.replace(ev, time_s=ev.time_s % period + k * period)
           for k in range(cycles) for ev in events[:1]]
    tr = run_setup(setup, evs, cycles * period)
    return valve_cycles(tr, evs, period, setup), tr, evs


def _one_valve(setup: ValveSetup, events: list[Event], sc: Scenario) -> list[CycleMetrics]:
    return _cycles(setup, events, sc)[0]


def stroke_sweep(sc: Scenario, paper: dict) -> list[dict]:
    """Energy per cycle at each stroke of the paper, the same rise time and gains."""
    out = []
    for valve in sc.valves:
        strokes = paper["stroke_sweep"].get(valve.name, {})
        setup = setup_valve(valve, sc.path)
        base = sc.events_for(valve.name)[0]
        for stroke, e_paper in strokes.items():
            ev = dataclasses.replace(base, lift_m=float(stroke))
            check_events([ev], setup, sc.path)
            m = _one_valve(setup, [ev], sc)[-1]
            out.append({"valve": valve.name, "stroke_m": float(stroke), "paper_J": e_paper,
                        "emulated_J": m.energy_cycle_J,
                        "diff_pct": 100 * (m.energy_cycle_J / e_paper - 1),
                        "tolerance_pct": paper["stroke_sweep"]["tolerance_pct"]})
    return out


def pressure_comparison(sc: Scenario, paper: dict) -> list[dict]:
    out = []
    for valve in sc.valves:
        for p, e_paper in paper["pressure"].get(valve.name, {}).items():
            v = dataclasses.replace(valve, gas=dataclasses.replace(
                valve.gas, pressure_difference_Pa=float(p)))
            m = _one_valve(setup_valve(v, sc.path), sc.events_for(valve.name), sc)[-1]
            out.append({"valve": valve.name, "pressure_difference_Pa": float(p),
                        "paper_J": e_paper, "emulated_J": m.energy_cycle_J,
                        "diff_pct": 100 * (m.energy_cycle_J / e_paper - 1)})
    return out


def load_fit(path: Path, sc: Scenario) -> dict:
    """The explanation `lvvactl fit-paper` found, from its report (read, not refitted: the
    whole fit takes about a minute, ten times the bench). {"status": ...} says whether it is
    there and fresh: a report made from other scenario, plant, gains or paper files than these
    is stale and not shown as this model's explanation."""
    from lvvactl.hil.paper_runs import inputs_fingerprint

    if not path.is_file():
        return {"status": "missing", "path": str(path)}
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        return {"status": f"unreadable ({exc})", "path": str(path)}
    if doc.get("inputs") != inputs_fingerprint(sc):
        return {"status": "stale", "path": str(path)}
    out: dict = {"status": "fresh", "path": str(path), "valves": {}}
    for valve, d in doc.get("valves", {}).items():
        out["valves"][valve] = {
            "best": d["best_text"], "before": d["error_before"], "after": d["error_after"],
            "unexplained": d["unexplained"], "n_figures": d["n_figures"],
            "outside_under_best": d.get("outside_target_under_best", {}),
            "figures": {f["figure"]: f["after"] for f in d["figures"]}}
    # the loops and the profile tuned together for the paper's figures, margins kept (the
    # profile search's, issue 22 item 7): the bench's "tuned" column
    for valve, t in (doc.get("profile_search") or {}).items():
        tuned = t.get("tuned_for_paper") or {}
        if not tuned.get("found") or valve not in out["valves"]:
            continue
        if tuned["meets"]:  # a column only of a design that meets the paper
            out["valves"][valve]["tuned"] = tuned["figures"]
        else:  # what the nearest design misses by, said in a line
            out["valves"][valve]["tuned_misses_pct"] = tuned["misses_pct"]
    return out


def fault_notes(traces: dict[str, Trace]) -> list[str]:
    """A line for each valve whose controller was in FAULT during the run: its figures are
    of a faulted valve (the outside attack ran a scenario whose rise the loop could not
    follow: 96 % of it in FAULT, the table printed as if nothing had happened)."""
    out = []
    for name, tr in traces.items():
        mode, flags = tr["mode"], tr["flags"]
        ok = np.isfinite(mode)
        if not ok.any():
            continue
        share = float(np.mean(mode[ok] == cascade.FAULT))
        if share > 0.0:
            seen = int(np.bitwise_or.reduce(flags[ok & np.isfinite(flags)].astype(np.int64)))
            why = ", ".join(faults.describe(seen & faults.LATCHING)) or "a fault"
            out.append(f"{name}: in FAULT for {100 * share:.1f} % of the run ({why}): its "
                       "figures are those of a faulted valve, not of the scenario's openings")
        rejected = np.isfinite(flags) & (flags.astype(np.int64) & faults.TRIGGER_REJECTED > 0)
        if rejected.any():  # a replayed log's trigger the firmware refused (cascade.trigger)
            # the flag stays up until a reset: its first tick, not a count
            at = float(tr["t"][np.argmax(rejected)])
            out.append(f"{name}: the controller refused a trigger at t = {at:.4f} s (and may "
                       "have refused more after it; trigger_rejected: outside the stroke, or "
                       "opening faster than its gains are proven at): the valve did not make "
                       "that opening")
    return out


def run_bench(sc: Scenario, traces: dict[str, Trace], extras: bool = True,
              fit_path: Path | None = None) -> BenchReport:
    paper = paper_figures()
    rows: list[Row] = []
    cycles: dict[str, list[CycleMetrics]] = {}
    base: dict[str, dict[str, float]] = {}
    notes: list[str] = []
    bounds: dict[str, dict] = {}
    for valve in sc.valves:
        setup = setup_valve(valve, sc.path)
        cyc = valve_cycles(traces[valve.name], sc.events_for(valve.name), sc.sequence.period_s,
                           setup)
        if not cyc:
            continue
        cycles[valve.name] = cyc
        base[valve.name] = mean_metrics(cyc)
        spec, paper_valve = paper_spec(valve, paper["operating_point"])
        if spec is None:
            rows += emulated_rows(valve.name, cyc)
            continue
        vrows = operating_rows(valve.name, cyc, spec)
        if paper_valve != valve.name:
            for r in vrows:
                r.note = f"paper: its {paper_valve}" + (f"; {r.note}" if r.note else "")
        rows += vrows
        bound = current_bound(setup, spec, valve.gas)
        at = peak_current_instant(traces[valve.name], sc.events_for(valve.name)[0],
                                  sc.sequence.period_s, setup)
        notes.append(_current_note(valve.name, spec, bound,
                                   base[valve.name]["peak_current_A"], at))
        bounds[valve.name] = {**dataclasses.asdict(bound), "peak_at": at}
    notes += fault_notes(traces)
    report = BenchReport(rows, notes=notes, cycles=cycles, current_bounds=bounds)
    if extras:
        report.sweep = stroke_sweep(sc, paper)
        report.pressure = pressure_comparison(sc, paper)
    if fit_path is not None:
        report.fit = load_fit(fit_path, sc)
    return report
