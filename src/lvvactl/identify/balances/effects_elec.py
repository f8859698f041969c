"""Candidate effects of the coil and the magnet.

Several act on both balances at once, and that is what tells them apart: a force-constant error
also changes the back-EMF (same magnet, same turns), a position-dependent inductance adds
L'·(x·di/dt + v·i) to the voltage and the reluctance force ½·L'·i² to the force balance, a
position-dependent force constant kf(x) scales the back-EMF kb(x) alike. Every one is written
into the plant file the emulator runs (coils[], force_constant_profile; heating as each coil's
first-order thermal model, plant/coil_vary.py).
"""

from __future__ import annotations

import numpy as np

from lvvactl.identify.balances.balance import kf_scale_of
from lvvactl.identify.balances.effects_mech import POSITIVE_SCALE
from lvvactl.identify.balances.library import (
    Candidate,
    Context,
    NonLinear,
    NotWritable,
    get_value,
    is_rig,
    set_value,
)
from lvvactl.plant.coil_vary import thermal_rise

PROFILE_POINTS = 5
MID = PROFILE_POINTS // 2
ONES = lambda c, nl: [{"force": np.ones_like(c.sig.i)}]  # noqa: E731  (scales F_mag by 1 + θ)


def _s(c: Context) -> np.ndarray:
    return kf_scale_of(c.model, c.sig.x)


def _u(c: Context, col: np.ndarray) -> np.ndarray | None:
    """A voltage column only when there is a voltage record and a circuit model."""
    return col if c.sig.u is not None and c.model.has_circuit else None


def _emf(c: Context) -> np.ndarray:
    return (c.model.kb or 0.0) * _s(c) * c.sig.ve   # the voltage balance's stencil


def _coils(doc: dict) -> range:
    return range(len(doc.get("coils", [])))


def _scale_coils(doc: dict, field: str, factor: float, note: str) -> list[str]:
    if factor <= 0.0:
        raise NotWritable(f"{field} would not stay positive")
    return [set_value(doc, ("coils", j, field), get_value(doc, ("coils", j, field)) * factor,
                      note) for j in _coils(doc)]


def _w_kf(doc, th, nl, ctx, note, chosen):
    if is_rig(doc):
        path = ("rig", "force_constant_N_per_A")
        return [set_value(doc, path, get_value(doc, path, 1.0) * (1 + th[0]), note)]
    return (_scale_coils(doc, "force_constant_N_per_A", 1 + th[0], note)
            + _scale_coils(doc, "back_emf_V_s_per_m", 1 + th[0], note))


def _w_profile(doc, th, nl, ctx, note, chosen):
    if is_rig(doc):
        raise NotWritable("a rig model has no force-constant profile")
    base = 1.0 + float(chosen.get("kf_scale", [0.0])[0])
    xs = np.linspace(ctx.x_lo, ctx.x_hi, PROFILE_POINTS)
    rel = np.insert(np.asarray(th, float), MID, 0.0)
    scale = kf_scale_of(ctx.model, xs) * (1.0 + rel / base)
    if np.any(scale <= 0.0):
        raise NotWritable("the fitted profile is not positive over the stroke")
    doc["force_constant_profile"] = {
        "position_m": {"value": [float(f"{x:.6g}") for x in xs],
                       "source": "knots over the record's free stroke"},
        "scale": {"value": [float(f"{s:.5g}") for s in scale], "source": note},
    }
    return [f"force_constant_profile = {PROFILE_POINTS} points {xs[0]:.4g}..{xs[-1]:.4g} m, "
            f"scale {scale.min():.4f}..{scale.max():.4f} ({note})"]


def _r_coils(ctx: Context) -> float:
    return (ctx.model.r_eq or 0.0) - ctx.model.r_drive


def _w_resistance(doc, th, nl, ctx, note, chosen):
    r = _r_coils(ctx)
    return _scale_coils(doc, "resistance_ohm", (r + th[0]) / r, note)


def _w_inductance(doc, th, nl, ctx, note, chosen):
    return _scale_coils(doc, "inductance_H", (ctx.model.l_eq + th[0]) / ctx.model.l_eq, note)


def _w_emf(doc, th, nl, ctx, note, chosen):
    return _scale_coils(doc, "back_emf_V_s_per_m", 1 + th[0], note)


def _shares(ctx: Context) -> list[float]:
    return [b[1] for b in ctx.model.heating] or [1.0]


def _w_reluctance(doc, th, nl, ctx, note, chosen):
    # the lumped slope is Σ L'_j·share_j²: each branch takes an equal part of the change
    shares = _shares(ctx)
    return [set_value(doc, ("coils", j, "inductance_slope_H_per_m"),
                      get_value(doc, ("coils", j, "inductance_slope_H_per_m"))
                      + th[0] / (len(shares) * sh**2), note)
            for j, sh in zip(_coils(doc), shares, strict=True)]


def _reluctance_bounds(c: Context) -> list[tuple[float, float]]:
    """L(x) = L + L'·x stays positive over the record's stroke (measured from the seat)."""
    top = max(c.x_hi - c.sig.seat_m, 1e-6)
    return [(-(c.model.l_eq + c.model.l_slope * top) / top, np.inf)]


def _loss(c: Context) -> np.ndarray:
    """The coils' loss R·i² [W] at the model's cold resistance (each branch's share)."""
    return _r_coils(c) * c.sig.i**2


def _heating(c: Context, tau: float) -> np.ndarray:
    """The coil's temperature rise per K/W with time constant tau (the plant's own thermal
    step, from ambient at the record's start), less its mean: what `resistance` cannot carry."""
    q = thermal_rise(_loss(c), 1.0 / c.sig.fs, tau)
    return q - q.mean()


