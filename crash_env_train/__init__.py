"""Stable-Baselines3 training, evaluation and replay for crash_env.

Entry points (each ``main(argv=None)``; console scripts ``crash-env-train``,
``crash-env-evaluate``, ``crash-env-enjoy``)::

    python -m crash_env_train.train --algo ppo --action-mode damping
    python -m crash_env_train.evaluate --run runs/ppo/latest
    python -m crash_env_train.enjoy --run runs/ppo/latest --gif crash.gif

Modules by concept: :mod:`~crash_env_train.config` (hyperparameter files, the resolved run config),
:mod:`~crash_env_train.runs` (run folders, ``latest``, loading a run's model with its normalisation
statistics), :mod:`~crash_env_train.agent` (SB3 env stacks, model, callbacks),
:mod:`~crash_env_train.wrappers` (the training-only early end, fixed-speed evaluation envs),
:mod:`~crash_env_train.baselines` (hand-written controllers), :mod:`~crash_env_train.bounds` (the physical
lower bound), :mod:`~crash_env_train.evaluation` (batched episodes, summaries, reports).
"""

from .cli import prog
from .runs import load_policy

__all__ = ["load_policy", "prog"]
