# rl-baselines3-zoo hyperparameters, keyed by env id: the residual agent of the feedforward track.
# `zoe train --conf sac --seed S --out DIR` and `python -m rl_zoo3.train --algo sac --gym-packages
# zoe_env --env ZoeRough-v1 --conf-file "$(zoe train --print-conf sac)"` read it.
ZoeRough-v1: &feedforward
  n_timesteps: 60000
  n_envs: 2
  # observations span rad, m and rad/s: normalised (SB3's VecNormalize), rewards as they are
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  env_kwargs:
    track: feedforward
    # the ranges of heading-v1's rough strata: randomised physics and sensing, the suite's
    # speeds (0.15 m/s on its ramps to 1 m/s) and arcs of radius 10 m and more, both ways
    randomisation:
      friction_range: [0.7, 1.3]
      mass_range: [0.9, 1.1]
      latency_steps: [0, 2]
      sensor_noise_scale: [0.5, 2.0]
    command: {speed_range: [0.15, 1.0], curvature_range: [-0.1, 0.1]}
    # the env's own reward terms: replaced by the score reward below (kept as info["reward_env"])
    episode: {length: 12.0, reward: {progress: 0.0, heading: 20.0, cross_track: 0.0, action_rate: 0.0}}
  env_wrapper:
    - zoe_env.residual.ResidualAction:
        base: kinematic_3d
        # one value, a pure turn of each wheel's rate by up to +-25 %: its authority follows the
        # base's speed, which ranges 0.15-1 m/s
        mode: turn
        scale: 0.25
        # the leaderboard's score as the reward (zoe_env.residual.ScoreShaping): the return is 100 x
        # (score - 1); the env's own reward ranked tuning episodes against the score (Spearman -0.4
        # to 0.6, agents/reward_vs_score.py)
        reward: score
        # per unit^2 of the scaled correction a step: 0.1 keeps the return ranking episodes as the
        # score does for random corrections too (1.0 took it to 0.5-0.8; agents/README.md)
        correction_cost: 0.1
  # the untrained agent is its base, bit for bit: its actor's output layer starts at zero
  callback:
    - zoe_env.sb3_callbacks.StartAtBase
  policy: MlpPolicy
  learning_rate: 0.0003
  buffer_size: 100000
  learning_starts: 2000
  batch_size: 256
  tau: 0.01
  gamma: 0.98
  train_freq: 1
  gradient_steps: 1
  # state-dependent exploration (gSDE), its noise redrawn every 10 steps (0.5 s): a turn shows
  # in the heading only after a few steps, and white noise at 20 Hz averages out before it does
  use_sde: true
  # the warm-up's actions are the policy's own (a zero correction and its gSDE noise), not
  # uniform random corrections of full authority: the agent starts as its base
  use_sde_at_warmup: true
  sde_sample_freq: 10
  policy_kwargs: "dict(net_arch=[128, 128], log_std_init=-3)"
# the same agent trained on the default suite's strata (`zoe train --env ZoeSuite-v1`): every
# episode one stratum's case, as the leaderboard runs it, on a training seed; the strata set the
# terrain, command, randomisation and length
ZoeSuite-v1:
  <<: *feedforward
  env_kwargs:
    track: feedforward
