# The Kaplan study's prequalification programme (docs/requirements.md, "Test programme of the
# Kaplan study"), all at the unit's test head (33.4 m). Droops in pu (0.04 = 4 %).
# Test 4's droop is 4 % (its capacity, 3.343 MW, fits 4 %, not the 1.33 % the study's table
# lists). Sine tests list their periods; each period is one run. FCR-D up has no sine set of its
# own: it takes the FCR-D down set, whose rows it shows as borrowed (docs/programme.md).
# A programme carries no edition: prequal scores it against --edition and --t-fme (default:
# edition 2025, T_FME 1 s); the study evaluated it with --edition 2023 --t-fme 0.
name: study
description: The 32 tests of the Kaplan FCR study (FCR-N steps and sines, FCR-D sines and ramps)
tests:
  - {id: 1, test: fcr-n-step, load: low, droop_level: low, initial_gv: 0.60, droop: 0.0133}
  - {id: 2, test: fcr-n-step, load: low, droop_level: high, initial_gv: 0.50, droop: 0.04}
  - {id: 3, test: fcr-n-step, load: high, droop_level: low, initial_gv: 0.70, droop: 0.0133, endurance: true}
  - {id: 4, test: fcr-n-step, load: high, droop_level: high, initial_gv: 0.65, droop: 0.04}
  - {id: 5-14, test: fcr-n-sine, load: hardest, droop_level: high, initial_gv: 0.75, droop: 0.04,
     periods: [10, 15, 25, 40, 50, 60, 70, 90, 150, 300]}
  - {id: 15-24, test: fcr-d-down-sine, load: hardest, droop_level: low, initial_gv: 0.65, droop: 0.04,
     periods: [10, 15, 25, 40, 50, 60, 70, 90, 150, 300]}
  - {id: 25, test: fcr-d-down-ramp, load: low, droop_level: low, initial_gv: 0.65, droop: 0.04}
  - {id: 26, test: fcr-d-down-ramp, load: low, droop_level: high, initial_gv: 0.60, droop: 0.08, fcr_n_droop: 0.04}
  - {id: 27, test: fcr-d-down-ramp, load: high, droop_level: low, initial_gv: 0.75, droop: 0.04, endurance: true}
  - {id: 28, test: fcr-d-down-ramp, load: high, droop_level: high, initial_gv: 0.75, droop: 0.08, fcr_n_droop: 0.04}
  - {id: 29, test: fcr-d-up-ramp, load: low, droop_level: low, initial_gv: 0.45, droop: 0.04}
  - {id: 30, test: fcr-d-up-ramp, load: low, droop_level: high, initial_gv: 0.45, droop: 0.08, fcr_n_droop: 0.04}
  - {id: 31, test: fcr-d-up-ramp, load: high, droop_level: low, initial_gv: 0.62, droop: 0.04, endurance: true}
  - {id: 32, test: fcr-d-up-ramp, load: high, droop_level: high, initial_gv: 0.70, droop: 0.08, fcr_n_droop: 0.04}