def _w_drift(doc, th, nl, ctx, note, chosen):
    """Each coil a first-order thermal model: dR/dP = R·α·R_th for one coil; n identical coils
    in parallel, each carrying 1/n of the current, give n·θ/(α·R_parallel)."""
    if any(b[2] > 0.0 for b in ctx.model.heating):
        raise NotWritable("the model already has a coil heating model; one per coil")
    r = _r_coils(ctx)
    n = len(_coils(doc))
    q_mean = float(thermal_rise(_loss(ctx), 1.0 / ctx.sig.fs, nl).mean())
    out = []
    for j in _coils(doc):
        alpha = get_value(doc, ("coils", j, "temperature_coefficient_per_K"), 0.00393)
        out.append(set_value(doc, ("coils", j, "thermal_resistance_K_per_W"),
                             n * th[0] / (alpha * r), note))
        out.append(set_value(doc, ("coils", j, "thermal_time_constant_s"), nl, note))
    # the fit's resistance is the record's mean; the plant's holds at ambient (cold)
    r_now = sum(1.0 / get_value(doc, ("coils", j, "resistance_ohm")) for j in _coils(doc))
    out += _scale_coils(doc, "resistance_ohm", (1.0 / r_now - th[0] * q_mean) * r_now,
                        note + " (the cold resistance, at the record's start)")
    return out


def _hats(c: Context, x: np.ndarray) -> list[np.ndarray]:
    """Piecewise-linear hat functions on the profile's knots, the middle knot left out: the
    profile is then relative to mid-stroke, and kf_scale carries the overall level."""
    knots = np.linspace(c.x_lo, c.x_hi, PROFILE_POINTS)
    eye = np.eye(PROFILE_POINTS)
    return [np.interp(x, knots, eye[k]) for k in range(PROFILE_POINTS) if k != MID]


m_ = lambda c: c.model  # noqa: E731
CIRCUIT = frozenset({"circuit"})
VOLT = frozenset({"u", "circuit"})

ELECTRICAL = (
    Candidate("kf_scale", "force constant scale (magnet strength, also back-EMF)",
              (("dkf/kf", "-"),), lambda c, nl: [(m_(c).kf * _s(c) * c.sig.i, _u(c, _emf(c)))],
              6, write=_w_kf, bounds=POSITIVE_SCALE, drive=ONES, built_of=frozenset("i"),
              declares=("coils[].force_constant_N_per_A", "rig.force_constant_N_per_A"),
              physical="the magnet or the turns give more or less force per ampere"),
    Candidate("resistance", "coil resistance error", (("dR", "ohm"),),
              lambda c, nl: [(None, c.sig.i)], 7, needs=VOLT, write=_w_resistance,
              built_of=frozenset("i"),
              bounds=lambda c: [(-(1 - 1e-9) * _r_coils(c), np.inf)],
              declares=("coils[].resistance_ohm",),
              physical="resistance differs from the model's: wiring, contacts, temperature"),
    Candidate("inductance", "coil inductance error", (("dL", "H"),),
              lambda c, nl: [(None, c.sig.di)], 8, needs=VOLT, write=_w_inductance,
              bounds=lambda c: [(-(1 - 1e-9) * (c.model.l_eq or 0.0), np.inf)],
              declares=("coils[].inductance_H",),
              physical="inductance differs from the datasheet (frequency, saturation)"),
    Candidate("back_emf", "back-EMF constant error (kb apart from kf)", (("dkb/kb", "-"),),
              lambda c, nl: [(None, _emf(c))], 9, needs=VOLT, write=_w_emf,
              bounds=POSITIVE_SCALE, declares=("coils[].back_emf_V_s_per_m",),
              physical="the back-EMF constant differs from the force constant"),
    Candidate("kf_profile", "position-dependent force constant kf(x)",
              tuple((f"ds{k}", "-") for k in range(PROFILE_POINTS) if k != MID),
              lambda c, nl: [(m_(c).kf * _s(c) * c.sig.i * h, _u(c, _emf(c) * h))
                             for h in _hats(c, c.sig.x)],
              15, needs=CIRCUIT, write=_w_profile,
              bounds=lambda c: [(-(1 - 1e-9), np.inf)] * (PROFILE_POINTS - 1),
              drive=lambda c, nl: [{"force": h} for h in _hats(c, c.sig.x)],
              declares=("force_constant_profile",),
              physical="force per ampere changes along the stroke (magnet overlap, fringing)"),
    Candidate("reluctance", "position-dependent inductance with its reluctance force",
              (("dL/dx", "H/m"),),
              lambda c, nl: [(0.5 * c.sig.i**2,
                              _u(c, (c.sig.x - c.sig.seat_m) * c.sig.di + c.sig.ve * c.sig.i))],
              17, needs=CIRCUIT, write=_w_reluctance, bounds=_reluctance_bounds,
              declares=("coils[].inductance_slope_H_per_m",),
              physical="the coil's inductance changes with position, pulling with 0.5*i^2*dL/dx"),
    Candidate("resistance_drift", "resistance drift with coil temperature",
              (("dR/dP", "ohm/W"),), lambda c, nl: [(None, c.sig.i * _heating(c, nl))], 18,
              needs=VOLT, nonlinear=NonLinear("tau", "s", lambda c: (0.02 * c.duration,
                                                                      25.0 * c.duration)),
              write=_w_drift, bounds=lambda c: [(0.0, np.inf)],
              declares=("coils[].thermal_resistance_K_per_W",),
              physical="copper warms with its own i^2*R losses: R rises about 0.39 %/K"),
)
