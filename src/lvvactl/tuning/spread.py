"""Gain sweeps and Monte Carlo over parameter spread, as cases for `batch`, rows for a table.

Gain (or any) sweep: `--vary name=lo:hi:n` (n values, evenly spaced) or `name=a,b,c`, several
of them crossed into a full grid; names as in `batch` (gains.vel_gain_A_s_per_m, ...).

Monte Carlo over the spread a rig shows, each sample one case. The spread is data: the plant
file's `spread:` section (`lvvactl.plant.params.PlantSpread`: per quantity its distribution,
range and source), any entry overridden for a run by an option (`Spread`'s fields, the
command line's --mass-sd, --kf-sd, --temp, --gas-spread, --supply-spread, --delay). A draw:
- moving mass and force constant (kf and kb alike): factors;
- coil temperature, each branch its own when the entry is per branch: that branch's
  R = R_file·(1 + α_j·(T_j − 20 °C)) (α_j its temperature_coefficient_per_K, copper 0.00393 /K;
  T_ref = 20 °C, *assumed*: the paper gives R without a temperature) and
  L = L_file·(1 + β·(T_j − 20 °C)), β drawn from the inductance's coefficient entry;
- the drive resistance (FETs and sense resistor), as it is;
- gas load: the scenario's pressure difference at opening times a factor; supply: a factor;
- CAN exchange delay: a whole number of controller ticks for the whole cycle.
Seeded, so a spread run is reproducible and can be rerun on another executor for the same rows.
`spread_corners` gives the box's corners instead (normal entries at ±`CORNER_SD` standard
deviations, the others at their range's ends), for a worst-case check.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lvvactl.errors import ConfigError
from lvvactl.hil.cycles import as_figures
from lvvactl.plant.params import SPREAD_LIMITS, PlantParams, PlantSpread, SpreadEntry
from lvvactl.tuning.batch import MAX_DELAY_TICKS, Case
from lvvactl.tuning.constraints import Constraints, violations

T_REF_C = 20.0
CORNER_SD = 2.0  # corners of a normal draw at ±2 sd: 95 % of a rig's spread inside
ENTRIES = tuple(SPREAD_LIMITS)  # the spread's quantities, in drawing order
FACTOR_ENTRIES = ("moving_mass", "force_constant", "gas_pressure", "supply_voltage")


def parse_vary(spec: str) -> tuple[str, list[float]]:
    """'name=lo:hi:n' or 'name=a,b,c' -> (name, values)."""
    name, eq, values = spec.partition("=")
    if not eq or not name or not values:
        raise ConfigError(f"--vary {spec}", "expected name=lo:hi:n or name=a,b,c")
    try:
        if ":" in values:
            lo, hi, n = values.split(":")
            count = int(n)
            if count < 1:
                raise ValueError
            return name, [float(v) for v in np.linspace(float(lo), float(hi), count)]
        return name, [float(v) for v in values.split(",")]
    except ValueError:
        raise ConfigError(f"--vary {spec}", "values must be numbers: lo:hi:n (n a whole "
                          "number >= 1) or a,b,c") from None


def grid(varies: list[tuple[str, list[float]]]) -> list[Case]:
    names = [n for n, _ in varies]
    if len(set(names)) != len(names):
        raise ConfigError("--vary", "each name may be varied once")
    return [dict(zip(names, combo, strict=True))
            for combo in itertools.product(*(v for _, v in varies))]


@dataclass(frozen=True)
class Spread:
    """Options over the plant file's declared spread, each None unless given (then that
    entry is the option's for this run): relative sd of mass and force constant (normal,
    kept within ±3 sd), the coil temperature's range (uniform, per branch as declared), the
    ± shares of gas and supply (uniform), the exchange delay's range in whole ticks."""

    mass_sd: float | None = None
    temp_c: tuple[float, float] | None = None
    kf_sd: float | None = None
    gas_spread: float | None = None
    supply_spread: float | None = None
    delay_ticks: tuple[int, int] | None = None

    def check(self) -> None:
        """One line naming the option of a spread no draw can come from."""
        for name, v in (("--mass-sd", self.mass_sd), ("--kf-sd", self.kf_sd),
                        ("--gas-spread", self.gas_spread),
                        ("--supply-spread", self.supply_spread)):
            if v is not None and not 0.0 <= v < 0.5:
                raise ConfigError(name, f"a share from 0 to 0.5 (exclusive), got {v:g}")
        if self.temp_c is not None and self.temp_c[0] > self.temp_c[1]:
            raise ConfigError("--temp", "give the range low:high")
        if self.delay_ticks is not None:
            lo, hi = self.delay_ticks
            if not 0 <= lo <= hi <= MAX_DELAY_TICKS:
                raise ConfigError("--delay", f"whole ticks 0 <= lo <= hi <= {MAX_DELAY_TICKS}, "
                                  f"got {lo}:{hi}")

    def declared(self, plant: PlantParams) -> Declared:
        """The plant file's spread with the options given laid over it."""
        self.check()
        entries = {k: getattr(plant.spread, k) for k in ENTRIES}
        origin = {k: (f"plant file ({plant.name})" if _declared_in_file(plant.spread, k)
                      else "lvvactl's default (the plant file declares none)") for k in ENTRIES}
        given = {"moving_mass": ("--mass-sd", self.mass_sd), "force_constant": ("--kf-sd",
                                                                              self.kf_sd)}
        for k, (flag, sd) in given.items():
            if sd is not None:
                entries[k] = (SpreadEntry("normal", [1 - 3 * sd, 1 + 3 * sd], sd, False,
                                          f"{flag} {sd:g}") if sd > 0 else
                              SpreadEntry("fixed", [1.0, 1.0], 0.0, False, f"{flag} 0"))
                origin[k] = flag
        for k, flag, share in (("gas_pressure", "--gas-spread", self.gas_spread),
                               ("supply_voltage", "--supply-spread", self.supply_spread)):
            if share is not None:
                entries[k] = SpreadEntry("uniform" if share > 0 else "fixed",
                                         [1 - share, 1 + share], 0.0, False, f"{flag} {share:g}")
                origin[k] = flag
        if self.temp_c is not None:
            lo, hi = (float(v) for v in self.temp_c)
            entries["coil_temperature_C"] = SpreadEntry(
                "uniform" if hi > lo else "fixed", [lo, hi], 0.0,
                entries["coil_temperature_C"].per_branch, f"--temp {lo:g}:{hi:g}")
            origin["coil_temperature_C"] = "--temp"
        if self.delay_ticks is not None:
            lo, hi = (int(v) for v in self.delay_ticks)
            entries["exchange_delay_ticks"] = SpreadEntry(
                "uniform" if hi > lo else "fixed", [float(lo), float(hi)], 0.0, False,
                f"--delay {lo}:{hi}")
            origin["exchange_delay_ticks"] = "--delay"
        return Declared(entries, origin, len(plant.coils))


