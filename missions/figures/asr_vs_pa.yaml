name: asr_vs_pa
title: ASR versus Alice's power budget P_a, case 1
paper: Fig. 11 (fig:pa)
kind: sweep
base: ../case1.yaml
x:
  key: radio.p_a_max_dbm
  label: Alice's power budget P_a^max [dBm]
  values: [10, 15, 20, 25, 30, 35, 40]
series:
  - {label: "M = 2", overrides: {radio.antennas: 2}}
  - {label: "M = 4", overrides: {radio.antennas: 4}}
metric: asr
schemes: [proposed, fast, fhf_bf, fhf, single_uav]
quick:
  values: [20, 30]
  overrides: {timing.t_s: 8}
