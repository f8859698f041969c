name: h34decl
description: One poppet valve on one voice coil motor, driven by an ACJ-055-18.
sources:
  paper: 'M. Li, U. Ngwaka, D. Wu et al., "Performance evaluation of linear variable
    valve actuation for a linear engine generator": Table 1 (coil, masses), eq. (4)
    and (6)-(11), section 3 (drive).'
  reference_sheet: ../shared/lvva-reference.md (numbers as extracted for this project)
mechanics:
  moving_mass_kg: 0.224
  stop_position_m:
    value: 0.0095
    assumed: not in the paper; placed beyond the largest exhaust stroke tested (8.05
      mm)
  contact_stiffness_N_per_m:
    value: 2000000.0
    assumed: not in the paper; stiff enough that 15 A of force dents the seat by <
      0.2 mm
  contact_damping_N_s_per_m:
    value: 500.0
    assumed: not in the paper; about 0.4 of critical damping for this mass and stiffness
valve_area_m2:
  value: 0.000491
  source: derived, simulated gas force at opening / pressure difference = 14.24 N
    / 0.29 bar
coils:
- resistance_ohm: 6.3
  inductance_H: 0.0016
  force_constant_N_per_A: 26.6
  back_emf_V_s_per_m: 26.6
force_constant_profile:
  position_m: []
  scale: []
drive:
  resistance_ohm:
    value: 0.2
    assumed: the paper gives 0.075-0.4 ohm (FETs plus sense resistor); middle of the
      range
  supply_V: 60.0
  current_limit_A: 15.0
  current_loop_hz:
    value: 15000.0
    assumed: commonly quoted for the Copley family, not confirmed from the datasheet
  current_kp_V_per_A:
    value: 10.05
    source: lvvactl tune, current loop at 1 kHz bandwidth by pole-zero cancellation
      (Kp = wc*L)
  current_ki_V_per_A_s:
    value: 40840.0
    source: lvvactl tune, current loop at 1 kHz bandwidth (Ki = wc*(R + R0))
friction:
  static_N: 0.0
  dynamic_N: 0.0
  stribeck_a1: 12.0
  stribeck_a2_m_per_s2: 0.1
  seal_coefficient: 0.0
  rod_diameter_m:
    value: 0.008
    assumed: D_B not given in the paper; a typical valve-stem diameter
  seal_contact_length_m:
    value: 0.002
    assumed: w_p not given in the paper; a typical U-seal lip contact length
extra_forces: {}
encoder:
  resolution_m:
    value: 1.0e-06
    assumed: Compact Veratus resolution not given in the paper
numerics:
  step_s:
    value: 3.3333333333333335e-05
    source: tests/plant/test_convergence.py (energy per cycle within 0.5 % of a 1
      us reference)
