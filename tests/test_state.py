"""State survives pickle / deepcopy / snapshot-restore exactly, mid-episode."""

import copy
import pickle

import numpy as np
import pytest

from crash_env import TrainCollisionEnv, TrainCollisionVectorEnv
from crash_env.sb3 import TrainCollisionVecEnv


def shape_of(env):
    if isinstance(env, TrainCollisionVecEnv):
        return (env.num_envs, *env.action_space.shape)
    return env.action_space.shape


def advance(env, n, rng, single=True):
    for _ in range(n):
        a = rng.uniform(-1, 1, shape_of(env)).astype(np.float32)
        out = env.step(a)
        if single and (out[2] or out[3]):
            env.reset()


def continue_and_record(env, n, seed):
    rng = np.random.default_rng(seed)
    rec = []
    for _ in range(n):
        out = env.step(rng.uniform(-1, 1, shape_of(env)).astype(np.float32))
        rec.append(np.asarray(out[0]).copy())
        if isinstance(out[2], bool) and (out[2] or out[3]):
            rec.append(env.reset()[0])
    return np.array(rec)


@pytest.mark.parametrize("clone", [lambda e: pickle.loads(pickle.dumps(e)), copy.deepcopy])
def test_single_env_clone_continues_identically(clone):
    env = TrainCollisionEnv(action_mode="both")
    env.reset(seed=9)
    advance(env, 37, np.random.default_rng(0))
    twin = clone(env)
    np.testing.assert_array_equal(continue_and_record(env, 300, 1), continue_and_record(twin, 300, 1))


def test_vector_envs_clone_continue_identically():
    venv = TrainCollisionVectorEnv(num_envs=6, num_threads=2, max_time=0.5)
    venv.reset(seed=3)
    advance(venv, 23, np.random.default_rng(0), single=False)
    twin = pickle.loads(pickle.dumps(venv))
    np.testing.assert_array_equal(continue_and_record(venv, 120, 2), continue_and_record(twin, 120, 2))

    sb = TrainCollisionVecEnv(num_envs=4, max_time=0.5)
    sb.seed(1)
    sb.reset()
    advance(sb, 11, np.random.default_rng(0), single=False)
    twin = copy.deepcopy(sb)
    np.testing.assert_array_equal(continue_and_record(sb, 100, 3), continue_and_record(twin, 100, 3))


def test_snapshot_restore_round_trips_and_rejects_misfits():
    env = TrainCollisionEnv()
    env.reset(seed=4)
    advance(env, 20, np.random.default_rng(0))
    snap = env.core.snapshot()
    a = continue_and_record(env, 50, 5)
    env.core.restore(snap)
    assert env.core.snapshot() == snap
    np.testing.assert_array_equal(a, continue_and_record(env, 50, 5))
    before = env.core.snapshot()
    other = TrainCollisionVectorEnv(num_envs=3)
    with pytest.raises(ValueError, match="snapshot"):
        other.core.restore(snap)
    with pytest.raises(ValueError, match="snapshot"):
        env.core.restore(b"not a snapshot")
    # A rejected restore leaves the state as it was.
    assert env.core.snapshot() == before
