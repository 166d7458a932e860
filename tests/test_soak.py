"""Short soak of the native vector env (benchmarks/soak.py --short): no NaN, every ended episode
auto-reset exactly once, resident memory flat."""

import importlib.util
import pathlib
import subprocess
import sys

import pytest

SOAK = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "soak.py"


def load_soak():
    spec = importlib.util.spec_from_file_location("soak", SOAK)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("mode,threads", [("both", 2), ("damping", 1)])
def test_short_soak_no_nan_counts_match_rss_flat(mode, threads):
    r = load_soak().soak(steps=2e5, num_envs=256, num_threads=threads, action_mode=mode, verbose=False)
    assert r["nonfinite"] == 0
    assert r["episodes"] > 100, "the soak must actually end (and auto-reset) episodes"
    assert r["episodes"] == r["autoresets"] == r["final_obs_flags"], r
    assert r["episodes"] == r["terminated"] + r["truncated"]
    # Flat memory: a leak of even a few bytes per env-step would show as megabytes here.
    assert r["rss_growth_mib"] < 8.0, r["rss_samples"]


def test_soak_cli_short_exits_zero():
    p = subprocess.run([sys.executable, str(SOAK), "--short"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "non-finite values: 0" in p.stdout
    assert p.stdout.rstrip().endswith("OK")
