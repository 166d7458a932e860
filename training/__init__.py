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

import os as _os
import sys as _sys


def prog(module: str) -> str:
    """The name a command was run by, for its usage line: the console script's name
    (``crash-env-train``) when run as one, else ``python -m <module>``."""
    name = _os.path.basename(_sys.argv[0]) if _sys.argv and _sys.argv[0] else ""
    return name if name.startswith("crash-env-") else f"python -m {module}"
