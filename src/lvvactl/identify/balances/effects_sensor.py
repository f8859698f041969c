"""Candidate effects of the measurement channels: gains, offsets and the relative timing of
every recorded channel, each in every balance the channel enters.

A current-sensor gain scales the force the model sees and R·i + L·di/dt alike; an encoder scale
error scales the inertia and the back-EMF; a channel read late (x, i, u or p) moves every term
that channel feeds, which `Context.moved_residual` computes exactly, so a late position is never
taken for a coil resistance. Each is written as the plant's sensor model (plant/sensors.py),
composed with what the model file already declares, so the emulator's channels read as the
record's did.
"""

from __future__ import annotations

import numpy as np

from lvvactl.identify.balances.balance import kf_scale_of
from lvvactl.identify.balances.effects_mech import POSITIVE_SCALE
from lvvactl.identify.balances.filters import sosfiltfilt
from lvvactl.identify.balances.library import (
    Candidate,
    Context,
    NonLinear,
    NotWritable,
    get_value,
    set_value,
)
from lvvactl.identify.balances.residuals import Channels, residuals
from lvvactl.identify.balances.signals import derivative, derivative_e

SENSOR = {"x": "position", "i": "current", "u": "voltage", "p": "pressure"}
OFFSET_KEY = {"current": "offset_A", "voltage": "offset_V"}


def _u(c: Context, col: np.ndarray) -> np.ndarray | None:
    return col if c.sig.u is not None and c.model.has_circuit else None


def _kf_s(c: Context) -> np.ndarray:
    return kf_scale_of(c.model, c.sig.x)


def _gain(doc: dict, channel: str) -> float:
    return get_value(doc, ("sensors", channel, "gain"), 1.0)


def _w_gain(key: str, channel: str):
    """θ = 1/g' − 1 for the undone channel: the sensor's gain becomes g·g'."""
    def write(doc, th, nl, ctx, note, chosen):
        return [set_value(doc, ("sensors", channel, "gain"),
                          _gain(doc, channel) / (1.0 + th[0]), note)]
    return write


def _w_offset(channel: str, gain_key: str):
    """The reading at zero, through the gain the record shows (this one's and any fitted)."""
    def write(doc, th, nl, ctx, note, chosen):
        g_new = _gain(doc, channel) / (1.0 + float(chosen.get(gain_key, [0.0])[0]))
        path = ("sensors", channel, OFFSET_KEY[channel])
        return [set_value(doc, path, get_value(doc, path) + g_new * th[0], note)]
    return write


def _w_skew(channel: str):
    def write(doc, th, nl, ctx, note, chosen):
        path = ("sensors", channel, "delay_s")
        return [set_value(doc, path, get_value(doc, path) + th[0] * nl, note)]
    return write


MAX_SKEW_S = 1e-3     # loggers on one rig rarely disagree by more (a slow bus's frame or two)


def _skew_range(c: Context) -> tuple[float, float]:
    """±1 ms, and at least ±5 samples (a record at 1 kHz)."""
    span = max(5.0 / c.sig.fs, MAX_SKEW_S)
    return (-span, span)


def _skew_cols(ch: str):
    """Below the filters' bandwidth a skew's column is its channel's change over τ in every
    term that channel feeds: the residual now less the residual with the channel read late."""
    def build(c: Context, tau: float):
        moved = c.moved_residual(ch, tau)
        return [tuple(c.raw[b] - moved[b] if b in moved else None
                      for b in ("force", "voltage"))]
    return build


def _skew_step(c: Context) -> float:
    """One sample, or finer where the range holds few (a slow record: its lags are
    fractions of a sample, as a drive's current loop behind its command)."""
    lo, hi = _skew_range(c)
    return min(1.0 / c.sig.fs, (hi - lo) / 25.0)


def _delay(name: str):
    """Below the filters' bandwidth only share·tau is seen: that product is the delay."""
    return lambda th, nl: {f"{name}_effective_s": float(th[0] * nl)}


