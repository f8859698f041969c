# The LEG at 10 Hz (paper: period 100 ms, intake opening 20 ms, exhaust 40 ms, operating
# pressure differences 1.77 bar / 0.29 bar). Two valves of one side of the engine.
name: leg-10hz
description: LEG 10 Hz operating point, one intake set and one exhaust valve, three cycles.
sources:
  paper: M. Li, U. Ngwaka, D. Wu et al., operating point (section 4) and Table 4 ideal pulses
  timing: >-
    assumed: exhaust opens at 10 ms, intake at 30 ms of each cycle (the paper gives durations,
    not phasing); rise times chosen so the lift curves land near the paper's (see README)
duration_s: 0.3
valves:
  - name: intake
    node: 1
    plant: intake
    gains: intake
    gas:
      profile: decay_with_lift
      pressure_difference_Pa: 177000.0
      decay_lift_m:
        value: 0.0002
        source: >-
          derived from the paper's bound, gas-force loss < 2.2 % of the energy per cycle
          (work p0*A*lambda), and its remark that the difference decays early in the lift
  - name: exhaust
    node: 2
    plant: exhaust
    gains: exhaust
    gas:
      profile: decay_with_lift
      pressure_difference_Pa: 29000.0
      decay_lift_m:
        value: 0.0002
        source: >-
          derived from the paper's bound, gas-force loss < 2.2 % of the energy per cycle
          (work p0*A*lambda), and its remark that the difference decays early in the lift
sequence:
  period_s: 0.1
  cycles: 3
  events:
    - {time_s: 0.010, valve: exhaust, action: open, lift_m: 0.00624, rise_time_s: 0.016, hold_s: 0.02408}
    - {time_s: 0.030, valve: intake, action: open, lift_m: 0.0055, rise_time_s: 0.014, hold_s: 0.00612}
