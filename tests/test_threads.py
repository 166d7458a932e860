"""One env used from several threads: every call either runs as if alone or raises exactly
``StateError`` (never numpy's "array is already borrowed" ``TypeError``), and no call returns an
observation torn between two steps. The faces hold the native env (``with env.core:``) over the
native step and their copies out of its shared buffers, so to another thread they are one call."""

from __future__ import annotations

import collections
import threading

import numpy as np
import pytest

import crash_env
from crash_env.sb3 import TrainCollisionVecEnv

N = 512
THREADS = 3
CALLS = 400


def _identical_envs(face: str):
    """Every env of the batch in the same state: any row of an observation that differs from
    another row is a torn read."""
    opts = {"speed_kmh": 40.0, "gap_m": 0.5}
    if face == "vector":
        env = crash_env.TrainCollisionVectorEnv(num_envs=N, autoreset_mode="same_step")
        env.reset(seed=[7] * N, options=opts)
        return env, lambda a: env.step(a)[0]
    if face == "sb3":
        env = TrainCollisionVecEnv(num_envs=N)
        env.seed([7] * N)
        env.set_options(opts)
        env.reset()
        return env, lambda a: env.step(a)[0]
    env = crash_env.TrainCollisionEnv()
    env.reset(seed=7, options=opts)

    def step(a):
        obs, _, term, trunc, _ = env.step(a[0])
        if term or trunc:
            env.reset(seed=7, options=opts)
        return obs[None]

    return env, step


@pytest.mark.parametrize("face", ["vector", "sb3", "env"])
def test_one_env_from_several_threads(face):
    env, step = _identical_envs(face)
    a = np.zeros((N if face != "env" else 1, env.core.act_dim), np.float32)
    others = [lambda: env.core.info(0), lambda: env.core.state(0), lambda: env.core.snapshot(),
              lambda: env.core.peak_decel_g()]
    outcomes: collections.Counter = collections.Counter()
    torn: list[np.ndarray] = []
    start = threading.Barrier(THREADS)

    def worker(k: int):
        start.wait()
        for i in range(CALLS):
            try:
                if k == 0 and i % 4 == 3:
                    others[i % len(others)]()
                else:
                    obs = step(a)
                    if not np.all(obs == obs[:1]):
                        torn.append(obs)
                outcomes["ok"] += 1
            except crash_env.StateError as e:
                assert "in use by another thread" in str(e)
                outcomes["StateError"] += 1
            except Exception as e:  # noqa: BLE001  (anything else is the failure under test)
                outcomes[f"{type(e).__name__}: {e}"] += 1

    ts = [threading.Thread(target=worker, args=(k,)) for k in range(THREADS)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert set(outcomes) <= {"ok", "StateError"}, outcomes
    assert outcomes["ok"] > 0 and not torn, (outcomes, len(torn))
    # Afterwards, from one thread, the env works as ever.
    step(a)


def test_a_with_block_holds_the_env_for_its_thread():
    env = crash_env.TrainCollisionVectorEnv(num_envs=2)
    env.reset(seed=0)
    seen = []
    with env.core:
        with env.core:  # nests on one thread
            env.core.info(0)
        t = threading.Thread(target=lambda: seen.append(_raises(lambda: env.core.info(0))))
        t.start()
        t.join()
        env.step(np.zeros((2, 3), np.float32))
    assert seen == ["StateError"]
    t = threading.Thread(target=lambda: seen.append(_raises(lambda: env.core.info(0))))
    t.start()
    t.join()
    assert seen == ["StateError", None]


def _raises(fn) -> str | None:
    try:
        fn()
    except crash_env.StateError:
        return "StateError"
    return None
