# PPO hyperparameters, keyed by env id (the configurable env or a task of the suite), then action
# mode; `scenarios:` holds per-scenario
# overrides (RL-Zoo style). Keys other than the run keys (n_envs, n_timesteps, policy, normalize,
# early_end, eval_speeds_kmh, eval_freq, checkpoint_freq, torch_threads, action_mean_init, shaping,
# init_from: docs/training.md) go to the PPO constructor.
crash_env/TrainCollision-v0:
  damping: &damping
    n_envs: 64
    n_timesteps: 1000000
    torch_threads: 1
    policy: MlpPolicy
    normalize: {norm_obs: true, norm_reward: true}
    early_end: true
    eval_speeds_kmh: [20, 25, 30, 35, 40, 45, 50, 55, 60]
    eval_freq: 50000
    checkpoint_freq: 250000
    n_steps: 64
    batch_size: 1024
    n_epochs: 10
    gamma: 0.99
    gae_lambda: 0.95
    learning_rate: 3.0e-4
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    policy_kwargs:
      net_arch: {pi: [64, 64], vf: [64, 64]}
      activation_fn: tanh
      log_std_init: -1.0
    scenarios:
      single-1v1:
        n_timesteps: 600000
  # Braking modes: longer episodes (5-30 m approach, 8 s limit) and a delayed effect of the brakes
  # (1 s build-up): braking costs deceleration at once and pays off at the impact hundreds of
  # steps later, so a near-undiscounted horizon (gamma 0.999, lambda 0.98) and more steps.
  braking: &braking
    n_envs: 64
    n_timesteps: 1200000
    torch_threads: 1
    policy: MlpPolicy
    normalize: {norm_obs: true, norm_reward: true}
    early_end: true
    eval_speeds_kmh: [20, 25, 30, 35, 40, 45, 50, 55, 60]
    eval_freq: 50000
    checkpoint_freq: 200000
    n_steps: 128
    batch_size: 2048
    n_epochs: 10
    gamma: 0.999
    gae_lambda: 0.98
    learning_rate: 3.0e-4
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    policy_kwargs:
      net_arch: {pi: [64, 64], vf: [64, 64]}
      activation_fn: tanh
      log_std_init: -1.0
  both: *braking

# The task suite (train --task NAME): each task's entry, here the configurable env's for its mode.
# The two small damping tasks train 2.4 M steps: their policies were still improving at 1 M.
crash_env/Damping1v1-v0:
  damping: &long
    <<: *damping
    n_timesteps: 2400000
    scenarios: {}
crash_env/Damping2v2-v0: {damping: *long}
crash_env/DampingRealistic-v0: {damping: *damping}
crash_env/DampingEN15227-v0: {damping: *damping}
# The 2v2 braking tasks start the actor at the striking train's full brake with the struck train's
# brakes released (dampers mid-range): from the default mean (half braking) PPO kept the struck
# train's brakes on; see docs/tasks.md, "Why PPO does not learn braking". Braking2v2-v0 starts
# from the tuned braking law instead: cloned (actor and critic) on 300 k env steps, the actor's
# mean fitted beyond the bounds where the law's action is at one (saturated: 2, so full braking
# and released brakes stay exactly that), then fine-tuned with little noise (sigma 0.08) and a
# small learning rate so that PPO keeps it: 1.018 x the oracle; from the initial mean alone PPO
# drifted to 1.0204 x (docs/tasks.md, "PPO on Braking2v2-v0 at the suite's budget").
crash_env/Braking2v2-v0:
  braking:
    <<: *braking
    init_from: {controller: braking law, steps: 300000, epochs: 60, saturated: 2}
    learning_rate: 5.0e-5
    policy_kwargs:
      net_arch: {pi: [64, 64], vf: [64, 64]}
      activation_fn: tanh
      log_std_init: -2.5
crash_env/Both2v2-v0:
  both:
    <<: *braking
    action_mean_init: [0, 0, 0, 1, -1]
crash_env/BothRealistic-v0: {both: *braking}
