"""A tune bundle: the folder `lvvactl tune --out DIR` writes, as one thing the other commands
take with `--gains DIR` (run, sequence, sweep, plant, controller).

`bundle.yaml` names, per valve tuned, the three records tune wrote beside it and what its
report proved with them:

    format: 1
    scenario: leg-10hz            # what tune ran on
    report: report.json           # the report whose verdict confirmed these gains
    valves:
      exhaust:
        gains: exhaust-gains.yaml      # a ControllerGains record
        drive: exhaust-drive.yaml      # plant overrides: the drive's current-loop Cp, Ci
        trigger: exhaust-trigger.yaml  # the S-curve rise time and hold of each opening
        plant: exhaust                 # the plant file the overrides apply to
        lift_m: 0.00624                # the opening the gains were tuned at
        nominal: {lift_time_s: ..., ...}      # the tuned gains' nominal run
        spread: {mode: sample, samples: 200, seed: 0, options: {delay_ticks: [0, 0]},
                 limit_margin: 0.05, pass_rate: 0.99, draws: 200, passed: 200, ...,
                 lift_time_p50_s: ..., ...}   # the search's draw, as the report judged it
        limits: {max_current_A: 15.0, ...}    # the limits judged (less limit_margin)

Paths are relative to the folder. Every value carries its unit in its key. Applied to a
scenario (`apply_bundles`) a bundle's valve gets its gains, its plant with the drive
overrides, and its trigger on every opening, so a run, a bus node or a sweep is the valve
tune proved; a bundle naming a valve the scenario lacks, a missing file or a bad value is a
ConfigError naming the file and key.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml

from lvvactl.controller.gains import ControllerGains, load_gains
from lvvactl.errors import ConfigError
from lvvactl.hil.scenario import Scenario, check_sequence
from lvvactl.plant.params import load_plant, merge_overrides, plant_file
from lvvactl.schema import bounded, load_record, read_yaml

BUNDLE_FILE = "bundle.yaml"
FORMAT = 1
# the figures whose 5/50/95 % points over the spread the report prints (report_text._spread),
# as (stem, unit) of their keys: lift_time_p50_s, energy_cycle_p50_J, ...
QUANTILE_FIGURES = (("lift_time", "s"), ("energy_cycle", "J"), ("peak_current", "A"),
                    ("peak_voltage", "V"), ("seating_velocity", "m_per_s"))
PERCENTILES = (5, 50, 95)


def quantile_key(figure: str, p: int) -> str:
    """`lift_time_s`, 50 -> `lift_time_p50_s` (the unit stays last in the key)."""
    for stem, unit in QUANTILE_FIGURES:
        if figure == f"{stem}_{unit}":
            return f"{stem}_p{p}_{unit}"
    raise KeyError(figure)


@dataclass(frozen=True)
class Trigger:
    """`<valve>-trigger.yaml`: the S-curve tune chose for each opening."""

    rise_time_s: float = bounded(ge=1e-4, le=10.0, source="as a scenario event's rise time")
    hold_s: float = bounded(ge=0.0, le=10.0, source="as a scenario event's hold")


@dataclass(frozen=True)
class Nominal:
    """The tuned gains' nominal run (report.json: after.emulated)."""

    lift_time_s: float = bounded(gt=0.0, le=10.0)
    energy_cycle_J: float = bounded(ge=0.0, le=1e4)
    peak_current_A: float = bounded(ge=0.0, le=1e3)
    peak_voltage_V: float = bounded(ge=0.0, le=1e4)
    seating_velocity_m_per_s: float = bounded(ge=0.0, le=100.0)
    overshoot_m: float = bounded(ge=-0.05, le=0.05, source="negative: the valve stayed short "
                                 "of the lift")
    position_error_m: float = bounded(ge=0.0, le=0.05)


@dataclass(frozen=True)
class SpreadOptions:
    """tune's options laid over the plant file's spread (absent: the file's own entry)."""

    mass_sd: float | None = bounded(None, ge=0.0, lt=0.5)
    kf_sd: float | None = bounded(None, ge=0.0, lt=0.5)
    temp_C: list[float] | None = None  # the unit in the key, as everywhere here
    gas_spread: float | None = bounded(None, ge=0.0, lt=0.5)
    supply_spread: float | None = bounded(None, ge=0.0, lt=0.5)
    delay_ticks: list[int] | None = None


