"""`lvvactl scenarios`: the shipped scenarios, one line each (what `run NAME` takes)."""

from __future__ import annotations

import argparse

from lvvactl.commands.common import add_check_arg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenarios", help="list the shipped scenarios",
                       description="List the scenarios shipped with lvvactl: name, valves, "
                       "control rate, cycle period, duration and what each is. Any command "
                       "taking a scenario takes one of these names or a YAML file of your own "
                       "(copy one of hil/scenarios/ as a start).")
    p.add_argument("--json", action="store_true", help="one JSON list instead of the table")
    add_check_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json

    from lvvactl.hil import assemble
    from lvvactl.hil.scenario import load_scenario, scenario_file, shipped_scenarios

    rows = []
    for name in shipped_scenarios():
        sc = load_scenario(name)
        tb = assemble.setups_for(sc)[0].timebase
        rows.append({"name": name, "valves": [v.name for v in sc.valves],
                     "control_rate_hz": round(1.0 / tb.control_dt_s, 6),
                     "period_s": sc.sequence.period_s, "duration_s": sc.duration_s,
                     "description": sc.description, "file": str(scenario_file(name))})
    if args.check:
        return 0  # every shipped scenario loaded
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    width = max(len(r["name"]) for r in rows)
    for r in rows:
        print(f"{r['name']:<{width}}  {r['control_rate_hz']:6.0f} Hz  "
              f"{1e3 * r['period_s']:5.0f} ms cycle  {r['duration_s']:g} s  "
              f"{', '.join(r['valves'])}")
        print(f"{'':<{width}}  {r['description']}")
    return 0
