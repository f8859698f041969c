"""The controller's settings record (gains and limits), loaded from YAML.

Names follow ODrive's habit (`pos_gain`, `vel_gain`, `vel_integrator_gain`) with units in the
key; the Copley names are Pp, Vp, Vi, Vff, Aff.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from lvvactl.errors import ConfigError
from lvvactl.schema import Provenance, bounded, load_record, named_file, read_yaml

PACKAGE_DIR = Path(__file__).resolve().parent


@dataclass(frozen=True)
class ControllerGains:
    name: str
    sources: dict[str, str]
    control_rate_hz: float = bounded(gt=0.0, le=20000.0, doc="position/velocity loop rate")
    pos_gain_1_per_s: float = bounded(ge=0.0, doc="Pp: velocity command per position error")
    vel_gain_A_s_per_m: float = bounded(ge=0.0, doc="Vp: current per velocity error")
    vel_integrator_gain_A_per_m: float = bounded(ge=0.0, doc="Vi")
    vel_ff: float = bounded(ge=0.0, le=2.0, doc="Vff, fraction of the reference velocity")
    acc_ff_A_s2_per_m: float = bounded(ge=0.0, doc="Aff: current per reference acceleration")
    vel_filter_hz: float = bounded(gt=0.0, doc="velocity estimate low-pass cut-off")
    current_limit_A: float = bounded(gt=0.0, le=100.0, doc="peak current command")
    continuous_current_A: float = bounded(gt=0.0, doc="I²t fold-back level")
    peak_current_time_s: float = bounded(gt=0.0, doc="time at peak before I²t fold-back")
    following_error_limit_m: float = bounded(gt=0.0)
    position_limit_m: float = bounded(gt=0.0, doc="software stop; triggers beyond are refused")
    holding_current_A: float = bounded(ge=0.0, doc="pressing current on the seat")
    seat_band_m: float = bounded(gt=0.0, doc="within this of the seat counts as seated")
    landing_depth_m: float = bounded(0.0, ge=0.0, doc="close target below the seat")
    feedback_timeout_s: float = bounded(0.002, gt=0.0)
    fault_close_time_s: float = bounded(0.05, gt=0.0, doc="slow close after a fault")
    cruise_fraction: float = bounded(0.0, ge=0.0, lt=1.0, doc="share of a move at top speed")
    jerk_fraction: float = bounded(0.5, ge=0.0, le=1.0, doc="S-curve shape, 0 = trapezoid")
    crack_lift_fraction: float = bounded(0.0, ge=0.0, le=0.5, doc="share of an opening's lift "
                                         "crossed at the low cracking acceleration; 0 = S-curve")
    crack_time_fraction: float = bounded(0.3, gt=0.0, le=1.0, doc="share of an opening's rise "
                                         "the crack move takes (the main move starts at half it)")
    gas_ff_A: float = bounded(0.0, ge=0.0, doc="gas-force feed-forward: current that balances "
                              "the pressure difference at opening (p*A/kf); 0 = none")
    gas_ff_decay_lift_m: float = bounded(2e-4, gt=0.0, doc="1/e lift of the gas feed-forward "
                                         "(the scenario's decay_lift_m)")
    provenance: Provenance = field(default_factory=Provenance, compare=False, repr=False)

    @property
    def control_period_s(self) -> float:
        """The loops' period, 1/control_rate_hz (the one place it is worked out)."""
        return 1.0 / self.control_rate_hz


def gains_file(name_or_path: str | Path) -> Path:
    """`intake`/`exhaust` name a shipped set; anything else is a path."""
    return named_file(name_or_path, PACKAGE_DIR)


def load_gains(name_or_path: str | Path, overrides: dict | None = None) -> ControllerGains:
    path = gains_file(name_or_path)
    data = read_yaml(path)
    if overrides:
        data = {**data, **overrides}
    prov = Provenance()
    gains = load_record(ControllerGains, data, str(path), prov)
    object.__setattr__(gains, "provenance", prov)
    if gains.continuous_current_A > gains.current_limit_A:
        raise ConfigError(f"{path}: continuous_current_A", "must not exceed current_limit_A")
    return gains
