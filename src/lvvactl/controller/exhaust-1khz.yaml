# Controller settings for the exhaust valve at a 1 kHz loop: what one CAN exchange per period
# allows comfortably across processes (real-time runs); the loops are slower to match.
# Gains: velocity loop ~150 Hz, PI zero at a quarter of it, position loop at ~1/5 of it, for the
# exhaust valve's 0.224 kg and 26.6 N/A.
name: exhaust-1khz
sources:
  paper: M. Li, U. Ngwaka, D. Wu et al. (holding current, position error)
  design: lvvactl tune, loop shaping from plant/exhaust.yaml
control_rate_hz:
  value: 1000.0
  source: chosen for real-time runs across processes on udp_multicast (hil benchmark)
pos_gain_1_per_s: {value: 104.7, source: "1/6 of the 100 Hz velocity loop (grid in hil benchmark notes)"}
vel_gain_A_s_per_m: {value: 5.29, source: "100 Hz velocity loop: w*m/kf"}
vel_integrator_gain_A_per_m: {value: 831.0, source: "PI zero at w/4"}
vel_ff: {value: 1.0, source: "full velocity feed-forward"}
acc_ff_A_s2_per_m: {value: 0.00842, source: "m/kf = 0.224 kg / 26.6 N/A"}
vel_filter_hz: {value: 450.0, assumed: "velocity estimate filter, just below the 500 Hz Nyquist rate"}
current_limit_A: 15.0
continuous_current_A:
  value: 6.0
  assumed: ACJ-055-18 datasheet continuous rating (6 A), not in the paper
peak_current_time_s: {value: 1.0, assumed: "I2t time at peak, a typical drive setting"}
following_error_limit_m: {value: 0.002, assumed: "2 mm: at 1 kHz the valve moves 0.8 mm a period at full speed"}
position_limit_m: {value: 0.0092, assumed: "just below the assumed open stop at 9.5 mm"}
holding_current_A: 0.04
seat_band_m: 2.0e-5           # the paper's position error, 0.02 mm
landing_depth_m: {value: 2.0e-5, assumed: "close target 0.02 mm below the seat so it lands"}
feedback_timeout_s: {value: 0.01, assumed: "ten control periods, as a heartbeat-consumer timeout"}
cruise_fraction:
  value: 0.0
  source: chosen so the emulated lift time, peak velocity and peak current land nearest the paper's
jerk_fraction:
  value: 0.3
  source: as cruise_fraction (hil/bench.py; the grid is in the README)
fault_close_time_s: {value: 0.05, assumed: "slow close after a fault"}
