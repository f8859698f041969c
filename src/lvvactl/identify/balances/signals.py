"""From a record to the signals both balances need: filtered position, its derivatives, masks.

The recipe is the one the EMPS benchmark's authors use, generalised by sample rate:
  1. zero-phase 4th-order Butterworth low-pass on position (default cut-off fs/10: the encoder's
     quantisation is real, and differentiating it twice amplifies it by (2πf)²);
  2. fourth-order central differences for velocity and acceleration (`derivative`: the
     second-order ones read a 224 Hz dither 0.66 % low in acceleration), second-order ones for
     the voltage balance: di/dt, du/dt and the back-EMF's velocity (`derivative_e`: the
     logged voltage is the drive's steps averaged over the period either side);
  3. "parallel" filtering and decimation (default 10): every column of a fit and the residual
     go through the same zero-phase decimator, so a balance that is linear in its terms still
     holds exactly after it, and the decimated samples are far less correlated.
Samples count only where the force balance is meaningful: away from the record's ends (the
position filter's transients), off the seat and the stop (contact forces are stiff and not
modelled), and in motion (friction at rest is indeterminate). The others are given weight zero
*before* the parallel filter, in the residual and in every column alike: the balance, true on
the samples that count, then still holds exactly after filtering, so no sample next to a rest
or a contact has to be thrown away for the decimator's sake. Only the contact mask is widened,
by the position filter's reach, since an impact smears the filtered acceleration around it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from lvvactl.errors import ConfigError
from lvvactl.identify.balances.balance import ModelView
from lvvactl.identify.balances.filters import butter_sos, cheby1_sos, sosfiltfilt
from lvvactl.identify.records.record import Record

MIN_VALID = 100          # decimated samples the fits need at least


@dataclass(frozen=True)
class Recipe:
    cutoff_hz: float | None = None   # position low-pass; None: fs/10
    decimate: int | None = None      # parallel decimation; None: 10 (1 below 200 Hz sampling)
    rest_fraction: float = 1e-3      # |v| below this share of the top speed counts as rest
    contact_margin_m: float = 1e-5   # off the seat/stop by at least this to count as free


@dataclass
class Signals:
    """Raw-rate signals (position filtered) and the decimated sample mask."""

    fs: float
    q: int
    cutoff_hz: float
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    i: np.ndarray
    di: np.ndarray
    u: np.ndarray | None
    du: np.ndarray | None
    p: np.ndarray | None
    x_peak: np.ndarray
    keep: np.ndarray                 # decimated-sample mask
    ve: np.ndarray | None = None     # velocity on the electrical stencil (derivative_e): the
    #                                  voltage balance's back-EMF and motional terms
    still: np.ndarray | None = None  # raw-rate: at rest over the filter's reach either side
    weight: np.ndarray | None = None  # raw-rate 1 where the balance counts, 0 elsewhere
    counts: dict[str, int] = field(default_factory=dict)
    resolution_m: float = 0.0
    seat_m: float = 0.0              # where the record's seat reads (0 if zeroed there)
    notes: list[str] = field(default_factory=list)
    _sos: np.ndarray | None = None
    _dec_sos: np.ndarray | None = None
    cache: dict = field(default_factory=dict)   # columns derived from these signals

    def __post_init__(self) -> None:
        if self.ve is None:
            self.ve = self.v

    def par(self, col: np.ndarray) -> np.ndarray:
        """Parallel-filtered, decimated column on the kept samples."""
        return self.par_all(col)[self.keep]

    def par_many(self, cols: list[np.ndarray]) -> list[np.ndarray]:
        """par() of several columns in one filter call (the same numbers, less overhead)."""
        if not cols:
            return []
        stack = np.stack(cols)
        if self.weight is not None:
            stack = stack * self.weight
        out = self._filter(stack)
        return [row[self.keep] for row in out]

    def par_all(self, col: np.ndarray) -> np.ndarray:
        return self._filter(col if self.weight is None else self.weight * col)

    def _filter(self, col: np.ndarray) -> np.ndarray:
        """Along the last axis: scipy's decimate(q, 'iir', zero_phase) (its Chebyshev filter,
        designed once here; filters.py), or the position filter when not decimating."""
        if self.q > 1:
            if self._dec_sos is None:
                self._dec_sos = cheby1_sos(8, 0.05, 0.8 / self.q)
            return sosfiltfilt(self._dec_sos, col)[..., :: self.q]
        return sosfiltfilt(self._sos, col)

    @property
    def t_kept(self) -> np.ndarray:
        return self.t[:: self.q][: self.keep.size][self.keep]


def derivative(y: np.ndarray, h: float) -> np.ndarray:
    """Fourth-order central difference (y[k-2] - 8 y[k-1] + 8 y[k+1] - y[k+2]) / 12h inside,
    np.gradient's second-order differences on the two samples at each end. Its gain on a
    sine of ωh rad a sample is 1 - (ωh)⁴/30; the second-order one's, sin(ωh)/ωh = 1 - (ωh)²/6,
    taken twice for the acceleration, read a 224 Hz dither at 10 kHz 0.66 % low, and the
    moving mass came out 0.66 % high at 12-17σ (helper-34's bench records)."""
    d = np.gradient(y, h, axis=-1)
    if y.shape[-1] >= 5:
        d[..., 2:-2] = (y[..., :-4] - 8.0 * y[..., 1:-3] + 8.0 * y[..., 3:-1] - y[..., 4:]) \
            / (12.0 * h)
    return d


def derivative_e(y: np.ndarray, h: float) -> np.ndarray:
    """The voltage balance's difference: second order, (y[k+1] - y[k-1]) / 2h inside. A drive
    holds its voltage over each period and the logger averages it over the half periods either
    side of the sample, so integrating u = R·i + L·di/dt + kb·ẋ over [k-1, k+1] gives exactly
    u[k] = L·(i[k+1] - i[k-1])/2h + kb·(x[k+1] - x[k-1])/2h + (the mean of R·i): this
    difference of the current and of the position is the one the recorded voltage matches.
    The back-EMF taken from `derivative`'s fourth-order velocity instead (gain 1 - (ωh)⁴/30
    against this one's sin(ωh)/ωh) left a 1 % mismatch at 600 Hz and a shorted turn's 0.2 ms
    time constant came out 0.167 ms (0.183 ms with both second order)."""
    return np.gradient(y, h, axis=-1)


def prepare(rec: Record, model: ModelView, recipe: Recipe | None = None) -> Signals:
    """Filter, differentiate and mask a record for the balances of `model`."""
    recipe = recipe or Recipe()
    h = rec.dt
    fs = 1.0 / h
    fc = recipe.cutoff_hz or fs / 10.0
    if not 0.0 < fc < 0.45 * fs:
        raise ConfigError("--cutoff", f"{fc:g} Hz must lie below 0.45 of the sampling rate "
                          f"({fs:g} Hz)")
    q = recipe.decimate if recipe.decimate is not None else (10 if fs >= 200.0 else 1)
    if q < 1:
        raise ConfigError("--decimate", f"must be at least 1, got {q}")
    if rec.t.size // q < 4 * MIN_VALID:
        raise ConfigError(rec.path, f"too short: {rec.t.size} samples decimated by {q} leave "
                          f"{rec.t.size // q}, at least {4 * MIN_VALID} are needed (a longer "
                          "record, or a smaller --decimate)")
    sos = butter_sos(4, fc / (0.5 * fs))
    x = sosfiltfilt(sos, rec.x)
    v = derivative(x, h)
    a = derivative(v, h)
    # the voltage balance keeps second-order differences (derivative_e) for di/dt, du/dt and
    # its own velocity: the voltage samples average a drive's steps over the period either
    # side, which the wider stencil smears over four samples
    di = derivative_e(rec.i, h)
    du = derivative_e(rec.u, h) if rec.u is not None else None
    res = estimate_resolution(rec.x)
    sig = Signals(fs=fs, q=q, cutoff_hz=fc, t=rec.t, x=x, v=v, a=a, i=rec.i, di=di, u=rec.u,
                  du=du, p=rec.p_dif, x_peak=_lift_peak(x, recipe.contact_margin_m),
                  keep=np.zeros(0, bool), ve=derivative_e(x, h), resolution_m=res, _sos=sos)
    sig.weight, sig.counts = _mask(sig, model, recipe, max(res, model.enc_res))
    # a decimated sample counts if mostly made of samples that count
    sig.keep = sig._filter(sig.weight) >= 0.5
    sig.counts["kept"] = int(sig.keep.sum())
    if sig.keep.sum() < MIN_VALID:
        raise ConfigError(rec.path, f"only {int(sig.keep.sum())} usable samples after masking "
                          f"({_mask_text(sig.counts)}): the record has too little free motion")
    return sig


def estimate_resolution(x: np.ndarray) -> float:
    """Spacing of the position values (the encoder count; tiny if the record was not quantised)."""
    steps = np.diff(np.unique(x))
    if steps.size == 0:
        return 0.0
    return float(np.percentile(steps, 5))


def velocity_noise(res: float, fs: float, fc: float) -> float:
    """RMS velocity noise of uniform quantisation res after a low-pass at fc (white model)."""
    sigma_x = res / math.sqrt(12.0)
    return 2.0 * math.pi * sigma_x * math.sqrt(fc**3 / (1.5 * fs))


KINK_TOL = 1e-5   # of a velocity jump: an impact's filtered v and a that far off are gone


def kink_reach(sos: np.ndarray, per: float) -> int:
    """How many samples either side of an impact (a kink in x, a jump in v) the position
    filter and the differences smear it: the nearest distance beyond which both the filtered
    velocity's error and its acceleration (per sample) stay below KINK_TOL of the jump. About
    four periods of the cut-off for the 4th-order filter run both ways: at two (the reach
    used before), a 0.5 m/s seating at 15 kHz still left 1 N in m·ẍ and 25 mV in kb·ẋ."""
    half = int(math.ceil(40.0 * per)) + 10
    t = np.arange(-2 * half, 2 * half + 1)
    v = np.gradient(sosfiltfilt(sos, np.maximum(t, 0).astype(float)))
    err = np.maximum(np.abs(v - (t > 0) - 0.5 * (t == 0)), np.abs(np.gradient(v)))
    inner = np.abs(t) <= half
    bad = np.flatnonzero(inner & (err >= KINK_TOL))
    return int(np.max(np.abs(t[bad]))) + 1 if bad.size else 0


def _mask(sig: Signals, m: ModelView, recipe: Recipe, res: float
          ) -> tuple[np.ndarray, dict[str, int]]:
    """Raw-rate weights (1: the balance counts here) and how many samples each mask took."""
    n = sig.x.size
    edge = int(math.ceil(3.0 * sig.fs / sig.cutoff_hz))
    reach = int(math.ceil(2.0 * sig.fs / sig.cutoff_hz))    # a smooth change's
    impact = max(kink_reach(sig._sos, sig.fs / sig.cutoff_hz), reach)
    v_rest = max(3.0 * velocity_noise(res, sig.fs, sig.cutoff_hz),
                 recipe.rest_fraction * float(np.max(np.abs(sig.v))))
    ends = np.zeros(n, bool)
    ends[:edge] = ends[n - edge:] = True
    rest = np.abs(sig.v) < v_rest
    contact = np.zeros(n, bool)
    if m.has_seat:
        # a valve rests on its seat much of the time: a low percentile is where it reads,
        # pressed into the seat by the holding force (the dent F/k the model's contact gives)
        low = sig.x <= np.percentile(sig.x, 10)
        lift = m.kf * sig.i[low] - (sig.p[low] if sig.p is not None else 0.0) * m.area
        dent = lift / m.contact_k if m.contact_k else 0.0
        seat = float(np.median(sig.x[low] - dent))
        # where the valve reads lowest is its seat only if it rests there pressed down harder
        # than friction could hold it anywhere else: a record whose valve never seats (held
        # between 1 and 8 mm, an outside attack) had its lowest rest taken for the seat and
        # 0.84-1.88 mm written as the encoder's zero error, the replay 15-29 times worse
        held = rest[low]
        seated = bool(held.mean() >= 0.5) and float(np.median(-lift[held])) > m.friction[0]
        if not seated:
            seat = 0.0
            sig.notes.append("the record does not show the valve resting pressed on a seat "
                             "harder than friction could hold it elsewhere: the encoder's zero "
                             "is not checked against the seat")
        if abs(seat) > 3.0 * recipe.contact_margin_m:
            sig.seat_m = seat
            sig.notes.append(f"the seat reads at {1e6 * seat:.0f} um, not 0: the encoder zero "
                             "is off; contact masked about the seat as recorded")
        lo, hi = sig.seat_m + recipe.contact_margin_m, m.stop + sig.seat_m - recipe.contact_margin_m
        contact = (sig.x < lo) | (sig.x > hi)
    bad = _contact_mask(contact, sig.v, reach, impact, 0.1 * float(np.max(np.abs(sig.v)))) \
        | rest | ends
    # decimate() returns ceil(n/q) samples, as the slice does
    counts = {"total": int(ends[:: sig.q].size), "ends": int(ends[:: sig.q].sum()),
              "rest": int(rest[:: sig.q].sum()), "contact": int(contact[:: sig.q].sum())}
    # still for the whole reach either side: what the raw channels' noise is estimated on
    sig.still = rest & ~_dilate(~rest, reach)
    return (~bad).astype(float), counts


def _contact_mask(contact: np.ndarray, v: np.ndarray, reach: int, impact: int,
                  v_impact: float) -> np.ndarray:
    """The contact samples widened on their free side: by an impact's reach before each
    landing (the velocity jumps there), by a smooth change's after each lift-off (the valve
    leaves from rest as the contact force fades), an impact's if it leaves fast (a bounce)."""
    out = _dilate(contact, reach)
    if not contact.any():
        return out
    edge = np.diff(contact.astype(np.int8))
    n = contact.size
    for k in np.flatnonzero(edge == 1) + 1:          # entries: a landing
        out[max(k - impact, 0):k] = True
    for k in np.flatnonzero(edge == -1) + 1:         # exits: lift-off, or a bounce
        if abs(v[min(k + 1, n - 1)]) > v_impact:
            out[k:k + impact] = True
    return out


def _mask_text(c: dict[str, int]) -> str:
    return (f"{c['kept']} of {c['total']} kept; at rest {c['rest']}, in contact "
            f"{c['contact']}, record ends {c['ends']}")


def _dilate(mask: np.ndarray, reach: int) -> np.ndarray:
    """True within `reach` samples of any True."""
    if reach <= 0 or not mask.any():
        return mask
    c = np.concatenate([[0], np.cumsum(mask)])
    n = mask.size
    lo = np.clip(np.arange(n) - reach, 0, n)
    hi = np.clip(np.arange(n) + reach + 1, 0, n)
    return (c[hi] - c[lo]) > 0


@njit(cache=True)
def _lift_peak(x: np.ndarray, seat_band: float) -> np.ndarray:
    """Largest lift since the valve last sat on its seat (the gas model's x_peak)."""
    out = np.empty(x.size)
    peak = 0.0
    for k in range(x.size):
        if x[k] <= seat_band:
            peak = 0.0
        elif x[k] > peak:
            peak = x[k]
        out[k] = peak
    return out
