"""The reference data's version: it numbers the reference peaks (every change of a peak, an
oracle pass above all, is a new version), the shipped file's digest matches its peaks, and every
report scored against the file names the version."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import yaml

from crash_env.tasks import task
from crash_env_train import reference

ROOT = Path(__file__).resolve().parents[1]
T1 = task("Damping1v1-v0")


def test_shipped_file_numbers_its_peaks():
    """A peak changed without a new version (e.g. edited by hand) fails here."""
    data = reference.load()
    assert isinstance(data["version"], int) and data["version"] >= 10
    assert data[reference.DIGEST_KEY] == reference.peaks_digest(data), (
        "the reference peaks changed without a new version: write the file with crash_env_train.reference "
        "(its _write bumps the version) or bump 'version' and the digest together")


def test_docs_state_the_files_version():
    text = (ROOT / "docs" / "tasks.md").read_text(encoding="utf-8")
    assert re.findall(r"Current reference data version: (\d+)\.", text) == [str(reference.load()["version"])]


def test_changing_a_peak_is_a_new_version(tmp_path: Path):
    out = tmp_path / "ref.json"
    data = reference.load()
    v = data["version"]
    reference._write(out, data)
    assert reference.load(out)["version"] == v  # the same peaks: the same version
    data = reference.load(out)
    o = data["tasks"][T1.id]["controllers"][reference.ORACLE]
    o["peaks_g"][3] = round(o["peaks_g"][3] - 0.01, 6)  # an oracle pass lowered one episode
    reference._write(out, data)
    again = reference.load(out)
    assert again["version"] == v + 1 and again[reference.DIGEST_KEY] == reference.peaks_digest(again)
    reference._write(out, again)
    assert reference.load(out)["version"] == v + 1


def test_reference_table_names_the_version(capsys):
    assert reference.main(["--table"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith(f"Reference data version {reference.load()['version']} ")


def test_task_report_names_the_version(tmp_path: Path, monkeypatch):
    from crash_env_train import scores

    run = tmp_path / "run"
    run.mkdir()
    cfg = {"algo": "ppo", "task": T1.id, "seed": 0, "scenario": "single-1v1", "action_mode": "damping"}
    (run / "config.yml").write_text(yaml.safe_dump(cfg))
    (run / "best_model.zip").write_bytes(b"")
    oracle = np.asarray(reference.load()["tasks"][T1.id]["controllers"][reference.ORACLE]["peaks_g"])
    monkeypatch.setattr(scores, "policy_peaks", lambda run, t, which: (T1, 1.1 * oracle, cfg))
    rep = scores.task_report(run, plots=False, quiet=True)
    v = reference.load()["version"]
    assert rep["reference_version"] == v
    assert json.loads((run / "task_report.json").read_text())["reference_version"] == v
    assert f"Reference data version {v} " in (run / "task_report.md").read_text()


def test_leaderboard_stores_and_prints_the_version(tmp_path: Path):
    from crash_env_train import suite

    board = suite.leaderboard(tmp_path / "runs", {"seeds": [0], "tasks": {T1.name: ["ppo"]}})
    v = reference.load()["version"]
    assert board["reference_version"] == v
    assert f"scored against reference data version {v}." in suite.markdown(board)
    shipped = json.loads((ROOT / "docs" / "leaderboard.json").read_text(encoding="utf-8"))
    table = suite.rescore_markdown(shipped, reference.load()["tasks"], v)
    assert f"scored against reference data version {shipped['reference_version']})" in table
    assert f"(version {v})" in table


def test_shipped_leaderboard_records_its_reference_version():
    shipped = json.loads((ROOT / "docs" / "leaderboard.json").read_text(encoding="utf-8"))
    assert isinstance(shipped["reference_version"], int) and 1 <= shipped["reference_version"] <= reference.load()["version"]


def test_a_lowered_oracle_is_compared_again_with_its_convergence_check():
    """After a pass lowers the oracle, the convergence check's figures are those of its stored
    larger-budget peaks against the oracle as it now stands (what the table checks)."""
    entry = {"controllers": {reference.ORACLE: {"peaks_g": [1.0, 2.0, 3.0]}},
             "convergence": {"episodes": [0, 2], "peaks_at_factor_g": [0.9, 3.3], "mean_at_budget_g": 2.5}}
    reference.recompare_convergence(entry)
    c = entry["convergence"]
    assert c["mean_at_budget_g"] == 2.0 and c["mean_of_best_g"] == (0.9 + 3.0) / 2
    assert abs(c["relative_change"] - (2.1 / 2.0 - 1)) < 1e-12 and abs(c["largest_episode_change"] - 0.1) < 1e-12
