# Tuning case T2 of the study (docs/model.md, "Tuning cases from the study"):
# T2: the Base governor with servos four times faster.
# Only the keys of the case are given; every other key is the study unit's
# (the schema defaults of kaplan_fcr_ros/unit_config.py, as in study_unit.yaml).
# `kaplan-fcr compare base t1 t2 t3` runs the four side by side.
unit:
  name: study_unit_t2
governor:
  stability:
    gain: 0.25                  # K
    feedback_time_s: 31         # T_feedback, stability mode
  performance:
    gain: 0.25                  # K (both modes)
    feedback_time_s: 1.9        # T_feedback, performance mode
guide_vane_servo:
  time_constant_s: 0.2          # T_s
runner_servo:
  time_constant_s: 0.2          # T_s (both servos)
