# SAC hyperparameters keyed by env id (rl-baselines3-zoo style). The residual's scale, the
# observation normalisation and the training envs' randomisation are part of the config.
ZoeRough-v0:
  n_timesteps: 100000
  n_envs: 6
  # one value, a pure turn (zoe_env.wrappers.TURN_PATTERN) of each wheel's rate x (1 +- 0.25 u):
  # the authority follows the speed (an additive 0.1 is as large as the whole command at the
  # ramp's 0.15 m/s; it cost 5 deg there), and a heading correction needs nothing but a turn
  residual_mode: turn
  residual_scale: 0.25
  # zoe_env.wrappers.TerrainGate: the residual acts only while the terrain tilts the rover by
  # more than 0.07 rad/s (5 s average); the paper's ramps peak at 0.052, its rough terrain at
  # 0.5 m/s stays above 0.079 (measured here, tuning seeds)
  residual_gate: 0.07
  # and, once open, shuts only below 0.035: rough ground dips under 0.07 for a few seconds here
  # and there, and a gate shut there hands the last metres back to the base (the hand heading
  # loop at gain 20: 0.142 deg on the nominal rough scenario with no release, 0.087 with it)
  residual_gate_release: 0.035
  # a price on departing from the base, per unit² of (scale x correction) on each wheel, per step
  correction_cost: 1.0
  # and on its change from the last step, per unit² per wheel: a correction flipping between its
  # extremes every step costs 0.5 a step (1 deg of heading error costs 0.35), one following the
  # heading error a few hundredths a step nothing measurable (attempt 9, without it, flipped its
  # turn from step to step; attempt 10, at 2.0, held a biased turn)
  correction_rate_cost: 0.5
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
  # generalised state-dependent exploration (gSDE, SB3's use_sde), its noise redrawn every 10
  # steps (0.5 s): a turn shows in the heading only after a few steps, and white noise at 20 Hz
  # averages out before it does; log_std_init -3 as rl-baselines3-zoo's gSDE configs
  use_sde: true
  sde_sample_freq: 10
  policy_kwargs: {net_arch: [128, 128], log_std_init: -3}
  env_kwargs:
    sensor_noise: 1.0
    latency_steps: 1
    friction_range: [0.7, 1.3]
    mass_range: [0.9, 1.1]
    dh_robot_source: roll
    # the leaderboard scores the final heading alone; cross-track is dropped (a residual would
    # otherwise buy it back by heading toward the path to the very end), and a turn changes
    # neither progress nor the base's own action rate: their terms are only noise in its return
    # (attempts 9-10 kept progress 10 and learned no heading feedback)
    reward_weights: {progress: 0.0, heading: 20.0, cross_track: 0.0, action_rate: 0.0}
    # the suite's rough-terrain speeds (0.5, 1.0; a command that never varies in training would
    # normalise to +-10 at evaluation); below 0.4 m/s the gate is mostly shut
    speed_range: [0.4, 1.0]
  env_variants:  # env i of n_envs: env_kwargs updated by variant i
    - {}  # the paper's rough terrain, straight paths, randomised
    - {terrain: rough_arc, curvature_range: [-0.1, 0.1], episode_length: 15.0}  # arcs, R >= 10 m
    # the same without noise, latency or the roll-inferred height: the paper's nominal conditions
    - {sensor_noise: 0.0, latency_steps: 0, dh_robot_source: truth}
    - {terrain: rough_arc, curvature_range: [-0.1, 0.1], episode_length: 15.0, sensor_noise: 0.0,
       latency_steps: 0, dh_robot_source: truth}
    # (no discrete obstacles: over them the gate is shut, and the env the base action's)
