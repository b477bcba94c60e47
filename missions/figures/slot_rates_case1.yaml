name: slot_rates_case1
title: Secrecy rate in each slot, case 1
paper: Fig. 5 (fig:time_rate)
kind: slot_rates
base: ../case1.yaml
schemes: [proposed, fast, fhf_bf, fhf, single_uav]
quick:
  overrides: {timing.t_s: 8}
