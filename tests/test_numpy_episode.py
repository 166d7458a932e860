"""The numpy twin's episode logic against the native vector env, step by step.

``tests/test_numpy_model.py`` checks the twin's physics; this checks what the env adds on top:
the action map (with out-of-range actions clipped), observations, rewards, the terminated and
truncated rules, final observations and the same-step auto-reset, over several episodes per env.
The twin replays the native env's episodes: its resets take the striking train's speed and the
gap that the native env drew (seeded ``reset(seed=...)`` first, its own generators on auto-reset).

Tolerances. Observations and rewards are float32. The twin computes the same float64 state in a
different order of operations (numpy's whole-batch expressions, its own observation and reward
arithmetic), so its state drifts from the core's at the level of float64 rounding (the physics
test bounds it at 1e-9 relative over 4 s; in practice it is bit for bit) and a float32 value may
round the other way: one float32 ulp is 6e-8 relative. Values are compared with ``RTOL = 1e-5``
(over a hundred float32 ulps, far below any real difference: a wrong scale, a missing term or a
step's lag is 1e-2 or more) and an absolute floor for entries near zero (closing rates,
deflections, a reward that is a difference of two peaks). Flags are compared exactly. A threshold
crossed by the drift (``v == 0``, the settled rate, half the peak) could flip a flag one step
apart after long runs, so an env whose flags disagree only after ``EXACT_EPISODES`` agreed
episode ends drops out of the comparison; before that, any disagreement fails.
"""

from __future__ import annotations

import numpy as np
import pytest
from twin import nm

import crash_env

#: Relative tolerance on observations and rewards (float32 values; see the module docs).
RTOL = 1e-5
#: Absolute floor for observations (normalised entries are of order one).
OBS_ATOL = 1e-6
#: Absolute floor for rewards, g (a reward is −Δpeak/g; peaks reach about 20 g, whose float32 ulp
#: is 2e-6).
REWARD_ATOL = 1e-5
#: Episode ends per env whose flags must agree exactly.
EXACT_EPISODES = 2
NUM_ENVS = 16
SEED = 7



# (preset, action mode, actions: "random" (uniform in [−1.2, 1.2], so clipping is exercised) or a
# constant command, env arguments)
CASES = [
    ("default-2v2", "damping", "random", {}),
    ("default-2v2", "braking", "random", {}),
    ("default-2v2", "both", "random", {}),
    ("single-1v1", "damping", -0.5, {}),
    ("single-1v1", "both", "random", {}),
    ("realistic", "damping", 0.3, {}),
    ("realistic", "both", "random", {}),
    # Short episodes (truncation), the optional reward terms, other ranges and control step.
    ("default-2v2", "damping", "random", {"max_time": 0.8, "reward_jerk": 0.05, "reward_runout": 0.5}),
    (
        "realistic",
        "both",
        "random",
        {
            "speed_range_kmh": (10.0, 40.0),
            "gap_range_m": (0.0, 3.0),
            "control_dt": 0.02,
            "max_time": 1.5,
            "reward_jerk": 0.1,
            "reward_runout": 1.0,
        },
    ),
]


def _pair(preset, mode, kwargs):
    """The native vector env and the twin, reset; the twin's draws are the native env's."""
    native = crash_env.TrainCollisionVectorEnv(autoreset_mode="same_step", num_envs=NUM_ENVS, scenario=preset, action_mode=mode, **kwargs)
    core = native.core

    def draw(idx):
        # After the native step (or reset) the envs `idx` are in their new episode.
        infos = [core.info(int(e)) for e in idx]
        return np.array([i["speed_kmh"] for i in infos]), np.array([i["gap_m"] for i in infos])

    obs_native, _ = native.reset(seed=SEED)
    twin = nm.NumpyVecEnv(NUM_ENVS, scenario=preset, action_mode=mode, draw=draw, **kwargs)
    obs_twin = twin.reset()
    return native, twin, obs_native, obs_twin


def _close(what, got, want, atol, where):
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=atol, err_msg=f"{what}, {where}")


@pytest.mark.parametrize(("preset", "mode", "actions", "kwargs"), CASES)
def test_episodes_match_the_native_env(preset, mode, actions, kwargs):
    native, twin, obs_native, obs_twin = _pair(preset, mode, kwargs)
    assert twin.obs_dim == native.single_observation_space.shape[0]
    assert twin.act_dim == native.single_action_space.shape[0]
    _close("reset observation", obs_twin, obs_native, OBS_ATOL, f"{preset} {mode}")
    max_steps = native.core.max_steps
    n_steps = max_steps + 200  # every env ends at least once (truncation) and auto-resets
    rng = np.random.default_rng(SEED)
    live = np.ones(NUM_ENVS, dtype=bool)  # still compared
    ends = np.zeros(NUM_ENVS, dtype=int)  # agreed episode ends per env
    n_term = n_trunc = 0
    for k in range(n_steps):
        if actions == "random":
            a = rng.uniform(-1.2, 1.2, (NUM_ENVS, twin.act_dim)).astype(np.float32)
        else:
            a = np.full((NUM_ENVS, twin.act_dim), actions, dtype=np.float32)
        obs_n, rew_n, term_n, trunc_n, infos = native.step(a)
        obs_t, rew_t, term_t, trunc_t = twin.step(a)
        agree = (term_n == term_t) & (trunc_n == trunc_t)
        early = live & ~agree & (ends < EXACT_EPISODES)
        if early.any():
            e = int(np.flatnonzero(early)[0])
            pytest.fail(
                f"{preset} {mode}: env {e}, step {k}, episode {ends[e] + 1}: native "
                f"terminated={term_n[e]} truncated={trunc_n[e]}, twin terminated={term_t[e]} "
                f"truncated={trunc_t[e]}"
            )
        live &= agree
        where = f"{preset} {mode}, step {k}"
        _close("observation", obs_t[live], obs_n[live], OBS_ATOL, where)
        _close("reward", rew_t[live], rew_n[live], REWARD_ATOL, where)
        _close("running peak, g", twin.peak[live] / twin.model.p.g, infos["peak_decel_g"][live], 1e-9, where)
        done = live & (term_n | trunc_n)
        if done.any():
            final_native = np.stack(infos["final_obs"][done])  # an object array of rows
            _close("final observation", twin.final_obs[done], final_native, OBS_ATOL, where)
            # The auto-reset observation: the new episode's first (time 0, peak 0).
            assert np.all(obs_t[done, -2:] == 0.0), where
        ends += done
        n_term += int((live & term_n).sum())
        n_trunc += int((live & trunc_n).sum())
    assert live.mean() >= 0.75, f"{preset} {mode}: flags drifted apart in {int((~live).sum())} envs"
    assert np.all(ends[live] >= 1), "every compared env ended an episode and auto-reset"
    assert n_term > 0, "some episodes terminated (not only truncated)"
    if "max_time" in kwargs:
        assert n_trunc > 0, "some episodes were truncated"
    assert ends.sum() >= 2 * NUM_ENVS, f"{preset} {mode}: only {ends.sum()} episode ends compared"
