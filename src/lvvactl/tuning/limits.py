"""What the supply allows: the shortest rise time the 15 A and 60 V limits leave for a lift.

The demand of a move is that of its feed-forward along the S-curve the controller will
generate (`lvvactl.controller.trajectory.evaluate`, with the gains' cruise and jerk fractions):
force m·ẍ + gas load at the largest lift so far + friction, current = force / (force per drive
ampere), voltage = R·i + L·di/dt + kb·ẋ (R, L, kb as the drive sees them). A feedback loop
adds to this, never takes away, so a rise time whose feed-forward already exceeds a limit
is impossible, and the limit is named.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lvvactl.controller.gains import ControllerGains
from lvvactl.controller.trajectory import evaluate_shaped
from lvvactl.errors import ConfigError
from lvvactl.plant.friction import seal_friction
from lvvactl.plant.gas import GasLoad
from lvvactl.plant.params import PlantParams
from lvvactl.tuning.linear import circuit, gas_pressure

SAMPLES = 600


@dataclass(frozen=True)
class Demand:
    peak_current_A: float
    peak_voltage_V: float


def profile(g: ControllerGains, lift: float, rise: float, n: int = SAMPLES
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, x, v, a) of the opening move from the seat."""
    t = np.linspace(0.0, rise, n)
    xva = np.array([evaluate_shaped(0.0, lift, 0.0, rise, g.cruise_fraction, g.jerk_fraction,
                                    g.crack_lift_fraction, g.crack_time_fraction, tk) for tk in t])
    return t, xva[:, 0], xva[:, 1], xva[:, 2]


def demand(params: PlantParams, gas: GasLoad | None, g: ControllerGains, lift: float,
           rise: float) -> Demand:
    t, x, v, a = profile(g, lift, rise)
    gas = gas or GasLoad(profile="constant", pressure_difference_Pa=0.0)
    p = np.array([gas_pressure(gas, float(xk)) for xk in np.maximum.accumulate(x)])
    f = params.friction
    fric = f.static_N + np.array([seal_friction(pk, f.seal_coefficient, f.rod_diameter_m,
                                                f.seal_contact_length_m) for pk in p])
    c = circuit(params)
    m = params.mechanics.moving_mass_kg
    i = (m * a + p * params.valve_area_m2 + fric) / c.force_constant_N_per_A
    u = c.resistance_ohm * i + c.inductance_H * np.gradient(i, t) + c.back_emf_V_s_per_m * v
    return Demand(float(np.abs(i).max()), float(np.abs(u).max()))


def lift_time_fraction(g: ControllerGains) -> float:
    """Share of the rise time the reference spends between 2 % and 98 % of the lift."""
    t, x, _, _ = profile(g, 1.0, 1.0, 4001)
    return float(t[np.argmax(x >= 0.98)] - t[np.argmax(x >= 0.02)])


def _shortest(ok, lo: float = 1e-4, hi: float = 1.0) -> float:  # noqa: ANN001
    if not ok(hi):
        return math.inf
    for _ in range(40):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


@dataclass(frozen=True)
class RiseLimits:
    by_current_s: float  # shortest rise time the current limit allows
    by_voltage_s: float  # ... the supply voltage
    lift_time_fraction: float

    @property
    def shortest_s(self) -> float:
        return max(self.by_current_s, self.by_voltage_s)

    @property
    def binding(self) -> str:
        return "current" if self.by_current_s >= self.by_voltage_s else "voltage"


def rise_limits(params: PlantParams, gas: GasLoad | None, g: ControllerGains, lift: float,
                i_max: float, u_max: float) -> RiseLimits:
    return RiseLimits(
        _shortest(lambda T: demand(params, gas, g, lift, T).peak_current_A <= i_max),
        _shortest(lambda T: demand(params, gas, g, lift, T).peak_voltage_V <= u_max),
        lift_time_fraction(g))


def check_lift_time(lim: RiseLimits, lift_time_s: float, lift: float, gas: GasLoad | None,
                    i_max: float, u_max: float, where: str = "--max-lift-time") -> None:
    """Refuse a lift time the limits cannot reach, naming the one that binds."""
    t_min = lim.shortest_s * lim.lift_time_fraction
    if lift_time_s >= t_min:
        return
    p = gas.pressure_difference_Pa if gas else 0.0
    other = lim.by_voltage_s if lim.binding == "current" else lim.by_current_s
    what = (f"the {i_max:g} A current limit" if lim.binding == "current"
            else f"the {u_max:g} V supply")
    raise ConfigError(where, f"{lift_time_s * 1e3:.2f} ms is out of reach: for a "
                      f"{lift * 1e3:.2f} mm lift against {p / 1e5:.2f} bar at opening, {what} "
                      f"allows no less than {t_min * 1e3:.2f} ms (the other limit: "
                      f"{other * lim.lift_time_fraction * 1e3:.2f} ms)")


def check_supply(params: PlantParams, gas: GasLoad | None, g: ControllerGains, lift: float,
                 lim: RiseLimits, duration_s: float, i_max: float, u_max: float) -> None:
    """Refuse limits under which no rise within the opening (rise + hold) reaches the lift,
    naming the option and the value the slowest rise would need."""
    if lim.shortest_s <= duration_s:
        return
    d = demand(params, gas, g, lift, duration_s)
    where, value, unit, have = (("--max-current", d.peak_current_A, "A", i_max)
                                if lim.by_current_s >= lim.by_voltage_s else
                                ("--max-voltage", d.peak_voltage_V, "V", u_max))
    raise ConfigError(where, f"{have:g} {unit}: no S-curve rise within the opening (rise + hold"
                      f" = {duration_s * 1e3:.2f} ms) reaches the {lift * 1e3:.2f} mm lift; "
                      f"its feed-forward alone needs {math.ceil(value * 10) / 10:g} {unit} at "
                      f"the slowest rise: give {where} >= {math.ceil(value * 10) / 10:g} or a "
                      "longer opening")
