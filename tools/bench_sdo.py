"""SDO round trip to `lvvactl controller` across processes on udp_multicast.

Starts the controller (and, with --plant, the plant in real time, so the 1 kHz inner link runs
beside the SDO traffic) as processes, then a python `canopen` master in this process does N
expedited uploads (0x6064, position actual) and N downloads (0x6081, profile velocity) and
prints the median and p95 of each. The issue's bound: median <= 5 ms. Needs multicast on lo:

    tools/netns-run.sh .venv/bin/python tools/bench_sdo.py [--n 500] [--plant]

Last line: JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can
import canopen
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EDS = ROOT / "src" / "lvvactl" / "protocol" / "acj055.eds"
GROUP = "239.74.163.2"
BUS = f"udp_multicast:{GROUP}"
SCENARIO = "exhaust-1khz"


def _spawn(args: list[str], out: Path, name: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "lvvactl.cli", *args, "--bus", BUS,
                             "--scenario", SCENARIO, "--realtime"],
                            stdout=(out / f"{name}.out").open("w"),
                            stderr=(out / f"{name}.err").open("w"))


def _stats(x: list[float]) -> dict:
    a = np.asarray(x) * 1e3
    return {"median_ms": round(float(np.median(a)), 3),
            "p95_ms": round(float(np.percentile(a, 95)), 3), "max_ms": round(float(a.max()), 3)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=500)
    p.add_argument("--plant", action="store_true", help="run the plant's 1 kHz loop beside")
    args = p.parse_args()
    out = Path(tempfile.mkdtemp(prefix="bench_sdo-"))
    procs = [_spawn(["controller"], out, "controller")]
    if args.plant:
        procs.append(_spawn(["plant", "--no-sequencer", "--duration", "600"], out, "plant"))
    net = canopen.Network(can.Bus(interface="udp_multicast", channel=GROUP))
    net.connect()
    try:
        node = net.add_node(0x12, str(EDS))
        node.nmt.wait_for_heartbeat(120)  # the controller is up (first run: numba compiles)
        time.sleep(1.0)
        up, down = [], []
        for k in range(args.n):
            t0 = time.perf_counter()
            node.sdo[0x6064].raw  # noqa: B018  (an expedited upload)
            up.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            node.sdo[0x6081].raw = 1_000_000 + k
            down.append(time.perf_counter() - t0)
    finally:
        net.disconnect()
        for proc in reversed(procs):
            proc.send_signal(signal.SIGINT)
        for proc in procs:
            proc.wait(30)
    res = {"n": args.n, "plant": args.plant, "upload": _stats(up), "download": _stats(down),
           "load_average": list(os.getloadavg())}
    res["ok"] = res["upload"]["median_ms"] <= 5.0 and res["download"]["median_ms"] <= 5.0
    print(f"SDO expedited upload   0x6064: median {res['upload']['median_ms']} ms, "
          f"p95 {res['upload']['p95_ms']} ms, max {res['upload']['max_ms']} ms")
    print(f"SDO expedited download 0x6081: median {res['download']['median_ms']} ms, "
          f"p95 {res['download']['p95_ms']} ms, max {res['download']['max_ms']} ms")
    print(f"load average {res['load_average']}; bound: median <= 5 ms "
          f"{'held' if res['ok'] else 'NOT held'}")
    print(json.dumps(res))
    return 0 if res["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
