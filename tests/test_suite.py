"""Tasks in training: ``train --task`` (config from the task, model selection off the evaluation
grid), the task report against the reference controllers (``crash_env_train.scores``), the suite's
leaderboard and its targets, and that the hyperparameter and suite files cover every task.
Training runs are tiny (2048 steps); the whole file takes well under a minute."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("stable_baselines3")

from crash_env.tasks import TASKS, task
from crash_env_train import config, evaluate, reference, scores, suite, train

T1 = task("Damping1v1-v0")
#: A tiny PPO run: 2048 steps, 8 envs, two evaluations.
TINY = ["--n-envs", "8", "--n-timesteps", "2048", "--eval-freq", "1024", "--hp", "n_steps=128",
        "--hp", "batch_size=256", "--hp", "n_epochs=2"]


def _ref(t, oracle: np.ndarray, **others: np.ndarray) -> dict:
    """A synthetic reference entry of task ``t``: the passive dampers at 3x the oracle, plus ``others``."""
    ctrl = {reference.PASSIVE: 3.0 * oracle, reference.ORACLE: oracle, **others}
    p, o = ctrl[reference.PASSIVE].mean(), oracle.mean()
    return {"status": "ok", "task": t.id, "date": "2026-01-01",
            "controllers": {k: {"mean_g": float(v.mean()), "peaks_g": [float(x) for x in v],
                                "normalised_score": reference.normalised_score(p, v.mean(), o)}
                            for k, v in ctrl.items()}}


# --- compare / check_spaces (no training) ---------------------------------------------------


def test_compare_normalised_score_ratios_and_episodes_below_oracle():
    """compare: score 0 at the passive peaks, 1 at the oracle's; ratio figures and counts per episode."""
    n, n_grid = len(T1.eval_set()), len(T1.eval_speeds_kmh)
    oracle = np.linspace(2.0, 6.0, n)
    ref = _ref(T1, oracle)
    passive = np.asarray(ref["controllers"][reference.PASSIVE]["peaks_g"])

    at_passive = scores.compare(T1, passive, ref)["policy"]
    assert at_passive["normalised_score"] == pytest.approx(0.0)
    assert at_passive["ratio_to_oracle_mean"] == pytest.approx(3.0)
    at_oracle = scores.compare(T1, oracle.copy(), ref)["policy"]
    assert at_oracle["normalised_score"] == pytest.approx(1.0)
    assert at_oracle["ratio_to_oracle_mean"] == pytest.approx(1.0) and at_oracle["episodes_below_oracle"] == 0

    pol = 1.1 * oracle
    pol[5] = 1.5 * oracle[5]  # the grid's worst, at its 6th speed
    pol[n_grid] = 2.0 * oracle[n_grid]  # worse still, but a random episode: not on the grid
    pol[[3, n_grid + 2, n - 1]] = 0.9 * oracle[[3, n_grid + 2, n - 1]]  # below the oracle
    rep = scores.compare(T1, pol, ref)
    p = rep["policy"]
    assert rep["task"] == T1.id and rep["episodes"] == n and len(p["peaks_g"]) == n
    assert p["mean_g"] == pytest.approx(pol.mean())
    assert p["normalised_score"] == pytest.approx((3 * oracle.mean() - pol.mean()) / (2 * oracle.mean()))
    assert p["ratio_to_oracle_mean"] == pytest.approx(np.mean(pol / oracle))
    assert p["over_oracle"] == pytest.approx(pol.mean() / oracle.mean()) != pytest.approx(p["ratio_to_oracle_mean"])
    assert p["ratio_to_oracle_grid_worst"] == pytest.approx(1.5)
    assert p["ratio_to_oracle_grid_worst_kmh"] == T1.eval_speeds_kmh[5] == 32.5
    assert p["episodes_below_oracle"] == 3
    assert set(rep["reference"]) == {reference.PASSIVE, reference.ORACLE}
    assert rep["reference"][reference.PASSIVE]["ratio_to_oracle_grid_worst"] == pytest.approx(3.0)
    assert rep["reference_date"] == "2026-01-01"
    md = scores.markdown(rep, "t")
    assert "| **policy** |" in md and "worst on the grid 1.500 at 32.5 km/h" in md and "3 of 41" in md


