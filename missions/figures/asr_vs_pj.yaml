name: asr_vs_pj
title: ASR versus Jack's power budget P_j, case 1
paper: Fig. 12 (fig:pj)
kind: sweep
base: ../case1.yaml
x:
  key: radio.p_j_max_dbm
  label: Jack's power budget P_j^max [dBm]
  values: [5, 10, 15, 20, 25, 30, 35]
series:
  - {label: "M = 2", overrides: {radio.antennas: 2}}
  - {label: "M = 4", overrides: {radio.antennas: 4}}
metric: asr
schemes: [proposed, fast, fhf_bf, fhf, single_uav]
quick:
  values: [15, 25]
  overrides: {timing.t_s: 8}
