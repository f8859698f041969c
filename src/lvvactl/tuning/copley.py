"""The tuned gains in the Copley ACJ-055-18's own terms, beside the SI record.

What Copley documents, and where (the research is in the project's notes on Copley's object
dictionary, `copley.md` §1.1 and §1.4, sources [S1]-[S9] there):
- every loop gain is an integer 0..32767 in the drive's object dictionary: Cp, Ci at
  0x60F6.1/.2 (ASCII 0x00/0x01), Vp, Vi at 0x60F9.1/.2 (0x27/0x28), Pp, Vff, Aff at
  0x60FB.1/.2/.3 (0x30/0x33/0x34); newer firmware mirrors them at 0x2380-0x2382 (EDS, CML);
- Vff: 16384 = 100 % of the profile velocity (CME 2 User Guide p. 124; Parameter Dictionary
  "scaled by 1/16384");
- the position loop's gain multiplier 0x60FB.4: 100 = ×1.00 (CML), left at 100 here;
- the velocity gains shift 0x60F9.4 (output down-shifted by that many bits), left at 0.
Copley publishes no SI scaling for Cp, Ci, Vp, Vi, Pp or Aff: their integer units depend on
the drive's PWM period, current and voltage scalers, encoder resolution and the gains
shift, and no formula from SI is given anywhere we could read. So only Vff is converted;
the others are given with their object and the SI value the integer must realise (set in
CME2 by its Calculate function and checked on the rig with a step, or by a scaling measured
on the drive), never an invented integer. The emulated drive (protocol/objects.py, its EDS)
serves Vp, Vi, Pp, Vff, Aff at 0x2381.1/.2 and 0x2382.1/.2/.3 with SI scales of its own
(marked "departs" there): each row gives that object and its integer too, which an SDO
download to the emulator (examples/canopen_master.py) takes as it is.

>>> rows = copley_rows({"vel_ff": 1.0, "pos_gain_1_per_s": 200.0})
>>> [(r["name"], r["drive_value"]) for r in rows if r["field"] in ("vel_ff",)]
[('Vff', 16384)]
"""

from __future__ import annotations

from lvvactl.protocol import objects

VFF_UNITY = 16384  # CME 2 User Guide p. 124: "100% Vff: 16,384"
RANGE = (0, 32767)
NO_SCALING = "no SI scaling published by Copley"
# the gains file's key -> the emulated drive's (index, sub) that holds it
EMULATOR = {key: obj for obj, (_, key) in objects.GAIN_OBJECTS.items()}
# (Copley name, SI field, SI unit, object, ASCII id)
GAINS = (
    ("Cp", "current_kp_V_per_A", "V/A", "0x60F6.1", "0x00"),
    ("Ci", "current_ki_V_per_A_s", "V/(A s)", "0x60F6.2", "0x01"),
    ("Vp", "vel_gain_A_s_per_m", "A s/m", "0x60F9.1", "0x27"),
    ("Vi", "vel_integrator_gain_A_per_m", "A/m", "0x60F9.2", "0x28"),
    ("Pp", "pos_gain_1_per_s", "1/s", "0x60FB.1", "0x30"),
    ("Vff", "vel_ff", "fraction", "0x60FB.2", "0x33"),
    ("Aff", "acc_ff_A_s2_per_m", "A s^2/m", "0x60FB.3", "0x34"),
)


def copley_rows(si: dict[str, float]) -> list[dict]:
    """One row a gain: the SI value, the drive's object, and its integer where documented."""
    out = []
    for name, fld, unit, obj, ascii_id in GAINS:
        if fld not in si:
            continue
        v = float(si[fld])
        if fld == "vel_ff":
            raw = round(v * VFF_UNITY)
            drive, note = (raw, "16384 = 100 % (CME 2 User Guide p. 124)") if (
                RANGE[0] <= raw <= RANGE[1]) else (None, f"{raw} is outside 0..32767")
        else:
            drive, note = None, NO_SCALING
        row = {"name": name, "field": fld, "si_value": v, "si_unit": unit, "object": obj,
               "ascii_id": ascii_id, "range": list(RANGE), "drive_value": drive, "note": note,
               "emulator_object": None, "emulator_value": None}
        if fld in EMULATOR:
            index, sub = EMULATOR[fld]
            row["emulator_object"] = f"0x{index:04X}.{sub}"
            row["emulator_value"] = round(v / objects.SCALE[(index, sub)])
        out.append(row)
    return out


def copley_text(rows: list[dict], valve: str) -> str:
    """The rows as a sheet for CME2."""
    lines = [f"{valve}: gains for the Copley ACJ-055-18 (CME2 / CANopen object dictionary)",
             f"  {'gain':5s}{'SI value':>14s} {'SI unit':10s}{'object':>10s} {'ASCII':>6s}  "
             f"{'emulator':>9s} {'integer':>10s}  drive integer"]
    for r in rows:
        d = "-" if r["drive_value"] is None else str(r["drive_value"])
        e_obj = r["emulator_object"] or "-"
        e_val = "-" if r["emulator_value"] is None else str(r["emulator_value"])
        lines.append(f"  {r['name']:5s}{r['si_value']:14.5g} {r['si_unit']:10s}"
                     f"{r['object']:>10s} {r['ascii_id']:>6s}  {e_obj:>9s} {e_val:>10s}  "
                     f"{d:8s} {r['note']}")
    lines += ["  gain multiplier 0x60FB.4 = 100 (x1.00), velocity gains shift 0x60F9.4 = 0",
              "  Copley documents only Vff's and the multiplier's scaling; set the others in "
              "CME2 to realise the SI values (its Calculate function, then a step on the rig).",
              "  emulator: the object and integer the emulated drive (its EDS) takes by SDO."]
    return "\n".join(lines)
