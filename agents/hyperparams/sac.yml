# SAC hyperparameters keyed by env id (rl-baselines3-zoo style). The residual's scale, the
# observation normalisation and the training envs' randomisation are part of the config.
ZoeRough-v0:
  n_timesteps: 100000
  n_envs: 6
  # each wheel's rate x (1 + 0.25 x agent): the residual's authority follows the speed (an
  # additive 0.1 is as large as the whole command at the ramp's 0.15 m/s; it cost 5 deg there)
  residual_mode: mul
  residual_scale: 0.25
  # a price on departing from the base, per unit² of (scale x agent action), per step
  correction_cost: 5.0
  # observations span rad, m and rad/s (a 0.03 rad heading error beside 5 rad/s wheel rates)
  normalize_obs: true
  policy: MlpPolicy
  learning_rate: 0.0003
  buffer_size: 150000
  learning_starts: 4000
  batch_size: 256
  tau: 0.01
  gamma: 0.98
  train_freq: 1
  gradient_steps: 3  # per step of the 6 envs: one update per two transitions
  policy_kwargs: {net_arch: [128, 128]}
  env_kwargs:
    sensor_noise: 1.0
    latency_steps: 1
    friction_range: [0.7, 1.3]
    mass_range: [0.9, 1.1]
    dh_robot_source: roll
    # the leaderboard scores the final heading alone: weigh heading next to progress
    # (0.03 rad x 20 ~ 0.025 m/step x 10 x 2) and drop cross-track, which a residual would
    # otherwise buy back by heading toward the path to the very end
    reward_weights: {heading: 20.0, cross_track: 0.0}
    # every speed of the suite (0.15 ramp, 0.3 step, 0.5 rough, 1.0 fast): a command that never
    # varies in training would normalise to +-10 at evaluation
    speed_range: [0.15, 1.0]
  env_variants:  # env i of n_envs: env_kwargs updated by variant i
    - {}  # the paper's rough terrain, straight paths, randomised
    - {terrain: rough_arc, curvature_range: [-0.1, 0.1], episode_length: 15.0}  # arcs, R >= 10 m
    # the same without noise, latency or the roll-inferred height: the paper's nominal conditions
    - {sensor_noise: 0.0, latency_steps: 0, dh_robot_source: truth}
    - {terrain: rough_arc, curvature_range: [-0.1, 0.1], episode_length: 15.0, sensor_noise: 0.0,
       latency_steps: 0, dh_robot_source: truth}
    # discrete obstacles unlike the suite's (its step is 0.15 m, its side slope 10 deg)
    - {terrain: step_high, episode_length: 9.0, sensor_noise: 0.0, latency_steps: 0, dh_robot_source: truth}
    - {terrain: cross_slope_steep, episode_length: 14.0}
