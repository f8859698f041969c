"""Force terms that real rigs show beyond the paper's model, linear in their parameters.

They start at zero in the paper's parameter sets; model validation fits them from rig data and
writes them into a parameter file, after which the emulator runs with them. `extra_force` is
what the simulation evaluates each step; `regressors` gives, for the same terms, the column
each parameter multiplies, so the fit and the simulation cannot disagree (a test checks
`extra_force == Σ coefficient·regressor` on random states).

Terms (v: velocity, forces positive towards +x):
  viscous          −c·v                          viscous_N_s_per_m
  Coulomb          −F₊ moving +x, +F₋ moving −x   coulomb_positive_N, coulomb_negative_N
  constant          F₀ (preload, gravity, offset) constant_N
  spring           −k·(x − x₀)                   spring_N_per_m, spring_free_position_m
  viscous by dir.  −c_a·|v| (adds c_a moving +x, removes it moving −x)
                                                 viscous_asymmetry_N_s_per_m
  Stribeck         −F_S·exp(−(v/v_S)²)·sign(v)   stribeck_N, stribeck_velocity_m_per_s
New fields are appended, so older coefficient arrays keep their meaning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

from lvvactl.schema import bounded


@dataclass(frozen=True)
class ExtraForces:
    """Forces on the moving mass, positive towards opening (+x)."""

    viscous_N_s_per_m: float = bounded(0.0, ge=0.0)
    coulomb_positive_N: float = bounded(0.0, ge=0.0, doc="extra Coulomb friction moving +x")
    coulomb_negative_N: float = bounded(0.0, ge=0.0, doc="extra Coulomb friction moving -x")
    constant_N: float = 0.0
    spring_N_per_m: float = 0.0
    spring_free_position_m: float = 0.0
    viscous_asymmetry_N_s_per_m: float = bounded(
        0.0, doc="added to the viscous coefficient moving +x, taken from it moving -x")
    stribeck_N: float = bounded(0.0, ge=0.0, doc="friction excess at low speed")
    stribeck_velocity_m_per_s: float = bounded(0.01, gt=0.0, doc="Stribeck velocity v_S")


# Index of each field in the coefficient array `extra_force` takes.
INDEX = {f.name: k for k, f in enumerate(fields(ExtraForces))}


def coefficients(extra: ExtraForces) -> np.ndarray:
    """The record as the array `extra_force` takes, in field order."""
    return np.array([getattr(extra, f.name) for f in fields(extra)], dtype=float)


@njit(cache=True, inline="always")
def smooth_force(x: float, v: float, c: np.ndarray) -> float:
    """The terms that are continuous in v: viscous (by direction too), constant, spring."""
    return -c[0] * v + c[3] - c[4] * (x - c[5]) - c[6] * abs(v)


@njit(cache=True, inline="always")
def friction_limits(v: float, c: np.ndarray) -> tuple[float, float]:
    """Extra friction magnitudes against motion (or push) towards +x and towards -x: the
    direction-dependent Coulomb and the Stribeck excess. The plant adds them to its stick-slip
    friction limit, so at rest they hold (up to these) instead of chattering."""
    s = c[7] * math.exp(-(v / c[8]) ** 2)
    return c[1] + s, c[2] + s


@njit(cache=True, inline="always")
def extra_force(x: float, v: float, c: np.ndarray) -> float:
    """All extra terms on a moving mass at (x, v) (the sliding friction by sign(v); zero at
    rest): what a force balance on measured data uses. c is `coefficients(ExtraForces)`."""
    f = smooth_force(x, v, c)
    up, down = friction_limits(v, c)
    if v > 0.0:
        f -= up
    elif v < 0.0:
        f += down
    return f


def regressors(x: np.ndarray, v: np.ndarray, stribeck_velocity_m_per_s: float = 0.01
               ) -> dict[str, np.ndarray]:
    """d(force)/d(parameter) for each linear parameter, over samples.

    The spring column is taken about its free position 0 (the constant term carries a preload),
    and the Stribeck column is for a given v_S, the one nonlinear parameter here.
    """
    sgn = np.sign(v)
    return {
        "viscous_N_s_per_m": -v,
        "coulomb_positive_N": -(sgn > 0).astype(float),
        "coulomb_negative_N": (sgn < 0).astype(float),
        "constant_N": np.ones_like(x),
        "spring_N_per_m": -x,
        "viscous_asymmetry_N_s_per_m": -np.abs(v),
        "stribeck_N": -sgn * np.exp(-(v / stribeck_velocity_m_per_s) ** 2),
    }
