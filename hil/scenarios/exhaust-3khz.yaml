# One exhaust valve at the drive's own 3 kHz loop rate: the real-time case across processes at the
# rate the ACJ-055-18 runs its position and velocity loops (tools/bench_realtime.sh 600 exhaust-3khz).
name: exhaust-3khz
description: The exhaust valve of the LEG at 10 Hz, controlled at 3 kHz over the bus.
sources:
  paper: as leg-10hz
duration_s: 0.3
valves:
  - name: exhaust
    node: 2
    plant: exhaust
    gains: exhaust
    gas:
      profile: decay_with_lift
      pressure_difference_Pa: 29000.0
      decay_lift_m: {value: 0.0002, source: "as leg-10hz"}
sequence:
  period_s: 0.1
  cycles: 3
  events:
    - {time_s: 0.010, valve: exhaust, action: open, lift_m: 0.00624, rise_time_s: 0.016, hold_s: 0.02408}
