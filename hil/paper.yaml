# The paper's measured figures the bench compares against (M. Li, U. Ngwaka, D. Wu et al.,
# "Performance evaluation of linear variable valve actuation for a linear engine generator").
# SI units in the keys. `tolerance_pct` is the project's acceptance target for a figure the
# emulator's physics and controller produce; figures without one are shown for information.
# `set_by` marks a figure the scenario's trigger fixes (the lift it commands, rise + hold for
# the width at half lift): it is shown beside the paper's but cannot test the model, so it is
# not judged. The trajectory's shape (cruise and jerk fractions of the gains files) was chosen
# to bring lift time, peak velocity and peak current nearest the paper's: those three are
# partly fitted, which their 10-15 % targets allow for.
operating_point:
  intake:
    lift_m: {value: 5.5e-3, set_by: "the trigger's lift"}
    lift_time_s: {value: 9.12e-3, tolerance_pct: 10}
    opening_duration_s: {value: 20.12e-3, set_by: "the trigger's rise + hold"}
    peak_velocity_m_per_s: {value: 0.77, tolerance_pct: 10}
    peak_current_A: {value: 6.16, tolerance_pct: 15}
    peak_voltage_V: {value: 39.60, tolerance_pct: 10}
    holding_current_A: {value: 0.1}
    response_time_s: {value: 3.0e-3}
    position_error_m: {value: 2.0e-5}
    seating_velocity_m_per_s: {value: 0.02, tolerance_pct: 25, note: "paper says 0.02 mm/s, probably m/s"}
    energy_cycle_J: {value: 1.40, tolerance_pct: 10}
    electrical_share_pct: {value: 84.66}
    gas_share_pct: {value: 2.2, note: "an upper bound (< 2.2 %)"}
  exhaust:
    lift_m: {value: 6.24e-3, set_by: "the trigger's lift"}
    lift_time_s: {value: 12.88e-3, tolerance_pct: 10}
    opening_duration_s: {value: 40.08e-3, set_by: "the trigger's rise + hold"}
    peak_velocity_m_per_s: {value: 0.86, tolerance_pct: 10}
    peak_current_A: {value: 1.11, tolerance_pct: 15}
    peak_voltage_V: {value: 27.11, tolerance_pct: 10}
    holding_current_A: {value: 0.04}
    response_time_s: {value: 3.0e-3}
    position_error_m: {value: 2.0e-5}
    seating_velocity_m_per_s: {value: 0.02, tolerance_pct: 25, note: "paper says 0.02 mm/s, probably m/s"}
    energy_cycle_J: {value: 0.207, tolerance_pct: 10}
    electrical_share_pct: {value: 92.29}
    gas_share_pct: {value: 2.2, note: "an upper bound (< 2.2 %)"}
stroke_sweep:          # energy per cycle at the operating pressure difference; target 20 %
  tolerance_pct: 20
  intake: {3.94e-3: 0.613, 5.50e-3: 1.400, 6.77e-3: 1.889}
  exhaust: {4.03e-3: 0.102, 5.50e-3: 0.182, 6.24e-3: 0.207, 8.05e-3: 0.383}
pressure:              # energy per cycle at 0 bar against the operating pressure difference
  intake: {0.0: 1.172, 177000.0: 1.400}
  exhaust: {0.0: 0.191, 29000.0: 0.207}
stroke_energy_bounds:  # Fig. 20: exhaust at 6.24 mm, forward (opening) and backward each < 0.25 J
  exhaust: {energy_open_J: 0.25, energy_close_J: 0.25}
