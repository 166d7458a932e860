"""Gymnasium's three autoreset modes on the native vector env, implemented once in the core:
each mode's contract as Gymnasium documents it, the ``_key`` info masks, Gymnasium's vector
wrappers on top, and trajectories that are bit-identical across modes apart from when resets
happen."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import crash_env
from crash_env import ENV_ID, TrainCollisionVectorEnv

N = 6
KW = {"max_time": 0.3, "speed_range_kmh": (20.0, 60.0)}


def schedule(n: int, act_dim: int, episode: np.ndarray, step: np.ndarray) -> np.ndarray:
    """Actions that depend only on (env, episode, step within the episode)."""
    i = np.arange(n)[:, None]
    k = np.arange(act_dim)[None, :]
    return np.sin(1.3 * i + 2.1 * episode[:, None] + 0.37 * step[:, None] + 0.7 * k).astype(np.float32)


def episodes(mode: AutoresetMode, steps: int = 400, action_mode: str = "damping"):
    """Per env, the list of its episodes: (first observation, [(obs, reward, term, trunc), ...])."""
    env = TrainCollisionVectorEnv(num_envs=N, autoreset_mode=mode, action_mode=action_mode, **KW)
    obs, _ = env.reset(seed=11)
    ad = env.core.act_dim
    ep, st = np.zeros(N, int), np.zeros(N, int)
    out = [[(obs[i].copy(), [])] for i in range(N)]
    pending = np.zeros(N, bool)  # NEXT_STEP: reset at this step
    for _ in range(steps):
        obs, rew, term, trunc, infos = env.step(schedule(N, ad, ep, st))
        for i in range(N):
            if pending[i]:
                assert rew[i] == 0.0 and not term[i] and not trunc[i]
                out[i].append((obs[i].copy(), []))
                continue
            last = infos["final_obs"][i] if (mode is AutoresetMode.SAME_STEP and (term[i] or trunc[i])) else obs[i]
            out[i][-1][1].append((last.copy(), float(rew[i]), bool(term[i]), bool(trunc[i])))
            st[i] += 1
            if term[i] or trunc[i]:
                ep[i] += 1
                st[i] = 0
                if mode is AutoresetMode.SAME_STEP:
                    out[i].append((obs[i].copy(), []))
        pending = (term | trunc) & (mode is AutoresetMode.NEXT_STEP)
        if mode is AutoresetMode.DISABLED and (term | trunc).any():
            obs, _ = env.reset(options={"reset_mask": term | trunc})
            for i in np.flatnonzero(term | trunc):
                out[i].append((obs[i].copy(), []))
    return out


def bits(ep):
    first, steps = ep
    return first.tobytes(), [(o.tobytes(), r, te, tr) for o, r, te, tr in steps]


@pytest.mark.parametrize("action_mode", ["damping", "both"])
def test_trajectories_are_the_same_in_every_mode(action_mode):
    runs = {m: episodes(m, action_mode=action_mode) for m in AutoresetMode}
    for i in range(N):
        complete = min(len(r[i]) for r in runs.values()) - 1  # the last may be cut short
        assert complete >= 3, "several episodes should end within the run"
        ref = [bits(e) for e in runs[AutoresetMode.SAME_STEP][i][:complete]]
        for m in (AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED):
            assert [bits(e) for e in runs[m][i][:complete]] == ref, f"env {i}: {m} differs from SAME_STEP"


def test_default_and_metadata():
    assert TrainCollisionVectorEnv(num_envs=2).metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    for m in AutoresetMode:
        v = gym.make_vec(ENV_ID, num_envs=2, autoreset_mode=m)
        assert v.metadata["autoreset_mode"] is m
        assert v.unwrapped.core.autoreset == {"NEXT_STEP": "next_step", "SAME_STEP": "same_step",
                                              "DISABLED": "disabled"}[m.name]
    with pytest.raises(crash_env.EnvConfigError, match="autoreset_mode"):
        TrainCollisionVectorEnv(num_envs=2, autoreset_mode="sometimes")


def test_next_step_contract():
    env = TrainCollisionVectorEnv(num_envs=N, autoreset_mode="next_step", **KW)
    env.reset(seed=3)
    a = np.zeros((N, env.core.act_dim), np.float32)
    for _ in range(200):
        obs, rew, term, trunc, infos = env.step(a)
        if (term | trunc).any():
            break
    done = term | trunc
    assert done.any()
    # The ending step: the episode's last observation, its summary with masks.
    assert np.array_equal(infos["_impact_speed_kmh"], done)
    assert np.all(infos["_peak_decel_g"])
    np.testing.assert_array_equal(env.core.ended(), done)
    # The next step: reset, action ignored, reward 0, flags false.
    obs2, rew2, term2, trunc2, _ = env.step(np.full_like(a, 0.7))
    assert np.all(rew2[done] == 0.0) and not term2[done].any() and not trunc2[done].any()
    assert not env.core.ended().any()
    time_entry = env.core.obs_names.index("time")
    assert np.all(obs2[done, time_entry] == 0.0)


def test_disabled_contract():
    env = TrainCollisionVectorEnv(num_envs=N, autoreset_mode="disabled", **KW)
    env.reset(seed=3)
    a = np.zeros((N, env.core.act_dim), np.float32)
    for _ in range(200):
        obs, _, term, trunc, _ = env.step(a)
        if (term | trunc).any():
            break
    done = term | trunc
    with pytest.raises(crash_env.StateError, match="after the episode ended"):
        env.step(a)
    obs_r, _ = env.reset(options={"reset_mask": done})
    np.testing.assert_array_equal(obs_r[~done], obs[~done])  # the others are untouched
    env.step(a)


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_every_info_entry_has_its_mask(mode):
    env = TrainCollisionVectorEnv(num_envs=N, autoreset_mode=mode, **KW)
    env.reset(seed=0)
    a = np.zeros((N, env.core.act_dim), np.float32)
    seen_end = False
    for _ in range(200):
        _, _, term, trunc, infos = env.step(a)
        stack = [infos]
        while stack:
            d = stack.pop()
            for k, v in d.items():
                if k.startswith("_"):
                    continue
                assert "_" + k in d, f"{mode}: {k} has no mask"
                if isinstance(v, dict):
                    stack.append(v)
        seen_end |= bool((term | trunc).any())
        if seen_end and mode is AutoresetMode.DISABLED:
            break
    assert seen_end


def test_gymnasium_vector_wrappers():
    from gymnasium.wrappers.vector import DictInfoToList, NormalizeObservation, RecordEpisodeStatistics

    env = RecordEpisodeStatistics(NormalizeObservation(gym.make_vec(ENV_ID, num_envs=N, **KW)))
    env.reset(seed=0)
    ended = 0
    for _ in range(120):
        _, _, term, trunc, infos = env.step(env.action_space.sample())
        if "episode" in infos:
            r = infos["episode"]["r"][infos["_episode"]]
            # The undiscounted return is minus the episode's peak deceleration.
            assert np.all(r <= 0.0)
            ended += int(infos["_episode"].sum())
    assert ended > 0
    lst = DictInfoToList(gym.make_vec(ENV_ID, num_envs=N, **KW))
    lst.reset(seed=0)
    _, _, _, _, infos = lst.step(lst.action_space.sample())
    assert isinstance(infos, list) and len(infos) == N and "peak_decel_g" in infos[0]
