"""The task suite: every task id makes the single and the native vector env with the task's
arguments fixed, passes Gymnasium's env checker, and has a fixed, reproducible evaluation set."""

from __future__ import annotations

import gymnasium as gym
import pytest
from gymnasium.utils.env_checker import check_env

import crash_env
from crash_env.tasks import EVAL_SEED, TASKS, task

IDS = sorted(TASKS)


@pytest.mark.parametrize("task_id", IDS)
def test_task_makes_both_faces_with_its_arguments(task_id):
    t = TASKS[task_id]
    env = gym.make(task_id)
    core = env.unwrapped.core
    assert core.scenario == crash_env.Scenario.preset(t.kwargs["scenario"])
    assert core.action_mode == t.action_mode
    assert core.speed_range_kmh == t.kwargs["speed_range_kmh"]
    check_env(env.unwrapped, skip_render_check=True)
    venv = gym.make_vec(task_id, num_envs=3)
    assert isinstance(venv, crash_env.TrainCollisionVectorEnv)
    assert venv.core.config == core.config and venv.scenario == core.scenario


@pytest.mark.parametrize("task_id", IDS)
def test_eval_set_is_fixed(task_id):
    t = TASKS[task_id]
    es = t.eval_set()
    assert len(es) == len(t.eval_speeds_kmh) + t.eval_random_episodes
    assert [s for s, _ in es] == list(range(EVAL_SEED, EVAL_SEED + len(es)))
    lo, hi = t.kwargs["speed_range_kmh"]
    assert all(lo <= v <= hi for _, v in es if v is not None)
    assert t.eval_set() == es


def test_lookup_and_unknown_task():
    assert task("Damping1v1-v0") is TASKS["crash_env/Damping1v1-v0"]
    with pytest.raises(crash_env.EnvConfigError, match="task"):
        task("Nope-v0")
