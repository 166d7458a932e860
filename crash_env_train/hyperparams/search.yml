# Direct policy search (python -m crash_env_train.search --task T): CMA-ES over a small tanh policy
# on the task's mean peak, popsize x episodes envs in one native batch per generation.
# `default` applies to every task; a task's entry (its id or name) overrides it. Keys: the fields of
# crash_env_train.search.SearchSettings.
default:
  policy: linear
  hidden: 16
  normalize: false
  features: false
  base: ""
  popsize: 24
  episodes: 48
  generations: 200
  sigma0: 0.5
  restarts: 0
  resample: true
  eval_every: 10
  validation_episodes: 64
  threads: 1
  seed: 0
Braking2v2-v0:
  generations: 120
Both2v2-v0:
  policy: mlp
  generations: 250
BothRealistic-v0:
  policy: mlp
  generations: 800
  restarts: 1
  episodes: 24
  eval_every: 20
# With seed 0 the linear policy beats PPO here, its best on validation at generation 350; seeds 1 and 2
# do not (docs/tasks.md, "The policy search on the damping tasks"). The MLP lagged it.
DampingEN15227-v0:
  generations: 350
