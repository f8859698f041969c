"""A run's record: fixed channels sampled once per current-loop period, preallocated.

Memory is exactly samples × channels × 8 bytes (the trace never grows while a run goes on);
`record_every` decimates for long runs. Energies are cumulative, so any window's energy is a
difference of two samples.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lvvactl.controller.cascade import RECORD
from lvvactl.plant.model import ENERGY_NAMES, MAX_BRANCHES
from lvvactl.plant.sensors import TRACE, Sensors, delays, late

# The controller's RECORD channels and the plant's energy integrals keep their owners' order.
# x, i, u, p_dif are the plant's own values (u: the voltage of the period that just ended);
# the *_meas channels are what a rig's record would hold (plant/sensors.py).
CHANNELS = (
    "t", "x", "v", "i", *(f"i_b{j}" for j in range(MAX_BRANCHES)), "u", "i_cmd", *RECORD,
    "p_dif", "f_mag", "counts", *TRACE.values(), "seat_v", "seatings", "current_clips",
    "voltage_clips", *ENERGY_NAMES, "e_kin", "e_mag",
)
INDEX = {name: k for k, name in enumerate(CHANNELS)}
UNITS = {
    "t": "s", "x": "m", "v": "m/s", "i": "A", "i_b0": "A", "i_b1": "A", "u": "V", "i_cmd": "A",
    "x_ref": "m", "v_ref": "m/s", "mode": "-", "flags": "-", "p_dif": "Pa", "f_mag": "N",
    "counts": "count", "x_meas": "m", "i_meas": "A", "u_meas": "V", "p_dif_meas": "Pa",
    "seat_v": "m/s", "seatings": "-", "current_clips": "-", "voltage_clips": "-",
}

# What each channel is, for the trace format's documentation (docs/trace-format.md is made
# from this, `python -m lvvactl.hil.trace`; a test holds the two equal).
MEANING = {
    "t": "simulated time at the end of the current-loop period",
    "x": "valve position above its seat (the plant's own, + open)",
    "v": "valve velocity (+ opening)",
    "i": "drive current (the coil's, all branches)",
    "i_b0": "current in coil branch 0", "i_b1": "current in coil branch 1 (0 with one coil)",
    "u": "drive voltage averaged over the period that just ended",
    "i_cmd": "current the position/velocity loop commands",
    "x_ref": "the loop's position reference (its trajectory)",
    "v_ref": "the loop's velocity reference",
    "mode": "the loop's mode (lvvactl.protocol.enums.Mode, as a number)",
    "flags": "the loop's fault flags (lvvactl.controller.faults, a bit set)",
    "p_dif": "gas pressure difference across the valve",
    "f_mag": "magnetic force kf(x)·i on the moving part",
    "counts": "encoder counts (floor(x / resolution))",
    "x_meas": "position as a rig's record holds it (the encoder's counts in metres, its "
              "sensor's gain, offset, delay)",
    "i_meas": "current as the drive samples it (sensor gain, offset, delay)",
    "u_meas": "voltage as a rig logs it: averaged over the half periods either side of the "
              "sample instant",
    "p_dif_meas": "pressure difference as its sensor reads it",
    "seat_v": "velocity at the last seating (landing speed)",
    "seatings": "number of seatings so far",
    "current_clips": "periods the drive's current limit clipped the command (cumulative)",
    "voltage_clips": "periods the supply clipped the voltage (cumulative)",
    "e_in": "net electrical energy in, ∫u·i dt (cumulative)",
    "e_drawn": "energy drawn from the supply, ∫max(u·i, 0) dt (cumulative)",
    "e_drive": "drive's own loss, ∫R0·i² dt (cumulative)",
    "e_emf": "back-EMF work, ∫kb·v·i dt (cumulative)",
    "w_mag": "magnetic force's work on the mass (cumulative)",
    "w_friction": "friction's work (cumulative, lost)",
    "w_gas": "gas force's work (cumulative)",
    "w_contact": "seat and stop contact work (cumulative)",
    "w_extra": "extra forces' work (viscous, spring, constant...: cumulative)",
    "w_rel": "reluctance force's work (0 unless L varies with x; cumulative)",
    "e_coil0": "coil 0's Joule loss, winding and secondary circuit (cumulative)",
    "e_coil1": "coil 1's Joule loss (cumulative)",
    "e_kin": "kinetic energy ½·m·v²",
    "e_mag": "magnetic energy stored in the coil(s)",
}


def unit_of(name: str) -> str:
    """A channel's SI unit ('-' for a count or a code; the energies and works in J)."""
    return UNITS.get(name, "J")


