"""Ray Tune and Ray tasks (``crash_env_train.sweep``, ``benchmarks/bench_rllib.py``, ``suite
--address``): a sweep with a trial lost mid-run completes from the trial's checkpoint with
``--resume``, the RLlib benchmark's quick mode gives every row, and the suite's runs as Ray tasks
give the local results.

The test worker's local Ray instance (``ray_local`` in conftest.py); the RLlib tests and the
oracle as Ray tasks are in ``test_ray.py`` (the two files take about as long, one per worker)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from crash_env_train import sweep

pytestmark = pytest.mark.ray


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


# --- the suite as Ray tasks -------------------------------------------------------------------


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
