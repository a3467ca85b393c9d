# SAC hyperparameters keyed by env id (rl-baselines3-zoo style). The residual's scale and the
# training env's domain randomisation are part of the config.
ZoeRough-v0:
  n_timesteps: 60000
  n_envs: 2
  residual_scale: 0.1
  policy: MlpPolicy
  learning_rate: 0.0003
  buffer_size: 100000
  learning_starts: 2000
  batch_size: 256
  tau: 0.01
  gamma: 0.98
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: {net_arch: [128, 128]}
  env_kwargs:
    sensor_noise: 1.0
    latency_steps: 1
    friction_range: [0.7, 1.3]
    mass_range: [0.9, 1.1]
    dh_robot_source: roll
