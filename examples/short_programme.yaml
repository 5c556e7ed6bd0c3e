# A short prequalification programme to start your own from (docs/programme.md): one FCR-N
# step and an FCR-N sine set at the study unit's test points, so that it runs in well under a
# minute. It is not a complete test set, so prequal reports FCR-N as incomplete, by design.
# A programme carries no edition: prequal, compare and tune score it against --edition and
# --t-fme (default: edition 2025, T_FME 1 s; the study's own: --edition 2023 --t-fme 0). The full programme is config/programmes/study.yaml; the keys
# are the same (initial_gv in pu of GV opening, droops in pu: 0.04 = 4 %).
name: short
description: FCR-N step at Y0 = 0.6 and 1.33 % droop, FCR-N sines at Y0 = 0.75 and 4 % droop
tests:
  - {id: 1, test: fcr-n-step, initial_gv: 0.60, droop: 0.0133}
  - {id: 2-4, test: fcr-n-sine, initial_gv: 0.75, droop: 0.04, periods: [25, 40, 60]}
