"""Candidate effects of the coil beyond the paper, each the emulator's own (plant/coil_fx.py):
a force constant that saturates with current, and a secondary circuit (an eddy current in the
coil former, a shorted turn).

Saturation, g(i) = 1/√(1 + (i/i_sat)²) on the force and the back-EMF alike: relative to the
model's kf·s(x)·i the force lacks kf·s·(g − 1)·i and the voltage kb·s·(g − 1)·ẋ. i_sat is
searched on a log grid; its one linear parameter is the depth of that shape (1 at the value
found: (g − 1) ≈ −½(i/i_sat)², so a depth θ is i_sat/√θ, what is written). The two trade off
along the flat valley a saturating curve makes, so the depth's range is wide (0.1..10): a
second effect coming in beside it moves the depth, not the physics.

A secondary circuit R2, L2 = τ2·R2 coupled by M = k·√(L·L2), its force share c (1: a former
moving in the gap, 0: a stationary shorted turn) carries i2 = −(M/R2)·LP(di/dt) − (c/R2)·LP(E),
LP the first-order low-pass of time constant τ2, E the back-EMF. The voltage balance lacks
M·di2/dt, the force balance c·kf·s·i2: for a given τ2 (searched) that is linear in
p1 = M²/R2, p2 = c·M/R2 and p3 = c²/R2 (the eddy damping c²·kf·kb/R2 at low frequency).
The record fixes k² = p1/(L·τ2) and c²/R2 = p3; c and R2 apart it cannot tell, so the file is
written with c = 1 (R2 = 1/p3) when the three parts hang together as a moving former's do
(p2² = p1·p3, within a factor of four), else as a shorted turn (c = 0, L2 = L).
"""

from __future__ import annotations

import math

import numpy as np

from lvvactl.identify.balances.balance import kf_scale_of
from lvvactl.identify.balances.filters import lowpass1
from lvvactl.identify.balances.library import (
    Candidate,
    Context,
    NonLinear,
    NotWritable,
    get_value,
    is_rig,
    set_value,
)

VOLT = frozenset({"u", "circuit"})
CIRCUIT = frozenset({"circuit"})


def _s(c: Context) -> np.ndarray:
    return kf_scale_of(c.model, c.sig.x)


def _u(c: Context, col: np.ndarray) -> np.ndarray | None:
    return col if c.sig.u is not None and c.model.has_circuit else None


def _coils(doc: dict) -> range:
    return range(len(doc.get("coils", [])))


# ---- kf(i) saturation -----------------------------------------------------------------------

def _g1(i: np.ndarray, i_sat: float) -> np.ndarray:
    """g(i) − 1 for g = 1/√(1 + (i/i_sat)²)."""
    return 1.0 / np.sqrt(1.0 + (i / i_sat) ** 2) - 1.0


def _sat_cols(c: Context, i_sat: float):
    g1 = _g1(c.sig.i, i_sat)
    s = _s(c)
    return [(c.model.kf * s * g1 * c.sig.i, _u(c, (c.model.kb or 0.0) * s * g1 * c.sig.v))]


def _sat_range(c: Context) -> tuple[float, float]:
    """From where the force constant would halve at the record's largest current (the plant
    asks g ≥ ½ at its current limit) to where g is 0.1 % from 1 there."""
    top = max(float(np.max(np.abs(c.sig.i))), 1e-3)
    return top / math.sqrt(3.0), top * 22.0


def _w_saturation(doc, th, nl, ctx, note, chosen):
    if is_rig(doc):
        raise NotWritable("a rig model has no coil to saturate")
    if any(get_value(doc, ("coils", j, "saturation_current_A")) > 0 for j in _coils(doc)):
        raise NotWritable("the model already has a saturation current; one per coil")
    i_sat = nl / math.sqrt(th[0])
    return [set_value(doc, ("coils", j, "saturation_current_A"), i_sat, note)
            for j in _coils(doc)]


# ---- the secondary circuit (eddy current, shorted turn) ------------------------------------

def _eddy_parts(c: Context, tau: float) -> dict[str, np.ndarray]:
    key = ("eddy", tau)
    if key not in c.sig.cache:
        h = 1.0 / c.sig.fs
        emf = (c.model.kb or 0.0) * _s(c) * c.sig.ve   # the voltage balance's stencil
        lp_di, lp_e = lowpass1(c.sig.di, h, tau), lowpass1(emf, h, tau)
        c.sig.cache[key] = {"lp_di": lp_di, "lp_e": lp_e, "d_lp_di": (c.sig.di - lp_di) / tau,
                            "d_lp_e": (emf - lp_e) / tau}
    return c.sig.cache[key]


