# The benchmark suite (python -m crash_env_train.suite, make benchmark-suite): which algorithms train
# on which task, and the training seeds of each. Hyperparameters: <algo>.yml, under the task's id.
seeds: [0, 1, 2]
tasks:
  Damping1v1-v0: [ppo, sac]
  Damping2v2-v0: [ppo, sac]
  Braking2v2-v0: [ppo]
  Both2v2-v0: [ppo]
  DampingRealistic-v0: [ppo, sac]
  BothRealistic-v0: [ppo]
  DampingEN15227-v0: [ppo, sac]
