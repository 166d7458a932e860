"""The task suite: every task id makes the single and the native vector env with the task's
arguments fixed, passes Gymnasium's env checker, and has a fixed, reproducible evaluation set."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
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


@pytest.mark.parametrize("task_id", IDS)
def test_registered_step_limit_is_the_tasks_own(task_id):
    """``gymnasium.make``'s step limit is the task's ``max_time / control_dt``, where the class
    truncates itself: the two end an episode at the same step."""
    t = TASKS[task_id]
    core = crash_env.TrainCollisionEnv(**t.kwargs).core
    assert gym.spec(task_id).max_episode_steps == round(core.max_time / core.control_dt) == core.max_steps


def _steps_to_end(env, options):
    env.reset(seed=0, options=options)
    a = -np.ones(env.action_space.shape, dtype=np.float32)
    n = 0
    while True:
        _, _, term, trunc, info = env.step(a)
        n += 1
        if term or trunc:
            return n, term, trunc, info["time"]


def test_configurable_env_is_not_cut_short_by_a_step_limit():
    """More than 1000 control steps (the former fixed backstop): ``gymnasium.make`` and the
    class both run to ``max_time``."""
    assert gym.spec(crash_env.ENV_ID).max_episode_steps is None
    kw = dict(action_mode="braking", control_dt=0.001, max_time=2.0)
    opts = {"speed_kmh": 20.0, "gap_m": 30.0}  # contact after 5.4 s: the time limit ends it
    made = _steps_to_end(gym.make(crash_env.ENV_ID, **kw), opts)
    cls = _steps_to_end(crash_env.TrainCollisionEnv(**kw), opts)
    assert made == cls
    assert made[:3] == (2000, False, True) and made[3] == pytest.approx(2.0)


# A value other than the task's for every keyword a task fixes, set or left at the default.
OVERRIDES = {
    "scenario": "seed-2v2",
    "action_mode": "both",
    "speed_range_kmh": (30.0, 40.0),
    "gap_range_m": (1.0, 2.0),
    "control_dt": 0.02,
    "max_time": 1.5,
    "reward_runout": 0.5,
    "reward_jerk": 0.5,
    "observe_accel": None,  # filled per task: the other boolean
}


@pytest.mark.parametrize("face", ["make", "make_vec", "make_vec_sync"])
@pytest.mark.parametrize("key", sorted(OVERRIDES))
def test_task_refuses_task_defining_overrides(key, face):
    t = TASKS["crash_env/Braking2v2-v0"]
    value = (not t.kwargs.get("observe_accel", False)) if key == "observe_accel" else OVERRIDES[key]
    make = {"make": lambda **kw: gym.make(t.id, **kw),
            "make_vec": lambda **kw: gym.make_vec(t.id, num_envs=2, **kw),
            "make_vec_sync": lambda **kw: gym.make_vec(t.id, num_envs=2, vectorization_mode="sync", **kw)}[face]
    with pytest.raises(ValueError, match=f"{key} = .*Braking2v2-v0 fixes {key}.*crash_env/TrainCollision-v0") as e:
        make(**{key: value})
    assert isinstance(e.value, crash_env.EnvConfigError) and e.value.field == key


@pytest.mark.parametrize("task_id", IDS)
def test_task_refuses_its_own_keywords_changed(task_id):
    t = TASKS[task_id]
    others = {"scenario": "seed-1v1", "action_mode": "braking" if t.action_mode != "braking" else "damping",
              "observe_accel": not t.kwargs.get("observe_accel", False)}
    for key in t.kwargs:
        value = others.get(key, OVERRIDES[key])
        assert value != t.kwargs[key]
        with pytest.raises(ValueError, match="crash_env/TrainCollision-v0"):
            gym.make(task_id, **{key: value})
    with pytest.raises(ValueError, match="scenario"):
        gym.make(task_id, scenario=None)  # None would mean the configurable env's default


def test_task_passes_run_keywords_and_its_own_values():
    t = TASKS["crash_env/Damping1v1-v0"]
    env = gym.make(t.id, render_mode="rgb_array", num_threads=1, speed_range_kmh=[20, 60], observe_accel=False,
                   control_dt=0.01, max_time=None)
    assert env.unwrapped.render_mode == "rgb_array" and env.unwrapped.core.max_time == 3.0
    venv = gym.make_vec(t.id, num_envs=2, num_threads=1, autoreset_mode="same_step", scenario="single-1v1")
    assert venv.core.config == env.unwrapped.core.config
    preset = crash_env.Scenario.preset("single-1v1")  # the task's scenario in another form passes
    for same in (preset, preset.to_dict()):
        assert gym.make(t.id, scenario=same).unwrapped.scenario == preset


def test_docs_task_table_matches_the_tasks():
    """docs/tasks.md's table: per id the action entries, whether it observes acceleration, and
    the time limit in steps, as the env has them."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "tasks.md").read_text(encoding="utf-8")
    rows = {m.group(1): m.group(0).split(" | ") for m in re.finditer(r"(?m)^\| `(crash_env/[^`]+)` \|.*$", text)}
    assert set(rows) == set(TASKS)
    for tid, cells in rows.items():
        t, env = TASKS[tid], gym.make(tid)
        entries = sum(int(n) for n in re.findall(r"(\d+)(?::| dampers| brakes|\))", cells[2].split("(", 1)[1]))
        assert entries == env.action_space.shape[0], (tid, cells[2])
        assert cells[3] == ("yes" if t.kwargs.get("observe_accel") else "no"), tid
        assert f"({gym.spec(tid).max_episode_steps} steps)" in cells[6], (tid, cells[6])
