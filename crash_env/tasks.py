"""The task suite: named, versioned Gymnasium ids, each fixing a scenario, an action mode, the
speed and gap distributions, a time limit and an evaluation set, so that results on a task
compare across papers and code bases. ``crash_env/TrainCollision-v0`` stays the configurable
env; every task is ``gymnasium.make(task_id)`` / ``gymnasium.make_vec(task_id, num_envs=N)`` with
the task's arguments fixed: an env keyword that would change the task (its scenario, action
mode, speed or gap range, control step, time limit, reward terms, observation) raises a
``ValueError`` naming the configurable id; the keywords of how the env runs (``render_mode``,
``num_threads``, ``num_envs``, ``autoreset_mode``) still pass. A task's registered
``max_episode_steps`` is its own ``max_time / control_dt``, so ``gymnasium.make`` and the class
end episodes at the same step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: The configurable env's id: the way to change what a task fixes.
CONFIGURABLE_ID = "crash_env/TrainCollision-v0"

#: Base seed of every task's evaluation episodes: episode ``k`` of the evaluation set is reset
#: with seed ``EVAL_SEED + k``.
EVAL_SEED = 1_000_000


def eval_seeds(n: int, start: int = 0) -> list[int]:
    """The seeds of evaluation episodes ``start .. start+n-1``: ``EVAL_SEED + k`` for episode ``k``."""
    return [EVAL_SEED + start + k for k in range(n)]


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
        grid = list(zip(eval_seeds(n), map(float, self.eval_speeds_kmh), strict=True))
        rand = [(s, None) for s in eval_seeds(self.eval_random_episodes, start=n)]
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
            "two trains of two carriages 5-30 m apart; command the brakes, one command per train",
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
            "EN 15227 scenario 1 (two 180 t four-car units with their absorber stacks) at 25-45 km/h; command "
            "the semi-active dampers at the colliding interface and in the six inter-vehicle couplers",
            {"scenario": "en15227-s1-semiactive-36", "action_mode": "damping", "speed_range_kmh": (25.0, 45.0),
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


def _same(given: Any, fixed: Any, key: str = "") -> bool:
    """Whether an env keyword's value equals the one a task fixes (pairs as tuples or lists; a
    scenario as a name, dict, file or ``Scenario`` equal to the task's preset)."""
    if key == "scenario" and given is not None and not (isinstance(given, str) and given == fixed):
        from .scenarios import as_scenario

        try:
            return as_scenario(given) == as_scenario(fixed)
        except (TypeError, ValueError, OSError):
            return False
    if isinstance(given, (str, bool, type(None))) or isinstance(fixed, (str, bool, type(None))):
        return type(given) is type(fixed) and given == fixed
    try:
        a, b = np.asarray(given, dtype=float), np.asarray(fixed, dtype=float)
    except (TypeError, ValueError):
        return False
    return a.shape == b.shape and bool(np.all(a == b))


def check_overrides(t: Task, kwargs: dict[str, Any]) -> None:
    """Refuse any env keyword in ``kwargs`` that would change task ``t``: one the task sets, at
    another value, or one it leaves at the core's default, at another value (``None`` is the
    default). The refusal names the configurable env, where every keyword is free."""
    from . import _core
    from ._common import ENV_KWARGS

    defaults = dict(_core.env_defaults(t.action_mode))
    for key in ENV_KWARGS:
        if key not in kwargs:
            continue
        given = kwargs[key]
        if key in t.kwargs:
            fixed = t.kwargs[key]
        elif given is None:
            continue
        else:
            fixed = defaults.get(key)
        if not _same(given, fixed, key):
            free = ", ".join(f"{k}={v!r}" for k, v in t.kwargs.items() if k != key)
            raise _core.invalid(
                "config", key, repr(given)[:80],
                f"{t.name} fixes {key} = {fixed!r}: a task's definition cannot be overridden; to change it, "
                f"make the configurable env {CONFIGURABLE_ID!r}, e.g. gymnasium.make({CONFIGURABLE_ID!r}, "
                f"{free}, {key}=...)")


class _TaskEntry:
    """Gymnasium entry point of one task's single (``vector=False``) or vector env: the merged
    keywords are checked against the task (:func:`check_overrides`), then passed to the env."""

    def __init__(self, task_id: str, vector: bool):
        self.task_id, self.vector = task_id, vector

    @property
    def _cls(self):
        if self.vector:
            from .vector import TrainCollisionVectorEnv

            return TrainCollisionVectorEnv
        from .envs import TrainCollisionEnv

        return TrainCollisionEnv

    @property
    def metadata(self) -> dict[str, Any]:
        # gymnasium.make reads the entry point's render modes.
        return self._cls.metadata

    def __call__(self, **kwargs: Any):
        check_overrides(TASKS[self.task_id], kwargs)
        return self._cls(**kwargs)


def _entry_name(t: Task, vector: bool) -> str:
    return ("vector_" if vector else "env_") + t.name.replace("-", "_")


for _t in TASKS.values():
    for _vector in (False, True):
        globals()[_entry_name(_t, _vector)] = _TaskEntry(_t.id, _vector)
del _t, _vector


def max_episode_steps(t: Task) -> int:
    """The control steps of one of the task's episodes at most: its ``max_time / control_dt``
    as the core rounds it, where the env truncates itself."""
    from . import _core

    cfg = {**_core.env_defaults(t.action_mode), **t.kwargs}
    return int(_core.max_episode_steps(cfg["max_time"], cfg["control_dt"]))


def register() -> None:
    """Register every task with Gymnasium (once), each with its own step limit."""
    import gymnasium

    for t in TASKS.values():
        if t.id not in gymnasium.registry:
            gymnasium.register(
                id=t.id,
                entry_point=f"crash_env.tasks:{_entry_name(t, False)}",
                vector_entry_point=f"crash_env.tasks:{_entry_name(t, True)}",
                max_episode_steps=max_episode_steps(t),
                kwargs=dict(t.kwargs),
            )