@dataclass(frozen=True)
class SpreadProved:
    """The search's draw as the report judged it: how it was drawn, what passed, and the
    figures' 5/50/95 % points over the draws run (those whose margins held, as the report's)."""

    mode: Literal["sample", "corners"] = "sample"
    samples: int = bounded(200, ge=1, le=1_000_000)
    seed: int = bounded(0, ge=0, le=2**63 - 1)
    options: SpreadOptions = dataclasses.field(default_factory=SpreadOptions)
    limit_margin: float = bounded(0.05, ge=0.0, lt=0.5)
    pass_rate: float = bounded(0.99, gt=0.0, le=1.0)
    draws: int = bounded(0, ge=0, le=10**7)
    passed: int = bounded(0, ge=0, le=10**7)
    margins_met: int = bounded(0, ge=0, le=10**7)
    limits_met: int = bounded(0, ge=0, le=10**7)
    lift_time_p5_s: float | None = None
    lift_time_p50_s: float | None = None
    lift_time_p95_s: float | None = None
    energy_cycle_p5_J: float | None = None
    energy_cycle_p50_J: float | None = None
    energy_cycle_p95_J: float | None = None
    peak_current_p5_A: float | None = None
    peak_current_p50_A: float | None = None
    peak_current_p95_A: float | None = None
    peak_voltage_p5_V: float | None = None
    peak_voltage_p50_V: float | None = None
    peak_voltage_p95_V: float | None = None
    seating_velocity_p5_m_per_s: float | None = None
    seating_velocity_p50_m_per_s: float | None = None
    seating_velocity_p95_m_per_s: float | None = None

    def quantile(self, figure: str, p: int) -> float | None:
        return getattr(self, quantile_key(figure, p))


@dataclass(frozen=True)
class Limits:
    """The limits and margins judged (tuning.constraints.Constraints' fields; a cap absent
    is none)."""

    max_current_A: float = bounded(gt=0.0, le=1e3)
    max_voltage_V: float = bounded(gt=0.0, le=1e4)
    max_overshoot_m: float = bounded(ge=0.0, le=0.05)
    max_seating_velocity_m_per_s: float = bounded(gt=0.0, le=100.0)
    max_position_error_m: float = bounded(gt=0.0, le=0.05)
    pm_deg: float = bounded(ge=0.0, le=180.0)
    gm_db: float = bounded(ge=-100.0, le=100.0)
    max_ms: float | None = bounded(None, gt=0.0)
    max_lift_time_s: float | None = bounded(None, gt=0.0)
    max_energy_J: float | None = bounded(None, gt=0.0)
    crack_stable: bool = False


@dataclass(frozen=True)
class ValveEntry:
    gains: str
    drive: str
    trigger: str
    plant: str
    lift_m: float = bounded(gt=0.0, lt=0.05)
    nominal: Nominal
    spread: SpreadProved
    limits: Limits
    # what tune wrote, to tell a bundle edited since (older bundles have none: not checked):
    # each file's sha256, and the digest of this entry's own proved figures
    sha256: dict[str, str] = dataclasses.field(default_factory=dict)


@dataclass(frozen=True)
class _BundleFile:
    format: int = bounded(ge=1, le=FORMAT, source="bundle formats this lvvactl reads")
    scenario: str = ""
    report: str = ""
    valves: dict[str, Any] = dataclasses.field(default_factory=dict)


@dataclass(frozen=True)
class ValveBundle:
    """One valve of a bundle, its files read and checked."""

    name: str
    entry: ValveEntry
    where: str  # "<bundle.yaml>: valves.<name>", for what a later check refuses
    gains_path: Path
    gains: ControllerGains
    drive: dict[str, Any]  # plant overrides (the drive's Cp, Ci)
    trigger: Trigger