def _declared_in_file(s: PlantSpread, key: str) -> bool:
    return getattr(s, key) != getattr(PlantSpread(), key)


@dataclass(frozen=True)
class Declared:
    """The spread draws come from: each entry and where it came from."""

    entries: dict[str, SpreadEntry]
    origin: dict[str, str]
    branches: int

    @property
    def delay_ticks(self) -> tuple[int, int]:
        lo, hi = self.entries["exchange_delay_ticks"].range
        return int(lo), int(hi)

    def replace(self, key: str, entry: SpreadEntry, origin: str) -> Declared:
        return dataclasses.replace(self, entries={**self.entries, key: entry},
                                   origin={**self.origin, key: origin})

    def rows(self) -> list[dict]:
        """One row an entry, for the report: name, distribution, range, sd, source."""
        out = []
        for k in ENTRIES:
            e = self.entries[k]
            unit = SPREAD_LIMITS[k][2] or ("factor" if k in FACTOR_ENTRIES else "")
            out.append({"name": k, "distribution": e.distribution, "range": list(e.range),
                        "sd": e.sd if e.distribution == "normal" else None, "unit": unit,
                        "per_branch": e.per_branch, "origin": self.origin[k],
                        "source": e.source or f"assumed: {e.assumed}"})
        return out


def _draw(rng: np.random.Generator, e: SpreadEntry, n: int) -> np.ndarray:
    lo, hi = e.range
    if e.distribution == "fixed" or hi == lo:
        return np.full(n, lo)
    if e.distribution == "uniform":
        return rng.uniform(lo, hi, n)
    mid = 0.5 * (lo + hi)
    v = rng.normal(mid, e.sd, n)
    for _ in range(100):  # outside the range: drawn again (the range truncates the normal)
        bad = (v < lo) | (v > hi)
        if not bad.any():
            break
        v[bad] = rng.normal(mid, e.sd, int(bad.sum()))
    return np.clip(v, lo, hi)


