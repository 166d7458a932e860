"""Stable-Baselines3 training, evaluation and replay for crash_env.

Entry points (each ``main(argv=None)``; console scripts ``crash-env-train``,
``crash-env-evaluate``, ``crash-env-enjoy``)::

    python -m training.train --algo ppo --action-mode damping
    python -m training.evaluate --run runs/ppo/latest
    python -m training.enjoy --run runs/ppo/latest --gif crash.gif

Modules by concept: :mod:`~training.config` (hyperparameter files, the resolved run config),
:mod:`~training.runs` (run folders, ``latest``, loading a run's model with its normalisation
statistics), :mod:`~training.agent` (SB3 env stacks, model, callbacks),
:mod:`~training.wrappers` (the training-only early end, fixed-speed evaluation envs),
:mod:`~training.baselines` (hand-written controllers), :mod:`~training.bounds` (the physical
lower bound), :mod:`~training.evaluation` (batched episodes, summaries, reports).
"""
