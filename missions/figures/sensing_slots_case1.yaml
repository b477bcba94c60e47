name: sensing_slots_case1
title: Slots Algorithm 2 selects for each target, case 1
paper: Fig. 4 (fig:target_slot)
kind: sensing_slots
base: ../case1.yaml
schemes: [proposed, fast, fhf_bf, fhf, single_uav]
quick:
  overrides: {timing.t_s: 8}
