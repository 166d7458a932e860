"""The two packages and their one-way dependency: ``crash_env`` (numpy and gymnasium only) never
imports ``crash_env_train``; only command-line entry points exit the process; every command
answers ``--help`` without its extras and stops with one line naming a missing extra."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ENV_PKG, TRAIN_PKG = ROOT / "crash_env", ROOT / "crash_env_train"
#: Every command of the training package (a module with ``main``, run as ``python -m``).
COMMANDS = ["train", "evaluate", "enjoy", "suite", "reference", "generalise", "en15227", "rllib", "sweep", "search",
            "braking_study"]


def _imports(path: Path) -> set[str]:
    """Every module name an ``import`` or ``from ... import`` of ``path`` names (absolute)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module)
    return out


def test_the_env_package_never_imports_the_training_package():
    for f in sorted(ENV_PKG.glob("*.py")):
        bad = {m for m in _imports(f) if m.split(".")[0] == "crash_env_train"}
        assert not bad, f"{f.name} imports {sorted(bad)}"


def test_the_env_package_imports_only_numpy_and_gymnasium():
    """Importing crash_env and running an episode loads no plotting, YAML, SB3, torch or training
    module (a fresh interpreter)."""
    code = ("import sys, crash_env, gymnasium as gym\n"
            "env = gym.make('crash_env/Damping1v1-v0'); env.reset(seed=0); env.step(env.action_space.sample())\n"
            "crash_env.run_episodes('crash_env/Damping1v1-v0', [0.0], seeds=[1, 2])\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
            "('crash_env_train', 'matplotlib', 'yaml', 'torch', 'stable_baselines3', 'ray', 'cma'))\n"
            "print(bad)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


def _exits_outside_main(path: Path) -> list[int]:
    """Lines of ``raise SystemExit`` / ``sys.exit`` / ``exit()`` outside a command: a function
    named ``main`` or ``fail``, or the ``if __name__ == "__main__"`` block."""
    tree = ast.parse(path.read_text())
    allowed: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and node.name in ("main", "fail"):
            allowed |= {n.lineno for n in ast.walk(node) if hasattr(n, "lineno")}
        if isinstance(node, ast.If) and "__main__" in ast.unparse(node.test):
            allowed |= {n.lineno for n in ast.walk(node) if hasattr(n, "lineno")}
    bad = []
    for node in ast.walk(tree):
        hit = isinstance(node, ast.Raise) and node.exc is not None and "SystemExit" in ast.unparse(node.exc)
        hit |= isinstance(node, ast.Call) and ast.unparse(node.func) in ("sys.exit", "exit", "quit", "os._exit")
        if hit and node.lineno not in allowed:
            bad.append(node.lineno)
    return bad


def test_only_commands_exit_the_process():
    for f in sorted([*ENV_PKG.glob("*.py"), *TRAIN_PKG.glob("*.py")]):
        assert not _exits_outside_main(f), f"{f.relative_to(ROOT)} exits outside a command at lines {_exits_outside_main(f)}"


def test_the_exit_check_can_fail(tmp_path: Path):
    f = tmp_path / "m.py"
    f.write_text("import sys\ndef load():\n    raise SystemExit('no')\ndef main():\n    sys.exit(2)\n")
    assert _exits_outside_main(f) == [3]


@pytest.mark.parametrize("module", COMMANDS)
def test_help_works_in_process(module: str, capsys):
    """``--help`` of every command (in this process: no interpreter or torch start per command)."""
    mod = __import__(f"crash_env_train.{module}", fromlist=["main"])
    with pytest.raises(SystemExit) as e:
        mod.main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert f"crash_env_train.{module}" in out and "--" in out


#: Run a command with the optional packages made unimportable (``sys.modules[name] = None``).
_WITHOUT = ("import sys, runpy\n"
            "for m in {missing!r}: sys.modules[m] = None\n"
            "sys.argv = ['x', *{argv!r}]\n"
            "runpy.run_module('crash_env_train.{module}', run_name='__main__', alter_sys=True)\n")


def _run_without(module: str, argv: list[str], missing: tuple[str, ...], cwd: Path) -> subprocess.CompletedProcess:
    code = _WITHOUT.format(missing=missing, argv=argv, module=module)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=cwd,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))


@pytest.mark.parametrize("module", COMMANDS)
def test_help_needs_no_extra(module: str, tmp_path: Path):
    r = _run_without(module, ["--help"], ("stable_baselines3", "torch", "ray", "cma", "yaml", "matplotlib"), tmp_path)
    assert r.returncode == 0 and "usage:" in r.stdout, r.stderr


@pytest.mark.parametrize("module, argv, extra", [
    ("train", ["--n-timesteps", "64"], "train"),
    ("rllib", ["--iterations", "1"], "ray"),
])
def test_a_missing_extra_is_one_line_naming_it(module: str, argv: list[str], extra: str, tmp_path: Path):
    missing = ("stable_baselines3", "torch", "yaml", "cma") if extra == "train" else ("ray",)
    r = _run_without(module, argv, missing, tmp_path)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    assert f"pip install 'crash_env[{extra}]'" in r.stderr
    assert not (tmp_path / "runs").exists()


def test_the_reference_tables_need_no_extra(tmp_path: Path):
    r = _run_without("reference", ["--table"], ("stable_baselines3", "torch", "yaml", "cma", "matplotlib"), tmp_path)
    assert r.returncode == 0, r.stderr
    assert "| oracle |" in r.stdout or "oracle" in r.stdout


def test_a_policy_for_other_spaces_is_named():
    """A batched policy whose actions do not fit the env (another task's) is refused by shape."""
    import crash_env

    with pytest.raises(ValueError, match=r"actions of shape \(2, 3\).*takes \(2, 1\)"):
        crash_env.run_episodes("crash_env/Damping1v1-v0", lambda obs: [[0.0] * 3] * len(obs), seeds=[0, 1])
