name: asr_vs_targets
title: ASR versus the number of targets K, case 2, delta_ns = 3
paper: Fig. 6 (fig:target_number)
kind: sweep
base: ../case2.yaml
overrides: {sensing.delta_ns: 3}
x:
  key: ground.n_targets          # the first K targets of the base mission
  label: number of targets K
  values: [1, 2, 3, 4, 5, 6]     # N_s = 3K <= N = 20 allows K <= 6
series:
  - {label: "Gamma = -10 dBm", overrides: {sensing.gamma_dbm: -10}}
  - {label: "Gamma = 0 dBm", overrides: {sensing.gamma_dbm: 0}}   # above the largest gain (18) allows: infeasible
metric: asr
schemes: [proposed, fast, fhf_bf, fhf, single_uav]
quick:
  values: [1, 2]
  overrides: {timing.t_s: 8}
