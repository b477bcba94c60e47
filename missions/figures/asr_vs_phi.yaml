name: asr_vs_phi
title: ASR versus the residual interference level phi = phi_rb = phi_jb, case 1, T = 12 s
paper: Fig. 9 (fig:cancellion factor)
kind: sweep
base: ../case1.yaml
overrides: {timing.t_s: 12}
x:
  key: [radio.phi_rb_db, radio.phi_jb_db]
  label: residual interference phi [dB]
  values: [-40, -30, -20, -10, -5, 0]
series:
  - {label: "P_a = 30 dBm", overrides: {radio.p_a_max_dbm: 30}}
  - {label: "P_a = 20 dBm", overrides: {radio.p_a_max_dbm: 20}}
metric: asr
schemes: [proposed, fast, fhf_bf, fhf, single_uav]
quick:
  values: [-20, 0]
  overrides: {timing.t_s: 8}
