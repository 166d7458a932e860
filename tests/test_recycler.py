"""The vector envs return fresh-looking arrays in recycled memory (``Recycler``): an array is
reused only once nobody but the recycler references it. These tests hold outputs the ways a
caller does (a variable, a view, an infos dict) and check that nothing held ever changes, that
dropped outputs really are reused, and that a reused ``final_info`` array carries no stale row."""

import copy

import numpy as np

from crash_env import TrainCollisionVectorEnv
from crash_env._common import Recycler
from crash_env.sb3 import TrainCollisionVecEnv

N = 8


def _leaves(d, path=""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _leaves(v, path + k + ".")
        else:
            yield path + k, v


def test_recycler_reuses_only_unreferenced_arrays():
    rec = Recycler(depth=2)
    a = rec.take("x", (4,), np.float64)
    b = rec.take("x", (4,), np.float64)
    assert b is not a  # a is held here
    view = a[1:]
    del a
    c = rec.take("x", (4,), np.float64)
    assert c is not view.base and c is not b  # a survives through its view; b is held
    b_memory = b.ctypes.data
    del view, b
    d = rec.take("x", (4,), np.float64)
    assert d.ctypes.data == b_memory  # b was let go: its memory comes back
    e = rec.take("x", (4,), np.float64)
    assert e is not d and e is not c
    assert rec.take("y", (3,), np.float32).dtype == np.float32
    # scatter: blank but the given rows, also when it reuses an array another scatter filled.
    z = rec.scatter("z", 6, np.array([1, 4]), np.array([7.0, 8.0]))
    np.testing.assert_array_equal(z, [0, 7, 0, 0, 8, 0])
    z_memory = z.ctypes.data
    del z
    z = rec.scatter("z", 6, np.array([2]), np.array([9.0]))
    assert z.ctypes.data == z_memory
    np.testing.assert_array_equal(z, [0, 0, 9, 0, 0, 0])
    # An array handed out by take() comes back with undefined contents: a scatter into it
    # blanks every row.
    t = rec.take("z", (6,), np.float64)  # a new array: z is still held
    t[:] = 5.0
    t_memory = t.ctypes.data
    del t
    w = rec.scatter("z", 6, np.array([0]), np.array([1.0]))
    assert w.ctypes.data == t_memory
    np.testing.assert_array_equal(w, [1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(z, [0, 0, 9, 0, 0, 0])


def test_held_outputs_are_never_overwritten():
    venv = TrainCollisionVectorEnv(autoreset_mode="same_step", num_envs=N, speed_range_kmh=(20.0, 60.0))
    venv.reset(seed=11)
    rng = np.random.default_rng(0)
    held, view, view_copy = None, None, None
    for t in range(300):
        out = venv.step(rng.uniform(-1, 1, (N, 3)).astype(np.float32))
        if held is None and "final_info" in out[4]:
            held, snapshot = out, copy.deepcopy(out)
        if t == 5:
            view, view_copy = out[0][2:], out[0][2:].copy()
    assert held is not None
    for a, b in zip(held[:4], snapshot[:4], strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(view, view_copy)
    for (k, a), (_, b) in zip(_leaves(held[4]), _leaves(snapshot[4]), strict=True):
        if k == "final_obs":
            for x, y in zip(a, b, strict=True):
                assert (x is None and y is None) or np.array_equal(x, y)
        else:
            np.testing.assert_array_equal(a, b, err_msg=k)


def test_dropped_outputs_are_reused():
    """Not a no-op: a loop that drops each step's outputs sees the same few buffers again."""
    venv = TrainCollisionVectorEnv(autoreset_mode="same_step", num_envs=N)
    venv.reset(seed=0)
    vec = TrainCollisionVecEnv(num_envs=N)
    vec.reset()
    a = np.zeros((N, 3), np.float32)
    seen, seen_sb3 = set(), set()
    for _ in range(20):
        obs, rew, *_ = venv.step(a)
        seen.add((obs.ctypes.data, rew.ctypes.data))
        obs, rew, *_ = vec.step(a)
        seen_sb3.add((obs.ctypes.data, rew.ctypes.data))
    del obs, rew
    assert len(seen) <= 3 and len(seen_sb3) <= 3


def test_recycled_final_info_has_no_stale_rows():
    """Every entry of every step's final_info is zero (and its mask false) where no episode ended,
    however often the arrays have been reused."""
    venv = TrainCollisionVectorEnv(autoreset_mode="same_step", num_envs=N, speed_range_kmh=(20.0, 60.0))
    venv.reset(seed=5)
    steps_with_ends = 0
    for _ in range(400):
        _, _, te, tr, info = venv.step(np.zeros((N, 3), np.float32))
        done = te | tr
        if not done.any():
            assert "final_info" not in info
            continue
        steps_with_ends += 1
        for k, v in _leaves(info["final_info"]):
            assert not v[~done].any(), k
            if k.rsplit(".", 1)[-1].startswith("_"):
                np.testing.assert_array_equal(v, done, err_msg=k)
        assert all(info["final_obs"][i] is None for i in np.flatnonzero(~done))
    assert steps_with_ends >= 5


def _scribble(out) -> None:
    """Write over every array of a step's outputs, as a caller that owns them may."""
    obs, rew, _, _, info = out
    obs[:] = 999.0
    rew[:] = 999.0
    for _, v in _leaves(info):
        if isinstance(v, np.ndarray):
            v[...] = True if v.dtype == bool else ("scribbled" if v.dtype == object else 999.0)


def _stale(out) -> list[str]:
    """Entries of a step's outputs that hold something where no episode ended."""
    obs, rew, te, tr, info = out
    done = te | tr
    bad = [] if np.all(np.abs(obs) < 1e3) and np.all(np.abs(rew) < 1e3) else ["obs/reward"]
    if done.any():
        for k, v in _leaves(info.get("final_info", info)):
            name = k.rsplit(".", 1)[-1]
            if name.startswith("_") or name == "peak_decel_g" or v.dtype == object:
                continue
            if v[~done].any():
                bad.append(k)
    if "final_obs" in info and not all(info["final_obs"][i] is None for i in np.flatnonzero(~done)):
        bad.append("final_obs")
    return bad


def test_values_written_into_handed_out_arrays_never_come_back():
    """A caller may write into the arrays it was handed (they are its own). Once it lets them go
    and they are reused, nothing it wrote may reappear: not in final_info rows of envs that did
    not end, not in final_obs, not in the observations or rewards."""
    for mode in ("same_step", "next_step"):
        venv = TrainCollisionVectorEnv(autoreset_mode=mode, num_envs=N, speed_range_kmh=(20.0, 60.0))
        venv.reset(seed=5)
        ends = 0
        for _ in range(400):
            out = venv.step(np.zeros((N, 3), np.float32))
            assert _stale(out) == [], mode
            ends += bool((out[2] | out[3]).any())
            _scribble(out)
            del out
        assert ends >= 5, mode