@dataclass(frozen=True)
class Bundle:
    path: Path  # its bundle.yaml
    scenario: str
    report: Path
    valves: dict[str, ValveBundle]
    changed: tuple[str, ...] = ()   # what differs from what tune wrote (sha256), one line each

    @property
    def folder(self) -> Path:
        return self.path.parent


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def entry_digest(entry: dict[str, Any]) -> str:
    """The digest of an entry's proved figures (everything but its sha256 block)."""
    body = {k: v for k, v in entry.items() if k != "sha256"}
    return hashlib.sha256(json.dumps(_plain(body), sort_keys=True).encode()).hexdigest()


def _files_of(folder: Path, entry: dict[str, Any]) -> dict[str, Path]:
    """The files a valve's entry names (the report is written after the bundle: its figures
    are the entry's own, digested with it)."""
    out = {k: (folder / entry[k]) if not Path(entry[k]).is_absolute() else Path(entry[k])
           for k in ("gains", "drive", "trigger")}
    out["plant"] = plant_file(entry["plant"])
    return out


def _changes(folder: Path, raw_entry: dict[str, Any], where: str) -> list[str]:
    """One line per file (or the entry's figures) changed since tune wrote the bundle."""
    sha = raw_entry.get("sha256") or {}
    if not sha:
        return []
    out = []
    for key, path in _files_of(folder, raw_entry).items():
        if key not in sha:
            continue
        if not path.is_file():
            out.append(f"{where}: {key} {path} is gone")
        elif _digest(path) != sha[key]:
            out.append(f"{where}: {key} {path} changed since tune proved the gains")
    if sha.get("entry") and entry_digest(raw_entry) != sha["entry"]:
        out.append(f"{where}: its proved figures (nominal, spread, limits) were edited")
    return out


def is_bundle(path: Path) -> bool:
    return path.is_dir() and (path / BUNDLE_FILE).is_file()


def _file(folder: Path, name: str, where: str) -> Path:
    p = Path(name)
    p = p if p.is_absolute() else folder / p
    if not p.is_file():
        raise ConfigError(where, f"no file {p}")
    return p


def load_bundle(folder: str | Path) -> Bundle:
    """The bundle in `folder` (its bundle.yaml), every file it names read and checked."""
    folder = Path(folder)
    path = folder / BUNDLE_FILE
    if not path.is_file():
        raise ConfigError(str(folder), f"no {BUNDLE_FILE}: not a tune bundle (what `lvvactl "
                          "tune --out DIR` writes once its gains are confirmed)")
    raw = read_yaml(path)
    doc = load_record(_BundleFile, raw, str(path))
    if not doc.valves:
        raise ConfigError(f"{path}: valves", "names no valve")
    valves = {}
    changed: list[str] = []
    for name, entry_raw in doc.valves.items():
        key = f"valves.{name}"
        where = f"{path}: {key}"
        entry = load_record(ValveEntry, entry_raw, str(path), prefix=f"{key}.")
        gains_path = _file(folder, entry.gains, f"{where}.gains")
        drive_path = _file(folder, entry.drive, f"{where}.drive")
        trigger_path = _file(folder, entry.trigger, f"{where}.trigger")
        try:
            gains = load_gains(gains_path)
        except ConfigError as exc:  # its own error names the file and key: said with ours
            raise ConfigError(f"{where}.gains", str(exc)) from None
        drive = read_yaml(drive_path)
        try:  # the overrides on the plant they were written for, checked as a whole
            load_plant(entry.plant, drive)
        except ConfigError as exc:
            raise ConfigError(f"{where}.drive", f"{drive_path}: {exc}") from None
        trigger = load_record(Trigger, read_yaml(trigger_path), str(trigger_path))
        valves[str(name)] = ValveBundle(str(name), entry, where, gains_path, gains, drive,
                                        trigger)
        changed += _changes(folder, dict(entry_raw), where)
    report = folder / doc.report if doc.report else path
    return Bundle(path, doc.scenario, report, valves, tuple(changed))


