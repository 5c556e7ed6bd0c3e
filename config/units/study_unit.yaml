# The study's 48 MW Swedish Kaplan unit (docs/model.md), with the project's synthetic
# characteristic standing in for the proprietary one (reference/calibration.md).
# Every key is validated on load; `kaplan-fcr unit show` prints the resolved file.
unit:
  name: study_unit
  rated_power_mw: 48.0          # P_nom
  nominal_head_m: 33.0          # h_nom
  head_m: 33.4                  # h_act, the test head
  characteristic: ../characteristics/synthetic_kaplan.npz
waterway:
  water_time_constant_s: 1.2    # T_W (the study's example value)
  compensation_time_constant_s: 0.0   # T_comp; the study's "Sim C" uses 1.2387
guide_vane_servo:
  time_constant_s: 0.8
  delay_s: 0.2
  backlash_pu: 0.0035
  dead_band_pu: 0.0035
  rate_open_pu_s: 0.05
  rate_close_pu_s: 0.05
runner_servo:
  time_constant_s: 0.8
  delay_s: 1.0
  backlash_pu: 0.0035
  dead_band_pu: 0.0065
  rate_open_pu_s: 0.03
  rate_close_pu_s: 0.03
governor:
  feedback: guide_vane          # guide_vane | active_power | tabulated_guide_vane
  power_feedback_time_s: 30.0   # T_P of the active-power loop
  stability:
    gain: 0.25                  # K
    feedback_time_s: 31.0       # T_feedback
  performance:
    gain: 0.25
    feedback_time_s: 1.9
  mode_shift:
    enabled: true
    threshold_hz: 0.2
    max_on_s: 10.0
    block_s: 300.0
  lfsm_droop: 0.0               # 0 = take the FCR-D droop
capacity:
  fcr_n_method: mean            # FCR-N dP_theo: mean | min of the up and down responses
