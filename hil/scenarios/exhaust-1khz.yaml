# One exhaust valve at a 1 kHz control loop: the real-time case across processes (issue
# benchmark: one valve at 1 kHz on udp_multicast) and the python-can replay tests.
name: exhaust-1khz
description: The exhaust valve of the LEG at 10 Hz, controlled at 1 kHz over the bus.
sources:
  paper: as leg-10hz
duration_s: 0.3
valves:
  - name: exhaust
    node: 2
    plant: exhaust
    gains: exhaust-1khz
    gas:
      profile: decay_with_lift
      pressure_difference_Pa: 29000.0
      decay_lift_m: {value: 0.0002, source: "as leg-10hz"}
sequence:
  period_s: 0.1
  cycles: 3
  events:
    - {time_s: 0.010, valve: exhaust, action: open, lift_m: 0.00624, rise_time_s: 0.016, hold_s: 0.02408}