def apply_bundles(sc: Scenario, bundles: list[Bundle]) -> tuple[Scenario, list[str]]:
    """The scenario with each bundle's valves as tune proved them: their gains file, their
    plant with the drive overrides (over the scenario's own overrides when it is the plant tune
    ran on, as tune's own plant had them), the tuned rise time and hold on every opening; and
    notes of what differs from what tune ran (another plant file, another lift)."""
    names = [v.name for v in sc.valves]
    by_name: dict[str, tuple[Bundle, ValveBundle]] = {}
    for b in bundles:
        for name, vb in b.valves.items():
            if name not in names:
                raise ConfigError(vb.where, f"no valve {name!r} in {sc.path} (its valves: "
                                  f"{', '.join(names)})")
            if name in by_name:
                other = by_name[name][0].path
                raise ConfigError(vb.where, "the bundle is given twice" if other == b.path else
                                  f"valve {name!r} is in {other} too: give each valve one "
                                  "bundle")
            by_name[name] = (b, vb)
    if not by_name:
        return sc, []
    notes: list[str] = [f"{line}: this run is not the one its report proved"
                        for b in {id(b): b for b, _ in by_name.values()}.values()
                        for line in b.changed]
    valves = []
    for v in sc.valves:
        if v.name not in by_name:
            valves.append(v)
            continue
        b, vb = by_name[v.name]
        same = plant_file(v.plant).resolve() == plant_file(vb.entry.plant).resolve()
        if not same:
            notes.append(f"{vb.where}.plant: {vb.entry.plant} (the plant tune proved the gains "
                         f"on) instead of the scenario's {v.plant}")
        own = v.plant_overrides if same and isinstance(v.plant_overrides, dict) else {}
        valves.append(dataclasses.replace(v, plant=vb.entry.plant, gains=str(vb.gains_path),
                                          plant_overrides=merge_overrides(own, vb.drive)))
    events = []
    for ev in sc.sequence.events:
        hit = by_name.get(ev.valve)
        if hit is None or ev.action != "open":
            events.append(ev)
            continue
        vb = hit[1]
        if abs(ev.lift_m - vb.entry.lift_m) > 1e-9:
            notes.append(f"{vb.where}.lift_m: tuned at {vb.entry.lift_m * 1e3:g} mm, this "
                         f"opening lifts {ev.lift_m * 1e3:g} mm (the trigger applies as tuned)")
        events.append(dataclasses.replace(ev, rise_time_s=vb.trigger.rise_time_s,
                                          hold_s=vb.trigger.hold_s))
    out = dataclasses.replace(sc, valves=valves,
                              sequence=dataclasses.replace(sc.sequence, events=events),
                              sources={**sc.sources, **{f"gains bundle {name}": str(b.path)
                                                        for name, (b, _) in by_name.items()}})
    # the tuned rise and hold must still fit the period (another scenario's may be shorter)
    check_sequence(out, f"{sc.path} with the trigger of "
                   + ", ".join(str(b.path) for b in bundles))
    return out, notes


def _plain(v: Any) -> Any:
    """YAML wants plain numbers (not numpy's) and no infinities (a cap absent is none)."""
    if hasattr(v, "item") and not isinstance(v, str):
        v = v.item()
    if isinstance(v, float) and v in (float("inf"), float("-inf")):
        return None
    if isinstance(v, tuple | list):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        out = {k: _plain(x) for k, x in v.items()}
        return {k: x for k, x in out.items() if x is not None}
    return v


def write_bundle(folder: Path, scenario: str, valve: str, entry: dict[str, Any],
                 header: str) -> Path:
    """Write bundle.yaml for one tuned valve (`entry`: ValveEntry's keys, file names relative
    to `folder`) and read it back, so a bundle the loader would refuse is never left."""
    entry = dict(_plain(entry))
    files = _files_of(folder, entry)
    entry["sha256"] = {**{k: _digest(p) for k, p in files.items() if p.is_file()},
                       "entry": entry_digest(entry)}
    doc = {"format": FORMAT, "scenario": scenario, "report": "report.json",
           "valves": {valve: entry}}
    path = folder / BUNDLE_FILE
    path.write_text(f"# {header}\n# take it whole: lvvactl run --gains {folder} (and sequence, "
                    "sweep, plant, controller)\n" + yaml.safe_dump(doc, sort_keys=False))
    try:
        load_bundle(folder)
    except ConfigError:
        path.unlink()
        raise
    return path