@pytest.mark.parametrize("ref", [None, {"status": "missing", "task": T1.id}], ids=["none", "missing"])
def test_compare_without_reference_data(ref):
    """compare: no reference entry (or one not generated) gives reference None and only the mean."""
    pol = np.full(len(T1.eval_set()), 4.0)
    rep = scores.compare(T1, pol, ref)
    assert rep["reference"] is None
    assert rep["policy"]["mean_g"] == 4.0 and "normalised_score" not in rep["policy"]
    assert "(no reference data for this task)" in scores.markdown(rep, "t")


def test_check_spaces():
    """check_spaces accepts the policy's own task and refuses one with other observations/actions."""
    scores.check_spaces(dict(T1.kwargs), T1)
    with pytest.raises(ValueError, match="Damping2v2-v0.*differs"):
        scores.check_spaces(dict(T1.kwargs), task("Damping2v2-v0"))
    with pytest.raises(ValueError, match="differs"):  # same observations, other action size
        scores.check_spaces(dict(task("Damping2v2-v0").kwargs), task("Braking2v2-v0"))


# --- train --task: the resolved config -------------------------------------------------------


def _cfg(*argv: str) -> dict:
    return config.resolve_config(train.parse_args(list(argv)))


def test_task_fixes_the_env_and_records_itself():
    """--task sets scenario, action mode and speed range from the task, its hyperparameter entry, cfg['task']."""
    cfg = _cfg("--task", "Damping1v1-v0")
    assert cfg["task"] == cfg["env_id"] == T1.id
    assert (cfg["scenario"], cfg["action_mode"]) == ("single-1v1", "damping")
    assert cfg["env_kwargs"] == {"speed_range_kmh": [20.0, 60.0]}
    assert cfg["env_config"]["speed_range_kmh"] == [20.0, 60.0]
    assert cfg["n_timesteps"] == 2_400_000  # the task's own entry, not the configurable env's 600 k for single-1v1
    assert config.env_label(cfg) == "Damping1v1-v0"
    assert _cfg("--task", "crash_env/Damping1v1-v0")["task"] == T1.id
    en = _cfg("--task", "DampingEN15227-v0")
    assert en["env_kwargs"] == {"speed_range_kmh": [25.0, 45.0], "max_time": 0.8}
    assert en["env_config"]["max_time"] == 0.8
    # No entry under the task's id (td3.yml): the configurable env's entry for the action mode.
    td3 = _cfg("--task", "Damping1v1-v0", "--algo", "td3")
    assert td3["task"] == T1.id and td3["noise_type"] == "normal" and td3["hyperparams"]["tau"] == 0.005


@pytest.mark.parametrize("task_id", sorted(TASKS))
@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_model_selection_never_sees_an_evaluation_speed(task_id, algo):
    """A task run selects its model on the midpoints of the task's grid, inside the task's speed range."""
    t = TASKS[task_id]
    cfg = _cfg("--task", task_id, "--algo", algo)
    grid = np.asarray(t.eval_speeds_kmh)
    assert cfg["eval_speeds_kmh"] == config.training_grid(t) == pytest.approx((grid[1:] + grid[:-1]) / 2)
    assert not set(cfg["eval_speeds_kmh"]) & set(t.eval_speeds_kmh)
    lo, hi = t.kwargs["speed_range_kmh"]
    assert all(lo < v < hi for v in cfg["eval_speeds_kmh"])


def test_task_eval_speeds_can_still_be_overridden():
    """--hp eval_speeds_kmh=[...] still sets a task run's selection speeds."""
    assert _cfg("--task", "Damping1v1-v0", "--hp", "eval_speeds_kmh=[31, 49]")["eval_speeds_kmh"] == [31.0, 49.0]


@pytest.mark.parametrize("extra", [["--speed-range", "20", "40"], ["--max-time", "2"]], ids=["speed-range", "max-time"])
def test_task_refuses_speed_range_and_max_time(extra):
    """--task with --speed-range or --max-time exits with an error naming both."""
    with pytest.raises(ValueError, match="--task fixes.*--speed-range / --max-time"):
        _cfg("--task", "Damping1v1-v0", *extra)


