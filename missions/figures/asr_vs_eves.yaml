name: asr_vs_eves
title: Worst-case ASR versus the number of eavesdroppers, case 1, r = 5 m (beyond the paper)
paper: beyond the paper (issue "Beyond the paper's channel")
kind: sweep
base: ../case1.yaml
overrides:
  ground.eve_uncertainty_m: 5
  ground.eves_m: [[85, 15], [5, 70], [95, 65]]
x:
  key: ground.n_eves
  label: number of eavesdroppers (ground.eve_m, then ground.eves_m)
  values: [1, 2, 3, 4]
series:
  - {label: "robust (planned for every Eve)", design: robust}
  - {label: "nominal (planned for Eve 1 at a point)", design: nominal}
metric: worst_case_asr
schemes: [proposed, fast, fhf_bf, fhf, single_uav]
quick:
  values: [1, 3]
  overrides: {timing.t_s: 8}
