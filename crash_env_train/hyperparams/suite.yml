# The benchmark suite (python -m crash_env_train.suite, make benchmark-suite): which algorithms train
# on which task, and the training seeds of each. Hyperparameters: <algo>.yml, under the task's id
# (search: the policy search, its settings in search.yml).
seeds: [0, 1, 2]
tasks:
  Damping1v1-v0: [ppo, sac]
  Damping2v2-v0: [ppo, sac]
  Braking2v2-v0: [ppo, search]
  Both2v2-v0: [ppo, search]
  DampingRealistic-v0: [ppo, sac]
  BothRealistic-v0: [ppo, search]
  DampingEN15227-v0: [ppo, sac]
