name: asr_vs_antennas
title: ASR versus the number of antennas M, case 1
paper: Fig. 13 (fig:antenna)
kind: sweep
base: ../case1.yaml
x:
  key: radio.antennas
  label: antennas per UAV M
  values: [2, 3, 4, 5, 6, 7, 8]
series:
  - {label: "P_a = 20 dBm", overrides: {radio.p_a_max_dbm: 20}}
  - {label: "P_a = 30 dBm", overrides: {radio.p_a_max_dbm: 30}}
metric: asr
schemes: [proposed, fast, fhf_bf, fhf, single_uav]
quick:
  values: [2, 4]
  overrides: {timing.t_s: 8}