def _share(c: Context) -> list[tuple[float, float]]:
    """A skew moves the whole channel: a share far from 1 is some other dynamics."""
    return [(0.5, 1.5)]


def _skew(ch: str, rank: int, needs: frozenset[str], what: str) -> Candidate:
    name = SENSOR[ch]
    return Candidate(f"{name}_skew", f"{name} channel skew against the others (tau_{ch} > 0: "
                     "late)", (("share", "-"),), _skew_cols(ch), rank, needs=needs,
                     nonlinear=NonLinear(f"tau_{ch}", "s", _skew_range, log=False,
                                         step=_skew_step),
                     bounds=_share, write=_w_skew(name), derived=_delay(f"tau_{ch}"),
                     declares=(f"sensors.{name}.delay_s",),
                     physical=f"the {name} is logged at another instant than the other "
                              f"channels{what}; share = 1 for a pure delay")


# ---- a periodic position-sensor error (an encoder's interpolation error) --------------------
# reading = x + A·sin(2πx/λ + φ) = x + a·sin(kx) + b·cos(kx): the record's x carries e(x), and
# every term the position feeds with it: m·ẍ takes e'' = k·f'(kx)·ẍ + k²·f''(kx)·ẋ², the
# back-EMF e' = k·f'(kx)·ẋ. The columns are the balances' own change for a unit a and b (the
# residuals with the position moved by ε·f(kx), ε far below a count). λ is searched on a long
# log grid, screened on the kept samples.
EPS_M = 1e-9


def _wave(k: float, x: np.ndarray, v: np.ndarray, a: np.ndarray, sine: bool):
    ph = k * x
    f, fp = (np.sin(ph), np.cos(ph)) if sine else (np.cos(ph), -np.sin(ph))
    return f, k * fp * v, k * fp * a - k * k * f * v * v


def _interp_cols(c: Context, lam: float):
    """The error enters the raw position, so it goes through the position filter and the
    differences as the record did (at high speed its wobble lies near the filter's cut-off)."""
    ch, k = c.channels, 2.0 * np.pi / lam
    h = ch.h
    out = []
    for sine in (True, False):
        dx = sosfiltfilt(c.sig._sos, np.sin(k * ch.x) if sine else np.cos(k * ch.x))
        dv = derivative(dx, h)
        da = derivative(dv, h)
        dve = derivative_e(dx, h)
        moved = Channels(ch.x - EPS_M * dx, ch.v - EPS_M * dv, ch.a - EPS_M * da, ch.i, ch.di,
                         ch.u, ch.p, ch.h, None if ch.ve is None else ch.ve - EPS_M * dve)
        r2, _ = residuals(c.model, moved, "voltage" in c.raw)
        out.append(tuple((c.raw[b] - r2[b]) / EPS_M if b in r2 else None
                         for b in ("force", "voltage")))
    return out


def _interp_approx(c: Context, lam: float):
    """On the kept samples, each weighted by what the filters pass of the wobble's frequency
    there, |ẋ|/λ: the position filter's gain (4th order both ways) and nothing beyond the
    decimator's passband (kept samples alias what lies above it)."""
    k = 2.0 * np.pi / lam
    x, v, a = c.kept("x"), c.kept("v"), c.kept("a")
    f = np.abs(v) / lam
    gain = np.where(f < 0.4 * c.sig.fs / c.sig.q, 1.0 / (1.0 + (f / c.sig.cutoff_hz) ** 8), 0.0)
    out = []
    for sine in (True, False):
        _dx, dv, da = _wave(k, x, v, a, sine)
        out.append((gain * m_(c).mass * da, _u(c, -gain * (m_(c).kb or 0.0) * dv)))
    return out


def _pitch_range(c: Context) -> tuple[float, float]:
    span = max(c.x_hi - c.x_lo, 1e-6)
    return max(1e-6, span / 1000.0), min(1e-2, span / 2.0)


