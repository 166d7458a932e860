"""RLlib on the native vector env (``crash_env_train.rllib``): the env runners build
``crash_env.TrainCollisionVectorEnv`` in NEXT_STEP mode, a short PPO run learns the
single-interface task (its grid mean peak falls well below the passive dampers' and the untrained
policy's), and the grid evaluation spread over Ray tasks gives the local numbers. Ray Tune and
the suite as Ray tasks: ``test_ray_tune.py``. The oracle's episodes as Ray tasks (``reference
--address``) give the local results.

The test worker's local Ray instance (``ray_local`` in conftest.py)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from crash_env_train import rllib as rl
from crash_env_train import sweep

pytestmark = pytest.mark.ray

SEED = 0
ITERATIONS = 25  # x 4096 env steps; the grid mean peak is about 5 g after 25 (passive 12.5 g)


@pytest.fixture(scope="module")
def trained(ray_local, env_spec):
    """PPO with 2 remote env runners x 16 native envs, fixed seed: (algo results, runner envs,
    the untrained policy's grid peaks, the trained policy, its grid evaluation)."""
    import torch

    torch.set_num_threads(1)
    env_id, env_config = env_spec
    algo = rl.build_config(env_id, env_config, num_env_runners=2, num_envs_per_runner=16, seed=SEED).build_algo()
    try:
        envs = rl.runner_env_types(algo)
        speeds, seeds = rl.eval_grid(env_id)
        untrained = rl.grid_peaks(rl.ModulePolicy(algo.get_module()), env_id, env_config, speeds, seeds)
        history = rl.train(algo, iterations=ITERATIONS, log=None)
        policy = rl.ModulePolicy(algo.get_module())
        ev = rl.evaluate(policy, env_id, env_config)
    finally:
        algo.stop()
    return {"history": history, "envs": envs, "untrained": untrained, "policy": policy, "eval": ev}


def test_env_runners_step_the_native_vector_env_in_next_step_mode(trained):
    envs = trained["envs"]
    assert len(envs) == 2
    for e in envs:
        assert e["class"] == "crash_env.vector.TrainCollisionVectorEnv"  # not Sync/AsyncVectorEnv
        assert e["num_envs"] == 16
        assert e["autoreset_mode"] == "NEXT_STEP"
        assert e["pid"] != os.getpid()  # remote env runners, separate processes
    assert len({e["pid"] for e in envs}) == 2


def test_worker_env_id_has_the_module_prefix():
    assert rl.worker_env_id("Damping1v1-v0") == "crash_env:crash_env/Damping1v1-v0"
    assert rl.worker_env_id("crash_env:crash_env/TrainCollision-v0") == "crash_env:crash_env/TrainCollision-v0"
    assert rl.parse_env_config(["scenario=single-1v1", "speed_range_kmh=[20, 40]", "max_time=2"]) == {
        "scenario": "single-1v1", "speed_range_kmh": (20, 40), "max_time": 2}
    assert sweep.parse_grid(["lr=3e-4,1e-3", "num_epochs=4,8"]) == {"lr": [3e-4, 1e-3], "num_epochs": [4, 8]}
    with pytest.raises(ValueError, match="unknown env id"):
        rl.resolve_env("crash_env/NoSuchTask-v0")


def test_ppo_learns_the_single_interface_task(trained):
    h, ev = trained["history"], trained["eval"]
    assert h[-1]["env_steps"] >= ITERATIONS * 4000
    # Returns are minus the episode's peak (g): they rise as PPO learns.
    first, last = h[0]["episode_return_mean"], h[-1]["episode_return_mean"]
    assert first < 0 and last < 0 and last > first + 2.0
    pol, pas = ev["policy_mean_peak_g"], ev["passive_mean_peak_g"]
    assert pas == pytest.approx(12.53, abs=0.05)  # the passive dampers on the 17-speed grid
    assert pol < 0.75 * pas, f"policy {pol:.2f} g vs passive {pas:.2f} g"
    assert pol < trained["untrained"].mean() - 1.0, f"policy {pol:.2f} g vs untrained {trained['untrained'].mean():.2f} g"


def test_grid_evaluation_is_the_same_spread_over_ray_tasks(trained, env_spec):
    env_id, env_config = env_spec
    speeds, seeds = rl.eval_grid(env_id)
    local = rl.grid_peaks(trained["policy"], env_id, env_config, speeds, seeds)
    np.testing.assert_array_equal(local, trained["eval"]["policy_peaks_g"])
    # Spread over Ray tasks, as the sweep's trials evaluate (``evaluate(..., workers)``), and over
    # more tasks than CPUs.
    spread = rl.evaluate(trained["policy"], env_id, env_config, workers=2)
    np.testing.assert_array_equal(spread["policy_peaks_g"], local)
    np.testing.assert_array_equal(rl.distributed_grid_peaks(trained["policy"], env_id, env_config, speeds, seeds, 5),
                                  local)
    # And per episode: one-env batches give the same peaks as the whole grid.
    singles = [rl.grid_peaks(trained["policy"], env_id, env_config, [v], [s])[0] for v, s in zip(speeds, seeds, strict=True)]
    np.testing.assert_array_equal(singles, local)


@pytest.mark.parametrize("module, argv, message", [
    (rl, ["--task", "crash_env/NoSuchTask-v0"], "unknown env id"),
    (rl, ["--env-config", "scenario"], "expected key=value"),
    (sweep, ["--tasks", "NoSuchTask-v0"], "unknown env id"),
    (sweep, ["--grid", "lr"], "expected key=v1,v2"),
])
def test_command_line_errors_are_usage_errors(module, argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        module.parse_args(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"python -m {module.__name__}: error:" in err and message in err


# --- the oracle as Ray tasks --------------------------------------------------------------------


def test_oracle_episodes_as_ray_tasks_are_the_local_results(ray_local):
    """``reference --address``: each evaluation episode's oracle is a Ray task; the same results
    as the local run, bit for bit (all but the wall time)."""
    from crash_env.tasks import task
    from crash_env_train import oracle

    t = task("Damping1v1-v0")
    tiny = oracle.OracleSettings(budget=120, refine_budget=60, n_constants=5, restarts=1)
    local = oracle.oracle_peaks(t, tiny, episodes=[0, 9, 20])
    remote = oracle.oracle_peaks(t, tiny, episodes=[0, 9, 20], address="local")
    strip = [{k: v for k, v in r.items() if k != "wall_time_s"} for r in local]
    assert [{k: v for k, v in r.items() if k != "wall_time_s"} for r in remote] == strip
    assert ray_local.is_initialized()  # "local" joined the run's instance