@pytest.mark.parametrize("extra", [["--scenario", "single-1v1"], ["--action-mode", "braking"]],
                         ids=["scenario", "action-mode"])
def test_task_refuses_scenario_and_action_mode(extra):
    """--task with --scenario or --action-mode exits rather than ignoring them."""
    with pytest.raises(ValueError, match="--task fixes the scenario and the action mode"):
        _cfg("--task", "Damping1v1-v0", *extra)


def test_without_task_the_defaults_apply():
    cfg = _cfg()
    assert (cfg["scenario"], cfg["action_mode"]) == (config.DEFAULT_SCENARIO, "damping") and cfg["task"] is None


def test_unknown_task_names_the_valid_ones():
    """An unknown --task exits with a message listing every task id."""
    with pytest.raises(ValueError) as e:
        _cfg("--task", "Nope-v0")
    msg = str(e.value)
    assert msg.startswith("--task: ") and "Nope-v0" in msg
    assert all(tid in msg for tid in TASKS)


# --- a tiny real task run, evaluated on its task -----------------------------------------------


@pytest.fixture(scope="module")
def task_run(tmp_path_factory) -> Path:
    """A 2048-step PPO run on Damping1v1-v0."""
    tmp = tmp_path_factory.mktemp("taskrun")
    return train.train(train.parse_args(["--task", "Damping1v1-v0", "--runs", str(tmp / "runs"), "--no-progress",
                                         "--seed", "4", *TINY]))


@pytest.mark.slow
def test_task_run_records_its_task(task_run: Path):
    """The run folder is named after the task; config.yml holds the task and the midpoint selection speeds."""
    assert task_run.name == "Damping1v1-v0_1"
    cfg = yaml.safe_load((task_run / "config.yml").read_text())
    assert cfg["task"] == T1.id and cfg["scenario"] == "single-1v1" and cfg["seed"] == 4
    assert cfg["eval_speeds_kmh"] == config.training_grid(T1)
    ev = np.load(task_run / "eval" / "evaluations.npz")
    assert ev["results"].shape[1] == len(T1.eval_speeds_kmh) - 1


@pytest.mark.slow
def test_evaluate_writes_the_task_report(task_run: Path):
    """evaluate --run on a task run writes task_report.* over the task's whole evaluation set, beside the references."""
    evaluate.main(["--run", str(task_run)])
    rep = json.loads((task_run / "task_report.json").read_text())
    n = len(T1.eval_set())
    assert n == 41 and rep["episodes"] == n and len(rep["policy"]["peaks_g"]) == n
    assert rep["task"] == T1.id and rep["trained_on"] == T1.id and rep["algo"] == "ppo" and rep["seed"] == 4
    assert {reference.PASSIVE, reference.ORACLE} <= set(rep["reference"])
    assert rep["reference"][reference.ORACLE]["normalised_score"] == pytest.approx(1.0)
    p = rep["policy"]
    assert p["mean_g"] == pytest.approx(np.mean(p["peaks_g"])) and np.isfinite(p["normalised_score"])
    assert p["ratio_to_oracle_grid_worst_kmh"] in T1.eval_speeds_kmh
    # The report's figures are compare() on its peaks against the shipped reference data.
    ref = reference.load()["tasks"][T1.id]
    again = scores.compare(T1, np.asarray(p["peaks_g"]), ref)["policy"]
    assert set(again) == set(p) and all(again[k] == pytest.approx(p[k]) for k in p)
    assert "| **policy** |" in (task_run / "task_report.md").read_text()
    assert (task_run / "task_peak_vs_speed.png").stat().st_size > 0
    assert not (task_run / "report.json").exists(), "a task run gets the task report, not the classic one"


def _exits_with(capsys, main, argv: list[str], text: str) -> None:
    """``main(argv)`` exits with code 2 and one line on stderr naming ``text``."""
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and text in err and err.count("\n") == 1 and "Traceback" not in err, err


@pytest.mark.slow
def test_evaluate_refuses_a_task_with_other_spaces(task_run: Path, tmp_path: Path, capsys):
    """evaluate --task onto a task whose observation/action spaces differ exits, writing nothing."""
    _exits_with(capsys, evaluate.main, ["--run", str(task_run), "--task", "Damping2v2-v0", "--out", str(tmp_path)],
                "Damping2v2-v0")
    assert not list(tmp_path.iterdir())


