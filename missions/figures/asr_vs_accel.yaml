name: asr_vs_accel
title: What flyability costs - ASR versus the acceleration limit a_max, case 1 (j_max 10 m/s^3)
paper: beyond the paper (the paper's kinematics have no acceleration limit)
kind: sweep
base: ../case1-flyable.yaml
x:
  key: uav.a_max_mps2
  label: horizontal acceleration limit a_max [m/s^2]
  values: [1, 2, 3, 4.5, 5, 8, 12]
series:
  - {label: "T = 10 s, j_max = 10 m/s^3", overrides: {}}
  # the paper's ideal kinematics (no acceleration or jerk limit): a flat reference line
  - {label: "ideal kinematics", overrides: {uav.a_max_mps2: null, uav.j_max_mps3: null}}
metric: asr
schemes: [proposed, fast, fhf_bf, fhf, single_uav]
quick:
  values: [3, 5, 12]
  overrides: {timing.t_s: 8}