def _case(plant: PlantParams, m: float, temps: tuple[float, ...], beta: float, r0: float,
          k: float, g: float, u: float, d: int) -> tuple[Case, dict]:
    r = tuple(1.0 + b.temperature_coefficient_per_K * (t - T_REF_C)
              for b, t in zip(plant.coils, temps, strict=True))
    ell = tuple(1.0 + beta * (t - T_REF_C) for t in temps)
    case = {"mechanics.moving_mass_kg*": m, "coils.force_constant_N_per_A*": k,
            "coils.back_emf_V_s_per_m*": k, "drive.resistance_ohm": r0,
            "gas.pressure_difference_Pa*": g, "drive.supply_V*": u,
            "bus.exchange_delay_ticks": float(d)}
    for j, (rj, lj) in enumerate(zip(r, ell, strict=True)):
        case[f"coils[{j}].resistance_ohm*"] = rj
        case[f"coils[{j}].inductance_H*"] = lj
    drawn = {"mass_factor": m, "coil_temp_C": max(temps), "coil_temps_C": temps,
             "resistance_factor": r[int(np.argmax(temps))], "resistance_factors": r,
             "inductance_factors": ell, "inductance_coefficient_per_K": beta,
             "drive_resistance_ohm": r0, "kf_factor": k, "gas_factor": g,
             "supply_factor": u, "delay_ticks": d}
    return case, drawn


