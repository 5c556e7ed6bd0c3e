# The study's sensitivity analysis (docs/model.md, "Parameter domains"): 500 sets drawn
# uniformly over the servo and waterway domains, each run through the programme's FCR-D ramp
# tests and its FCR-N and FCR-D sine sets (config/programmes/study.yaml, tests 5-32), scored as
# the study did: edition 2023, T_FME 0 (below). docs/studies.md describes specs and tables.
#   kaplan-fcr sweep examples/sweep_sensitivity.yaml       # writes sweeps/sensitivity/
name: sensitivity
edition: 2023
t_fme: 0
tests:
  - {id: 5-14, test: fcr-n-sine, initial_gv: 0.75, droop: 0.04,
     periods: [10, 15, 25, 40, 50, 60, 70, 90, 150, 300]}
  - {id: 15-24, test: fcr-d-down-sine, initial_gv: 0.65, droop: 0.04,
     periods: [10, 15, 25, 40, 50, 60, 70, 90, 150, 300]}
  - {id: 25, test: fcr-d-down-ramp, initial_gv: 0.65, droop: 0.04}
  - {id: 26, test: fcr-d-down-ramp, initial_gv: 0.60, droop: 0.08, fcr_n_droop: 0.04}
  - {id: 27, test: fcr-d-down-ramp, initial_gv: 0.75, droop: 0.04, endurance: true}
  - {id: 28, test: fcr-d-down-ramp, initial_gv: 0.75, droop: 0.08, fcr_n_droop: 0.04}
  - {id: 29, test: fcr-d-up-ramp, initial_gv: 0.45, droop: 0.04}
  - {id: 30, test: fcr-d-up-ramp, initial_gv: 0.45, droop: 0.08, fcr_n_droop: 0.04}
  - {id: 31, test: fcr-d-up-ramp, initial_gv: 0.62, droop: 0.04, endurance: true}
  - {id: 32, test: fcr-d-up-ramp, initial_gv: 0.70, droop: 0.08, fcr_n_droop: 0.04}
sample:
  n: 500
  seed: 2024
  parameters:
    waterway.water_time_constant_s: {uniform: [0.01, 2.0]}
    guide_vane_servo.time_constant_s: {uniform: [0.1, 1.0]}
    runner_servo.time_constant_s: {uniform: [0.1, 1.0]}
    guide_vane_servo.delay_s: {uniform: [0.0, 1.0]}
    runner_servo.delay_s: {uniform: [0.0, 1.0]}
    guide_vane_servo.backlash_pu: {uniform: [0.0, 0.012]}
    runner_servo.backlash_pu: {uniform: [0.0, 0.012]}
    guide_vane_servo.rate_open_pu_s: {uniform: [0.02, 0.18]}
    guide_vane_servo.rate_close_pu_s: {uniform: [0.02, 0.18]}
    runner_servo.rate_open_pu_s: {uniform: [0.02, 0.18]}
    runner_servo.rate_close_pu_s: {uniform: [0.02, 0.18]}
    guide_vane_servo.dead_band_pu: {uniform: [0.0, 0.012]}
    runner_servo.dead_band_pu: {uniform: [0.0, 0.012]}
