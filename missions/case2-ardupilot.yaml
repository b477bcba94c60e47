# Case 2 of the paper (Table I) within the envelope of ArduPilot SITL's default quad (ArduCopter 4.5.7, --model +). Units are in the key names; see docs/scenario.md.
name: case2-ardupilot
description: >-
  Table I, case 2: Bob at [40, 60] m, Eve at [40, -60] m, K = 6 targets.
uav:
  h_a_m: 120
  h_j_m: 100
  alice_start_m: [0, 0]
  alice_end_m: [100, 0]
  jack_start_m: [0, 0]
  jack_end_m: [100, 0]
  # At 20 m/s that quad's drag takes ~14 of the ~15 m/s^2 its 56-58 degree lean limit gives (ArduCopter keeps
  # 20 % of its thrust for attitude control), so the plans of case2-flyable ask it for more than it has in the
  # fastest slots (docs/ardupilot.md, "The airframe's envelope"). 15 m/s leaves a margin; T = 12 s so that
  # the end points can still be reached.
  v_max_mps: 15
  d_min_m: 20
  # Flyable plans (beyond the paper): a multirotor's limits. a_max = 5 m/s^2 is PX4's MPC_ACC_HOR_MAX
  # default (ArduPilot's WPNAV_ACCEL default is 2.5 m/s^2); j_max = 10 m/s^3 is a tuned airframe,
  # a little above PX4's MPC_JERK_MAX = 8 m/s^3 (PX4's mission-mode MPC_JERK_AUTO is 4). With T = 10 s
  # and 100 m between start and end, 5 m/s^2 still lets the UAVs cross in time (at 2 m/s^2 they could
  # not: the shortest mission would be 15 s). Start and end in hover (the default boundary velocities).
  # `a2g-isac run` flies them on an emulated airframe with twice this acceleration and four times this
  # jerk, the headroom its position controller needs to correct errors (docs/sim.md).
  a_max_mps2: 5
  j_max_mps3: 10
ground:
  bob_m: [40, 60]
  eve_m: [40, -60]
  # K = 6 targets drawn uniformly in x in [0, 100] m, y in [-50, 50] m:
  #   numpy.random.default_rng(2).uniform([0, -50], [100, 50], size=(6, 2)), rounded to 1 cm
  targets_m:
    - [26.16, -20.15]
    - [81.42, -40.81]
    - [60.01, 22.86]
    - [18.79, -44.49]
    - [27.5, 15.74]
    - [56.23, -34.99]
  target_seed: 2
timing:
  t_s: 12
  dt_s: 0.5
radio:
  antennas: 4
  spacing_wavelengths: 0.5
  p_a_max_dbm: 30
  p_j_max_dbm: 25
  noise_bob_dbm: -80
  noise_eve_dbm: -80
  beta_db: -30          # a ratio in dB (DESIGN reading 2)
  phi_jb_db: -20
  phi_rb_db: -20
  phi_je_db: 0
  phi_re_db: 0
sensing:
  gamma_dbm: -20
  delta_ns: 2           # N_s = K * delta_ns = 12
  tau: 0.5
  constraint: assigned
solver:
  initial_trajectories: [straight, fhf]
origin:                 # ArduPilot SITL's default home (CMAC, Canberra)
  lat_deg: -35.363261
  lon_deg: 149.165230
  alt_m: 584
mavlink:
  alice_sysid: 1
  jack_sysid: 2
  acceptance_radius_m: 0.5
  home_at_seq0: false
