"""The command line (``crash-env`` / ``python -m crash_env``), run in subprocesses: the program
name in usage and errors, help without arguments, ``--version``, and bad values refused with a
one-line message and exit status 2 before anything is simulated."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import crash_env

SCRIPT = Path(sys.executable).with_name("crash-env")


def _script() -> list[str]:
    exe = str(SCRIPT) if SCRIPT.exists() else shutil.which("crash-env")
    if exe is None:
        pytest.skip("the crash-env console script is not installed")
    return [exe]


def run(args: list[str], cwd: Path, script: bool = True) -> subprocess.CompletedProcess:
    cmd = (_script() if script else [sys.executable, "-m", "crash_env"]) + args
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=120)


def _one_error_line(r: subprocess.CompletedProcess, prog: str = "crash-env") -> str:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f"{prog}: error: "), r.stderr
    assert r.stdout == "", "nothing is simulated after a refused option"
    return lines[0]


def test_no_arguments_prints_the_full_help_and_exits_2(tmp_path):
    r = run([], tmp_path)
    assert r.returncode == 2
    assert r.stderr.startswith("usage: crash-env "), r.stderr
    for cmd in ("simulate", "presets"):
        assert cmd in r.stderr
    assert "simulate a preset or scenario file" in r.stderr and "list the built-in presets" in r.stderr
    assert "required" not in r.stderr


def test_usage_names_the_program_invoked(tmp_path):
    r = run(["--help"], tmp_path)
    assert r.returncode == 0 and r.stdout.startswith("usage: crash-env "), r.stdout
    r = run(["simulate", "--help"], tmp_path)
    assert r.returncode == 0 and r.stdout.startswith("usage: crash-env simulate "), r.stdout
    r = run(["--help"], tmp_path, script=False)
    assert r.returncode == 0 and r.stdout.startswith("usage: python -m crash_env "), r.stdout


@pytest.mark.parametrize("script", [True, False], ids=["crash-env", "python -m crash_env"])
def test_version(tmp_path, script):
    r = run(["--version"], tmp_path, script=script)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"crash_env {crash_env.__version__}"


def test_presets(tmp_path):
    r = run(["presets"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert [line.split()[0] for line in r.stdout.splitlines()] == crash_env.presets()


def test_simulate_runs_and_writes(tmp_path):
    r = run(["simulate", "default-2v2", "--duration", "0.5", "--damping", "1e5", "--brake", "0.5",
             "--csv", "out.csv", "--plot", "out.svg"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("scenario default-2v2: 50 samples")
    assert (tmp_path / "out.csv").stat().st_size > 0 and (tmp_path / "out.svg").stat().st_size > 0


def test_damping_without_a_semi_active_interface(tmp_path):
    line = _one_error_line(run(["simulate", "seed-1v1", "--damping", "1e5"], tmp_path))
    assert "--damping" in line and "seed-1v1" in line and "no semi-active interface" in line


@pytest.mark.parametrize("value", ["1e12", "1", "nan", "inf", "-5"])
def test_damping_outside_the_range(tmp_path, value):
    line = _one_error_line(run(["simulate", "default-2v2", "--damping", value], tmp_path))
    assert "--damping" in line and f"{float(value):g}" in line and "[20000, 3e+06]" in line


def test_damping_range_is_that_of_every_semi_active_interface(tmp_path):
    # realistic: couplers up to 2 MN*s/m, the crash absorber up to 3 MN*s/m.
    line = _one_error_line(run(["simulate", "realistic", "--damping", "2.5e6"], tmp_path))
    assert "2.5e+06" in line and "[20000, 2e+06]" in line


@pytest.mark.parametrize("value", ["2", "-0.1", "nan"])
def test_brake_outside_0_1(tmp_path, value):
    line = _one_error_line(run(["simulate", "default-2v2", "--brake", value], tmp_path))
    assert "--brake" in line and f"{float(value):g}" in line and "[0, 1]" in line


def test_unsupported_plot_format_is_refused_before_the_run(tmp_path):
    line = _one_error_line(run(["simulate", "default-2v2", "--plot", "out.jpgx"], tmp_path))
    assert "--plot" in line and "'jpgx'" in line and "png" in line and "svg" in line
    assert not (tmp_path / "out.jpgx").exists()


def test_plot_without_extension_and_missing_directory(tmp_path):
    line = _one_error_line(run(["simulate", "default-2v2", "--plot", "out"], tmp_path))
    assert "--plot" in line and "no extension" in line
    line = _one_error_line(run(["simulate", "default-2v2", "--csv", "nodir/out.csv"], tmp_path))
    assert "--csv" in line and "does not exist" in line


@pytest.mark.parametrize(
    "args, words",
    [
        (["nosuch"], ["unknown preset", "nosuch"]),
        (["nosuch.toml"], ["nosuch.toml"]),
        (["seed-1v1", "--duration", "-1"], ["duration", "-1"]),
        (["seed-1v1", "--sample-dt", "0.0015"], ["sample_dt", "0.0015"]),
    ],
)
def test_library_value_errors_print_one_line(tmp_path, args, words):
    line = _one_error_line(run(["simulate", *args], tmp_path))
    for w in words:
        assert w in line


def test_bad_scenario_file_is_an_error_not_a_traceback(tmp_path):
    (tmp_path / "bad.toml").write_text("[[trains]]\ncarriages = [{ mass = -1 }]\n")
    r = run(["simulate", "bad.toml"], tmp_path, script=False)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.startswith("python -m crash_env: error: ") and "mass" in r.stderr
