"""Moving mass, eq. (6): m·ẍ = F_mag + F_air + F_friction + contacts + extra terms.

Integrated explicitly with the step's mean velocity (see model.py). Friction is applied as an
impulse bounded by its magnitude (a stick-slip treatment): when the other forces cannot beat
friction within a step, the velocity is set to exactly zero and the valve stays parked, with
no sign(ẋ) chatter. The
seat (x = 0) and the open stop are stiff spring-dampers that only push.
"""

from __future__ import annotations

from dataclasses import dataclass

from numba import njit

from lvvactl.schema import bounded


@dataclass(frozen=True)
class Mechanics:
    moving_mass_kg: float = bounded(gt=0.0)
    stop_position_m: float = bounded(gt=0.0, lt=0.05, doc="open stop")
    contact_stiffness_N_per_m: float = bounded(gt=0.0)
    contact_damping_N_s_per_m: float = bounded(ge=0.0)


@njit(cache=True, inline="always")
def contact_force(x: float, v: float, stop: float, k: float, c: float) -> float:
    """Seat below x = 0, stop above x = stop: compressive spring-damper, never pulls."""
    if x < 0.0:
        return max(-k * x - c * v, 0.0)
    if x > stop:
        return min(-k * (x - stop) - c * v, 0.0)
    return 0.0


@njit(cache=True, inline="always")
def friction_impulse_step(v: float, f_other: float, limit_up: float, limit_down: float,
                          m: float, h: float) -> tuple[float, float]:
    """New velocity and the friction force that acted, given the non-friction force.

    Friction can remove at most h·limit of momentum in a step (the limit for the direction the
    mass would move in: friction may differ by direction); if that is enough to stop the mass,
    it stops exactly (stick) and friction took only what it needed.
    """
    p_free = m * v + h * f_other
    if p_free > 0.0:
        if p_free <= h * limit_up:
            return 0.0, -p_free / h
        return (p_free - h * limit_up) / m, -limit_up
    if -p_free <= h * limit_down:
        return 0.0, -p_free / h
    return (p_free + h * limit_down) / m, limit_down
