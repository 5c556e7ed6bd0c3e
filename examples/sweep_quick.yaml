# A small tuning grid to start a study from (docs/studies.md): 2 x 2 settings of the FCR-D
# stability-mode PI (the study unit uses them for FCR-N too) on a short FCR-N sine set.
# Scored against edition 2025 with T_FME 1 s (the defaults, stated below). The study's own
# tuning grid, scored as the study did (edition 2023, T_FME 0), is examples/sweep_tuning.yaml.
name: quick
edition: 2025
t_fme: 1
tests:
  - {test: fcr-n-sine, initial_gv: 0.75, droop: 0.04, periods: [10, 40]}
grid:
  governor.stability.gain: [0.25, 0.5]
  governor.stability.feedback_time_s: {from: 10, to: 31, points: 2}