# --- the suite ----------------------------------------------------------------------------------


def _suite(out: Path, *extra: str, seeds: tuple[str, ...] = ("0", "1")) -> dict:
    """The suite on Damping1v1-v0 with tiny runs; the shipped oracle is left as it is unless
    ``--reference`` names another file."""
    train_args = [f"--train-arg={a}={b}" for a, b in zip(TINY[::2], TINY[1::2], strict=True)]
    keep = [] if "--reference" in extra else ["--keep-oracle"]
    assert suite.main(["--tasks", "Damping1v1-v0", "--algos", "ppo", "--seeds", *seeds, "--jobs", "2",
                       "--out", str(out), *train_args, *keep, *extra]) == 0
    return json.loads((out / "leaderboard.json").read_text())


@pytest.mark.slow
def test_suite_trains_and_scores_the_policy_search(tmp_path: Path):
    """The suite runs the policy search like an algorithm: its runs get task reports and their own
    leaderboard rows."""
    out = tmp_path / "suite"
    tiny = [f"--search-arg={a}" for a in ("--generations=2", "--popsize=4", "--episodes=2",
                                          "--validation-episodes=4", "--eval-every=1")]
    assert suite.main(["--tasks", "Braking2v2-v0", "--algos", "search", "--seeds", "0", "--out", str(out),
                       "--keep-oracle", *tiny]) == 0
    board = json.loads((out / "leaderboard.json").read_text())
    a = board["tasks"]["Braking2v2-v0"]["algos"]["search"]
    assert a["seeds"] == [0] and 1.0 <= a["over_oracle"]["mean"] < 1.5 and "met" in a["target"]
    assert "| Braking2v2-v0 | **SEARCH** (1 seeds) |" in (out / "leaderboard.md").read_text()


@pytest.mark.slow
def test_suite_improves_the_oracle_where_a_run_beats_it(tmp_path: Path, two_seed_suite: Path):
    """At the end of the suite the oracle is improved around every run that beats it on an
    episode, the data file's version goes up, and the runs are scored again: none below the oracle."""
    data = json.loads(reference.REFERENCE_FILE.read_text())
    entry = data["tasks"][T1.id]
    k = len(T1.eval_speeds_kmh) - 1  # the 60 km/h grid episode: any damping policy beats the passive dampers
    raised = np.asarray(entry["controllers"][reference.ORACLE]["peaks_g"], dtype=float)
    raised[k] = entry["controllers"][reference.PASSIVE]["peaks_g"][k]  # an oracle no better than passive there
    reference._set_oracle(entry, raised)
    ref = tmp_path / "ref.json"
    ref.write_text(json.dumps(data))
    # The seed-0 run of the two-seed suite, reused by this suite as its own (nothing is trained).
    seed0 = "ppo_Damping1v1-v0_seed0"
    shutil.copytree(two_seed_suite / "runs" / seed0, tmp_path / "suite" / "runs" / seed0)
    _suite(tmp_path / "suite", "--reference", str(ref), seeds=("0",))
    new = reference.load(ref)
    assert new["version"] == data["version"] + 1
    (d,) = _run_dirs(tmp_path / "suite")
    rep = json.loads((d / "task_report.json").read_text())
    got = new["tasks"][T1.id]["controllers"][reference.ORACLE]["peaks_g"][k]
    assert got < raised[k] and got <= rep["policy"]["peaks_g"][k] + 1e-6
    assert rep["policy"]["episodes_below_oracle"] == 0
    assert new["tasks"][T1.id]["oracle_improvements"][-1]["command"].startswith("python -m crash_env_train.suite")


def _run_dirs(out: Path) -> list[Path]:
    return sorted((out / "runs").glob("*/ppo/Damping1v1-v0_*"))


@pytest.fixture(scope="module")
def two_seed_suite(tmp_path_factory) -> Path:
    """The suite's folder after two seeds of PPO were trained in slots on Damping1v1-v0."""
    out = tmp_path_factory.mktemp("two_seeds") / "suite"
    _suite(out)
    return out


