"""The training scripts: short runs only (a minute or so in total)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

import crash_env
from crash_env_train import baselines, bounds, config, enjoy, evaluation, runs, train

SPEEDS = [20.0, 35.0, 50.0, 60.0]


def _train(tmp_path: Path, *extra: str) -> Path:
    args = train.parse_args([
        "--runs", str(tmp_path / "runs"), "--n-envs", "8", "--n-timesteps", "2048", "--eval-freq", "1024",
        "--no-progress", "--seed", "3", *extra,
    ])
    return train.train(args)


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory) -> Path:
    """A 2048-step PPO run on the single-interface scenario (where the bound is exact)."""
    tmp = tmp_path_factory.mktemp("train")
    return _train(tmp, "--algo", "ppo", "--scenario", "single-1v1", "--hp", "n_steps=128", "--hp", "batch_size=256",
                  "--hp", "n_epochs=2", "--hp", f"eval_speeds_kmh={SPEEDS}")


def test_run_folder(ppo_run: Path):
    assert ppo_run.name == "TrainCollision-v0-single-1v1-damping_1"
    for f in ("config.yml", "model.zip", "vecnormalize.pkl", "best_model.zip", "vecnormalize_best.pkl",
              "train_summary.json", "eval/evaluations.npz", "scenario.json"):
        assert (ppo_run / f).exists(), f
    latest = ppo_run.parent / "latest"
    assert runs.resolve_run(latest) == ppo_run.resolve()
    import yaml

    cfg = yaml.safe_load((ppo_run / "config.yml").read_text())
    assert cfg["algo"] == "ppo" and cfg["scenario"] == "single-1v1" and cfg["n_envs"] == 8
    assert cfg["hyperparams"]["n_steps"] == 128 and cfg["eval_speeds_kmh"] == SPEEDS


def test_run_numbers_increment(tmp_path: Path):
    base = tmp_path / "runs"
    a = runs.new_run_dir(base, "ppo", "X")
    b = runs.new_run_dir(base, "ppo", "X")
    assert (a.name, b.name) == ("X_1", "X_2")
    runs.point_latest(b)
    assert (base / "ppo" / "latest").resolve() == b.resolve()


def test_model_loads_and_evaluates(ppo_run: Path):
    model, cfg, norm, path = runs.load_run(ppo_run)
    assert path.name == "best_model.zip" and norm is not None and not norm.training
    infos = crash_env.run_episodes(config.env_kwargs_of(cfg), runs.policy_fn(model, norm), seeds=range(len(SPEEDS)), speeds_kmh=SPEEDS).infos
    assert [round(i["speed_kmh"], 6) for i in infos] == SPEEDS
    assert all(np.isfinite(i["peak_decel_g"]) and i["peak_decel_g"] > 0 for i in infos)
    out = enjoy.enjoy(str(ppo_run), episodes=1, speed_kmh=40.0, compare_passive=False)
    assert out[0]["speed_kmh"] == 40.0


@pytest.fixture(scope="module")
def report(ppo_run: Path, tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("report")
    return evaluation.evaluate(ppo_run, episodes=6, seed=500, grid=np.array([20.0, 40.0, 60.0]), out=out,
                             c_grid_size=7, plots=True, quiet=True) | {"_out": out}


def test_report_keys(report: dict):
    out = report["_out"]
    for f in ("report.json", "report.md", "peak_vs_speed.png", "episode.png"):
        assert (out / f).exists(), f
    saved = json.loads((out / "report.json").read_text())
    for k in ("results", "goals", "baselines", "controllers", "random_set", "grid_kmh"):
        assert k in saved
    for name in ("random", "grid"):
        res = saved["results"][name]
        for c in (evaluation.POLICY, evaluation.PASSIVE, evaluation.FIXED_SPEED, evaluation.FIXED_GLOBAL, evaluation.FEEDBACK,
                  evaluation.BOUND):
            assert c in res, (name, c)
            for k in ("mean_g", "median_g", "worst_g", "end_stop_hits", "ratio_to_bound_mean"):
                assert k in res[c], (name, c, k)
    assert saved["results"]["random"][evaluation.POLICY]["episodes"] == 6
    assert "policy_vs_best_global_fixed_pct_lower" in saved["goals"]
    assert "| policy |" in (out / "report.md").read_text()


def test_bound_below_every_controller(report: dict):
    for name in ("random", "grid"):
        res = report["results"][name]
        bound = np.asarray(res[evaluation.BOUND]["peaks_g"])
        for label, s in res.items():
            if label != evaluation.BOUND:
                assert np.all(np.asarray(s["peaks_g"]) >= bound), (name, label)


@pytest.mark.parametrize("scenario", ["single-1v1", "default-2v2"])
def test_bound_below_baselines_over_speeds(scenario: str):
    kw = {"scenario": scenario, "action_mode": "damping"}
    layout = baselines.Layout(kw)
    speeds = list(np.linspace(20, 60, 9))
    ctrls = [layout.passive] + [baselines.constant_damping(layout, c) for c in np.geomspace(2e4, 3e6, 9)]
    ctrls += [baselines.feedback_law(layout, m) for m in baselines.MARGINS]
    for ctl in ctrls:
        infos = crash_env.run_episodes(kw, ctl, seeds=range(len(speeds)), speeds_kmh=speeds).infos
        b = bounds.lower_bounds_g(kw["scenario"], [i["impact_speed_kmh"] for i in infos])
        assert np.all(evaluation.peaks(infos) >= b)


def test_lower_bound_formula():
    # Single interface, equal masses m, stroke s, Coulomb mu_k: F = (m/2)·dv²/(2·s_eff), peak F/m + mu_k·g.
    sc = "single-1v1"
    dv = 50 / 3.6
    m, s, k = 80_000.0, 1.0, 1e8
    f = (m / 2) * dv**2 / 2 / s  # rigid end stop
    got = bounds.lower_bound_g(sc, 50.0) * 9.81
    assert f / m + 0.05 * 9.81 > got > 0.95 * (f / m)  # end-stop compliance lowers it a little
    # Compliance exactly: F·(s + F/k) = mu·dv²/2.
    ff = got - 0.05 * 9.81
    assert (ff * m) * (s + ff * m / k) == pytest.approx((m / 2) * dv**2 / 2, rel=1e-9)
    assert bounds.lower_bound_g("seed-extra-cart", 50.0) is None  # a barrier: no bound derived


def test_fixed_damping_search_returns_grid_minimum():
    kw = {"scenario": "default-2v2", "action_mode": "damping"}
    layout = baselines.Layout(kw)
    c_grid = np.geomspace(1e5, 2e6, 6)
    sets = {"grid": {"seeds": [0, 1], "speeds_kmh": [25.0, 55.0]}, "random": {"seeds": [1, 2, 3]}}
    tables = evaluation.fixed_damping_search(kw, layout, c_grid, sets)
    for name, spec in sets.items():
        direct = np.array([crash_env.run_episodes(kw, baselines.constant_damping(layout, c), **spec).peaks
                           for c in c_grid])
        np.testing.assert_allclose(tables[name], direct)
        best, best_c = evaluation.best_per_episode(tables[name], c_grid)
        np.testing.assert_allclose(best, direct.min(axis=0))
        assert all(b in c_grid for b in best_c)
        k, c = evaluation.best_global(tables[name], c_grid)
        assert tables[name][k].mean() == pytest.approx(direct.mean(axis=1).min()) and c == c_grid[k]


def test_seeded_set_matches_single_env():
    kw = {"scenario": "default-2v2", "action_mode": "damping"}
    infos = crash_env.run_episodes(kw, baselines.Layout(kw).passive, seeds=[1, 7]).infos
    env = crash_env.TrainCollisionEnv(**kw)
    for s, info in zip([1, 7], infos, strict=True):
        ref = crash_env.rollout(env, "passive", seed=s)["info"]
        assert info["speed_kmh"] == ref["speed_kmh"] and info["peak_decel_g"] == pytest.approx(ref["peak_decel_g"])


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_off_policy_smoke(tmp_path: Path, algo: str):
    run = train.train(train.parse_args([
        "--runs", str(tmp_path / "runs"), "--algo", algo, "--n-envs", "4", "--n-timesteps", "400",
        "--eval-freq", "200", "--no-progress", "--hp", "learning_starts=100", "--hp", "gradient_steps=1",
        "--hp", "eval_speeds_kmh=[30, 50]", "--tensorboard",
    ]))
    assert (run / "model.zip").exists() and (run / "config.yml").exists()
    assert any(p.name.startswith("events.out.tfevents") for p in run.iterdir())
    model, cfg, norm, _ = runs.load_run(run, "final")
    assert cfg["algo"] == algo


def test_fixed_speed_sets_repeat_in_braking_modes():
    # The gap is drawn in braking modes: fixed-speed sets are seeded so they repeat exactly.
    kw = {"scenario": "default-2v2", "action_mode": "both"}
    layout = baselines.Layout(kw)
    act = baselines.constant_damping(layout, 5e5, brake=1.0)
    a = crash_env.run_episodes(kw, act, seeds=[0, 1], speeds_kmh=[30.0, 50.0]).infos
    b = crash_env.run_episodes(kw, act, seeds=[0, 1], speeds_kmh=[30.0, 50.0]).infos
    assert [i["gap_m"] for i in a] == [i["gap_m"] for i in b]
    assert [i["peak_decel_g"] for i in a] == [i["peak_decel_g"] for i in b]
    bound = bounds.lower_bounds_g(kw["scenario"], [i["impact_speed_kmh"] for i in a])
    assert np.all(evaluation.peaks(a) >= bound)
