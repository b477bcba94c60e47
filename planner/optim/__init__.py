"""The paper's optimiser (Sections III-IV): SDR/SCA beamforming (P6, P13), trust-region
trajectories (P8, P10), BCD (Algorithm 1) and the SCS phase (Algorithm 2 + P13)."""