@pytest.mark.slow
def test_suite_end_to_end_reuse_and_missing_reference(two_seed_suite: Path, tmp_path: Path):
    """Suite: two seeds trained in slots, the leaderboard, runs reused, a task without reference data marked."""
    out = two_seed_suite
    board = json.loads((out / "leaderboard.json").read_text())
    dirs = _run_dirs(out)
    assert [d.parent.parent.name for d in dirs] == ["ppo_Damping1v1-v0_seed0", "ppo_Damping1v1-v0_seed1"]
    assert [yaml.safe_load((d / "config.yml").read_text())["seed"] for d in dirs] == [0, 1]
    assert all((d / "task_report.json").exists() for d in dirs)
    e = board["tasks"]["Damping1v1-v0"]
    assert e["kind"] == "damping" and e["reference_status"] == "ok"
    assert {reference.PASSIVE, reference.ORACLE} <= set(e["reference"])
    a = e["algos"]["ppo"]
    assert a["seeds"] == [0, 1] and len(a["runs"]) == 2
    peaks = [json.loads((d / "task_report.json").read_text())["policy"]["mean_g"] for d in dirs]
    assert a["mean_peak_g"]["mean"] == pytest.approx(np.mean(peaks))
    assert a["mean_peak_g"]["std"] == pytest.approx(np.std(peaks, ddof=1)) and a["mean_peak_g"]["std"] >= 0
    for key in ("normalised_score", "ratio_to_oracle_mean", "ratio_to_oracle_grid_worst"):
        assert a[key]["std"] >= 0 and a[key]["min"] <= a[key]["mean"] <= a[key]["max"]
    assert "<= 1.03" in a["target"]["rule"] and isinstance(a["target"]["met"], bool)
    assert a["target"]["met"] is False, "2048 steps do not reach the oracle"
    assert board["seeds"] == [0, 1] and board["command"].startswith("python -m crash_env_train.suite ")
    md = (out / "leaderboard.md").read_text()
    assert "| Damping1v1-v0 | **PPO** (2 seeds) |" in md and "| Damping1v1-v0 | oracle |" in md and "missed" in md

    # Again: the finished runs are reused, nothing is trained.
    logs = {d: (d.parent.parent / "train.log").stat().st_mtime_ns for d in dirs}
    assert _suite(out)["tasks"] == board["tasks"]
    assert _run_dirs(out) == dirs
    assert {d: (d.parent.parent / "train.log").stat().st_mtime_ns for d in dirs} == logs
    (out / "leaderboard.json").unlink()
    assert _suite(out, "--leaderboard-only")["tasks"] == board["tasks"]
    assert _run_dirs(out) == dirs

    # Reference data not generated for the task: the leaderboard says so rather than scoring.
    data = reference.load()
    data["tasks"][T1.id] = {"status": "missing", "task": T1.id}
    ref_file = tmp_path / "ref.json"
    ref_file.write_text(json.dumps(data))
    e = _suite(out, "--leaderboard-only", "--reference", str(ref_file))["tasks"]["Damping1v1-v0"]
    assert e["reference_status"] == "missing" and "reference" not in e
    a = e["algos"]["ppo"]
    assert a["target"] == {"status": "no reference data"} and "normalised_score" not in a
    assert a["mean_peak_g"] == board["tasks"]["Damping1v1-v0"]["algos"]["ppo"]["mean_peak_g"]
    row = [r for r in (out / "leaderboard.md").read_text().splitlines() if "**PPO**" in r]
    assert len(row) == 1 and "no reference data" in row[0]


def test_suite_refuses_a_task_outside_it(tmp_path: Path, capsys):
    """--tasks naming a task that the suite file does not list exits with the list."""
    _exits_with(capsys, suite.main, ["--tasks", "Nope-v0", "--out", str(tmp_path), "--leaderboard-only"], "Nope-v0")