def _eddy_cols(c: Context, tau: float):
    p = _eddy_parts(c, tau)
    kfs = c.model.kf * _s(c)
    return [(None, -p["d_lp_di"]),                    # p1 = M²/R2
            (-kfs * p["lp_di"], -p["d_lp_e"]),        # p2 = c·M/R2
            (-kfs * p["lp_e"], None)]                 # p3 = c²/R2


def _eddy_range(c: Context) -> tuple[float, float]:
    """Half a sample (what the differences of a sampled current still see, smeared) to 2 % of
    the record (and within the plant's 1 µs..1 s)."""
    return max(0.5 / c.sig.fs, 1e-6), min(0.02 * c.duration, 1.0)


def _eddy_bounds(c: Context) -> list[tuple[float, float]]:
    """p1 = M²/R2 > 0 (k < 1 is the writer's); p2, p3 are zero for a shorted turn, so noise
    takes them either side: not bounded (the writer reads a moving former only where they
    hang together)."""
    return [(0.0, np.inf), (-np.inf, np.inf), (-np.inf, np.inf)]


def _w_eddy(doc, th, nl, ctx, note, chosen):
    if is_rig(doc):
        raise NotWritable("a rig model has no coil circuit")
    if any(get_value(doc, ("coils", j, "eddy_resistance_ohm")) > 0 for j in _coils(doc)):
        raise NotWritable("the model already has a secondary circuit; one per coil")
    p1, _p2, p3 = (float(v) for v in th)
    ell = ctx.model.l_eq or 0.0
    if p1 <= 0.0 or ell <= 0.0:
        raise NotWritable("no coupling found (M²/R2 not positive)")
    k = math.sqrt(p1 / (ell * nl))
    if k >= 1.0:
        raise NotWritable(f"the coupling would be {k:.3g}, not below 1: not a secondary "
                          "circuit")
    # a moving former's three parts hang together (p2² = p1·p3); a shorted turn has no force
    moving = p3 > 0.0 and _p2 > 0.0 and 0.25 <= _p2**2 / (p1 * p3) <= 4.0
    r2 = 1.0 / p3 if moving else ell / nl
    out = []
    for j in _coils(doc):
        out += [set_value(doc, ("coils", j, "eddy_resistance_ohm"), r2, note),
                set_value(doc, ("coils", j, "eddy_time_constant_s"), nl, note),
                set_value(doc, ("coils", j, "eddy_coupling"), k, note),
                set_value(doc, ("coils", j, "eddy_force_share"), 1.0 if moving else 0.0,
                          note + (" (a former moving in the gap)" if moving else
                                  " (a stationary shorted turn: no force)"))]
    return out


def _eddy_derived(th, nl) -> dict[str, float]:
    p1, _p2, p3 = (float(v) for v in th)
    return {"eddy_damping_per_kf_kb": p3, "M2_over_R2_H_s": p1}


COIL_FX = (
    Candidate("kf_saturation", "force constant saturating with current, kf(i)",
              (("depth", "-"),), _sat_cols, 29, needs=CIRCUIT,
              nonlinear=NonLinear("i_sat", "A", _sat_range, points=10),
              bounds=lambda c: [(0.1, 10.0)], write=_w_saturation, built_of=frozenset("i"),
              drive=lambda c, nl: [{"force": _g1(c.sig.i, nl)}],
              declares=("coils[].saturation_current_A",),
              physical="the magnet circuit's iron saturates at high current: kf and kb fall "
                       "with |i| alike"),
    Candidate("eddy_current", "second electrical time constant (eddy current, shorted turn)",
              (("M2/R2", "H*s"), ("c*M/R2", "-"), ("c2/R2", "1/ohm")), _eddy_cols, 30,
              # searched with its exact columns: kept samples cannot hold a τ2 below their step
              needs=VOLT, nonlinear=NonLinear("tau2", "s", _eddy_range, points=10),
              bounds=_eddy_bounds, write=_w_eddy,
              derived=_eddy_derived, declares=("coils[].eddy_resistance_ohm",),
              physical="a conducting former or a shorted turn coupled to the coil: a second, "
                       "faster time constant in the current, and a damping if it moves"),
)
