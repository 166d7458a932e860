# TD3 hyperparameters, keyed by env id, then action mode (RL-Zoo style); `scenarios:` holds
# per-scenario overrides.
crash_env/TrainCollision-v0:
  damping: &damping
    n_envs: 8
    n_timesteps: 200000
    policy: MlpPolicy
    normalize: {norm_obs: true, norm_reward: false}
    early_end: true
    eval_speeds_kmh: [20, 25, 30, 35, 40, 45, 50, 55, 60]
    eval_freq: 20000
    checkpoint_freq: 100000
    noise_type: normal
    noise_std: 0.1
    learning_starts: 5000
    buffer_size: 300000
    batch_size: 256
    gamma: 0.99
    tau: 0.005
    learning_rate: 1.0e-3
    train_freq: 1
    gradient_steps: 4
    policy_kwargs:
      net_arch: [256, 256]
  braking: *damping
  both: *damping
