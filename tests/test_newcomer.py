"""What a newcomer trips on in the first hour, each pinned: a policy whose spaces differ from the
env's, ``enjoy --episodes 0``, an evaluation interval longer than the run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

import crash_env


class _Model:
    """Enough of a Stable-Baselines3 model for ``rollout``: its spaces and ``predict``."""

    def __init__(self, env):
        self.observation_space, self.action_space = env.observation_space, env.action_space

    def predict(self, obs, deterministic=True):
        return np.zeros(self.action_space.shape, dtype=np.float32), None

    def get_vec_normalize_env(self):
        return None


def test_rollout_refuses_a_policy_of_other_spaces():
    trained_on = crash_env.TrainCollisionEnv(scenario="single-1v1")
    env = crash_env.TrainCollisionEnv()  # default-2v2: 18 observations, 3 actions
    with pytest.raises(ValueError, match=r"observation Box.*\(10,\).*action Box.*\(1,\).*env's.*\(18,\).*\(3,\)"):
        crash_env.rollout(env, _Model(trained_on))
    assert crash_env.rollout(env, _Model(env))["info"]["peak_decel_g"] > 0  # same spaces run


def test_rollout_refuses_a_loaded_policy_of_other_spaces():
    """A run's policy loaded as a function (``policy_fn``, what loading a run folder gives)
    carries its model's spaces, and rollout checks them."""
    from crash_env_train.runs import policy_fn

    trained_on = crash_env.TrainCollisionEnv(scenario="single-1v1")
    act = policy_fn(_Model(trained_on), None)
    assert act.observation_space == trained_on.observation_space
    with pytest.raises(ValueError, match=r"policy's spaces .*\(10,\).*differ from the env's.*\(18,\)"):
        crash_env.rollout(crash_env.TrainCollisionEnv(), act)


def test_enjoy_refuses_zero_episodes(capsys):
    from crash_env_train import enjoy

    with pytest.raises(SystemExit) as e:
        enjoy.parse_args(["--run", "runs/ppo/latest", "--episodes", "0"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].endswith("error: --episodes 0: must be at least 1")
    with pytest.raises(ValueError, match="episodes = 0"):
        enjoy.enjoy("runs/does/not/matter", episodes=0)


def _config(*argv: str) -> dict:
    from crash_env_train import config, train

    return config.resolve_config(train.parse_args(["--runs", "unused", *argv]))


def test_evaluation_interval_is_cut_to_the_run():
    """An ``eval_freq`` beyond ``n_timesteps`` would never evaluate (no best model, "best eval
    None"); the run is evaluated at its end instead."""
    assert _config("--n-timesteps", "512", "--eval-freq", "1024")["eval_freq"] == 512
    assert _config("--n-timesteps", "4096", "--eval-freq", "1024")["eval_freq"] == 1024


def test_evaluate_says_when_it_scores_the_final_model(tmp_path: Path, monkeypatch, capsys):
    from crash_env_train import evaluate

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yml").write_text(yaml.safe_dump({"algo": "ppo", "task": None, "scenario": "single-1v1",
                                                    "action_mode": "damping"}))
    (run / "model.zip").write_bytes(b"")
    scored = []
    monkeypatch.setattr(evaluate, "evaluate", lambda run, *a, **k: scored.append(run))
    evaluate.main(["--run", str(run)])
    assert "no best_model.zip" in capsys.readouterr().out and scored == [str(run)]


def test_crashworthiness_runs_as_a_module_without_warnings():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-W", "error", "-m", "crash_env.crashworthiness", "--help"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert "usage: python -m crash_env.crashworthiness" in r.stdout
    assert crash_env.crashworthiness.report is not None  # still reached as an attribute of the package


@pytest.mark.parametrize("mode", ["damping", "braking", "both"])
def test_a_scenario_without_dampers_or_brakes_names_no_other_mode(mode):
    """The report's seed cases have neither: the refusal must not send the caller to the other
    mode (which is refused in turn); where the other mode applies it is named."""
    with pytest.raises(crash_env.EnvConfigError, match="no action mode applies") as e:
        crash_env.TrainCollisionEnv(scenario="seed-2v2", action_mode=mode)
    assert "use " not in str(e.value)
    with pytest.raises(crash_env.EnvConfigError, match='no brakes.*use "damping"'):
        crash_env.TrainCollisionEnv(scenario="lumped-unit-semiactive-36", action_mode="both")
    crash_env.TrainCollisionEnv(scenario="lumped-unit-semiactive-36", action_mode="damping")
