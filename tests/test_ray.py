"""RLlib and Ray Tune on the native vector env (``crash_env_train.rllib``, ``crash_env_train.sweep``): the env
runners build ``crash_env.TrainCollisionVectorEnv`` in NEXT_STEP mode, a short PPO run learns the
single-interface task (its grid mean peak falls well below the passive dampers' and the untrained
policy's), the grid evaluation spread over Ray tasks gives the local numbers, and a sweep with a
trial lost mid-run completes from the trial's checkpoint with ``--resume``.

The run's one local Ray instance (``ray_local`` in conftest.py). About 2 min on 2 vCPUs."""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path

import numpy as np
import pytest

from crash_env_train import rllib as rl
from crash_env_train import sweep

pytestmark = pytest.mark.ray

TASK = rl.DEFAULT_TASK
SEED = 0
ITERATIONS = 25  # x 4096 env steps; the grid mean peak is about 5 g after 25 (passive 12.5 g)


@pytest.fixture(scope="module")
def env_spec():
    return rl.resolve_env(TASK if TASK in rl.registered_ids() else None)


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


def test_sweep_survives_a_lost_trial_and_resumes_from_its_checkpoint(ray_local, tmp_path, env_spec):
    flag = tmp_path / "fail-once"
    flag.touch()
    common = ["--tasks", env_spec[0], "--storage", str(tmp_path / "sweeps"), "--name", "lost", "--verbose", "0"]
    args = sweep.parse_args(common + ["--seeds", "0", "1", "--trainer", "sb3", "--timesteps", "8192", "--chunks", "2",
                                      "--fail-once", str(flag)])
    first = sweep.run(args)
    assert not flag.exists()
    errored = [r for r in first["trials"] if r["error"]]
    assert len(errored) == 1 and "lost on purpose" in errored[0]["error"]
    assert errored[0]["timesteps"] == 4096 and errored[0]["mean_peak_g"] is None
    assert first["table"][0]["completed"] == 1

    second = sweep.run(sweep.parse_args(common + ["--resume"]))
    rows = {r["seed"]: r for r in second["trials"]}
    assert sorted(rows) == [0, 1] and not any(r["error"] for r in rows.values())
    lost = rows[errored[0]["seed"]]
    assert lost["restored_from_chunk"] == 1  # continued from its checkpoint, not from scratch
    assert all(r["timesteps"] == 8192 for r in rows.values())
    row = second["table"][0]
    assert row["completed"] == 2 and row["seeds"] == [0, 1]
    peaks = [rows[s]["mean_peak_g"] for s in (0, 1)]
    assert row["mean_peak_g_mean"] == pytest.approx(np.mean(peaks))
    assert row["mean_peak_g_std"] == pytest.approx(np.std(peaks, ddof=1))
    saved = json.loads((tmp_path / "sweeps" / "lost" / "sweep.json").read_text())
    assert saved["table"] == json.loads(json.dumps(second["table"]))
    md = (tmp_path / "sweeps" / "lost" / "sweep.md").read_text()
    assert env_spec[0] in md and "±" in md


def test_bench_rllib_quick_produces_every_row(ray_local, tmp_path):
    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "bench_rllib.json"
    spec = importlib.util.spec_from_file_location("bench_rllib", root / "benchmarks" / "bench_rllib.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    bench.main(["--quick", "--out", str(out)])  # on the run's Ray instance, which it leaves running
    assert ray_local.is_initialized()
    data = json.loads(out.read_text())
    rows = {(r["mode"], r["num_envs"]): r for r in data["sampling"]}
    assert set(rows) == {("vector_entry_point", 8), ("sync", 8)}
    assert rows[("vector_entry_point", 8)]["env_class"] == "TrainCollisionVectorEnv"
    assert rows[("sync", 8)]["env_class"] == "SyncVectorEnv"
    assert all(r["median_steps_per_s"] > 0 and 0 < r["median_env_step_share"] < 1 for r in rows.values())
    assert [r["max_concurrent_trials"] for r in data["sweep"]] == [1, 2]
    assert all(r["median_wall_s"] > 0 for r in data["sweep"])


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


# --- the oracle and the suite as Ray tasks -------------------------------------------------------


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


def test_suite_runs_as_ray_tasks_give_the_local_leaderboard(ray_local, tmp_path):
    """``suite --address``: every (task, algorithm, seed) run is a Ray task; the leaderboard's
    scores are the local run's."""
    from crash_env_train import suite

    tiny = ["--n-timesteps=1024", "--n-envs=4", "--eval-freq=512", "--hp=n_steps=64", "--hp=batch_size=128",
            "--hp=n_epochs=1", "--torch-threads=1"]
    common = ["--tasks", "Damping1v1-v0", "--algos", "ppo", "--seeds", "0", *[f"--train-arg={a}" for a in tiny]]
    assert suite.main([*common, "--out", str(tmp_path / "local"), "--jobs", "1"]) == 0
    assert suite.main([*common, "--out", str(tmp_path / "ray"), "--address", "local"]) == 0
    a, b = (json.loads((tmp_path / d / "leaderboard.json").read_text())["tasks"]["Damping1v1-v0"]["algos"]["ppo"]
            for d in ("local", "ray"))
    assert a["mean_peak_g"] == b["mean_peak_g"] and a["normalised_score"] == b["normalised_score"]