def format_markdown() -> str:
    """The trace format as a page: files, channels, units, meanings."""
    rows = "\n".join(f"| {j} | `{c}` | {unit_of(c)} | {MEANING[c]} |"
                      for j, c in enumerate(CHANNELS))
    return f"""# The trace format

`lvvactl run` (and `lvvactl plant --trace`) writes each valve's run as a table of fixed
channels sampled once per current-loop period (every `record_every`-th period), SI units:

- **`trace.npz`** (numpy's `.npz`, `numpy.load`): one 2-D float64 array per valve, named by
  the valve, one row per sample, one column per channel in the order below; the array
  `channels` holds the channel names. In Python: `lvvactl.load_traces(path)` gives
  `{{valve: Trace}}`, and `trace["x"]` a channel by name.
- **`trace.csv`**: the valves stacked, a `valve` column first, each channel's column named
  `<channel>_<unit>` (`x_m`, `i_A`, `e_in_J`).

Energies and works are cumulative from the start of the run, so a window's energy is the
difference of two samples; the energy balance of eq. (12) closes per cycle on them.

| column | channel | unit | meaning |
|---|---|---|---|
{rows}
"""


@dataclass
class Trace:
    """Samples of one valve's run; columns are named by CHANNELS."""

    data: np.ndarray
    meta: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[:, INDEX[name]]

    def __len__(self) -> int:
        return self.data.shape[0]

    @property
    def dt(self) -> float:
        return float(self["t"][1] - self["t"][0]) if len(self) > 1 else 0.0

    def window(self, t0: float, t1: float) -> Trace:
        t = self["t"]
        k0, k1 = np.searchsorted(t, [t0, t1])
        return Trace(self.data[k0:k1], self.meta)


def record_skews(data: np.ndarray, sensors: Sensors) -> np.ndarray:
    """Shift the measured channels by their record skews (sensors.delay_s), in place; the
    one place both the in-process loop and the plant's bus node finish a trace."""
    t = data[:, INDEX["t"]]
    if t.size > 1:
        for name, d in delays(sensors).items():
            k = INDEX[TRACE[name]]
            data[:, k] = late(t, data[:, k], d)
    return data


def save_traces(traces: dict[str, Trace], path: str | Path) -> Path:
    """NPZ (one array a valve) or CSV (valves stacked, with a `valve` column) by suffix."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if p.suffix == ".csv":
        with p.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["valve", *(f"{c}_{UNITS[c]}" if c in UNITS else f"{c}_J"
                                   for c in CHANNELS)])
            for name, tr in traces.items():
                for row in tr.data:
                    w.writerow([name, *(f"{v:.9g}" for v in row)])
    else:
        np.savez_compressed(p, channels=np.array(CHANNELS),
                            **{name: tr.data for name, tr in traces.items()})
    return p


def load_traces(path: str | Path) -> dict[str, Trace]:
    """Each valve's trace of a `trace.npz` (`save_traces`). A file that is missing or no
    trace: ConfigError naming it."""
    from lvvactl.errors import ConfigError

    try:
        z = np.load(path)
    except (OSError, ValueError) as exc:
        why = getattr(exc, "strerror", None) or exc
        raise ConfigError(str(path), f"cannot read a trace ({why}); `lvvactl run` writes "
                          "trace.npz") from None
    with z:
        names = [k for k in z.files if k != "channels"]
        return {k: Trace(z[k]) for k in names}


if __name__ == "__main__":
    print(format_markdown(), end="")
