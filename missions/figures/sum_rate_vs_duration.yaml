name: sum_rate_vs_duration
title: Sum secrecy rate versus the mission duration T, case 1
paper: Fig. 8 (fig:T)
kind: sweep
base: ../case1.yaml
x:
  key: timing.t_s
  label: mission duration T [s]
  values: [8, 10, 12, 14, 16, 18, 20]   # T >= 7.9 s lets FHF reach Bob and leave again
series:
  - {label: "", overrides: {}}
metric: sum_rate
schemes: [proposed, fast, fhf_bf, fhf, single_uav]
quick:
  values: [6, 8]