def _fake_run(root: Path, algo: str, t, seed: int, peaks: np.ndarray, ref: dict) -> None:
    """A finished run folder of the suite, without training: config, summary and task report."""
    d = root / f"{algo}_{t.name}_seed{seed}" / algo / f"{t.name}_1"
    d.mkdir(parents=True)
    (d / "config.yml").write_text(yaml.safe_dump({"algo": algo, "task": t.id, "seed": seed}))
    (d / "train_summary.json").write_text(json.dumps({"wall_time_s": 10.0 + seed}))
    rep = scores.compare(t, np.asarray(peaks, dtype=float), ref) | {"run": str(d), "algo": algo, "seed": seed}
    (d / "task_report.json").write_text(json.dumps(rep))


def test_leaderboard_targets_per_task_kind(tmp_path: Path):
    """Targets: damping mean and worst grid ratio, braking mean ratio, both vs the braking refs and damping policy."""
    dmp, brk, both = task("Damping2v2-v0"), task("Braking2v2-v0"), task("Both2v2-v0")
    D, B, X = dmp.name, brk.name, both.name
    n, n_grid = len(dmp.eval_set()), len(dmp.eval_speeds_kmh)
    oracle = np.full(n, 2.0)
    refs = {dmp.id: _ref(dmp, oracle), brk.id: _ref(brk, oracle),
            both.id: _ref(both, oracle, **{reference.BRAKING: np.full(n, 3.0),
                                           reference.BRAKING_FIXED: np.full(n, 2.5)})}
    data = reference.load()
    data["tasks"].update(refs)
    ref_file = tmp_path / "ref.json"
    ref_file.write_text(json.dumps(data))

    def board(peaks: dict) -> dict:
        root = tmp_path / f"b{len(list(tmp_path.iterdir()))}"
        for (name, algo, s), p in peaks.items():
            _fake_run(root, algo, task(name), s, p, refs[task(name).id])
        spec = {"seeds": [0, 1], "tasks": {"Damping2v2-v0": ["ppo", "sac"], "Braking2v2-v0": ["ppo"],
                                           "Both2v2-v0": ["ppo", "sac"]}}
        b = suite.leaderboard(root, spec, ref_file)
        suite.markdown(b)  # renders every verdict
        return b["tasks"]

    spike = np.full(n, 1.02 * 2.0)
    spike[7] = 1.10 * 2.0  # one grid speed above 1.08
    good_both = np.full(n, 1.01 * 2.0)
    bad_both = good_both.copy()
    bad_both[:3] = 1.05 * 2.0  # above the damping policy at 3 grid speeds
    tasks = board({
        (D, "ppo", 0): np.full(n, 2.04), (D, "ppo", 1): np.full(n, 2.04),  # ratio 1.02: met
        (D, "sac", 0): spike, (D, "sac", 1): spike,  # mean 1.022 but a grid speed at 1.10: missed
        (B, "ppo", 0): np.full(n, 2.02), (B, "ppo", 1): np.full(n, 2.04),  # mean ratio 1.015: met
        (X, "ppo", 0): good_both, (X, "ppo", 1): good_both,
        (X, "sac", 0): bad_both,  # one seed only
    })
    assert tasks["Damping2v2-v0"]["algos"]["ppo"]["target"]["met"] is True
    sac = tasks["Damping2v2-v0"]["algos"]["sac"]
    assert sac["ratio_to_oracle_mean"]["mean"] <= 1.03 and sac["target"]["met"] is False
    b = tasks["Braking2v2-v0"]["algos"]["ppo"]
    assert b["ratio_to_oracle_mean"]["mean"] == pytest.approx(1.015) and b["target"]["met"] is True
    assert b["ratio_to_oracle_mean"]["std"] == pytest.approx(np.std([1.01, 1.02], ddof=1))
    bp = tasks["Both2v2-v0"]["algos"]["ppo"]["target"]
    assert bp["met"] is True and bp["beats_braking_and_fixed"] is True
    assert bp["grid_speeds_below_damping_policy"] == bp["grid_speeds"] == n_grid
    bs = tasks["Both2v2-v0"]["algos"]["sac"]
    assert bs["seeds"] == [0] and bs["mean_peak_g"]["std"] == 0.0
    assert bs["target"]["met"] is False and bs["target"]["grid_speeds_below_damping_policy"] == n_grid - 3

    # Braking mean ratio 1.03: missed; a both policy not below full braking + best fixed (2.5 g): missed.
    tasks = board({(B, "ppo", 0): np.full(n, 2.06), (B, "ppo", 1): np.full(n, 2.06),
                   (D, "ppo", 0): np.full(n, 2.6), (X, "ppo", 0): np.full(n, 2.55)})
    assert tasks["Braking2v2-v0"]["algos"]["ppo"]["target"]["met"] is False
    bp = tasks["Both2v2-v0"]["algos"]["ppo"]["target"]
    assert bp["beats_braking_and_fixed"] is False and bp["grid_speeds_below_damping_policy"] == n_grid
    assert bp["met"] is False
    # No damping-only policy of that algorithm: the comparison is unknown, the target not met.
    tasks = board({(X, "sac", 0): good_both})
    assert tasks["Both2v2-v0"]["algos"]["sac"]["target"]["grid_speeds_below_damping_policy"] is None
    assert tasks["Both2v2-v0"]["algos"]["sac"]["target"]["met"] is False
    assert "sac" not in tasks["Damping2v2-v0"]["algos"]


