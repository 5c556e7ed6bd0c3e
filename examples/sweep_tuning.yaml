# The study's controller tuning grid (docs/model.md, "Tuning cases from the study"): the
# stability-mode gain K from 0.1 to 1.0 and T_feedback from 2 to 50 s, 19 points each (361
# sets), on the programme's FCR-N and FCR-D sine sets, scored as the study did (2023
# edition, T_FME 0, below; docs/studies.md describes specs and tables). The study unit's FCR-N controller uses the stability-mode settings too.
#   kaplan-fcr sweep examples/sweep_tuning.yaml            # writes sweeps/tuning/table.csv
name: tuning
edition: 2023
t_fme: 0
tests:
  - {test: fcr-n-sine, initial_gv: 0.75, droop: 0.04,
     periods: [10, 15, 25, 40, 50, 60, 70, 90, 150, 300]}
  - {test: fcr-d-down-sine, initial_gv: 0.65, droop: 0.04,
     periods: [10, 15, 25, 40, 50, 60, 70, 90, 150, 300]}
grid:
  governor.stability.gain: {from: 0.1, to: 1.0, points: 19}
  governor.stability.feedback_time_s: {from: 2, to: 50, points: 19}
