# SAC hyperparameters, keyed by env id, then action mode (RL-Zoo style); `scenarios:` holds
# per-scenario overrides. Off-policy: fewer envs, one gradient step per env step.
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
    learning_starts: 5000
    buffer_size: 300000
    batch_size: 256
    gamma: 0.99
    tau: 0.01
    learning_rate: 3.0e-4
    train_freq: 1
    gradient_steps: 4
    ent_coef: auto
    policy_kwargs:
      net_arch: [256, 256]
      log_std_init: -2.0
  braking: *damping
  both: *damping

# The task suite (train --task NAME): smaller networks and half the gradient steps, so that
# three seeds of every damping task fit the suite's budget on two cores.
crash_env/Damping1v1-v0:
  damping: &task
    <<: *damping
    n_timesteps: 80000
    gradient_steps: 2
    eval_freq: 10000
    policy_kwargs:
      net_arch: [64, 64]
      log_std_init: -2.0
crash_env/Damping2v2-v0: {damping: *task}
crash_env/DampingRealistic-v0: {damping: *task}
crash_env/DampingEN15227-v0: {damping: *task}