def test_rescore_equals_a_leaderboard_built_against_the_new_reference(tmp_path: Path):
    """--rescore: a board scored against one oracle, rescored against a lower one, gives the
    normalised scores and mean / oracle's mean of a board built against the lower one."""
    t = task("Damping2v2-v0")
    n = len(t.eval_set())
    rng = np.random.default_rng(0)
    peaks = {s: 2.0 + rng.uniform(0.0, 0.5, n) for s in (0, 1, 2)}
    spec = {"seeds": [0, 1, 2], "tasks": {t.name: ["ppo"]}}
    boards = {}
    for label, orc in (("old", np.full(n, 2.0)), ("new", np.linspace(1.6, 1.9, n))):
        ref = _ref(t, orc)
        ref["controllers"][reference.PASSIVE] = {"mean_g": 6.0, "peaks_g": [6.0] * n, "normalised_score": 0.0}
        ref["controllers"][reference.ORACLE]["normalised_score"] = 1.0
        data = reference.load()
        data["tasks"][t.id] = ref
        (tmp_path / f"{label}.json").write_text(json.dumps(data))
        root = tmp_path / label
        for s, p in peaks.items():
            _fake_run(root, "ppo", t, s, p, ref)
        boards[label] = suite.leaderboard(root, spec, tmp_path / f"{label}.json")
    new_refs = reference.load(tmp_path / "new.json")["tasks"]
    got = suite.rescore(boards["old"], new_refs)[t.name]["ppo"]
    want = boards["new"]["tasks"][t.name]["algos"]["ppo"]
    assert boards["old"]["tasks"][t.name]["algos"]["ppo"]["normalised_score"]["mean"] != \
        pytest.approx(want["normalised_score"]["mean"])
    for k in ("normalised_score", "over_oracle"):
        assert got[k] == pytest.approx(want[k]), k
    (tmp_path / "board.json").write_text(json.dumps(boards["old"]))
    table = suite.rescore_markdown(boards["old"], new_refs)
    assert f"{want['normalised_score']['mean']:.3f} ± {want['normalised_score']['std']:.3f}" in table
    assert suite.main(["--rescore", str(tmp_path / "board.json"), "--reference", str(tmp_path / "new.json")]) == 0


# --- the files cover every task ------------------------------------------------------------------


def test_hyperparams_and_suite_cover_every_task():
    """ppo.yml has every task under its id and action mode, sac.yml every damping task; suite.yml lists all."""
    ppo = yaml.safe_load(config.hyperparams_file("ppo").read_text())
    sac = yaml.safe_load(config.hyperparams_file("sac").read_text())
    spec = suite.load_suite()
    names = {task(n).id for n in spec["tasks"]}
    assert names == set(TASKS), f"suite.yml misses {set(TASKS) - names}"
    for tid, t in TASKS.items():
        assert t.action_mode in ppo.get(tid, {}), f"ppo.yml: no {t.action_mode} entry for {tid}"
        algos = spec["tasks"].get(t.name) or spec["tasks"].get(tid)
        assert "ppo" in algos, tid
        if t.action_mode == "damping":
            assert "damping" in sac.get(tid, {}), f"sac.yml: no damping entry for {tid}"
    assert [int(s) for s in spec["seeds"]] and len(set(spec["seeds"])) == len(spec["seeds"])


