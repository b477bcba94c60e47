name: asr_vs_gamma
title: ASR versus the sensing threshold Gamma, case 1, T = 14 s
paper: Fig. 10 (fig:sensing threshold)
kind: sweep
base: ../case1.yaml
overrides: {timing.t_s: 14}
x:
  key: sensing.gamma_dbm
  label: sensing threshold Gamma [dBm]
  values: [-30, -20, -15, -10, -8, -6, -4, -2, 0]   # the bound (18) allows is -3.93 dBm
series:
  - {label: "phi = -20 dB", overrides: {radio.phi_rb_db: -20, radio.phi_jb_db: -20}}
  - {label: "phi = -10 dB", overrides: {radio.phi_rb_db: -10, radio.phi_jb_db: -10}}
metric: asr
schemes: [proposed, fast, fhf_bf, fhf, single_uav]
quick:
  values: [-20, 0]
  overrides: {timing.t_s: 8}
