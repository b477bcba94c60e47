name: trajectories_case1_ula3d
title: UAV trajectories of the schemes, case 1, horizontal arrays (Alice's axis east, Jack's north; beyond the paper)
paper: beyond the paper (the paper's steering (9) is that of a vertical array)
kind: trajectories
base: ../case1.yaml
overrides: {radio.array_model: ula3d, radio.alice_array_axis_deg: 90, radio.jack_array_axis_deg: 0}
schemes: [proposed, fast, fhf_bf, fhf, single_uav]
quick:
  overrides: {timing.t_s: 8}