# --- generalisation -----------------------------------------------------------------------------


def test_variants_change_one_thing():
    """A speed variant changes only the speed range and grid; a mass variant scales every mass and nothing else."""
    from crash_env_train import generalise

    t = task("Damping2v2-v0")
    v = generalise.speed_variant(t, 60.0, 80.0, n_grid=5, n_random=2)
    assert v.kwargs == t.kwargs | {"speed_range_kmh": (60.0, 80.0)}
    assert v.eval_speeds_kmh == (60.0, 65.0, 70.0, 75.0, 80.0) and len(v.eval_set()) == 7
    m = generalise.mass_variant(t, 1.25)
    import crash_env

    a, b = crash_env.as_scenario(t.kwargs["scenario"]).to_dict(), m.kwargs["scenario"]
    for ta, tb in zip(a["trains"], b["trains"], strict=True):
        for ca, cb in zip(ta["carriages"], tb["carriages"], strict=True):
            assert cb["mass"] == pytest.approx(1.25 * ca["mass"])
            assert {k: x for k, x in cb.items() if k != "mass"} == {k: x for k, x in ca.items() if k != "mass"}
    assert b["contact"] == a["contact"] and m.kwargs["speed_range_kmh"] == t.kwargs["speed_range_kmh"]
    assert [g.id for g in generalise.default_variants(t)][1].endswith("@ 60-80 km/h")


@pytest.mark.slow
def test_generalise_scores_a_run_on_a_variant(task_run: Path, tmp_path: Path):
    """generalise() scores the policy against the variant's own references and oracle, which is never above them."""
    from crash_env_train import generalise

    v = generalise.speed_variant(T1, 60.0, 70.0, n_grid=3, n_random=1)
    res = generalise.generalise(task_run, budget_factor=0.01, out=tmp_path, variants=[v], quiet=True)
    (row,) = res["variants"]
    ref = row["reference"]
    assert row["episodes"] == 4 and len(row["policy"]["peaks_g"]) == 4
    assert ref[reference.ORACLE]["mean_g"] <= min(e["mean_g"] for k, e in ref.items() if k != reference.BOUND) + 1e-9
    assert ref[reference.PASSIVE]["normalised_score"] == 0.0
    # The variant's oracle is improved around the policy wherever the policy beat it.
    assert row["oracle_improved_episodes"] >= 0 and row["policy"]["episodes_below_oracle"] == 0
    assert (tmp_path / "generalisation.md").read_text().count("| Damping1v1-v0 @ 60-70 km/h |") == 1
    assert json.loads((tmp_path / "generalisation.json").read_text())["variants"][0]["variant"] == v.id


@pytest.mark.slow
def test_evaluate_unknown_task_exits(task_run: Path, capsys):
    """evaluate --task with an unknown task exits with the list of tasks, not a traceback."""
    _exits_with(capsys, evaluate.main, ["--run", str(task_run), "--task", "Nope-v0", "--no-plots"], "Damping1v1-v0")


# --- the crashworthiness task judged by EN 15227 --------------------------------------------------


def test_en15227_judges_replayed_episodes():
    """Each controller's episode replayed by simulate() has the env's peak, and the verdict follows the mean deceleration."""
    from crash_env_train import en15227

    res = en15227.en15227(None, speeds=[30.0], budget_factor=0.005, quiet=True)
    rows = {r["controller"]: r for r in res["rows"]}
    assert {reference.PASSIVE, reference.ORACLE} <= set(rows)
    for r in rows.values():
        assert r["speed_kmh"] == 30.0 and r["impact_window_s"][1] > r["impact_window_s"][0]
        assert r["passes"] == all(abs(m) <= res["limit_g"] for m in r["mean_decel_g"])
        assert r["worst_mean_decel_g"] == pytest.approx(max(abs(m) for m in r["mean_decel_g"]))
    # The oracle replays every constant damping, passive included, so it is never above it.
    assert rows[reference.ORACLE]["peak_decel_g"] <= rows[reference.PASSIVE]["peak_decel_g"] + 1e-9
    assert "| 30 | oracle |" in en15227.markdown(res)
