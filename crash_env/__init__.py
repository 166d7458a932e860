"""crash_env: a Gymnasium environment for train-collision control.

A Rust step function advances a one-dimensional lumped-mass model of a rear-end collision
(carriages, couplers, dampers, Coulomb stick-slip friction, brakes). This package exposes it as

* :class:`TrainCollisionEnv`, registered as ``crash_env/TrainCollision-v0``;
* :class:`TrainCollisionVectorEnv`, the native Gymnasium ``VectorEnv`` (``gymnasium.make_vec``);
* ``crash_env.sb3.TrainCollisionVecEnv``, the native Stable-Baselines3 ``VecEnv``;
* :func:`simulate`, the plain simulator, and :class:`Scenario` with the built-in presets;
* :func:`run_episodes`, batched episodes of a policy on the native core, and :func:`rollout`,
  one episode with its time histories.

The package needs numpy and gymnasium only; plots take matplotlib (the ``plot`` extra), the SB3
face ``crash_env.sb3`` takes Stable-Baselines3.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import gymnasium

from . import tasks
from ._core import (
    ActionError,
    EnvConfigError,
    Scenario,
    ScenarioError,
    StateError,
    ValidationError,
    __version__,
    env_defaults,
    memory_limit,
    presets,
    set_memory_limit,
)
from .envs import TrainCollisionEnv
from .episodes import Episodes, run_episodes
from .plotting import plot_episode, plot_simulation
from .rollout import rollout
from .scenarios import as_scenario
from .simulate import Simulation, simulate
from .tasks import TASKS, Task
from .vector import TrainCollisionVectorEnv

ENV_ID = tasks.CONFIGURABLE_ID

if TYPE_CHECKING:
    from . import crashworthiness


def __getattr__(name: str):
    # crash_env.crashworthiness is imported on first use, not with the package, so that
    # ``python -m crash_env.crashworthiness`` runs it as a fresh __main__ (runpy warns about a
    # module the package has already imported).
    if name == "crashworthiness":
        import importlib

        return importlib.import_module(f"{__name__}.crashworthiness")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "__version__",
    "ENV_ID",
    "ActionError",
    "EnvConfigError",
    "Episodes",
    "Scenario",
    "ScenarioError",
    "Simulation",
    "StateError",
    "TASKS",
    "Task",
    "TrainCollisionEnv",
    "TrainCollisionVectorEnv",
    "ValidationError",
    "as_scenario",
    "crashworthiness",
    "env_defaults",
    "memory_limit",
    "plot_episode",
    "plot_simulation",
    "presets",
    "rollout",
    "run_episodes",
    "set_memory_limit",
    "simulate",
    "tasks",
]

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="crash_env.envs:TrainCollisionEnv",
        vector_entry_point="crash_env.vector:TrainCollisionVectorEnv",
        # No step limit: the env truncates itself at ``max_time``, whatever ``max_time`` and
        # ``control_dt`` a caller passes (a fixed number would cut long episodes short).
    )
tasks.register()
