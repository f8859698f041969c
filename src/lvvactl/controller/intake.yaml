# Controller settings for the intake valve set (ACJ-055-18-style cascade).
# Gains: velocity loop ~150 Hz, PI zero at a quarter of it, position loop at ~1/5 of it, for the
# intake's 0.837 kg and 41.2 N/A (two coils in parallel, per ampere of drive current).
name: intake
sources:
  paper: M. Li, U. Ngwaka, D. Wu et al. (holding current, position error)
  design: lvvactl tune, loop shaping from plant/intake.yaml
control_rate_hz:
  value: 3000.0
  assumed: position/velocity loop rate commonly quoted for the Copley family, not confirmed
pos_gain_1_per_s: {value: 200.0, source: "lvvactl tune, ~1/5 of the velocity-loop bandwidth"}
vel_gain_A_s_per_m: {value: 19.1, source: "lvvactl tune, 150 Hz velocity loop: w*m/kf"}
vel_integrator_gain_A_per_m: {value: 4500.0, source: "lvvactl tune, PI zero at w/4"}
vel_ff: {value: 1.0, source: "full velocity feed-forward"}
acc_ff_A_s2_per_m: {value: 0.0203, source: "m/kf = 0.837 kg / 41.2 N/A"}
vel_filter_hz: {value: 1000.0, assumed: "velocity estimate filter; Copley's default is similar"}
current_limit_A: 15.0
continuous_current_A:
  value: 6.0
  assumed: ACJ-055-18 datasheet continuous rating (6 A), not in the paper
peak_current_time_s: {value: 1.0, assumed: "I2t time at peak, a typical drive setting"}
following_error_limit_m: {value: 0.001, assumed: "1 mm, a fifth of the lift"}
position_limit_m: {value: 0.0072, assumed: "just below the assumed open stop at 7.5 mm"}
holding_current_A: 0.1
seat_band_m: 2.0e-5           # the paper's position error, 0.02 mm
landing_depth_m: {value: 2.0e-5, assumed: "close target 0.02 mm below the seat so it lands"}
feedback_timeout_s: {value: 0.002, assumed: "six control periods"}
cruise_fraction:
  value: 0.2
  source: chosen so the emulated lift time, peak velocity and peak current land nearest the paper's
jerk_fraction:
  value: 0.3
  source: as cruise_fraction (hil/bench.py; the grid is in the README)
fault_close_time_s: {value: 0.05, assumed: "slow close after a fault"}
