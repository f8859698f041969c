"""One record under one model: its signals, each balance's residual block and the drive on the
kept samples, and the context every candidate's columns are built from."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lvvactl.identify.balances import balance as bal
from lvvactl.identify.balances.library import Context
from lvvactl.identify.balances.noise import Noise, channel_noise
from lvvactl.identify.balances.residuals import Channels, residuals, undo_sensors
from lvvactl.identify.balances.signals import Recipe, Signals, prepare
from lvvactl.identify.records.record import Record


@dataclass
class Analysis:
    """One record under one model: signals, residual blocks, their context."""

    rec: Record
    sig: Signals
    ctx: Context
    y: dict[str, np.ndarray]
    drive: dict[str, np.ndarray]       # the drive per block (F_mag, u) on kept samples
    terms: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # kept samples
    noise: dict[str, Noise] = field(default_factory=dict)   # each channel's, from outside

    def norm(self, b: str) -> float:
        return float(np.linalg.norm(self.drive[b]))


def analyse(rec: Record, model: bal.ModelView, recipe: Recipe) -> Analysis:
    """Undo the model's sensors, filter, differentiate, mask; each balance's residual."""
    undone = undo_sensors(rec, model)
    sig = prepare(undone, model, recipe)
    rec.notes.extend(n for n in sig.notes if n not in rec.notes)
    ch = Channels(sig.x, sig.v, sig.a, sig.i, sig.di, sig.u, sig.p, 1.0 / sig.fs, sig.ve)
    raw, terms = residuals(model, ch, model.has_circuit)
    y = {b: sig.par(r) for b, r in raw.items()}
    drive = {b: sig.par(terms[b]["magnetic" if b == "force" else "u"]) for b in raw}
    xk = sig.x[:: sig.q][: sig.keep.size][sig.keep]
    ctx = Context(sig, model, terms["force"], float(np.max(np.abs(sig.v))),
                  float(rec.t[-1] - rec.t[0]), float(xk.min()), float(xk.max()), ch, raw, terms)
    kept = {b: {k: sig.par(v) for k, v in ts.items()} for b, ts in terms.items()}
    noise = channel_noise(undone, sig.still, model.enc_res)
    return Analysis(rec, sig, ctx, y, drive, kept, noise)
