"""The model's residuals on a record, and the same with one recorded channel moved in time.

A record's channels are first turned back into the quantities they measure by the model's own
sensor models (plant/sensors.py: delay, gain and offset undone), so a model that already
carries a sensor error is judged on what it says was measured. The residual of each balance is
then computed from the signals (balance.py). Moving one channel by τ and computing the
residuals again gives the column of that channel's skew, exactly and in every balance the
channel enters: the position (inertia, friction, springs, back-EMF, L(x)), the current (force,
resistive and inductive voltage), the voltage, the pressure (gas force, seal friction).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from lvvactl.identify.balances import balance as bal
from lvvactl.identify.records.record import Record
from lvvactl.plant.sensors import undo

SKEW_CHANNELS = {"x": "position", "i": "current", "u": "voltage", "p": "pressure"}


def undo_sensors(rec: Record, m: bal.ModelView) -> Record:
    """The record as the physical quantities the model's sensors say were measured."""
    s = m.sensors
    if s == type(s)():
        return rec
    out = dataclasses.replace(rec, notes=rec.notes)
    out.x = undo(rec.t, rec.x, s, "position")
    out.i = undo(rec.t, rec.i, s, "current")
    if rec.u is not None:
        out.u = undo(rec.t, rec.u, s, "voltage")
    if rec.p_dif is not None:
        out.p_dif = undo(rec.t, rec.p_dif, s, "pressure")
    return out


@dataclass(frozen=True)
class Channels:
    """The raw-rate signals both balances are made of."""

    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    i: np.ndarray
    di: np.ndarray
    u: np.ndarray | None
    p: np.ndarray | None
    h: float
    ve: np.ndarray | None = None   # velocity on the voltage balance's stencil (None: v)

    @property
    def v_e(self) -> np.ndarray:
        return self.v if self.ve is None else self.ve

    def moved(self, channel: str, tau: float) -> Channels:
        """This set with one channel (x, i, u, p) as it was τ later: y(t + τ)."""
        h = self.h
        if channel == "x":
            return dataclasses.replace(self, x=ahead(self.x, tau, h), v=ahead(self.v, tau, h),
                                       a=ahead(self.a, tau, h),
                                       ve=None if self.ve is None else ahead(self.ve, tau, h))
        if channel == "i":
            return dataclasses.replace(self, i=ahead(self.i, tau, h), di=ahead(self.di, tau, h))
        return dataclasses.replace(self, **{channel: ahead(getattr(self, channel), tau, h)})


def ahead(y: np.ndarray, tau: float, h: float) -> np.ndarray:
    """y(t + τ) on the record's uniform grid, linear between samples, held at the ends."""
    s = tau / h
    k = int(np.floor(s))
    f = s - k
    out = _shift(y, k)
    if f == 0.0:
        return out
    return (1.0 - f) * out + f * _shift(y, k + 1)


def _shift(y: np.ndarray, k: int) -> np.ndarray:
    """y[n + k], the end values held."""
    if k == 0:
        return y.copy()
    k = max(min(k, y.size - 1), -(y.size - 1))
    if k > 0:
        return np.concatenate([y[k:], np.full(k, y[-1])])
    return np.concatenate([np.full(-k, y[0]), y[:k]])


# the balances each recorded channel enters
ENTERS = {"x": ("force", "voltage"), "i": ("force", "voltage"), "u": ("voltage",),
          "p": ("force",)}


def residuals(m: bal.ModelView, ch: Channels, with_voltage: bool
              ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, np.ndarray]]]:
    """Raw-rate residual of each balance, and the model's terms in each (the drive: the
    magnetic force, the recorded voltage)."""
    forces = bal.force_terms(m, ch.x, ch.v, ch.a, ch.i, ch.p)
    res = {"force": bal.force_residual(forces)}
    terms = {"force": forces}
    if with_voltage and ch.u is not None:
        vt = bal.voltage_terms(m, ch.x, ch.v_e, ch.i, ch.di, ch.h)
        res["voltage"] = bal.voltage_residual(ch.u, vt)
        terms["voltage"] = {"u": ch.u, **vt}
    return res, terms


def moved_residuals(m: bal.ModelView, ch: Channels, base: dict[str, np.ndarray],
                    terms: dict[str, dict[str, np.ndarray]], channel: str, tau: float
                    ) -> dict[str, np.ndarray]:
    """Each balance's residual with one channel read τ later; only the balances and terms the
    channel enters are computed again (a voltage or a pressure moved touches one term)."""
    mv = ch.moved(channel, tau)
    out = {}
    if "voltage" in base and channel in ("x", "i", "u"):
        if channel == "u":
            out["voltage"] = base["voltage"] + (mv.u - ch.u)
        else:
            out["voltage"] = bal.voltage_residual(mv.u, bal.voltage_terms(
                m, mv.x, mv.v_e, mv.i, mv.di, mv.h))
    if channel == "x":
        out["force"] = bal.force_residual(bal.force_terms(m, mv.x, mv.v, mv.a, mv.i, mv.p))
    elif channel in ("i", "p"):
        f = dict(terms["force"])
        if channel == "i":
            f["magnetic"] = m.kf * bal.kf_scale_of(m, ch.x) * mv.i
            if "reluctance" in f:
                f["reluctance"] = 0.5 * m.l_slope * mv.i**2
        else:
            new = bal.force_terms(m, ch.x, ch.v, ch.a, ch.i, mv.p)
            f["gas"], f["friction"] = new["gas"], new["friction"]
        out["force"] = bal.force_residual(f)
    return out
