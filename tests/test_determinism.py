"""Determinism: the same seed gives the same trajectories in separate processes, whatever the number
of threads, and env ``i`` of a batch reset with seed ``s`` is a single env seeded ``s + i``, over
whole episodes including the batch's auto-resets."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from crash_env import TrainCollisionEnv, TrainCollisionVectorEnv
from crash_env.sb3 import TrainCollisionVecEnv

#: Run in a fresh interpreter: a vector env driven by seeded random actions; prints a digest of
#: every observation, reward, flag and final observation, and the number of episodes that ended.
SCRIPT = textwrap.dedent(
    """
    import hashlib, sys
    import numpy as np
    import crash_env

    threads, mode = int(sys.argv[1]), sys.argv[2]
    env = crash_env.TrainCollisionVectorEnv(autoreset_mode="same_step", num_envs=16, num_threads=threads, action_mode=mode)
    h = hashlib.sha256()
    obs, _ = env.reset(seed=1234)
    h.update(obs.tobytes())
    rng = np.random.default_rng(5)
    ended = 0
    for _ in range(400):
        a = rng.uniform(-1, 1, size=(16, env.single_action_space.shape[0])).astype(np.float32)
        obs, rew, term, trunc, infos = env.step(a)
        for x in (obs, rew, term, trunc):
            h.update(np.ascontiguousarray(x).tobytes())
        for i in np.nonzero(term | trunc)[0]:
            h.update(infos["final_obs"][i].tobytes())
        ended += int(np.count_nonzero(term | trunc))
    print(h.hexdigest(), ended)
    """
)


def run_digest(threads: int, mode: str, hashseed: str) -> tuple[str, int]:
    env = {**os.environ, "PYTHONHASHSEED": hashseed}
    p = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(threads), mode], capture_output=True, text=True, env=env, timeout=120
    )
    assert p.returncode == 0, p.stderr
    digest, ended = p.stdout.split()
    return digest, int(ended)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["damping", "both"])
def test_same_seed_same_trajectories_across_processes_and_threads(mode):
    runs = {
        ("1 thread", "0"): run_digest(1, mode, "0"),
        ("1 thread", "1"): run_digest(1, mode, "1"),
        ("2 threads", "2"): run_digest(2, mode, "2"),
    }
    digests = {d for d, _ in runs.values()}
    assert len(digests) == 1, runs
    # The run covers auto-resets.
    assert all(ended >= 8 for _, ended in runs.values()), runs


# 140 envs: more than one 128-lane chunk, stepped by the calling thread alone (below
# PARALLEL_MIN_CARRIAGE_LANES); 1100 envs of 4 carriages: shared out with the pool.
@pytest.mark.parametrize("num_envs", [140, 1100])
@pytest.mark.parametrize("threads", [1, 2, 3, 0])
def test_thread_count_does_not_change_trajectories_in_process(threads, num_envs):
    def trajectory(t):
        env = TrainCollisionVectorEnv(autoreset_mode="same_step", num_envs=num_envs, num_threads=t, action_mode="both")
        out = [env.reset(seed=9)[0]]
        rng = np.random.default_rng(1)
        for _ in range(150):
            a = rng.uniform(-1, 1, size=(num_envs, env.single_action_space.shape[0])).astype(np.float32)
            obs, rew, term, trunc, _ = env.step(a)
            out += [obs, rew, term, trunc]
        return out

    for x, y in zip(trajectory(1), trajectory(threads), strict=True):
        np.testing.assert_array_equal(x, y)


def actions(k: int, n: int, dim: int) -> np.ndarray:
    return np.random.default_rng(1000 + k).uniform(-1, 1, size=(n, dim)).astype(np.float32)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"action_mode": "damping"},
        {"action_mode": "both", "max_time": 1.5},  # some episodes end truncated
        {"action_mode": "braking", "scenario": "realistic", "max_time": 2.0},
    ],
)
def test_vector_env_i_is_single_env_seeded_s_plus_i_over_whole_episodes(kwargs):
    n, seed = 4, 77
    vec = TrainCollisionVectorEnv(autoreset_mode="same_step", num_envs=n, num_threads=2, **kwargs)
    singles = [TrainCollisionEnv(**kwargs) for _ in range(n)]
    vobs, _ = vec.reset(seed=seed)
    for i, env in enumerate(singles):
        obs, _ = env.reset(seed=seed + i)
        np.testing.assert_array_equal(vobs[i], obs)
    dim = vec.single_action_space.shape[0]
    episodes = np.zeros(n, dtype=int)
    truncated = 0
    k = 0
    while episodes.min() < 2:
        assert k < 5000, "episodes do not end"
        a = actions(k, n, dim)
        vobs, vrew, vterm, vtrunc, infos = vec.step(a)
        for i, env in enumerate(singles):
            obs, rew, term, trunc, info = env.step(a[i])
            assert (term, trunc) == (bool(vterm[i]), bool(vtrunc[i])), (k, i)
            assert np.float32(rew) == vrew[i]
            if term or trunc:
                # The batch reset env i in the same step; the single env resets now, unseeded,
                # drawing from its own generator exactly as the batch lane did.
                np.testing.assert_array_equal(infos["final_obs"][i], obs)
                assert infos["final_info"]["peak_decel_g"][i] == info["peak_decel_g"]
                obs, _ = env.reset()
                episodes[i] += 1
                truncated += trunc
            np.testing.assert_array_equal(vobs[i], obs, err_msg=f"step {k}, env {i}")
        k += 1
    if kwargs.get("max_time") == 1.5:
        assert truncated > 0


def test_sb3_vecenv_i_is_single_env_seeded_s_plus_i():
    n, seed = 3, 5
    vec = TrainCollisionVecEnv(num_envs=n, num_threads=1)
    singles = [TrainCollisionEnv() for _ in range(n)]
    vec.seed(seed)
    vobs = vec.reset()
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(vobs[i], env.reset(seed=seed + i)[0])
    ended = 0
    for k in range(400):
        a = actions(k, n, vec.action_space.shape[0])
        vobs, vrew, vdone, vinfos = vec.step(a)
        for i, env in enumerate(singles):
            obs, rew, term, trunc, _ = env.step(a[i])
            assert bool(vdone[i]) == (term or trunc)
            if term or trunc:
                np.testing.assert_array_equal(vinfos[i]["terminal_observation"], obs)
                obs, _ = env.reset()
                ended += 1
            np.testing.assert_array_equal(vobs[i], obs)
    assert ended >= n


def test_unseeded_envs_differ_but_reseeding_repeats():
    a, b = TrainCollisionEnv(), TrainCollisionEnv()
    oa, ob = a.reset()[0], b.reset()[0]
    assert not np.array_equal(oa, ob), "unseeded envs draw from OS entropy"
    np.testing.assert_array_equal(a.reset(seed=3)[0], b.reset(seed=3)[0])
    first = [a.step(actions(k, 1, 3)[0])[0] for k in range(20)]
    a.reset(seed=3)
    again = [a.step(actions(k, 1, 3)[0])[0] for k in range(20)]
    for x, y in zip(first, again, strict=True):
        np.testing.assert_array_equal(x, y)