def spread_cases(n: int, s: Spread | Declared, seed: int = 0, *, plant: PlantParams
                 ) -> tuple[list[Case], list[dict]]:
    """(cases, the drawn parameters of each: mass factor, coil temperatures (the hottest
    branch's as coil_temp_C), resistance and inductance factors per branch, the drive
    resistance, kf, gas and supply factors, exchange delay)."""
    if n < 1:
        raise ConfigError("--samples", f"need at least 1, got {n}")
    decl = s.declared(plant) if isinstance(s, Spread) else s
    rng = np.random.default_rng(seed)
    e = decl.entries
    mass = _draw(rng, e["moving_mass"], n)
    kf = _draw(rng, e["force_constant"], n)
    nb = decl.branches if e["coil_temperature_C"].per_branch else 1
    temps = np.column_stack([_draw(rng, e["coil_temperature_C"], n) for _ in range(nb)])
    temps = np.repeat(temps, decl.branches // nb, axis=1) if nb == 1 else temps
    beta = _draw(rng, e["inductance_temperature_coefficient_per_K"], n)
    r0 = _draw(rng, e["drive_resistance_ohm"], n)
    gas = _draw(rng, e["gas_pressure"], n)
    supply = _draw(rng, e["supply_voltage"], n)
    lo, hi = decl.delay_ticks
    delay = rng.integers(lo, hi + 1, n)
    pairs = [_case(plant, float(mass[i]), tuple(float(t) for t in temps[i]), float(beta[i]),
                   float(r0[i]), float(kf[i]), float(gas[i]), float(supply[i]), int(delay[i]))
             for i in range(n)]
    return [c for c, _ in pairs], [d for _, d in pairs]


def _ends(e: SpreadEntry) -> tuple[float, ...]:
    lo, hi = e.range
    if e.distribution == "fixed" or hi == lo:
        return (lo,)
    if e.distribution == "normal":
        mid = 0.5 * (lo + hi)
        return (max(lo, mid - CORNER_SD * e.sd), min(hi, mid + CORNER_SD * e.sd))
    return (lo, hi)


def spread_corners(s: Spread | Declared, *, plant: PlantParams
                   ) -> tuple[list[Case], list[dict]]:
    """Every corner of the spread's box: normal entries at ±CORNER_SD sd, the others at
    their range's ends, each coil branch's temperature an axis of its own when per branch."""
    decl = s.declared(plant) if isinstance(s, Spread) else s
    e = decl.entries
    nb = decl.branches if e["coil_temperature_C"].per_branch else 1
    axes = [_ends(e["moving_mass"]), *([_ends(e["coil_temperature_C"])] * nb),
            _ends(e["inductance_temperature_coefficient_per_K"]),
            _ends(e["drive_resistance_ohm"]), _ends(e["force_constant"]),
            _ends(e["gas_pressure"]), _ends(e["supply_voltage"]),
            tuple(float(d) for d in sorted(set(decl.delay_ticks)))]
    pairs = []
    for m, *rest in itertools.product(*axes):
        temps, (beta, r0, k, g, u, d) = tuple(rest[:nb]), rest[nb:]
        temps = temps * (decl.branches // nb) if nb == 1 else temps
        pairs.append(_case(plant, float(m), tuple(float(t) for t in temps), float(beta),
                           float(r0), float(k), float(g), float(u), int(d)))
    return [c for c, _ in pairs], [d for _, d in pairs]


def _flat(col: dict) -> dict:
    """A drawn row's per-branch tuples as one column a branch (coil_temps_C_0, ...)."""
    out = {}
    for k, v in col.items():
        if isinstance(v, tuple):
            out.update({f"{k}_{j}": x for j, x in enumerate(v)})
        else:
            out[k] = v
    return out


def rows(columns: list[dict], figures: np.ndarray, c: Constraints) -> list[dict]:
    out = []
    for col, row in zip(map(_flat, columns), figures, strict=True):
        f = as_figures(row)
        broken = violations(f, c)
        out.append({**col, **f, "feasible": not broken, "broken": "; ".join(broken)})
    return out


def write_csv(table: list[dict], path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(table[0]))
        w.writeheader()
        for r in table:
            w.writerow({k: (f"{v:.9g}" if isinstance(v, float) else v) for k, v in r.items()})
    return path


def summary(table: list[dict]) -> dict:
    """Share meeting every constraint, and 5/50/95 % points of the main figures."""
    out = {"runs": len(table), "feasible_share": sum(r["feasible"] for r in table) / len(table)}
    for key in ("lift_time_s", "energy_cycle_J", "peak_current_A", "peak_voltage_V",
                "seating_velocity_m_per_s", "overshoot_m"):
        v = np.array([r[key] for r in table], float)
        v = v[np.isfinite(v)]
        out[key] = ({f"p{q}": float(np.percentile(v, q)) for q in (5, 50, 95)} if v.size
                    else None)
    broken: dict[str, int] = {}
    for r in table:
        for b in filter(None, r["broken"].split("; ")):
            broken[b] = broken.get(b, 0) + 1
    out["broken_by"] = broken
    return out


# how `summary_text` shows each figure: (label, unit, factor from SI)
SHOWN = {"lift_time_s": ("lift time", "ms", 1e3), "energy_cycle_J": ("energy a cycle", "J", 1.0),
         "peak_current_A": ("peak current", "A", 1.0), "peak_voltage_V": ("peak voltage", "V", 1.0),
         "seating_velocity_m_per_s": ("seating velocity", "m/s", 1.0),
         "overshoot_m": ("overshoot", "µm", 1e6)}


def summary_text(s: dict) -> str:
    """`summary` as a table to read (`--json` prints the summary itself).

    >>> print(summary_text({"runs": 2, "feasible_share": 0.5, "lift_time_s": {"p5": 0.0112,
    ...     "p50": 0.0118, "p95": 0.012}, "broken_by": {"seating velocity": 1}}))
    2 plants of the spread, 50.0 % meet every limit
    figure           unit       p5     p50     p95
    lift time        ms       11.2    11.8      12
    broken by: seating velocity 1
    """
    lines = [f"{s['runs']} plants of the spread, {100 * s['feasible_share']:.1f} % meet every "
             "limit", f"{'figure':<16} {'unit':<5} {'p5':>7} {'p50':>7} {'p95':>7}"]
    for key, (label, unit, k) in SHOWN.items():
        q = s.get(key)
        if q is not None:
            lines.append(f"{label:<16} {unit:<5} " + " ".join(f"{k * q[p]:7.4g}"
                                                               for p in ("p5", "p50", "p95")))
    broken = s.get("broken_by") or {}
    if broken:
        lines.append("broken by: " + ", ".join(f"{b} {n}" for b, n in broken.items()))
    return "\n".join(lines)
