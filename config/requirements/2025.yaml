# Nordic TSOs, "Technical Requirements for Frequency Containment Reserve Provision in the
# Nordic Synchronous Area", version 1.1, 28 March 2025 (restated in docs/requirements.md).
# Test sequences and requirement limits as data; kaplan_fcr_ros reads nothing of this from code.
edition: '2025'
title: Technical Requirements for FCR Provision in the Nordic Synchronous Area, v1.1 (2025-03-28)

sequences:
  fcr_n_step:
    # Holds in order; endurance_s replaces duration_s in the endurance variant.
    holds:
      - {label: start, f_hz: 50.0, duration_s: 30}
      - {label: pre_step, f_hz: 49.95, duration_s: 30}
      - {label: P_ss0, f_hz: 50.0, duration_s: 300}
      - {label: P_ss1, f_hz: 49.9, duration_s: 300, endurance_s: 900}
      - {label: P_ss2, f_hz: 50.1, duration_s: 300, endurance_s: 900}
      - {label: P_ss3, f_hz: 50.0, duration_s: 300}
  fcr_d_ramp:
    # Frequencies given for the up direction; down mirrors them about 50 Hz.
    start_hz: 49.9
    # Each ramp starts at start_s (standard timing), runs at rate_hz_s to target_hz, and holds.
    # hold_extra_endurance_s stretches the hold after that ramp in the endurance variant
    # (all later times shift). The ramp end follows from the rate (the published end times of
    # ramps 7 and 8 do not match 0.24 Hz/s).
    ramps:
      - {ramp: 1, start_s: 30.0, rate_hz_s: 0.14, target_hz: 49.45}
      - {ramp: 2, start_s: 34.9, rate_hz_s: 0.09, target_hz: 49.9}
      - {ramp: 3, start_s: 90.0, rate_hz_s: 0.24, target_hz: 49.5, hold_extra_endurance_s: 600}
      - {ramp: 4, start_s: 390.0, rate_hz_s: 0.24, target_hz: 49.9}
      - {ramp: 5, start_s: 690.0, rate_hz_s: 0.24, target_hz: 49.0}
      - {ramp: 6, start_s: 750.0, rate_hz_s: 0.24, target_hz: 50.0}
      - {ramp: 7, start_s: 1050.0, rate_hz_s: 0.24, target_hz: 49.7, combination: true}
      - {ramp: 8, start_s: 1350.0, rate_hz_s: 0.24, target_hz: 49.89, combination: true}
    end_s: 1650.0
    end_without_combination_s: 1050.0
  sine:
    amplitude_hz: 0.1
    centre_hz: {fcr-n: 50.0, fcr-d-up: 49.7, fcr-d-down: 50.3}
    # stationary: periods to evaluate; total: recommended periods to run.
    periods:
      - {period_s: 10, stationary: 5, total: 20}
      - {period_s: 15, stationary: 5, total: 15}
      - {period_s: 25, stationary: 5, total: 10}
      - {period_s: 40, stationary: 5, total: 7}
      - {period_s: 50, stationary: 5, total: 7}
      - {period_s: 60, stationary: 5, total: 7}
      - {period_s: 70, stationary: 5, total: 7}
      - {period_s: 90, stationary: 5, total: 7}
      - {period_s: 150, stationary: 3, total: 4}
      - {period_s: 300, stationary: 2, total: 3}
    # FCR-D needs these periods only with mode shifting.
    fcr_d_mode_shift_only_s: [90, 150, 300]


# What a complete prequalification needs, per product (docs/requirements.md, "The required
# test set"). Tests scored one by one (`kind`) at `droops` droops (the lowest and the highest
# of the unit's setting range) and at each of them `loads_per_droop` loads (a low and a high
# initial guide-vane opening); `endurance` of them with the endurance hold; with
# `combination`, the tests at the highest droop run with FCR-N active beside the tested
# product when FCR-N is tested too (ramps 7 and 8). A sine set with every period of the
# sine table (FCR-D: the periods of fcr_d_mode_shift_only_s only for a unit with mode
# shifting). `sine_shared_with`: the product whose sine set may stand in for this one's when
# up and down share their parameters (its rows are then marked as borrowed); `none`: no such.
required:
  fcr-n: {kind: step, droops: 2, loads_per_droop: 2, endurance: 1, combination: false,
          sine_shared_with: none}
  fcr-d-up: {kind: ramp, droops: 2, loads_per_droop: 2, endurance: 1, combination: true,
             sine_shared_with: fcr-d-down}
  fcr-d-down: {kind: ramp, droops: 2, loads_per_droop: 2, endurance: 1, combination: true,
               sine_shared_with: fcr-d-up}

# Linear band of each product as deviations |f - 50 Hz|: activation starts at from_hz and is
# full at to_hz (FCR-N 49.9-50.1 Hz, FCR-D up 49.9-49.5 Hz, FCR-D down 50.1-50.5 Hz).
bands:
  fcr-n: {from_hz: 0.0, to_hz: 0.1}
  fcr-d-up: {from_hz: 0.1, to_hz: 0.5}
  fcr-d-down: {from_hz: 0.1, to_hz: 0.5}

limits:
  fcr_n_step:
    up: [-0.05, 0.20]      # (dP_ss,1 - |dP_theo|)/|dP_theo|
    down: [-0.20, 0.05]    # (dP_ss,2 + |dP_theo|)/|dP_theo|
  fcr_d_steady_state:
    up: [-0.05, 0.20]
    down: [-0.20, 0.05]
  fcr_d_combination:
    ramps: [7, 8]
    up: [-0.05, 0.20]
    down: [-0.20, 0.05]
  fcr_d_activation:
    at_s: 7.5              # after the start of ramp 5
    power_fraction: 0.86   # dP_7.5s >= 0.86 dP_theo
    energy_s: 3.2          # E_7.5s >= 3.2 s * dP_theo
  fcr_d_deactivation:
    nadir_after_s: 4.4     # after the start of ramp 1
    window_s: 40.0
    nadir_cap_fraction: 0.5
    energy_s: 2.5          # E_overshoot <= C |dP_theo|, C = 2.5 s in 2025
  mode_shift:
    threshold_hz: 0.2
    max_on_s: 10.0
    block_min_s: 300.0
    block_max_s: 900.0
  stability:
    margin: 0.43
    margin_reduced: 0.4085     # 0.43 * 0.95
    fcr_n_granted_fraction: 0.75
  performance:
    disturbance_time_constant_s: 70.0   # D(s) = 1/(70 s + 1)
    factor: 0.95
  linearity:
    max_ratio: 1.0
  reduction:
    fcr-n: {min: 0.9, max: 1.0}
    fcr-d: {min: 0.75, max: 1.0}

power_system:
  f0_hz: 50.0
  k_f_pu_hz: 0.01
  cases:
    fcr-n:
      stability: {dP_mw: 600, df_hz: 0.1, S_n_mw: 23000, H_s: 5.2174}
      performance: {dP_mw: 600, df_hz: 0.1, S_n_mw: 42000, H_s: 4.5238}
    fcr-d:
      stability: {dP_mw: 1450, df_hz: 0.4, S_n_mw: 23000, H_s: 5.2174}
      performance: {dP_mw: 1450, df_hz: 0.4, S_n_mw: 42000, H_s: 4.5238}
