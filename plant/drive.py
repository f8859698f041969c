"""Drive power stage: the ACJ-055-18's current loop, supply limit and current saturation.

The current loop (PI, ≈15 kHz) runs on the plant side because it is faster than any CAN
exchange. The command is clipped at the current limit (15 A: the supply's), the output voltage
at the supply (60 V); both clips are counted by the caller. The voltage computed from the
current sampled at tick k is applied from tick k+1, as a sampling drive does.
"""

from __future__ import annotations

from dataclasses import dataclass

from numba import njit

from lvvactl.schema import bounded


@dataclass(frozen=True)
class Drive:
    """Drive settings (paper: 60 V / 15 A supply, drive resistance 0.075-0.4 Ω)."""

    resistance_ohm: float = bounded(ge=0.0, doc="FETs plus sense resistor")
    supply_V: float = bounded(gt=0.0)
    current_limit_A: float = bounded(gt=0.0)
    current_loop_hz: float = bounded(gt=0.0)
    current_kp_V_per_A: float = bounded(gt=0.0)
    current_ki_V_per_A_s: float = bounded(ge=0.0)


@njit(cache=True, inline="always")
def clip(value: float, limit: float) -> tuple[float, bool]:
    """Symmetric clip; the flag says whether it bit."""
    if value > limit:
        return limit, True
    if value < -limit:
        return -limit, True
    return value, False


@njit(cache=True, inline="always")
def current_loop(i_cmd: float, i_meas: float, integ: float, kp: float, ki: float, dt: float,
                 supply: float) -> tuple[float, float, bool]:
    """One PI tick; returns (voltage, new integrator, voltage-limited).

    Anti-windup by conditional integration: the integrator holds while the output is clipped
    in the direction the error pushes.
    """
    err = i_cmd - i_meas
    u_raw = kp * err + integ + ki * err * dt
    u, limited = clip(u_raw, supply)
    if not limited or (u_raw > 0.0) != (err > 0.0):
        integ += ki * err * dt
    return u, integ, limited
