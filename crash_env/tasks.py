"""The task suite: named, versioned Gymnasium ids, each fixing a scenario, an action mode, the
speed and gap distributions, a time limit and an evaluation set, so that results on a task
compare across papers and code bases. ``crash_env/TrainCollision-v0`` stays the configurable
env; every task is ``gymnasium.make(task_id)`` / ``gymnasium.make_vec(task_id, num_envs=N)`` with
the task's arguments fixed (other keywords, e.g. ``render_mode`` or ``num_threads``, still pass).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Base seed of every task's evaluation episodes: episode ``k`` of the evaluation set is reset
#: with seed ``EVAL_SEED + k``.
EVAL_SEED = 1_000_000


@dataclass(frozen=True)
class Task:
    """One task: what the env is, and the episodes it is evaluated on."""

    #: Gymnasium id, ``crash_env/<Name>-v<version>``.
    id: str
    #: One line on what is asked.
    description: str
    #: The env keyword arguments the task fixes. Where braking is an action the agent's own brakes
    #: decelerate the train long before any contact, so those tasks observe every carriage's
    #: acceleration (``observe_accel``).
    kwargs: dict[str, Any]
    #: The evaluation speed grid, km/h: one episode per speed (seeded ``EVAL_SEED + k``, which
    #: also draws the gap where the task draws one).
    eval_speeds_kmh: tuple[float, ...]
    #: Further seeded evaluation episodes with speeds (and gaps) drawn from the task's ranges:
    #: seeds ``EVAL_SEED + len(eval_speeds_kmh) + k``.
    eval_random_episodes: int = 24
    #: Whether a physical lower bound on the peak exists (a single interface).
    exact_bound: bool = False
    tags: tuple[str, ...] = field(default_factory=tuple)

    @property
    def name(self) -> str:
        """The id without the namespace: ``Damping1v1-v0``."""
        return self.id.split("/", 1)[1]

    @property
    def action_mode(self) -> str:
        return self.kwargs["action_mode"]

    def eval_set(self) -> list[tuple[int, float | None]]:
        """The evaluation episodes as ``(seed, fixed speed or None)`` pairs, grid first."""
        n = len(self.eval_speeds_kmh)
        grid = [(EVAL_SEED + k, float(v)) for k, v in enumerate(self.eval_speeds_kmh)]
        rand = [(EVAL_SEED + n + k, None) for k in range(self.eval_random_episodes)]
        return grid + rand


#: 17 speeds from 20 to 60 km/h.
GRID_20_60 = tuple(float(v) for v in np.linspace(20.0, 60.0, 17))
#: 17 speeds from 25 to 45 km/h, around EN 15227's 36 km/h.
GRID_25_45 = tuple(float(v) for v in np.linspace(25.0, 45.0, 17))

TASKS: dict[str, Task] = {
    t.id: t
    for t in (
        Task(
            "crash_env/Damping1v1-v0",
            "one 80 t carriage into another through a 1 m semi-active absorber; command its damping",
            {"scenario": "single-1v1", "action_mode": "damping", "speed_range_kmh": (20.0, 60.0)},
            GRID_20_60,
            exact_bound=True,
            tags=("damping",),
        ),
        Task(
            "crash_env/Damping2v2-v0",
            "two trains of two 80 t carriages; command the damping of both couplers and the contact",
            {"scenario": "default-2v2", "action_mode": "damping", "speed_range_kmh": (20.0, 60.0)},
            GRID_20_60,
            tags=("damping",),
        ),
        Task(
            "crash_env/Braking2v2-v0",
            "two trains of two carriages 5-30 m apart; command the striking train's brakes",
            {"scenario": "default-2v2", "action_mode": "braking", "speed_range_kmh": (20.0, 60.0),
             "observe_accel": True},
            GRID_20_60,
            tags=("braking",),
        ),
        Task(
            "crash_env/Both2v2-v0",
            "two trains of two carriages 5-30 m apart; command brakes and damping together",
            {"scenario": "default-2v2", "action_mode": "both", "speed_range_kmh": (20.0, 60.0),
             "observe_accel": True},
            GRID_20_60,
            tags=("damping", "braking"),
        ),
        Task(
            "crash_env/DampingRealistic-v0",
            "the realistic preset (Davis resistance, lagged brakes); command every semi-active damper",
            {"scenario": "realistic", "action_mode": "damping", "speed_range_kmh": (20.0, 60.0)},
            GRID_20_60,
            tags=("damping",),
        ),
        Task(
            "crash_env/BothRealistic-v0",
            "the realistic preset; command brakes and damping together",
            {"scenario": "realistic", "action_mode": "both", "speed_range_kmh": (20.0, 60.0),
             "observe_accel": True},
            GRID_20_60,
            tags=("damping", "braking"),
        ),
        Task(
            "crash_env/DampingEN15227-v0",
            "EN 15227-style scenario 1 (7-mass 80 t units, crush absorbers) at 25-45 km/h; command the "
            "semi-active damper in parallel with the front crush absorbers",
            {"scenario": "en15227-semiactive-36", "action_mode": "damping", "speed_range_kmh": (25.0, 45.0),
             "max_time": 0.8},
            GRID_25_45,
            tags=("damping", "crashworthiness"),
        ),
    )
}


def task(task_id: str) -> Task:
    """The task with this id (``crash_env/Damping1v1-v0`` or just ``Damping1v1-v0``)."""
    full = None
    if isinstance(task_id, str):
        full = task_id if "/" in task_id else f"crash_env/{task_id}"
    if full not in TASKS:
        from . import _core

        raise _core.invalid("config", "task", repr(task_id)[:60], f"must be one of {', '.join(TASKS)}")
    return TASKS[full]


def register(max_episode_steps: int) -> None:
    """Register every task with Gymnasium (once)."""
    import gymnasium

    for t in TASKS.values():
        if t.id not in gymnasium.registry:
            gymnasium.register(
                id=t.id,
                entry_point="crash_env.envs:TrainCollisionEnv",
                vector_entry_point="crash_env.vector:TrainCollisionVectorEnv",
                max_episode_steps=max_episode_steps,
                kwargs=dict(t.kwargs),
            )
