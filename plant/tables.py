"""Piecewise-linear lookup in small tables, held flat outside (np.interp costs ~0.17 µs a call
inside numba, several times a whole plant step)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def lookup(x: float, xs: np.ndarray, ys: np.ndarray) -> float:
    n = xs.shape[0]
    if x <= xs[0]:
        return ys[0]
    if x >= xs[n - 1]:
        return ys[n - 1]
    k = 1
    while xs[k] < x:
        k += 1
    w = (x - xs[k - 1]) / (xs[k] - xs[k - 1])
    return ys[k - 1] + w * (ys[k] - ys[k - 1])
