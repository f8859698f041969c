# Exhaust valve set of the LEG's LVVA: one poppet valve moved by one VCM.
# Plain numbers are from the paper (sources.paper); every other value says where it comes from.
name: exhaust
description: One poppet valve on one voice coil motor, driven by an ACJ-055-18.
sources:
  paper: >-
    M. Li, U. Ngwaka, D. Wu et al., "Performance evaluation of linear variable valve actuation
    for a linear engine generator": Table 1 (coil, masses), eq. (4) and (6)-(11), section 3 (drive).
  reference_sheet: ../shared/lvva-reference.md (numbers as extracted for this project)
mechanics:
  moving_mass_kg: 0.224
  stop_position_m:
    value: 0.0095
    assumed: not in the paper; placed beyond the largest exhaust stroke tested (8.05 mm)
  contact_stiffness_N_per_m:
    value: 2.0e+6
    assumed: not in the paper; stiff enough that 15 A of force dents the seat by < 0.2 mm
  contact_damping_N_s_per_m:
    value: 500.0
    assumed: not in the paper; about 0.4 of critical damping for this mass and stiffness
valve_area_m2:
  value: 4.91e-4
  source: derived, simulated gas force at opening / pressure difference = 14.24 N / 0.29 bar
coils:
  - resistance_ohm: 6.3
    inductance_H: 1.6e-3
    force_constant_N_per_A: 26.6
    back_emf_V_s_per_m: 26.6
force_constant_profile:
  # Paper Fig. 7 shows a flat middle and lower ends but tabulates nothing: flat is assumed.
  position_m: []
  scale: []
drive:
  resistance_ohm:
    value: 0.2
    assumed: the paper gives 0.075-0.4 ohm (FETs plus sense resistor); middle of the range
  supply_V: 60.0
  current_limit_A: 15.0
  current_loop_hz:
    value: 15000.0
    assumed: commonly quoted for the Copley family, not confirmed from the datasheet
  current_kp_V_per_A:
    value: 10.05
    source: lvvactl tune, current loop at 1 kHz bandwidth by pole-zero cancellation (Kp = wc*L)
  current_ki_V_per_A_s:
    value: 40840.0
    source: lvvactl tune, current loop at 1 kHz bandwidth (Ki = wc*(R + R0))
friction:
  static_N: 0.0
  dynamic_N: 0.0
  stribeck_a1: 0.0
  stribeck_a2_m_per_s2: 0.1
  seal_coefficient: 0.0            # steel on PTFE (the rod's U-seals are PTFE)
  rod_diameter_m:
    value: 0.008
    assumed: D_B not given in the paper; a typical valve-stem diameter
  seal_contact_length_m:
    value: 0.002
    assumed: w_p not given in the paper; a typical U-seal lip contact length
extra_forces: {}                    # none known: effects found by `lvvactl validate` go here
encoder:
  resolution_m:
    value: 1.0e-6
    assumed: Compact Veratus resolution not given in the paper
numerics:
  step_s:
    value: 3.3333333333333335e-05
    source: tests/plant/test_convergence.py (energy per cycle within 0.5 % of a 1 us reference)
spread:
  # Over rigs of this valve (issue 22): what `lvvactl tune` and `lvvactl sweep spread` judge
  # gains over, margins and limits alike. Factors multiply this file's value (the gas load:
  # the scenario's); --mass-sd, --kf-sd, --temp, --gas-spread, --supply-spread and --delay
  # override an entry for one run, and the report says which came from where.
  moving_mass:
    distribution: normal
    sd: 0.02
    range: [0.94, 1.06]
    assumed: weighed parts, 2 % sd; incoming inspection keeps +-3 sd
  force_constant:                   # kf and kb alike (one constant, SI)
    distribution: normal
    sd: 0.03
    range: [0.91, 1.09]
    assumed: magnet batch and gap tolerance, 3 % sd; +-3 sd kept
  coil_temperature_C:               # R and L of each branch with its own temperature
    distribution: uniform
    range: [20.0, 120.0]
    per_branch: true
    assumed: a cold coil to a hot one (class-F insulation allows 155 C); the paper gives R without a temperature, taken as 20 C
  inductance_temperature_coefficient_per_K:
    distribution: uniform
    range: [-1.0e-3, 1.0e-3]
    assumed: unmeasured; copper's expansion alone is +3.4e-5 /K, eddy currents in the former and the iron's permeability move L either way, so +-10 % over 100 K covers both signs
  drive_resistance_ohm:
    distribution: uniform
    range: [0.075, 0.4]
    source: the paper, section 3 (FETs plus sense resistor, 0.075-0.4 ohm)
  gas_pressure:                     # the pressure difference at opening
    distribution: uniform
    range: [0.8, 1.2]
    assumed: cycle-to-cycle spread of the cylinder pressure at exhaust/intake opening, +-20 %
  supply_voltage:
    distribution: uniform
    range: [0.9, 1.1]
    assumed: a 60 V bench supply under load, or a LEG's DC link, +-10 %
  exchange_delay_ticks:             # whole controller ticks a command is late, for a whole cycle
    distribution: uniform
    range: [0, 0]
    assumed: >-
      none: the ACJ-055-18 closes these loops in the drive, no bus inside them; the emulator's
      split over CAN exchanges in lockstep without delay, and in real time its p99 answer
      (258-310 us) lands inside its 333 us tick (a late one is held a tick, not a cycle).
      A controller over a bus whose every command is a tick late is judged with --delay 0:1
      (a tick costs the actuator break about 16 deg: tune then refuses with its remedies)
