name: asr_vs_sensing_slots
title: ASR versus the number of sensing slots N_s, case 2, T = 20 s
paper: Fig. 7 (fig:target_sensing_slot)
kind: sweep
base: ../case2.yaml
overrides: {timing.t_s: 20}
x:
  key: sensing.delta_ns          # N_s = K * delta_ns with K = 6
  label: sensing slots per target delta_ns (N_s = 6 delta_ns)
  values: [0, 1, 2, 3, 4, 5, 6]
series:
  - {label: "", overrides: {}}
metric: asr
schemes: [proposed, fast, fhf_bf, fhf, single_uav]
quick:
  values: [1, 2]
  overrides: {timing.t_s: 10}
