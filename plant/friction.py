"""Friction of the rod: pressure-loaded seal, eq. (10), and dry friction, eq. (11).

Both return magnitudes; the mechanics applies them against the motion with a stick-slip
treatment (see mechanics.py), since sign(ẋ) chatters under a fixed step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from numba import njit

from lvvactl.schema import bounded


@dataclass(frozen=True)
class Friction:
    """Paper eq. (10)-(11) coefficients; rod diameter and seal length are not in the paper."""

    static_N: float = bounded(ge=0.0, doc="f_s")
    dynamic_N: float = bounded(ge=0.0, doc="f_d")
    stribeck_a1: float = bounded(ge=0.0, doc="a1, dimensionless")
    stribeck_a2_m_per_s2: float = bounded(gt=0.0, doc="a2")
    seal_coefficient: float = bounded(ge=0.0, doc="f_dp")
    rod_diameter_m: float = bounded(gt=0.0, doc="D_B")
    seal_contact_length_m: float = bounded(ge=0.0, doc="w_p")


@njit(cache=True, inline="always")
def dry_friction(v: float, a: float, f_s: float, f_d: float, a1: float, a2: float) -> float:
    """Eq. (11) magnitude: f_d + (f_s - f_d)·exp(-a1·|ẋ| / (|ẍ| + a2))."""
    return f_d + (f_s - f_d) * math.exp(-a1 * abs(v) / (abs(a) + a2))


@njit(cache=True, inline="always")
def seal_friction(p_dif: float, f_dp: float, rod_d: float, width: float) -> float:
    """Eq. (10) magnitude: f_dp·π·p_dif·D_B·w_p (pressure pushes the seal lip on the rod)."""
    return f_dp * math.pi * abs(p_dif) * rod_d * width
