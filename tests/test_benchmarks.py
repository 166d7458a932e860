"""The benchmark scripts' quick modes run end to end and produce every row (no timing checks)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "benchmarks"


def _run(script: str, out: Path, timeout: float) -> None:
    proc = subprocess.run(
        [sys.executable, str(BENCH / script), "--quick", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


@pytest.fixture(scope="module")
def env_results(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench_envs")
    _run("bench_envs.py", out, timeout=240)
    return out


def test_bench_envs_quick_produces_every_row(env_results):
    sys.path.insert(0, str(BENCH))
    try:
        import bench_envs
    finally:
        sys.path.remove(str(BENCH))
    data = json.loads((env_results / "bench_envs.json").read_text())
    rows = data["rows"]
    assert data["meta"]["quick"] is True
    measured = {(r["kind"], r["num_envs"], r["threads"]) for r in rows if not r["skipped"]}
    kinds = {r["kind"] for r in rows if not r["skipped"]}
    assert kinds == {k for k, *_ in bench_envs.KINDS}, "every path measured at least once"
    for kind, _, sweeps, threaded in bench_envs.KINDS:
        if not sweeps:
            assert (kind, 1, None) in measured
            continue
        for n in (1, 4):
            if threaded:
                assert {(kind, n, 1), (kind, n, 2)} <= measured, (kind, n)
            else:
                assert any((kind, n, None) == m for m in measured) or any(
                    r["kind"] == kind and r["num_envs"] == n and r["skipped"] for r in rows
                ), (kind, n)
    for r in rows:
        if r["skipped"]:
            assert r["steps_per_s"] is None
        else:
            assert r["steps_per_s"] > 0 and len(r["rounds"]) == data["meta"]["rounds"]
            assert r["min"] <= r["steps_per_s"] <= r["max"]
            # Per-CPU-second rates exactly for the paths whose work all runs on the calling thread.
            on_caller = r["kind"] not in ("gym_async", "sb3_subproc") and r["threads"] in (None, 1)
            assert (r["cpu_steps_per_s"] is not None) == on_caller, r
            # Steal per round where /proc/stat ticked over during it (a short round may not).
            assert len(r["steal"]) <= len(r["rounds"]) and all(0.0 <= x <= 1.0 for x in r["steal"])
    assert set(data["ratios"]) >= {
        "native_vector_over_gym_sync",
        "native_vector_over_numpy",
        "native_vector_over_numpy_per_cpu_second",
        "native_vector_2_threads_over_1",
        "native_vector_2_threads_over_1_best_rounds",
        "make_over_cartpole_make",
    }
    md = (env_results / "bench_envs.md").read_text()
    for _, label, _, _ in bench_envs.KINDS:
        assert label in md
    assert (env_results / "bench_envs.png").stat().st_size > 1000


def test_bench_training_quick(tmp_path):
    _run("bench_training.py", tmp_path, timeout=240)
    data = json.loads((tmp_path / "bench_training.json").read_text())
    assert set(data["results"]) == {"native", "dummy"}
    for r in data["results"].values():
        assert r["timesteps"] > 0 and r["steps_per_s"] > 0
        assert 0.0 < r["env_share"] < 1.0
    assert "env share" in (tmp_path / "bench_training.md").read_text()


@pytest.mark.parametrize("case", ["c1", "ice1"])
def test_peer_comparison(case, tmp_path):
    """bench_peer runs each peer case four ways: figures written, crash_env's energies add up
    to the peer's initial energy, the fair pairs agree (crash_env with the ground dashpot and the
    peer as it runs; crash_env as ported and the peer with alpha = 0), and the docs' tables are
    the script's."""
    sys.path.insert(0, str(BENCH))
    try:
        import bench_peer
    finally:
        sys.path.remove(str(BENCH))
    series = bench_peer.runs(case)
    bench_peer.plot(case, series, str(tmp_path))
    prefix, e0 = bench_peer.CASES[case][6], bench_peer.CASES[case][3]
    assert (tmp_path / f"{prefix}_wall_force_penetration_velocity.png").exists()
    assert (tmp_path / f"{prefix}_energies.png").exists()
    out = {name: bench_peer.summary(s) for name, s in series.items()}
    damped, peer, ported, peer0 = out.values()
    for run in out.values():
        assert sum(run["energy_MJ"].values()) == pytest.approx(e0 / 1e6, rel=2e-3)
    for ours, theirs in ((damped, peer), (ported, peer0)):
        assert ours["max_pen_mm"] == pytest.approx(theirs["max_pen_mm"], rel=1e-2)
        assert ours["peak_force_MN"] == pytest.approx(theirs["peak_force_MN"], rel=1.5e-2)
        assert ours["energy_MJ"]["kinetic"] == pytest.approx(theirs["energy_MJ"]["kinetic"], abs=0.1)
    # The dashpot takes what the peer's Rayleigh term takes, to 3 % of the initial energy.
    assert damped["energy_MJ"]["damping"] == pytest.approx(peer["energy_MJ"]["damping"], abs=0.03 * e0 / 1e6)
    docs = (BENCH.parent / "docs" / "crashworthiness.md").read_text()
    assert bench_peer.table(case, series) in docs


def test_peer_side_by_side_sets_each_case_against_the_peers(tmp_path, capsys, monkeypatch):
    """bench_peer --side-by-side runs the peer's driver in the given interpreter and sets
    crash_env's cases against the peer case each names: here a stand-in for the peer package
    (its two functions, a solver that takes no time) in this interpreter."""
    pkg = tmp_path / "railway_simulator"
    (pkg / "config").mkdir(parents=True)
    (pkg / "core").mkdir()
    for d in (pkg, pkg / "config", pkg / "core"):
        (d / "__init__.py").write_text("")
    (pkg / "config" / "loader.py").write_text(
        "def load_simulation_config(p):\n    return {'T_max': 0.4, 'n_masses': 7}\n"
        "def apply_collision_to_params(p, config_path):\n    return p\n")
    (pkg / "core" / "engine.py").write_text(
        "import time\ndef run_simulation(p):\n    t = time.process_time()\n"
        "    while time.process_time() - t < 0.05:\n        pass\n")
    case = tmp_path / "generic_passenger__EN15227_C1.yml"
    case.write_text("T_max: 0.4\n")
    sys.path.insert(0, str(BENCH))
    try:
        import bench_peer
    finally:
        sys.path.remove(str(BENCH))
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    rows = bench_peer.main(["--side-by-side", sys.executable, "--peer-case", f"{case}:0.2", "--repeats", "1"])
    peer, *ours = rows
    assert peer["simulated_s"] == 0.2 and peer["masses"] == 7 and peer["cpu_s"] >= 0.05
    # The C1 case's counterparts only (no ice1 file given): the ported case and scenario 1.
    assert [r["case"] for r in ours] == ["peer-c1-wall", "en15227-s1-units-36", "en15227-s1-semiactive-36"]
    for r in ours:
        assert r["ratio"] == pytest.approx(r["rtf"] / (0.2 / peer["cpu_s"]))
    assert "| en15227-s1-units-36 | 12 | 1 |" in capsys.readouterr().out
