"""The least peak current any lift profile needs, from the plant file and the gas profile.

The question the bench asks of the paper's exhaust figures: can a valve of this mass reach the
paper's peak velocity v within its lift L and stop there, against this gas force, with a drive
current that never exceeds the paper's peak? A lower bound on the peak current of *every*
profile follows from the work-energy theorem along the lift, with the loads the plant runs
taken as functions of position (the gas pressure difference decays with the largest lift
reached, `lvvactl.plant.gas.pressure_difference`, and loads the rod seal, eq. (10)):

    R(x) = p(x)·A + f_dp·π·p(x)·D_B·w_p + f_d + F_pre + k·x      (loads against opening)

- Cracking: the valve leaves its seat only once kf·i exceeds R(0) with the static friction
  f_s in place of f_d:  F ≥ R_static(0).
- Accelerating to v by x_v with a force of at most F:  F·x_v − ∫₀^x_v R ≥ ½·m·v².
- Braking from v to rest by L with at most F the other way (the loads help):
  F·(L − x_v) + ∫_x_v^L R ≥ ½·m·v².
The least F for which some x_v satisfies both is what a bang-bang profile (full force to x_v,
full reverse force after) needs, and no profile needs less: any other force history of peak F
reaches a lower velocity at every x. Without loads it is m·v²/L. The current bound divides by
the largest force constant along the lift (kf·s(x), per ampere of drive current).

Left out, each only making a real profile need more (so the bound stays a lower bound): the
velocity-dependent terms (Stribeck excess, viscous and eddy damping), the inductance, the
drive's voltage limit, the position loop's transients.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lvvactl.plant.friction import seal_friction
from lvvactl.plant.gas import PROFILE_CODES, GasLoad, pressure_difference, table_arrays
from lvvactl.plant.params import PlantParams

GRID = 4001  # points along the lift for the load integral (trapezoid rule)


@dataclass(frozen=True)
class CurrentBound:
    """The bound and the figures it is made of (SI units)."""

    current_A: float            # the least peak drive current of any profile
    force_N: float              # the least peak magnetic force, max(crack, move)
    crack_force_N: float        # R_static(0): gas + seal + static friction + preload at x = 0
    move_force_N: float         # the bang-bang force to reach v within L and stop there
    inertial_force_N: float     # m·v²/L, the loadless bang-bang force
    load_work_J: float          # ∫₀^L R dx (gas, seal, dynamic friction, preload, spring)
    gas_work_J: float           # the gas force's part of it
    kinetic_J: float            # ½·m·v²
    switch_m: float             # x_v, where the bang-bang profile reverses its force
    kf_N_per_A: float           # the largest force constant along the lift

    def explanation(self) -> str:
        return (f"{self.current_A:.2f} A = max(crack {self.crack_force_N:.2f} N, move "
                f"{self.move_force_N:.2f} N) / {self.kf_N_per_A:.1f} N/A, where move is the "
                f"bang-bang force that reaches the peak velocity by {self.switch_m * 1e3:.2f} mm "
                f"and stops at the lift (m*v^2/L = {self.inertial_force_N:.2f} N without loads; "
                f"the loads take {self.load_work_J * 1e3:.2f} mJ over the lift, the gas "
                f"{self.gas_work_J * 1e3:.2f} mJ of it, against {self.kinetic_J * 1e3:.1f} mJ "
                "kinetic)")


def load_profile(plant: PlantParams, gas: GasLoad, lift_m: float, n: int = GRID
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, R(x) with dynamic friction, gas force alone) along the lift, from the plant's own
    compiled gas and seal functions."""
    x = np.linspace(0.0, lift_m, n)
    tx, tp = table_arrays(gas)
    code = PROFILE_CODES[gas.profile]
    p = np.array([pressure_difference(code, gas.pressure_difference_Pa, gas.decay_lift_m, xi,
                                      tx, tp) for xi in x])
    f = plant.friction
    gas_f = p * plant.valve_area_m2
    seal = np.array([seal_friction(pi, f.seal_coefficient, f.rod_diameter_m,
                                   f.seal_contact_length_m) for pi in p])
    ex = plant.extra_forces
    # extra_forces.constant_N acts along +x (opening); a closing preload is negative
    spring = ex.spring_N_per_m * (x - ex.spring_free_position_m)
    r = gas_f + seal + f.dynamic_N - ex.constant_N + spring
    return x, r, gas_f


def _cumtrapz(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.concatenate(([0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(x))))


def least_peak_current(plant: PlantParams, gas: GasLoad, lift_m: float,
                       peak_velocity_m_per_s: float) -> CurrentBound:
    """The least peak drive current with which any profile reaches `peak_velocity_m_per_s`
    within `lift_m` and stops there, against the plant's loads (see the module text)."""
    m = plant.mechanics.moving_mass_kg
    x, r, gas_f = load_profile(plant, gas, lift_m)
    w = _cumtrapz(x, r)                  # ∫₀^x R
    ek = 0.5 * m * peak_velocity_m_per_s**2
    crack = float(r[0] - plant.friction.dynamic_N + plant.friction.static_N)

    def feasible(force: float) -> tuple[bool, float]:
        gain = force * x - w             # kinetic energy reachable at x under full force
        reach = np.flatnonzero(gain >= ek)
        if reach.size == 0:
            return False, lift_m
        k = reach[0]
        brake = force * (lift_m - x[k]) + (w[-1] - w[k])
        return bool(brake >= ek), float(x[k])

    lo, hi = 0.0, 4.0 * (ek / lift_m + float(r.max())) + 1.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if feasible(mid)[0] else (mid, hi)
    move = hi
    force = max(move, crack)
    kf = plant.lumped.force_constant_N_per_A * _largest_scale(plant, lift_m)
    return CurrentBound(current_A=force / kf, force_N=force, crack_force_N=crack,
                        move_force_N=move, inertial_force_N=2.0 * ek / lift_m,
                        load_work_J=float(w[-1]), gas_work_J=float(_cumtrapz(x, gas_f)[-1]),
                        kinetic_J=ek, switch_m=feasible(move)[1], kf_N_per_A=kf)


def _largest_scale(plant: PlantParams, lift_m: float) -> float:
    """The largest force-constant scale s(x) over [0, lift] (1 when the file tabulates none)."""
    prof = plant.force_constant_profile
    if not len(prof.position_m):
        return 1.0
    xs = np.linspace(0.0, lift_m, 200)
    return float(np.interp(xs, prof.position_m, prof.scale).max())