def _w_interp(doc, th, nl, ctx, note, chosen):
    if get_value(doc, ("sensors", "position", "interpolation_error_m")) != 0.0:
        raise NotWritable("the model already has a periodic position error; one per sensor")
    g = _gain(doc, "position")
    amp = float(np.hypot(th[0], th[1])) * g
    path = ("sensors", "position")
    return [set_value(doc, (*path, "interpolation_error_m"), amp, note),
            set_value(doc, (*path, "interpolation_pitch_m"), nl, note),
            set_value(doc, (*path, "interpolation_phase_rad"),
                      float(np.arctan2(th[1], th[0])), note)]


def _interp_derived(th, nl) -> dict[str, float]:
    return {"amplitude_m": float(np.hypot(th[0], th[1])),
            "phase_rad": float(np.arctan2(th[1], th[0]))}


m_ = lambda c: c.model  # noqa: E731
CIRCUIT = frozenset({"circuit"})
VOLT = frozenset({"u", "circuit"})

SENSORS = (
    Candidate("current_offset", "current sensor offset", (("i0", "A"),),
              lambda c, nl: [(-m_(c).kf * _kf_s(c),
                              _u(c, -(m_(c).r_eq or 0.0) * np.ones_like(c.sig.i)))],
              20, needs=CIRCUIT, write=_w_offset("current", "current_gain"),
              declares=("sensors.current.offset_A",),
              physical="the current channel reads i0 when no current flows"),
    Candidate("current_gain", "current sensor gain error", (("1/g-1", "-"),),
              lambda c, nl: [(c.forces["magnetic"],
                              _u(c, (m_(c).r_eq or 0.0) * c.sig.i
                                 + (m_(c).l_eq or 0.0) * c.sig.di))],
              21, needs=CIRCUIT, write=_w_gain("current_gain", "current"), built_of=frozenset("i"),
              bounds=POSITIVE_SCALE, drive=lambda c, nl: [{"force": np.ones_like(c.sig.i)}],
              declares=("sensors.current.gain",),
              physical="the current channel reads g times the coil current (shunt, amplifier)"),
    Candidate("encoder_scale", "encoder scale error", (("1/g-1", "-"),),
              lambda c, nl: [(-c.forces["inertia"],
                              _u(c, (m_(c).kb or 0.0) * _kf_s(c) * c.sig.ve))], 22,
              write=_w_gain("encoder_scale", "position"), bounds=POSITIVE_SCALE,
              declares=("sensors.position.gain",),
              physical="the encoder's counts are not the length the record assumes"),
    _skew("i", 23, frozenset(), " (or the force acts a sample after its command is logged)"),
    _skew("x", 24, frozenset(), ""),
    _skew("u", 25, VOLT, ""),
    _skew("p", 26, frozenset({"p"}), ""),
    Candidate("voltage_offset", "voltage offset", (("u0", "V"),),
              lambda c, nl: [(None, np.ones_like(c.sig.i))], 27, needs=VOLT,
              write=_w_offset("voltage", "voltage_gain"), declares=("sensors.voltage.offset_V",),
              physical="the voltage channel reads u0 at zero volts"),
    Candidate("encoder_interpolation", "periodic position-sensor error (interpolation)",
              (("a_sin", "m"), ("b_cos", "m")), _interp_cols, 32,
              nonlinear=NonLinear("pitch", "m", _pitch_range, points=240),
              bounds=lambda c: [(-1e-4, 1e-4), (-1e-4, 1e-4)], write=_w_interp,
              approx=_interp_approx, derived=_interp_derived,
              declares=("sensors.position.interpolation_error_m",),
              physical="an incremental encoder's sine/cosine not quite in quadrature or equal: "
                       "the position read wobbles once per signal period of the scale"),
    Candidate("voltage_gain", "voltage sensor gain error", (("1/g-1", "-"),),
              lambda c, nl: [(None, -c.sig.u)], 28, needs=VOLT,
              write=_w_gain("voltage_gain", "voltage"), bounds=POSITIVE_SCALE,
              drive=lambda c, nl: [{"voltage": np.ones_like(c.sig.u)}],
              declares=("sensors.voltage.gain",),
              physical="the voltage channel reads g times the drive's voltage (a divider)"),
)

