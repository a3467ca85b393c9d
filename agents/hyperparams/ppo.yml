ZoeRough-v0:
  n_timesteps: 100000
  n_envs: 2
  residual_scale: 0.1
  policy: MlpPolicy
  n_steps: 1024
  batch_size: 128
  learning_rate: 0.0003
  gamma: 0.98
  policy_kwargs: {net_arch: [128, 128]}
  env_kwargs:
    sensor_noise: 1.0
    latency_steps: 1
    friction_range: [0.7, 1.3]
    mass_range: [0.9, 1.1]
    dh_robot_source: roll
