name: asr_vs_eve_radius
title: Worst-case ASR versus Eve's uncertainty radius r, case 1 (beyond the paper)
paper: beyond the paper (issue "Beyond the paper's channel")
kind: sweep
base: ../case1.yaml
x:
  key: ground.eve_uncertainty_m
  label: radius r of Eve's uncertainty disk [m] (Bob is 20 m from Eve)
  values: [0, 2.5, 5, 7.5, 10, 12.5, 15, 17.5, 20, 25, 30]
series:
  - {label: "robust (planned for the disk)", design: robust}
  - {label: "nominal (planned for the point)", design: nominal}
metric: worst_case_asr
schemes: [proposed, fast, fhf_bf, fhf, single_uav]
quick:
  values: [0, 10]
  overrides: {timing.t_s: 8}
