"""The documented ways in, as a user meets them.

* A fresh install outside the checkout: a wheel built from the checkout (as ``pip install .``
  builds it: maturin packages the files git does not ignore), installed into a new venv, and every
  documented command run from a directory outside the checkout that has a ``training/`` package
  of its own (as many RL projects do), importing crash_env and crash_env_train from the wheel and
  nothing from the checkout. The dependencies (numpy, gymnasium, matplotlib, Stable-Baselines3,
  ...) come from the running interpreter's site-packages, listed after the new venv's own in a
  ``.pth`` file, so nothing is downloaded. The wheel is built in the checkout's own ``target/``
  with the `ci` profile, so it reuses what `make test`'s editable install compiled.
* Gymnasium's own vectorisers (``make_vec`` in sync and async mode) with crash_env's vector
  keywords, and SB3's ``SubprocVecEnv`` in fresh worker processes.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import site
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import crash_env

ROOT = Path(__file__).resolve().parents[1]
KWARGS = dict(num_threads=2, scenario="single-1v1", action_mode="both", speed_range_kmh=(30.0, 50.0))


# --- make_vec in Gymnasium's sync and async modes -----------------------------------------------


def _same_step(a, b, k):
    for name, x, y in zip(("obs", "reward", "terminated", "truncated"), a[:4], b[:4], strict=True):
        assert np.array_equal(x, y), f"step {k}: {name} differs"


def test_make_vec_sync_takes_the_native_keywords_and_matches_the_native_env():
    native = gym.make_vec(crash_env.ENV_ID, num_envs=3, **KWARGS)
    assert isinstance(native.unwrapped, crash_env.TrainCollisionVectorEnv)
    mode = native.metadata["autoreset_mode"]
    sync = gym.make_vec(crash_env.ENV_ID, num_envs=3, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": mode}, **KWARGS)
    assert isinstance(sync, gym.vector.SyncVectorEnv)
    assert sync.single_action_space == native.single_action_space
    assert sync.single_observation_space == native.single_observation_space
    o1, _ = sync.reset(seed=7)
    o2, _ = native.reset(seed=7)
    assert np.array_equal(o1, o2)
    rng = np.random.default_rng(0)
    ended = 0
    for k in range(400):  # several episodes per env (max_time 8 s = 800 steps, most end sooner)
        a = rng.uniform(-1, 1, native.action_space.shape).astype(np.float32)
        s, n = sync.step(a), native.step(a)
        _same_step(s, n, k)
        ended += int(np.sum(n[2] | n[3]))
        if "final_obs" in n[4]:
            mask = n[4]["_final_obs"]
            assert np.array_equal(mask, s[4]["_final_obs"])
            final = [np.stack(list(np.asarray(i["final_obs"])[mask])) for i in (s[4], n[4])]
            assert np.array_equal(*final), f"step {k}: final_obs differs"
    assert ended > 0, "no episode ended: the comparison did not cover an auto-reset"
    sync.close()
    native.close()


def test_make_vec_async_takes_the_native_keywords():
    native = gym.make_vec(crash_env.ENV_ID, num_envs=2, **KWARGS)
    venv = gym.make_vec(crash_env.ENV_ID, num_envs=2, vectorization_mode="async",
                        vector_kwargs={"autoreset_mode": native.metadata["autoreset_mode"]}, **KWARGS)
    try:
        o1, _ = venv.reset(seed=3)
        o2, _ = native.reset(seed=3)
        assert np.array_equal(o1, o2)
        a = np.zeros(native.action_space.shape, dtype=np.float32)
        for k in range(20):
            _same_step(venv.step(a), native.step(a), k)
    finally:
        venv.close()


@pytest.mark.parametrize("value", [0, 1, 2, np.int64(3)])
def test_single_env_accepts_num_threads(value):
    env = crash_env.TrainCollisionEnv(num_threads=value)
    ref = crash_env.TrainCollisionEnv()
    assert np.array_equal(env.reset(seed=1)[0], ref.reset(seed=1)[0])


@pytest.mark.parametrize("value", [-1, 1.5, True, "2", 10**6])
def test_single_env_checks_num_threads(value):
    with pytest.raises(crash_env.EnvConfigError, match="num_threads") as e:
        crash_env.TrainCollisionEnv(num_threads=value)
    assert e.value.field == "num_threads" and "integer >= 0" in e.value.allowed


# --- SB3's SubprocVecEnv in fresh workers -------------------------------------------------------

SUBPROC = textwrap.dedent(
    """
    import gymnasium as gym  # no `import crash_env`: the id's module prefix imports it
    from stable_baselines3.common.vec_env import SubprocVecEnv

    if __name__ == "__main__":
        venv = SubprocVecEnv([lambda: gym.make("crash_env:crash_env/TrainCollision-v0")] * 2,
                             start_method="forkserver")
        venv.seed(0)
        obs = venv.reset()
        for _ in range(5):
            obs, rewards, dones, infos = venv.step([venv.action_space.sample() for _ in range(2)])
        venv.close()
        print("ok", obs.shape)
    """
)


@pytest.mark.slow
def test_subproc_vec_env_with_the_module_prefixed_id(tmp_path):
    pytest.importorskip("stable_baselines3")
    script = tmp_path / "subproc.py"
    script.write_text(SUBPROC)
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip() == f"ok (2, {crash_env.TrainCollisionEnv().observation_space.shape[0]})"


# --- a fresh install from a wheel ---------------------------------------------------------------


def _tool(name: str) -> str:
    exe = Path(sys.executable).with_name(name)
    found = str(exe) if exe.exists() else shutil.which(name)
    if found is None:
        pytest.skip(f"{name} not found")
    return found


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    assert r.returncode == 0, f"{cmd} exited {r.returncode}:\n{r.stdout[-2000:]}\n{r.stderr[-4000:]}"
    return r


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A venv with crash_env installed from a freshly built wheel: (bin dir, env for commands)."""
    maturin = _tool("maturin")
    if shutil.which("cargo") is None:
        pytest.skip("cargo not found")
    tmp = tmp_path_factory.mktemp("install")
    wheels, venv = tmp / "wheels", tmp / "venv"
    env = dict(os.environ, CARGO_TARGET_DIR=str(ROOT / "target"))
    env.pop("VIRTUAL_ENV", None)
    _run([maturin, "build", "--profile", "ci", "--interpreter", sys.executable, "-o", str(wheels)],
         cwd=ROOT, env=env, timeout=1800)
    (wheel,) = wheels.glob("crash_env-*.whl")
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)])
    _run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install",
          "--no-deps", "--no-index", "--quiet", str(wheel)])
    # The dependencies come from this interpreter's site-packages, after the venv's own (a path in
    # a .pth file is appended to sys.path; the .pth files inside it, such as the checkout's
    # editable install, are not read).
    purelib = subprocess.run([str(venv / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    Path(purelib, "zz_crash_env_test_deps.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    bindir = venv / "bin"
    run_env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    run_env.update(PATH=f"{bindir}{os.pathsep}{os.environ.get('PATH', '')}", MPLBACKEND="Agg")
    workdir = tmp / "elsewhere"
    # A project of the user's with its own `training` package, beside which everything must work.
    (workdir / "training").mkdir(parents=True)
    (workdir / "training" / "__init__.py").write_text("OWNER = 'user'\n")
    (workdir / "training" / "train.py").write_text("print('the user training script')\n")
    return bindir, run_env, workdir


COMMANDS = [
    ["python", "-c", "import crash_env, gymnasium as gym; e = gym.make('crash_env/TrainCollision-v0'); e.reset(seed=0)"],
    ["crash-env", "--version"],
    ["crash-env", "simulate", "seed-2v2", "--duration", "1"],
    ["crash-env-train", "--help"],
    ["crash-env-evaluate", "--help"],
    ["crash-env-enjoy", "--help"],
    ["crash-env-rllib", "--help"],
    ["crash-env-sweep", "--help"],
    ["python", "-m", "crash_env_train.train", "--help"],
    ["python", "-m", "crash_env_train.reference", "--table"],
    ["python", "-m", "crash_env_train.train", "--scenario", "single-1v1", "--n-envs", "4", "--n-timesteps", "256",
     "--no-progress", "--hp", "n_steps=64", "--hp", "batch_size=128", "--hp", "n_epochs=1",
     "--hp", "eval_speeds_kmh=[30, 50]"],
    ["python", "-m", "crash_env_train.evaluate", "--run", "runs/ppo/latest", "--episodes", "3", "--grid", "30", "50",
     "--c-grid-size", "3", "--no-plots"],
    ["python", "-c", "import crash_env, crash_env_train, training; assert training.OWNER == 'user'; "
     "e = crash_env.TrainCollisionEnv(scenario='single-1v1'); "
     "print(crash_env.rollout(e, crash_env_train.load_policy('runs/ppo/latest'), seed=0)['info']['peak_decel_g'])"],
]


@pytest.mark.install
def test_the_wheel_is_what_runs(installed):
    bindir, env, cwd = installed
    r = _run([str(bindir / "python"), "-c", "import crash_env, crash_env_train; print(crash_env.__file__); print(crash_env_train.__file__)"],
             cwd=cwd, env=env)
    for line in r.stdout.split():
        path = Path(line).resolve()
        assert path.is_relative_to(bindir.parent.resolve()), f"{path} is not inside the new venv"
        assert not path.is_relative_to(ROOT), f"{path} comes from the checkout"


@pytest.mark.install
@pytest.mark.parametrize("cmd", COMMANDS, ids=[" ".join(c[:3]) if c[1] != "-c" else f"python -c {k}"
                                               for k, c in enumerate(COMMANDS)])
def test_documented_commands_run_from_a_fresh_install(installed, cmd):
    """In order: the tiny training run writes the run folder the rollout after it loads."""
    bindir, env, cwd = installed
    r = _run([str(bindir / cmd[0]), *cmd[1:]], cwd=cwd, env=env, timeout=300)
    if cmd[-1] == "--version":
        assert r.stdout.strip() == f"crash_env {crash_env.__version__}"
    if cmd[:2] == ["crash-env", "simulate"]:
        assert r.stdout.startswith("scenario seed-2v2: 100 samples")
    if cmd[-1] == "--help":
        assert r.stdout.startswith("usage: ")
    if "crash_env_train.train" in cmd and "--help" not in cmd:  # runs land in ./runs of the current directory
        latest = cwd / "runs" / "ppo" / "latest"
        assert (latest / "model.zip").exists() and (latest / "vecnormalize.pkl").exists()
    if "crash_env_train.evaluate" in cmd:
        assert "| policy |" in r.stdout and re.search(r"\d % (lower|higher)\*\* than", r.stdout)
        assert "-" not in re.search(r"\*\*(.*?)\*\*", r.stdout).group(1)
        report = json.loads((cwd / "runs" / "ppo" / "latest" / "report.json").read_text())
        assert report["results"]["grid"]["policy"]["episodes"] == 2
