# The feedforward residual with an asymmetric actor-critic: `sac.yml` with the critic given the
# simulator's truth (zoe_env.residual.TRUTH_FIELDS: the heading's deviation from the reference
# run, the path left, the sensing's errors) and the actor the rover's observation, its base's
# action and their last 2 s. `zoe train --conf sac_asymmetric` only: rl-baselines3-zoo resolves
# a policy by SB3's alias, not by a dotted class path.
ZoeRough-v1: &asymmetric
  n_timesteps: 60000
  n_envs: 2
  # every key of the Dict observation normalised (SB3's VecNormalize), rewards as they are
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  env_kwargs:
    track: feedforward
    # as sac.yml: the ranges of heading-v1's rough strata
    randomisation:
      friction_range: [0.7, 1.3]
      mass_range: [0.9, 1.1]
      latency_steps: [0, 2]
      sensor_noise_scale: [0.5, 2.0]
    command: {speed_range: [0.15, 1.0], curvature_range: [-0.1, 0.1]}
    episode: {length: 12.0, reward: {progress: 0.0, heading: 20.0, cross_track: 0.0, action_rate: 0.0}}
  env_wrapper:
    - zoe_env.residual.ResidualAction:
        base: kinematic_3d
        mode: turn
        scale: 0.25
        reward: score
        correction_cost: 0.1
        # the critic's privileged inputs; the actor's network never reads them
        critic_truth: true
        # the actor sees what it saw 0.25, 0.5, ... 2 s ago (8 frames, 5 control steps apart):
        # the feedforward heading error is an integral of the past, which one frame does not hold
        history_frames: 8
        history_every: 5
  callback:
    - zoe_env.sb3_callbacks.StartAtBase
  # SAC's MultiInputPolicy, its actor reading the "observation" key only
  policy: zoe_env.sb3_policies.AsymmetricSACPolicy
  learning_rate: 0.0003
  buffer_size: 100000
  learning_starts: 2000
  batch_size: 256
  tau: 0.01
  gamma: 0.98
  train_freq: 1
  gradient_steps: 1
  use_sde: true
  use_sde_at_warmup: true
  sde_sample_freq: 10
  policy_kwargs: "dict(net_arch=[128, 128], log_std_init=-3)"
# the same agent trained on the default suite's strata (`zoe train --conf sac_asymmetric --env
# ZoeSuite-v1`): every episode one stratum's case, as the leaderboard runs it, on a training
# seed; the strata set the terrain, command, randomisation and length
ZoeSuite-v1:
  <<: *asymmetric
  env_kwargs:
    track: feedforward
