#!/usr/bin/env python3
"""Benchmark: `lvvactl tune` for one valve, start of the command to written gains.

Runs the command as a user would (a fresh interpreter, `python -m lvvactl.cli tune VALVE`),
for each valve asked, and prints the wall time, when the gains file appeared, the margins
per loop and the verdict from the report. Goal: 60 s a valve. The last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def tune_once(valve: str, out: Path, extra: list[str]) -> dict:
    gains = out / f"{valve}-gains.yaml"
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "lvvactl.cli", "tune", valve, "--out",
                             str(out), *extra], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    t_gains = None
    while proc.poll() is None:
        if t_gains is None and gains.exists():
            t_gains = time.perf_counter() - t0
        time.sleep(0.02)
    wall = time.perf_counter() - t0
    if t_gains is None and gains.exists():
        t_gains = wall
    if proc.returncode not in (0, 1):
        raise SystemExit(f"tune {valve} failed ({proc.returncode}): {proc.stderr.read()}")
    doc = json.loads((out / "report.json").read_text())
    after = doc["after"] or doc["before"]
    margins = {loop: {"pm_deg": m["phase_margin_deg"], "gm_db": m["gain_margin_db"],
                      "crossover_hz": m["crossover_hz"]}
               for loop, m in after["margins"]["hold"].items()}
    return {"valve": valve, "wall_s": wall, "gains_written_s": t_gains,
            "confirmed": doc["verdict"]["confirmed"], "margins": margins,
            "lift_time_ms": {k: (doc[k]["emulated"]["lift_time_s"] or 0) * 1e3
                             for k in ("before", "after") if doc[k]},
            "energy_J": {k: doc[k]["emulated"]["energy_cycle_J"] for k in ("before", "after")
                         if doc[k]}, "phases_s": doc["wall_s"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("valves", nargs="*", default=["intake", "exhaust"])
    ap.add_argument("--objective", default="lift-time", choices=("lift-time", "energy"))
    args = ap.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for v in args.valves:
            r = tune_once(v, Path(tmp) / v, ["--objective", args.objective])
            results.append(r)
            m = ", ".join(f"{k} PM {x['pm_deg']:.1f} deg GM {x['gm_db']:.1f} dB"
                          for k, x in r["margins"].items())
            print(f"{v}: {r['wall_s']:.1f} s start to finish, gains written at "
                  f"{r['gains_written_s']:.1f} s (goal 60 s); confirmed: {r['confirmed']}; "
                  f"lift time {r['lift_time_ms']} ms; {m}")
    print(json.dumps({"objective": args.objective, "goal_s": 60.0, "runs": results}))


if __name__ == "__main__":
    main()
