name: trajectories_case1
title: UAV trajectories of the schemes, case 1
paper: Fig. 2 (fig:trajectory)
kind: trajectories
base: ../case1.yaml
schemes: [proposed, fast, fhf_bf, fhf, single_uav]
quick:
  overrides: {timing.t_s: 8}
