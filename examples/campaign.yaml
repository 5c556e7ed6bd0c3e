# A field campaign for `kaplan-fcr score --manifest` (docs/field_data.md, "A field campaign").
# Scored against the command's --edition and --t-fme (default: edition 2025, T_FME 1 s).
# One entry per logged test; `file` is relative to this manifest's folder. Without `capacity`
# the test's dP_theo is computed from `--unit` at the operating point (initial_gv, or read
# from the log's GuideVane / ContSetP before the test starts) and the droop given here.
# The files are those `kaplan-fcr export-csv` writes for the example runs of the README and
# docs/field_data.md (named by test and operating point).
name: G1 example campaign
tests:
  - file: ../field/studyunit_Fcrn_Step_SE3_UTC_000000-002059_100Hz_20260101_Y0.6_Ep0.0133.csv
    droop: 0.0133
  - file: ../field/studyunit_FcrdUp_Ramp_SE3_UTC_000000-001729_100Hz_20260101_Y0.45_Ep0.04.csv
    test: fcr-d-up-ramp
    droop: 0.04
  - file: ../field/studyunit_Fcrn_Sine25_SE3_UTC_000000-000409_100Hz_20260101_Y0.75_Ep0.04.csv
    initial_gv: 0.75
    droop: 0.04
    note: one sine period only (a full set gives Requirements 8 and 9)
