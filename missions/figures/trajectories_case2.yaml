name: trajectories_case2
title: UAV trajectories of the schemes, case 2
paper: Fig. 3 (fig:trajectory_case2)
kind: trajectories
base: ../case2.yaml
schemes: [proposed, fast, fhf_bf, fhf, single_uav]
quick:
  overrides: {timing.t_s: 8}
