"""Every flag is checked before the run: one line and exit 2, never a traceback, never a value
outside its physical range taken silently.

A hypothesis-driven fuzz of every subcommand of `lvvactl --help`, 1000 argument sets each,
drawn from each command's flags with values good and bad (inside, at and just past each end of
the range, nan, inf, negative, zero, absurd sizes, text, unwritable and missing paths, a folder
named like a log, unknown suffixes, bus strings with options out of range, files that are no
YAML or no CAN log). Each set runs `lvvactl ... --check` in-process: the checks a run makes
before its work, then exit 0. The ranges are typed here, each with its reason, not read from
lvvactl's own table (that would test the table against itself): a set holding a value outside
them must exit 2 with one line; a set that exits 0 had every value inside them. A few sets a
command also run as real processes, and the cases issues 9 and 18 (and the outside attack on
this branch) reported are run as they were reported.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import random
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from lvvactl import cli
from lvvactl.commands import new_rig
from lvvactl.errors import ConfigError, LvvaError
from lvvactl.hil.scenario import scenario_file

PARSER = cli.build_parser()  # built once: 50 ms a build would be most of a set's time


def _main(argv: list[str], parser=PARSER) -> tuple[int, str]:  # noqa: ANN001
    """What `lvvactl.cli.main` does with argv (its parser built once); the real main runs in
    the subprocess sample below."""
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            args = parser.parse_args(argv)
            try:
                code = int(args.func(args) or 0)
            except ConfigError as exc:
                print(f"lvvactl {args.command}: {exc}", file=sys.stderr)
                code = 2
            except LvvaError as exc:
                print(f"lvvactl {args.command}: {exc}", file=sys.stderr)
                code = 1
        except SystemExit as exc:  # argparse
            code = exc.code if isinstance(exc.code, int) else 2
    return code, err.getvalue()


def _assert_clean(argv: list[str], code: int, err: str) -> None:
    """Exit 0, 1 (a fault the run reports) or 2 (refused), never a traceback; a refusal is
    one line starting `lvvactl`, and with --check (nothing run) the only line on stderr."""
    assert code in (0, 1, 2, 130), (argv, code, err)
    assert "Traceback" not in err, (argv, err)
    if code == 2:
        lines = [x for x in err.strip().splitlines() if x.strip()]
        assert lines and lines[-1].startswith("lvvactl"), (argv, err)
        if "--check" in argv:
            assert len(lines) == 1, (argv, err)


class R(NamedTuple):
    """A physical range the command line is held to, with its reason: typed here."""

    lo: float
    hi: float
    why: str
    lo_open: bool = False
    hi_open: bool = False
    whole: bool = False

    def holds(self, v: float) -> bool:
        return (math.isfinite(v) and (v > self.lo if self.lo_open else v >= self.lo)
                and (v < self.hi if self.hi_open else v <= self.hi)
                and (not self.whole or v == int(v)))


# Each flag's range and why a value beyond it is no run of this rig:
SECONDS_RUN = R(0, 3600, "a run: more than 0, at most an hour (longer ones are split)",
                lo_open=True)
WAIT = R(0, 3600, "waiting for peers: 0 (not at all) to an hour")
PEER = R(0.2, 3600, "CiA 301: a consumer's timeout above the 100 ms heartbeat period, twice; "
         "a plant first heard: as long (it announces itself every period)")
PRIORITY = R(1, 99, "Linux SCHED_FIFO priorities", whole=True)
COMMAND_WATCHDOG = R(0, 1, "more than 0; a drive a second without commands has lost its link",
                    lo_open=True)
RECORD_EVERY = R(1, 1e6, "one current period in N; 10^6 keeps one sample a minute", whole=True)
STEP = R(1e-7, 1e-3, "an integration step: 0.1 us to 1 ms (the convergence test's 1 us)")
SHARE = R(0, 0.5, "a relative spread: half the value is another plant", hi_open=True)
TEMP = R(-40, 180, "a coil from a cold start to class-H insulation's 180 C")
TICKS = R(0, 16, "exchange delay ticks: beyond 16 the bus is lost", whole=True)
SEED = R(0, 2**63 - 1, "numpy seeds are non-negative", whole=True)
TUNE = {
    "--current-bw": R(0, 5e4, "a crossover below the fastest current loop's Nyquist rate",
                      lo_open=True),
    "--velocity-bw": R(0, 1e4, "below the fastest control rate's Nyquist rate", lo_open=True),
    "--zero-ratio": R(1, 100, "the PI zero at or below the velocity crossover, not 100x"),
    "--position-ratio": R(1, 100, "the position loop at or below the velocity loop"),
    "--filter": R(10, 1e4, "a velocity filter from 10 Hz to 10 kHz"),
    "--exchange-delay": TICKS,
    "--pm": R(0, 90, "a phase margin is above 0 and below 90 deg", lo_open=True, hi_open=True),
    "--gm": R(0, 60, "a gain margin above 0, not a factor 1000", lo_open=True),
    "--max-current": R(0, 20, "the command frame's +-20 A", lo_open=True),
    "--max-voltage": R(0, 100, "no drive of the family runs above 90 V", lo_open=True),
    "--max-overshoot": R(0, 50, "mm: no stroke is longer", lo_open=True),
    "--max-seating-velocity": R(0, 1, "m/s: cam valve trains seat at 0.3-0.5", lo_open=True),
    "--max-position-error": R(0, 50, "mm: no stroke is longer", lo_open=True),
    "--max-lift-time": R(0, 327.67, "ms: the longest rise a trigger frame carries",
                         lo_open=True),
    "--max-energy": R(0, 2000, "J: 100 V x 20 A for a second", lo_open=True),
    "--samples": R(200, 1e5, "draws: fewer than 200 judge nothing", whole=True),
    "--pass-rate": R(0, 1, "a share", lo_open=True),
    "--validation-samples": R(2000, 1e6, "fresh draws: fewer than 2000 pin 99 % to only "
                              "+-0.5 %", whole=True),
    "--max-ms": R(1, 10, "a peak sensitivity is above 1 (1: no feedback at all); 10 is a "
                  "loop amplifying disturbances twentyfold", lo_open=True),
    "--limit-margin": R(0, 0.5, "a share of each limit", hi_open=True),
    "--mass-sd": SHARE, "--kf-sd": SHARE, "--gas-spread": SHARE, "--supply-spread": SHARE,
    "--seed": SEED,
}
SWEEP = {"--samples": R(1, 1e6, "one to a million runs", whole=True), "--seed": SEED,
         "--mass-sd": SHARE, "--kf-sd": SHARE, "--gas-spread": SHARE,
         "--supply-spread": SHARE, "--workers": R(1, 1024, "processes", whole=True),
         "--chunk": R(1, 1e6, "runs a task", whole=True)}
VALIDATE = {"--cutoff": R(0, 1e6, "a low-pass above 0 Hz (below the record's Nyquist rate)",
                          lo_open=True),
            "--decimate": R(1, 1e4, "keep one sample in N", whole=True),
            "--folds": R(3, 1000, "held-out segments: three at least", whole=True),
            "--min-gain": R(0, 1, "a share", lo_open=True, hi_open=True),
            "--max-effects": R(1, 100, "effects chosen", whole=True)}


class V(NamedTuple):
    """A drawn value: its text and whether it must be taken (True), refused (False) or may be
    either (None: it depends on the rest, e.g. a step that must divide the scenario's)."""

    text: str
    ok: bool | None


def numbers(r: R, context: bool = False) -> st.SearchStrategy[V]:
    """Values inside r (`context`: then either, the scenario decides), at its ends, past them
    and not numbers at all."""
    span = r.hi - r.lo
    inside = st.floats(r.lo, r.hi, exclude_min=r.lo_open, exclude_max=r.hi_open) \
        if r.lo <= 0 or r.hi / r.lo < 1e3 else \
        st.floats(math.log(r.lo), math.log(r.hi)).map(math.exp)
    if r.whole:
        inside = st.integers(int(r.lo), int(min(r.hi, r.lo + 10**6))).map(float)
    edges = [r.lo, r.hi, r.lo - max(abs(r.lo), 1) * 1e-3, r.hi + max(abs(r.hi), 1) * 1e-3,
             r.lo - span, r.hi * 2 + 1, -1.0, 0.0, 1e30, -1e30, 2.0**32, 1e-30]
    if r.whole:
        edges += [r.lo + 0.5, 2.5]

    def judge(v: float) -> V:
        text = str(int(v)) if r.whole and v == int(v) and abs(v) < 1e18 else repr(v)
        # an integer literal judged as the integer it is: as a float 2^63-1 rounds to 2^63,
        # past the seed's range, and the fuzz called the command's taking it silent
        exact = int(text) if r.whole and text.lstrip("-").isdigit() else float(text)
        ok = r.holds(exact)
        return V(text, None if context and ok else ok)

    garbage = st.sampled_from(["nan", "inf", "-inf", "NaN", "1e400", "abc", "", "0x10", "1,5",
                               " ", "1e"]).map(lambda t: V(t, False))
    return _weighted((12, inside.map(judge)), (5, st.sampled_from(edges).map(judge)),
                     (3, garbage))


def _weighted(*parts: tuple[int, st.SearchStrategy]) -> st.SearchStrategy:
    """One of the strategies, each `weight` times in 20 or so."""
    parts = tuple((w, s) for w, s in parts if s is not None)
    total = sum(w for w, _ in parts)

    def pick(k: int) -> st.SearchStrategy:
        for w, strategy in parts:
            if k < w:
                return strategy
            k -= w
        raise AssertionError(k)
    return st.sampled_from(range(total)).flatmap(pick)


def pairs(r: R) -> st.SearchStrategy[V]:
    """LO:HI with both in r and LO <= HI, or not."""
    def join(a: V, b: V) -> V:
        try:
            ordered = float(a.text) <= float(b.text)
        except ValueError:
            ordered = False
        return V(f"{a.text}:{b.text}", a.ok and b.ok and ordered)
    bad = st.sampled_from([":", "1", "1:2:3", "a:b", "nan:1", "1:nan"]).map(lambda t: V(t, False))
    return st.one_of(st.builds(join, numbers(r), numbers(r)), bad)


def texts(good: list[str], bad: list[str] = (), either: list[str] = ()) -> st.SearchStrategy[V]:
    """A good text 12 times in 20, a bad one 5, one the rest decides 3 (of those given)."""
    def of(values: list[str], ok: bool | None) -> st.SearchStrategy[V] | None:
        return st.sampled_from(list(values)).map(lambda t: V(t, ok)) if values else None
    return _weighted((12, of(good, True)), (5, of(bad, False)), (3, of(either, None)))


@pytest.fixture(scope="module")
def files(tmp_path_factory, leg) -> dict[str, str]:
    d = tmp_path_factory.mktemp("cli")
    base = yaml.safe_load(scenario_file("exhaust-1khz").read_text())
    bad_node = {**base, "valves": [{**base["valves"][0], "node": 5}]}
    events = [{**base["sequence"]["events"][0], "rise_time_s": 0.5}]
    bad_rise = {**base, "sequence": {**base["sequence"], "events": events}}
    heavy = {**base, "valves": [{**base["valves"][0], "plant_overrides": {
        "mechanics": {"moving_mass_kg": 224.0}}}]}  # 0.224 kg typed in grams
    for name, data in (("node5.yaml", bad_node), ("rise.yaml", bad_rise),
                       ("heavy.yaml", heavy)):
        (d / name).write_text(yaml.safe_dump(data))
    (d / "twice.yaml").write_text(scenario_file("exhaust-1khz").read_text()
                                  + "duration_s: 3000\n")
    (d / "notyaml.yaml").write_text("valves: [unclosed\n")
    (d / "binary.yaml").write_bytes(bytes(range(256)) * 4)
    (d / "garbage.blf").write_bytes(bytes(range(256)) * 4)
    (d / "text.asc").write_text("hello\nthis is no CAN log\n")
    (d / "empty.csv").write_text("")
    (d / "folder").mkdir()
    (d / "folder.blf").mkdir()
    (d / "a-file").write_text("x")
    t = np.arange(0.0, 0.5, 1e-4)  # a record at 10 kHz: 5000 samples (400 after decimation)
    x = 0.003 * (1 - np.cos(2 * np.pi * 10 * t))
    np.savetxt(d / "record.csv", np.column_stack([t, x, 0.5 * np.sin(2 * np.pi * 10 * t)]),
               delimiter=",", header="t_s,x_m,i_A", comments="")
    from lvvactl.hil.lockstep import run_over_bus

    run_over_bus(dataclasses.replace(leg, duration_s=0.05), record=d / "run.blf")
    from lvvactl.controller.gains import gains_file

    (d / "gains.yaml").write_text(gains_file("exhaust").read_text())
    _bundle(d / "bundle", "exhaust")  # a tune bundle of the exhaust at 1 kHz (--gains DIR)
    _bundle(d / "bundle-nope", "nope")  # one naming a valve no scenario has
    names = ("node5.yaml", "rise.yaml", "heavy.yaml", "twice.yaml", "notyaml.yaml",
             "binary.yaml", "garbage.blf", "text.asc", "empty.csv", "folder", "folder.blf",
             "a-file", "record.csv", "run.blf", "gains.yaml", "bundle", "bundle-nope")
    return {k: str(d / k) for k in names} | {"dir": str(d)}


BUSES = texts(
    ["virtual", "virtual:x", "udp_multicast", "udp_multicast:239.74.163.2", "virtual,"
     "rx_queue_size=10", "udp_multicast,port=43113", "udp_multicast,hop_limit=1"],
    ["kvaser:0,bitrate=nan", "virtual,bogus=1", "udp_multicast,prot=1", "nope", ":", "virtual,",
     "virtual,=1", "ud p", "virtua", "udp_multicast,port=99999", "udp_multicast,port=0",
     "udp_multicast,hop_limit=nan", "udp_multicast,hop_limit=256", "virtual,rx_queue_size=-1",
     "udp_multicast,fd=2", "virtual,can_filters=1"],
    ["socketcan:vcan0", "kvaser:0", "pcan:PCAN_USBBUS1,bitrate=500000"])


# python-can's -i/-c/-b (their long forms: '-i=x' would read as '=x'); whether a set is good
# depends on them together and with --bus (_context)
BITRATE = R(5e3, 1e6, "classic CAN, ISO 11898: up to 1 Mbit/s", whole=True)
BUS_PARTS = {"--interface": texts(["udp_multicast", "virtual"], ["virtua", "nope"], ["pcan"]),
             "--channel": texts(["239.74.163.5"], [], ["vcan0", "x"]),
             "--bitrate": numbers(BITRATE)}
SHORT_BUS = {"-i": "the short form of --interface", "-c": "the short form of --channel",
             "-b": "the short form of --bitrate"}


def _bundle(d: Path, valve: str) -> None:
    """What `lvvactl tune --out DIR` writes, made without the minute's tune: the shipped 1 kHz
    exhaust gains, the plant file's own drive gains, the scenario's trigger (the figures it
    'proved' are placeholders: the fuzz checks what is taken, not what was proved)."""
    from lvvactl.controller.gains import gains_file
    from lvvactl.hil.bundle import write_bundle

    d.mkdir()
    (d / "g.yaml").write_text(gains_file("exhaust-1khz").read_text())
    (d / "d.yaml").write_text(yaml.safe_dump({"drive": {"current_kp_V_per_A": 10.0}}))
    (d / "t.yaml").write_text(yaml.safe_dump({"rise_time_s": 0.016, "hold_s": 0.02408}))
    nominal = {"lift_time_s": 0.014, "energy_cycle_J": 0.2, "peak_current_A": 1.5,
               "peak_voltage_V": 25.0, "seating_velocity_m_per_s": 0.02, "overshoot_m": 0.0,
               "position_error_m": 1e-5}
    limits = {"max_current_A": 15.0, "max_voltage_V": 60.0, "max_overshoot_m": 5e-5,
              "max_seating_velocity_m_per_s": 0.05, "max_position_error_m": 5e-5,
              "pm_deg": 45.0, "gm_db": 6.0}
    write_bundle(d, "exhaust-1khz", valve, {
        "gains": "g.yaml", "drive": "d.yaml", "trigger": "t.yaml", "plant": "exhaust",
        "lift_m": 0.00624, "nominal": nominal, "spread": {}, "limits": limits}, "fuzz")


def _scenarios(f: dict[str, str], weight_light: bool = True) -> st.SearchStrategy[V]:
    good = ["exhaust-1khz"] * 4 + ["leg-10hz"] if weight_light else ["leg-10hz"]
    return texts(good, ["missing.yaml", "/proc/nope", f["node5.yaml"], f["rise.yaml"],
                        f["notyaml.yaml"], f["binary.yaml"], f["heavy.yaml"], f["twice.yaml"],
                        f["folder"], "/dev/zero"], ["leg-4valve"])


def _read_logs(f: dict[str, str]) -> st.SearchStrategy[V]:
    return texts([], ["missing.blf", f["garbage.blf"], "x.foo", f["text.asc"], f["empty.csv"],
                      f["folder"], f["folder.blf"]], [f["run.blf"]])


def _out_dirs(f: dict[str, str]) -> st.SearchStrategy[V]:
    return texts([f"{f['dir']}/out", f"{f['dir']}/new/sub"],
                 ["/proc/nope", "/proc/self/x", f["a-file"], f"{f['a-file']}/sub", ""])


def _out_files(f: dict[str, str], suffixes: list[str]) -> st.SearchStrategy[V]:
    return texts([f"{f['dir']}/out{s}" for s in suffixes],
                 ["/proc/nope/x" + suffixes[0], "/nonexistent/dir/x" + suffixes[0],
                  f["folder.blf"], f["folder"], f"{f['dir']}/out.txt", f"{f['dir']}/out.mf4",
                  ""], [f"{f['dir']}/out"])  # no suffix: record adds .log, others refuse


def _flags(command: str, f: dict[str, str]) -> dict[str, st.SearchStrategy[V] | None]:
    """Every flag of the command (None: a switch), keyed as on the command line; positional
    arguments start with '@' ('@?' if they may be left out)."""
    node = {**BUS_PARTS, "--bus": BUSES, "--scenario": _scenarios(f), "--realtime": None,
            "--peer-timeout": numbers(PEER), "--rt-priority": numbers(PRIORITY),
            "--json": None}
    rejoin = {"--rejoin-wait": numbers(PEER)}  # the nodes a plant's end ends
    plants = texts(["intake", "exhaust"], ["missing.yaml", f["binary.yaml"], f["twice.yaml"]])
    gains = texts(["intake", "exhaust"], ["missing.yaml", f["binary.yaml"], f["folder"],
                                          f["bundle-nope"]], [f["bundle"]])
    # a tune bundle: its valve's control rate must be the scenario's (the rest decides)
    bundles = texts([], [f["folder"], "missing-dir", f["bundle-nope"], f["a-file"]],
                    [f["bundle"]])
    vary_good = ["gains.vel_gain_A_s_per_m=10:30:3", "gains.pos_gain_1_per_s=100,200"]
    vary_bad = ["gains.vel_gain_A_s_per_m=nan:1:3", "x=1:2:3", "gains.vel_gain_A_s_per_m=1:2:-1",
                "gains.vel_gain_A_s_per_m=1:2:1e12", "gains.vel_gain_A_s_per_m=-1,2",
                "gains.vel_gain_A_s_per_m=0,0", "mechanics.moving_mass_kg=224",
                "gains.pos_gain_1_per_s=1e30", "gains.vel_gain_A_s_per_m"]
    return {
        "run": {"@?scenario": _scenarios(f), "--out": _out_dirs(f), "--json": None,
                "--quick": None, "--no-fit": None,
                "--trace-format": texts(["npz", "csv"], ["txt"]),
                "--step": numbers(STEP, context=True), "--no-figure": None,
                "--loop": texts(["bus", "inprocess"], ["x"]), "--bus": BUSES,
                "--record": _out_files(f, [".blf", ".asc", ".log"]), "--log": _read_logs(f),
                "--gains": bundles},
        "plant": {**node, "--gains": bundles, "--duration": numbers(SECONDS_RUN),
                  "--trace": _out_files(f, [".npz", ".csv"]),
                  "--record-every": numbers(RECORD_EVERY, context=True),
                  "--no-sequencer": None, "--wait": numbers(WAIT),
                  "--command-watchdog": numbers(COMMAND_WATCHDOG, context=True)},
        "controller": {**node, **rejoin, "--gains": bundles, "--spin": None,
                       "--wait": numbers(PEER),
                       "--cia402-start": texts(["enabled", "disabled"], ["on"]),
                       "--eds": texts([], [f["binary.yaml"], "missing.eds", f["folder"]])},
        "sequence": {**node, **rejoin, "--log": _read_logs(f), "--repeat": None,
                     "--wait": numbers(WAIT),
                     "--gains": texts([], ["exhaust", "=x", "exhaust=missing.yaml",
                                           f"exhaust={f['binary.yaml']}", f["folder"],
                                           f["bundle-nope"]],
                                      [f"exhaust={f['gains.yaml']}", f["bundle"]])},
        "scenarios": {"--json": None},
        # the datasheet's numbers, each within the plant file's own bound (new_rig's ranges)
        "new-rig": {"@name": texts(["myvalve", "rig_2"], ["-x", "a/b", "é"]),
                    **{"--" + k.replace("_", "-"): numbers(r)
                       for k, r in new_rig._flag_ranges().items()},
                    # the required datasheet: actuators like the paper's (so that a rig is
                    # taken often enough to exercise writing it), or past its bounds
                    **{k: texts(good, ["-1", "0", "nan", "1e9", "x"] if k in (
                        "--mass", "--stroke") else [], []) for k, good in DATASHEETS.items()},
                    "--out": _out_dirs(f), "--force": None},
        "record": {"@log": _out_files(f, [".blf", ".asc", ".log", ".csv", ".trc", ".asc.gz"]),
                   **BUS_PARTS, "--bus": BUSES, "--duration": numbers(SECONDS_RUN),
                   "--scenario": _scenarios(f), "--json": None,
                   "--receive-buffer": numbers(R(4096, 2**30, "a socket buffer: a page to 1 GiB",
                                                 whole=True))},
        "tune": {"@valve": texts(["exhaust"], ["nope"], ["intake"]),
                 "--scenario": _scenarios(f), "--plant": plants, "--gains": gains,
                 "--objective": texts(["lift-time", "energy"], ["x"]),
                 **{k: numbers(r) for k, r in TUNE.items()},
                 "--temp": pairs(TEMP), "--delay": pairs(TICKS), "--crack-stable": None,
                 "--spread": texts(["sample", "corners"], ["x"]), "--no-search": None,
                 "--out": _out_dirs(f), "--no-figures": None, "--json": None},
        "sweep": {"@kind": texts(["spread"], ["x"], ["gains", "tradeoff"]),
                  "@?valve": texts(["exhaust"], ["nope"], ["intake"]),
                  "--scenario": _scenarios(f), "--plant": plants, "--gains": gains,
                  "--vary": texts([], vary_bad, vary_good),
                  **{k: numbers(r) for k, r in SWEEP.items()},
                  "--temp": pairs(TEMP), "--delay": pairs(TICKS),
                  "--executor": texts(["serial", "thread", "process"], ["x"]),
                  "--scheduler": texts([], ["tcp://nowhere:1"]),
                  "--out": _out_dirs(f), "--no-figure": None, "--json": None},
        "validate": {"@record": texts([f["record.csv"]], ["missing.csv", f["binary.yaml"],
                                                          f["folder"], f["empty.csv"]]),
                     "--model": texts(["exhaust"], ["missing.yaml", f["binary.yaml"]]),
                     "--columns": texts([], [f["binary.yaml"], "missing.yaml"]),
                     "--col": texts(["x=x_m"], ["x", "=x"], ["i=nope"]),
                     "--unit": texts([], ["x=furlong", "x"], ["x=m"]),  # with --col x=...
                     "--scale": texts(["x=1.0", "i=-2"], ["x=nan", "x=inf", "x=0", "x=abc",
                                                          "x=", "x=1e400", "x=1e-300"]),
                     "--noise": texts(["i=0.005", "x=1e-6"], ["i=nan", "i=inf", "i=0", "i=-1",
                                                              "i=abc", "i=", "i", "nope=1"]),
                     **{k: numbers(r, context=k != "--min-gain" and k != "--max-effects")
                        for k, r in VALIDATE.items()},
                     "--holdout": texts([f["record.csv"]], ["missing.csv", f["binary.yaml"]]),
                     "--no-sim": None, "--out": _out_dirs(f), "--json": None,
                     "--no-figure": None, "-q": None},
        "fit-paper": {"@?scenario": _scenarios(f, weight_light=False),
                      "--valve": texts(["exhaust"], ["nope"], ["intake"]),
                      "--effects": texts(["viscous", "viscous,constant"], ["nope", ","]),
                      "--no-pairs": None, "--no-profile-search": None, "--out": _out_dirs(f),
                      "--json": None, "--no-figure": None},
    }[command]


DATASHEETS = {"--resistance": ["6.3", "4.2", "1.5"], "--inductance": ["1.6e-3", "5e-3"],
              "--force-constant": ["26.6", "41.2", "12"], "--mass": ["0.224", "0.837", "0.1"],
              "--stroke": ["8e-3", "0.012", "4e-3"]}
# the required options: validate's model; new-rig's datasheet
REQUIRED = {"--model", "--resistance", "--inductance", "--force-constant", "--mass", "--stroke"}


def _argv(draw, command: str, flags: dict) -> tuple[list[str], bool | None, list[str]]:  # noqa: ANN001
    """One argument set, whether it must be taken, and the offending texts (which a refusal
    must name)."""
    head, opts, ok, bad = [command], [], True, []
    left_out = False  # a required positional left out: a stray word would take its place
    # which flags, by a seeded PRNG: hypothesis' own draws lean to the ends (0.0 often), which
    # suits values, not how many flags a set has
    rng = random.Random(draw(st.integers(0, 2**32 - 1)))
    n_opts = sum(1 for k in flags if not k.startswith("@"))
    for name, values in flags.items():
        if name.startswith("@"):
            if rng.random() < 0.05:  # left out
                if name.startswith("@?"):
                    break  # its default (and no later positional)
                ok, bad = False, bad + [name[1:]]  # argparse's own refusal
                left_out = True
                break
            v = draw(values)
            head.append(v.text)
        elif name in REQUIRED or rng.random() < min(0.35, 3.0 / n_opts):
            if values is None:
                opts.append(name)
                continue
            v = draw(values)
            opts.append(f"{name}={v.text}")  # '=' keeps a negative value a value
        else:
            continue
        if v.ok is False:
            bad.append(v.text or name)
        ok = False if (ok is False or v.ok is False) else (None if None in (ok, v.ok) else True)
    if rng.random() < 1 / 30:
        opts.append(rng.choice(["--bogus"] if left_out else ["--bogus", "extra"]))
        ok, bad = False, bad + [opts[-1]]
    return [*head, *opts, "--check"], ok, bad


def _context(command: str, argv: list[str], ok: bool | None) -> bool | None:
    """Combinations a flag's range alone cannot judge (still: never a traceback)."""
    if ok is not True:
        return ok
    inprocess = "--loop=inprocess" in argv
    if command == "run" and ((any(a.startswith("--step") for a in argv) and not inprocess)
                             or (any(a.startswith("--record") for a in argv) and inprocess)):
        return False  # a step goes with the compiled loop, a recording with the bus
    if any(a.startswith(("--interface=", "--channel=", "--bitrate=")) for a in argv):
        given = {a.split("=", 1)[0] for a in argv}
        value = {a.split("=", 1)[0]: a.split("=", 1)[1] for a in argv if "=" in a}
        if "--bus" in given and given & {"--interface", "--channel"}:
            return False  # one bus, said one way
        if "--interface" not in given and "--bus" not in given:
            return False  # -c/-b with no interface (and no python-can configuration here)
        iface = value.get("--interface") or value.get("--bus", "virtual").split(":")[0]
        if "--bitrate" in given and iface.split(",")[0] in ("virtual", "udp_multicast"):
            return False  # a software bus has no bitrate
        return None  # the channel with the interface decides
    if command == "plant" and any(a.startswith("--trace=") for a in argv):
        return None  # the trace's size against its limit
    if command in ("tune", "sweep", "fit-paper", "validate", "new-rig"):
        return None  # the valve, the files and the scenario decide together (new-rig: its
        # required numbers, and whether the rig they make is stable and fits its encoder)
    return ok


@pytest.mark.slow
@pytest.mark.parametrize("command", cli.COMMANDS)
def test_a_thousand_argument_sets_a_command_exit_cleanly(command, files, monkeypatch):
    monkeypatch.chdir(files["dir"])
    flags = _flags(command, files)
    seen: dict[str, int] = {}

    # no shrinking: a failure's message holds its argv whole, and shrinking sets that each
    # load a scenario took minutes
    @settings(max_examples=1000, deadline=None, suppress_health_check=list(HealthCheck),
              database=None, phases=(Phase.explicit, Phase.generate))
    @given(st.data())
    def each(data: st.DataObject) -> None:
        argv, ok, bad = _argv(data.draw, command, flags)
        ok = _context(command, argv, ok)
        code, err = _main(argv)
        _assert_clean(argv, code, err)
        if ok is False:  # out of range, a bad file, a wrong flag: one line naming it
            assert code == 2, ("taken silently", argv, bad, err)
        if code == 0:
            assert ok is not False, ("taken silently", argv, bad)
        key = {0: "taken", 2: "refused"}.get(code, str(code))
        seen[key] = seen.get(key, 0) + 1

    each()
    assert sum(seen.values()) >= 1000, seen
    # a command whose flags take no value (`scenarios`) has only stray words to refuse (one
    # set in 30): its refusals are those, not 200
    refusable = 200 if any(v is not None for v in flags.values()) else 15
    assert seen.get("taken", 0) >= 50 and seen.get("refused", 0) >= refusable, seen


# flags the fuzz leaves alone, each with why: they take names checked elsewhere, or switch the
# command to another job
NOT_FUZZED = {**{c: SHORT_BUS for c in ("plant", "controller", "sequence", "record")},
              "validate": {"--list-effects": "lists the effects and exits, RECORD unused",
                           "--valve": "a valve name the record's valve column must hold",
                           "--only": "effect keys, checked against the catalogue",
                           "--exclude": "effect keys, as --only",
                           "--quiet": "the long form of -q"}}


def test_the_fuzz_knows_every_command_and_flag(files):
    """A new command, or a new flag of one, must come with its range here."""
    sub = next(a for a in PARSER._actions if a.dest == "command")
    assert set(sub.choices) == set(cli.COMMANDS)
    for command, parser in sub.choices.items():
        known = set(_flags(command, files)) | {"--check", "-h", "--help"} | set(
            NOT_FUZZED.get(command, {}))
        flags = {o for a in parser._actions for o in a.option_strings}
        assert flags <= known, (command, sorted(flags - known))


def test_every_numeric_flag_says_its_range_in_its_help():
    sub = next(a for a in PARSER._actions if a.dest == "command")
    for command, parser in sub.choices.items():
        for a in parser._actions:
            if getattr(a.type, "__name__", "") == "number":
                assert "[" in (a.help or "") or "(" in (a.help or ""), (command, a.dest)
    tune = sub.choices["tune"]
    for flag, r in TUNE.items():  # the documented range is the one this file holds it to
        a = next(a for a in tune._actions if flag in a.option_strings)
        assert f"{r.lo:g}, {r.hi:g}" in a.help, (flag, a.help)


@pytest.mark.slow
@pytest.mark.parametrize("command", cli.COMMANDS)
def test_a_sample_of_argument_sets_as_real_processes(command, files):
    """The real `lvvactl` (python -m lvvactl.cli), two sets a command drawn as above: the same
    rules, and the real main's exit codes."""
    flags = _flags(command, files)

    @settings(max_examples=2, deadline=None, suppress_health_check=list(HealthCheck),
              database=None)
    @given(st.data())
    def each(data: st.DataObject) -> None:
        argv, ok, bad = _argv(data.draw, command, flags)
        ok = _context(command, argv, ok)
        r = subprocess.run([sys.executable, "-m", "lvvactl.cli", *argv], capture_output=True,
                           text=True, timeout=120, cwd=files["dir"])
        _assert_clean(argv, r.returncode, r.stderr)
        if ok is False:
            assert r.returncode == 2, (argv, bad, r.stderr)
        if r.returncode == 0:
            assert ok is not False, (argv, bad)

    each()


# The cases issue 9 reported (tracebacks, or silently accepted), as they were run: no --check.
REPORTED = [
    ["plant", "--duration", "nan"], ["plant", "--duration", "0"], ["plant", "--duration", "-1"],
    ["plant", "--duration", "1e9", "--trace", "t.npz"], ["plant", "--record-every", "0"],
    ["plant", "--trace", "t.txt"], ["plant", "--trace", "/proc/nope/t.npz"],
    ["plant", "--bus", "kvaser:0", "--wait", "0.1"], ["plant", "--bus", "virtual,bogus=1"],
    ["sequence", "--log", "missing.blf"], ["sequence", "--log", "NOTCAN"],
    ["sequence", "--log", "x.foo"], ["record", "/nonexistent/dir/x.blf"],
    ["record", "x.blf", "--duration", "-1"], ["run", "--loop", "inprocess", "--step=-1e-5"],
    ["run", "--loop", "inprocess", "--step=0"], ["run", "--scenario-with-node-5"],
    ["run", "--scenario-with-long-rise"],
]
# ... and those issue 18 reported, and the outside attack on this branch found: each a
# traceback or a silent acceptance before (with --check where the run would be long)
REPORTED_18 = [
    ["sweep", "spread", "exhaust", "--temp=nan:1", "--check"],
    ["sweep", "spread", "exhaust", "--seed=-1", "--check"],
    ["sweep", "spread", "exhaust", "--chunk=-1", "--check"],
    ["validate", "RECORD", "--model", "exhaust", "--scale", "x=nan", "--check"],
    ["validate", "RECORD", "--model", "exhaust", "--cutoff", "0", "--check"],
    ["validate", "RECORD", "--model", "exhaust", "--cutoff", "6000", "--check"],
    ["validate", "RECORD", "--model", "exhaust", "--cutoff", "1e-30", "--check"],  # singular
    ["tune", "exhaust", "--max-current", "1e30", "--check"],
    ["tune", "intake", "--gm", "50", "--no-search", "--no-figures"],  # NaN in the refusal
    ["run", "BINARY", "--check"], ["run", "TWICE", "--check"], ["run", "HEAVY", "--check"],
    ["run", "/dev/zero", "--check"],  # read until memory ran out
    ["record", "FOLDER.blf", "--check"], ["record", "x.blf", "--bus",
                                          "udp_multicast,port=99999", "--check"],
    ["plant", "--bus", "udp_multicast,hop_limit=nan", "--check"],
    ["plant", "--peer-timeout", "0.05", "--check"], ["plant", "--command-watchdog", "1e-6",
                                                     "--check"],
    ["run", "--out=", "--check"], ["run", "--out", "/proc/nope", "--check"],
    ["sweep", "spread", "exhaust", "--vary", "gains.pos_gain_1_per_s=1,2", "--check"],
    ["sweep", "spread", "exhaust", "--scheduler", "local", "--check"],
    ["sweep", "gains", "exhaust", "--vary", "gains.vel_gain_A_s_per_m=1:2:1e12", "--check"],
    ["sweep", "gains", "exhaust", "--vary", "gains.vel_gain_A_s_per_m=0,0", "--check"],
    ["fit-paper", "--out=", "--check"],
]


@pytest.mark.parametrize("argv", REPORTED + REPORTED_18, ids=" ".join)
def test_what_issues_9_and_18_reported_is_refused_in_one_line(argv, files, tmp_path,
                                                              monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "NOTCAN.asc").write_text("not a log\n")
    argv = [{"NOTCAN": "NOTCAN.asc", "--scenario-with-node-5": files["node5.yaml"],
             "--scenario-with-long-rise": files["rise.yaml"], "RECORD": files["record.csv"],
             "BINARY": files["binary.yaml"], "TWICE": files["twice.yaml"],
             "HEAVY": files["heavy.yaml"], "FOLDER.blf": files["folder.blf"]}.get(a, a)
            for a in argv]
    code, err = _main(argv)
    assert code == 2, (argv, err)
    _assert_clean(argv, code, err)
    assert not list(Path(tmp_path).glob("t.*"))  # nothing written for a refused run


def test_a_refusal_names_the_file_the_key_and_the_line(files):
    code, err = _main(["run", files["twice.yaml"], "--check"])
    assert code == 2 and "twice.yaml:line" in err and "duration_s" in err \
        and "duplicate key" in err, err
    code, err = _main(["run", files["heavy.yaml"], "--check"])
    assert code == 2 and "moving_mass_kg" in err and "224" in err and "<= 10" in err, err
