# The whole LEG: both sides of the engine, two intake sets and two exhaust valves, four drives
# on one bus with one sequencer. Side B fires half a period after side A (the two combustion
# chambers of a dual-piston LEG alternate). Node numbers follow the DBC: 1 intake-A,
# 2 exhaust-A, 3 intake-B, 4 exhaust-B.
name: leg-4valve
description: Whole LEG at 10 Hz, four valves on one bus (sides A and B half a period apart).
sources:
  paper: as leg-10hz (operating point, Table 4 ideal pulses)
  timing: assumed, as leg-10hz; side B offset by 50 ms (alternating chambers)
duration_s: 0.2
valves:
  - name: intake-a
    node: 1
    plant: intake
    gains: intake
    gas: {profile: decay_with_lift, pressure_difference_Pa: 177000.0,
          decay_lift_m: {value: 0.0002, source: "as leg-10hz"}}
  - name: exhaust-a
    node: 2
    plant: exhaust
    gains: exhaust
    gas: {profile: decay_with_lift, pressure_difference_Pa: 29000.0,
          decay_lift_m: {value: 0.0002, source: "as leg-10hz"}}
  - name: intake-b
    node: 3
    plant: intake
    gains: intake
    gas: {profile: decay_with_lift, pressure_difference_Pa: 177000.0,
          decay_lift_m: {value: 0.0002, source: "as leg-10hz"}}
  - name: exhaust-b
    node: 4
    plant: exhaust
    gains: exhaust
    gas: {profile: decay_with_lift, pressure_difference_Pa: 29000.0,
          decay_lift_m: {value: 0.0002, source: "as leg-10hz"}}
sequence:
  period_s: 0.1
  cycles: 2
  events:
    - {time_s: 0.010, valve: exhaust-a, action: open, lift_m: 0.00624, rise_time_s: 0.016, hold_s: 0.02408}
    - {time_s: 0.030, valve: intake-a, action: open, lift_m: 0.0055, rise_time_s: 0.014, hold_s: 0.00612}
    - {time_s: 0.060, valve: exhaust-b, action: open, lift_m: 0.00624, rise_time_s: 0.016, hold_s: 0.02408}
    - {time_s: 0.080, valve: intake-b, action: open, lift_m: 0.0055, rise_time_s: 0.014, hold_s: 0.00612}
