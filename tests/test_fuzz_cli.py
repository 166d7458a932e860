"""The commands fail like commands: Hypothesis draws argument lists, hyperparameter files and run
folder contents, and every case, run through the command's ``main`` (one probe process for a
test's cases, ``cli_probe.py``), must end with exit code 0 or 2, no traceback, and no run folder
left behind by a run that never started.

``CRASH_ENV_FUZZ=long`` draws many more cases (the long run; see docs/robustness.md)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from fuzz_cases import LONG, collect
from hypothesis import strategies as st

pytest.importorskip("stable_baselines3")

ROOT = Path(__file__).resolve().parents[1]
PROBE = Path(__file__).with_name("cli_probe.py")
#: Cases per test: (short, long).
EXAMPLES = {"hp": (16, 600), "file": (12, 400), "run": (12, 400)}

#: Hyperparameter keys (real ones, dotted ones, malformed ones) and value texts (YAML that is
#: valid, invalid, hostile or of the wrong type).
HP_KEYS = ["n_steps", "batch_size", "n_epochs", "learning_rate", "gamma", "ent_coef", "clip_range", "policy_kwargs",
           "policy_kwargs.net_arch", "policy_kwargs.activation_fn", "normalize", "eval_speeds_kmh", "early_end",
           "n_envs.x", "torch_threads", "policy", "", "a.b", ".", "target_kl", "gae_lambda"]
VALUE_TEXTS = ["1", "-1", "0", "64", "1e-3", "3E5", "nan", "inf", "-inf", "[1,2", "[1, 2]", "{a: 1}", "[]", "{}",
               "'x'", "relu", "sigmoid", "true", "null", "!!python/object/apply:os.system ['true']",
               "!!binary aGk=", "*a", "&a [1]", "[[64, 64]]", "{pi: [8], vf: [8]}", "lin_3e-4", "lin_x", "10**9",
               "- 1\n- 2", ":", "a: b: c", "\t", "%YAML 1.1", "1_000", "0x10", "[20, 60]"]
FILE_TEXTS = ["", "x", "[1, 2]", "42", "{a: [1,", "&a [*a]", "*undefined", "!!python/object/apply:os.system ['true']",
              "crash_env/TrainCollision-v0: 3", "crash_env/TrainCollision-v0: {damping: [1]}",
              "crash_env/TrainCollision-v0: {damping: {n_steps: x}}",
              "crash_env/TrainCollision-v0: {damping: {n_steps: 16, batch_size: 32, scenarios: 5}}",
              "crash_env/TrainCollision-v0: {damping: {n_steps: 16, batch_size: 32, n_epochs: 1}}",
              "\xff\xfe", "a: 1\na: 2"]
CONFIG_TEXTS = ["", "[]", "42", "algo: ppo", "{algo: nope, scenario: single-1v1, action_mode: damping}",
                "{algo: ppo, scenario: 3, action_mode: damping}", "{algo: ppo, scenario: single-1v1, action_mode: x}",
                "{algo: ppo, scenario: single-1v1, action_mode: damping, env_kwargs: 5}",
                "{algo: ppo, scenario: single-1v1, action_mode: damping, env_kwargs: {max_time: -1}}",
                "{algo: ppo, scenario: no-such-preset, action_mode: damping}",
                "{algo: ppo, scenario: single-1v1, action_mode: damping, normalize: {norm_obs: true}}",
                "{algo: sac, scenario: single-1v1, action_mode: damping, task: crash_env/Nope-v0}", "!!binary aGk="]
MODEL_BYTES = [None, b"", b"not a zip", b"PK\x03\x04garbage"]
RUN_ARGVS = [["evaluate", "--episodes", "1", "--grid", "30", "--c-grid-size", "2", "--no-plots"],
             ["enjoy", "--episodes", "1", "--no-compare"], ["enjoy", "--episodes", "1", "--gif", "/nonexistent/x.gif"],
             ["evaluate", "--which", "final", "--episodes", "1", "--grid", "30", "--no-plots"]]


def run_cases(cases: list[dict]) -> list[dict]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1", CRASH_ENV_PROGRESS="0")
    r = subprocess.run([sys.executable, str(PROBE)], input=json.dumps(cases), capture_output=True, text=True,
                       timeout=3600, env=env, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-4000:]
    return [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]


def check(cases: list[dict], results: list[dict]) -> None:
    assert len(results) == len(cases)
    for case, res in zip(cases, results, strict=True):
        label = f"{case['module']} {case['argv']}"
        assert res["escaped"] is None, f"{label}: an exception escaped main:\n{res['escaped']}"
        assert res["code"] in (0, 2), f"{label}: exit code {res['code']}: {res['stderr']}"
        assert "Traceback" not in res["stderr"], f"{label}: {res['stderr']}"
        if res["code"] == 2:
            lines = [ln for ln in res["stderr"].splitlines() if ln.strip()]
            assert lines and ("error" in lines[-1] or "usage" in lines[0]), f"{label}: {res['stderr']}"


def _train_argv(runs: Path) -> list[str]:
    return ["--scenario", "single-1v1", "--n-envs", "2", "--n-timesteps", "32", "--no-progress",
            "--runs", str(runs), "--hp", "n_steps=16", "--hp", "batch_size=32", "--hp", "n_epochs=1",
            "--hp", "eval_speeds_kmh=[30]"]


@pytest.mark.slow
def test_train_hp_values(tmp_path: Path):
    pairs = collect(st.lists(st.tuples(st.sampled_from(HP_KEYS), st.sampled_from(VALUE_TEXTS)), min_size=1,
                             max_size=3), EXAMPLES["hp"][LONG])
    cases = []
    for k, items in enumerate(pairs):
        argv = _train_argv(tmp_path / f"runs{k}")
        for key, text in items:
            argv += ["--hp", f"{key}={text}"]
        cases.append({"module": "train", "argv": argv})
    results = run_cases(cases)
    check(cases, results)
    for k, res in enumerate(results):
        if res["code"] == 2:  # a run that never started leaves no run folder
            ppo = tmp_path / f"runs{k}" / "ppo"
            assert not ppo.exists() or not any(ppo.iterdir()), (cases[k]["argv"], list(ppo.iterdir()))


@pytest.mark.slow
def test_hyperparameter_files(tmp_path: Path):
    texts = collect(st.one_of(st.sampled_from(FILE_TEXTS), st.text(max_size=40)), EXAMPLES["file"][LONG])
    cases = []
    for k, text in enumerate(texts):
        f = tmp_path / f"hp{k}.yml"
        cases.append({"module": "train", "argv": _train_argv(tmp_path / f"runs{k}") + ["--hyperparams", str(f)],
                      "files": {str(f): text}})
    check(cases, run_cases(cases))


@pytest.mark.slow
def test_tampered_run_folders(tmp_path: Path):
    drawn = collect(st.tuples(st.sampled_from(CONFIG_TEXTS), st.sampled_from(MODEL_BYTES), st.booleans(),
                              st.sampled_from(RUN_ARGVS), st.sampled_from(["", "model.zip", "model.zip.zip"])),
                    EXAMPLES["run"][LONG])
    cases = []
    for k, (config, model, stats, argv, target) in enumerate(drawn):
        run = tmp_path / f"run{k}"
        files = {str(run / "config.yml"): config}
        if model is not None:
            files[str(run / "model.zip")] = list(model)
        if stats:
            files[str(run / "vecnormalize.pkl")] = list(b"garbage")
        module, *rest = argv
        cases.append({"module": module, "argv": ["--run", str(run / target) if target else str(run), *rest],
                      "files": files})
    check(cases, run_cases(cases))


# --- the cases that once printed tracebacks, one by one ------------------------------------------

def _one_line_exit_2(capsys, main, argv: list[str], *fragments: str) -> str:
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    for f in fragments:
        assert f in err, err
    return err


@pytest.mark.parametrize("hp, fragment", [
    ("n_envs.x=1", "n_envs"), ("policy_kwargs=[1,2", "--hp policy_kwargs"),
    ("policy_kwargs=!!python/object/apply:os.system ['true']", "--hp policy_kwargs"), ("noequals", "key=value"),
])
def test_bad_hp_values_are_one_line(hp: str, fragment: str, tmp_path: Path, capsys):
    from crash_env_train import train

    _one_line_exit_2(capsys, train.main, ["--runs", str(tmp_path / "runs"), "--hp", hp], fragment)
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("text, fragment", [
    ("crash_env/TrainCollision-v0: {damping: [1,", "not valid YAML"), ("x: *nowhere", "not valid YAML"),
    ("42", "a mapping of env ids"), ("", "no entry for env id"),
])
def test_bad_hyperparameter_files_are_one_line(text: str, fragment: str, tmp_path: Path, capsys):
    from crash_env_train import train

    f = tmp_path / "hp.yml"
    f.write_text(text)
    _one_line_exit_2(capsys, train.main, ["--runs", str(tmp_path / "runs"), "--hyperparams", str(f)], fragment)
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("config, target, fragment", [
    ("- a\n- b\n", "", "a run config is a mapping"), ("", "", "a run config is a mapping"),
    ("{algo: nope, scenario: single-1v1, action_mode: damping}", "", "algo = 'nope'"),
    ("{algo: ppo, scenario: single-1v1, action_mode: damping}", "", "no model file"),
    ("{algo: ppo, scenario: single-1v1, action_mode: damping}", "model.zip.zip", "not a run folder"),
])
def test_tampered_run_folders_are_one_line(config: str, target: str, fragment: str, tmp_path: Path, capsys):
    from crash_env_train import evaluate

    (tmp_path / "config.yml").write_text(config)
    _one_line_exit_2(capsys, evaluate.main, ["--run", str(tmp_path / target)], fragment)


@pytest.mark.parametrize("gif, fragment", [("/nonexistent/dir/x.gif", "does not exist"), ("out.mp4", "end in .gif")])
def test_enjoy_checks_the_gif_path_before_any_episode(gif: str, fragment: str, tmp_path: Path, capsys, monkeypatch):
    from crash_env_train import enjoy

    def no_run(*_a, **_k):
        raise AssertionError("the run was loaded before the GIF path was checked")

    monkeypatch.setattr(enjoy, "load_run", no_run)
    _one_line_exit_2(capsys, enjoy.main, ["--run", str(tmp_path), "--gif", gif], fragment)
