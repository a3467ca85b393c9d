algo: sac
correction_cost: 1.0
correction_rate_cost: 0.5
env_id: ZoeRough-v0
env_kwargs:
  dh_robot_source: roll
  friction_range:
  - 0.7
  - 1.3
  latency_steps: 1
  mass_range:
  - 0.9
  - 1.1
  reward_weights:
    action_rate: 0.0
    cross_track: 0.0
    heading: 20.0
    progress: 0.0
  sensor_noise: 1.0
  speed_range:
  - 0.4
  - 1.0
env_variants:
- {}
- curvature_range:
  - -0.1
  - 0.1
  episode_length: 15.0
  terrain: rough_arc
- dh_robot_source: truth
  latency_steps: 0
  sensor_noise: 0.0
- curvature_range:
  - -0.1
  - 0.1
  dh_robot_source: truth
  episode_length: 15.0
  latency_steps: 0
  sensor_noise: 0.0
  terrain: rough_arc
heading_reference: body
hyperparams:
  batch_size: 256
  buffer_size: 150000
  gamma: 0.98
  gradient_steps: 3
  learning_rate: 0.0003
  learning_starts: 4000
  policy: MlpPolicy
  policy_kwargs:
    log_std_init: -3
    net_arch:
    - 128
    - 128
  sde_sample_freq: 10
  tau: 0.01
  train_freq: 1
  use_sde: true
n_envs: 6
normalize_obs: true
residual_deadband: 0.0
residual_gate: 0.07
residual_gate_release: 0.035
residual_mode: turn
residual_scale: 0.25
seed: 1
timesteps: 100000
