"""The training package: rollout / plot_episode with a run's normalisation statistics, and the GIF
(train + evaluate through the entry points from another directory: test_install.py; their
--help: test_packages.py)."""

from __future__ import annotations

import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import crash_env
from crash_env_train import enjoy, evaluation, load_policy, runs, train

ROOT = Path(__file__).resolve().parent.parent
SPEEDS = [20.0, 40.0, 60.0]


def test_no_path_hacks_in_the_package():
    for f in (ROOT / "crash_env_train").glob("*.py"):
        text = f.read_text()
        assert "sys.path" not in text and "noqa: E402" not in text and "._seeds" not in text, f.name


def test_comparison_wording():
    assert evaluation.compare_pct(12.34) == "12.3 % lower"
    assert evaluation.compare_pct(-6.2) == "6.2 % higher"


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    """A tiny PPO run on single-1v1, trained under VecNormalize (as the packaged hyperparameters say)."""
    tmp = tmp_path_factory.mktemp("pkgrun")
    return train.train(train.parse_args([
        "--runs", str(tmp / "runs"), "--scenario", "single-1v1", "--n-envs", "8", "--n-timesteps", "2048",
        "--eval-freq", "1024", "--no-progress", "--seed", "3", "--hp", "n_steps=128", "--hp", "batch_size=256",
        "--hp", "n_epochs=2", "--hp", f"eval_speeds_kmh={SPEEDS}",
    ]))


@pytest.fixture(scope="module")
def grid_peaks(run: Path, tmp_path_factory) -> dict[float, float]:
    rep = evaluation.evaluate(run, episodes=2, seed=500, grid=np.array(SPEEDS), out=tmp_path_factory.mktemp("rep"),
                              c_grid_size=3, plots=False, quiet=True)
    pol = rep["results"]["grid"][evaluation.POLICY]
    return dict(zip(pol["speed_kmh"], pol["peaks_g"], strict=True))


def test_rollout_reproduces_evaluate(run: Path, grid_peaks: dict[float, float]):
    model, cfg, norm, path = runs.load_run(run)
    assert cfg["normalize"]["norm_obs"] and norm is not None and path.name == "best_model.zip"
    env = crash_env.TrainCollisionEnv(scenario="single-1v1")
    opts = {"speed_kmh": 40.0}
    ref = grid_peaks[40.0]
    by_folder = crash_env.rollout(env, load_policy(str(run)), options=opts)["info"]["peak_decel_g"]
    by_latest = crash_env.rollout(env, load_policy(run.parent / "latest"), options=opts)["info"]["peak_decel_g"]
    by_object = crash_env.rollout(env, model, options=opts, vecnormalize=norm)["info"]["peak_decel_g"]
    by_path = crash_env.rollout(env, model, options=opts, vecnormalize=run / "vecnormalize_best.pkl")["info"]["peak_decel_g"]
    by_file = crash_env.rollout(env, load_policy(run / "best_model.zip"), options=opts)["info"]["peak_decel_g"]
    for got in (by_folder, by_latest, by_object, by_path, by_file):
        assert got == pytest.approx(ref, rel=1e-6)
    raw = crash_env.rollout(env, model, options=opts)["info"]["peak_decel_g"]  # without statistics: wrong
    assert raw != pytest.approx(ref, rel=1e-6)
    _, runs_ = crash_env.plot_episode(env, load_policy(run), options=opts, compare="passive")
    assert runs_[0]["info"]["peak_decel_g"] == pytest.approx(ref, rel=1e-6)
    import matplotlib.pyplot as plt

    plt.close("all")


def test_final_model_pairs_with_final_statistics(run: Path):
    env = crash_env.TrainCollisionEnv(scenario="single-1v1")
    opts = {"speed_kmh": 40.0}
    model, _, norm, path = runs.load_run(run, "final")
    assert path.name == "model.zip"
    a = crash_env.rollout(env, load_policy(run, which="final"), options=opts)["info"]["peak_decel_g"]
    b = crash_env.rollout(env, model, options=opts, vecnormalize=run / "vecnormalize.pkl")["info"]["peak_decel_g"]
    assert a == b


def test_run_without_its_statistics_is_refused(run: Path, tmp_path: Path):
    broken = tmp_path / "broken"
    shutil.copytree(run, broken, ignore=shutil.ignore_patterns("checkpoints", "eval"))
    (broken / "vecnormalize_best.pkl").unlink()
    env = crash_env.TrainCollisionEnv(scenario="single-1v1")
    with pytest.raises(ValueError, match="normalised observations"):
        load_policy(broken)
    with pytest.raises(ValueError, match="normalised observations"):
        runs.load_run(broken)
    with pytest.raises(ValueError, match="not a run folder"):
        load_policy(tmp_path / "nowhere")
    with pytest.raises(ValueError, match="crash_env_train.load_policy"):
        crash_env.rollout(env, str(run))


def test_gif_frames_and_durations(run: Path, tmp_path: Path, capsys):
    from PIL import Image

    gif = tmp_path / "crash.gif"
    out = enjoy.enjoy(str(run), episodes=1, speed_kmh=40.0, gif=str(gif), compare_passive=False)
    printed = capsys.readouterr().out
    m = re.search(r"wrote .*crash\.gif \((\d+) frames, (\d+) ms each", printed)
    assert m, printed
    reported, each = int(m.group(1)), int(m.group(2))
    steps = round(out[0]["time"] / 0.01)
    every = 4  # 25 fps at 10 ms control steps
    assert each == 40 and reported == math.ceil(steps / every) + 1
    with Image.open(gif) as im:
        assert im.n_frames == reported
        durations = []
        for k in range(im.n_frames):
            im.seek(k)
            durations.append(im.info["duration"])
        frame = np.asarray(im.convert("RGB"))
    assert durations[:-1] == [40] * (reported - 1) and durations[-1] == 40 + enjoy.HOLD_MS
    assert frame.shape[0] > 200  # the env's 200-pixel frame plus the text panel


def test_usage_line_names_the_command_run(monkeypatch):
    import crash_env_train

    monkeypatch.setattr("sys.argv", ["/usr/bin/crash-env-train", "--help"])
    assert crash_env_train.prog("crash_env_train.train") == "crash-env-train"
    monkeypatch.setattr("sys.argv", ["/x/crash_env_train/train.py"])
    assert crash_env_train.prog("crash_env_train.train") == "python -m crash_env_train.train"
