"""The Gymnasium env, the native vector envs, and their agreement."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.vector import AutoresetMode

import crash_env
from crash_env import ENV_ID, TrainCollisionEnv, TrainCollisionVectorEnv

MODES = ["damping", "braking", "both"]


@pytest.mark.parametrize("mode", MODES)
def test_gymnasium_check_env_passes_without_warnings(mode):
    env = gym.make(ENV_ID, action_mode=mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped, skip_render_check=False)


@pytest.mark.parametrize("mode", MODES)
def test_sb3_check_env_passes_without_warnings(mode):
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(TrainCollisionEnv(action_mode=mode), warn=True)


def test_registration_and_spaces():
    spec = gym.spec(ENV_ID)
    assert spec.entry_point == "crash_env.envs:TrainCollisionEnv"
    assert spec.vector_entry_point == "crash_env.vector:TrainCollisionVectorEnv"
    assert spec.max_episode_steps is None  # the env truncates itself at max_time
    env = gym.make(ENV_ID)
    assert env.action_space.shape == (3,) and env.action_space.dtype == np.float32
    assert env.observation_space.shape == (18,) and env.observation_space.dtype == np.float32
    assert len(env.unwrapped.obs_names) == 18
    assert gym.make(ENV_ID, action_mode="braking").action_space.shape == (2,)
    assert gym.make(ENV_ID, action_mode="both").action_space.shape == (5,)


def run_episode(env, action, seed=None, options=None):
    obs, info = env.reset(seed=seed, options=options)
    total, steps = 0.0, 0
    while True:
        obs, r, term, trunc, info = env.step(action)
        total += r
        steps += 1
        if term or trunc:
            return total, info, steps, term


@pytest.mark.parametrize("mode", MODES)
def test_return_is_minus_peak_deceleration(mode):
    env = TrainCollisionEnv(action_mode=mode)
    rng = np.random.default_rng(0)
    for seed in range(3):
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        total, info, _, _ = run_episode(env, a, seed=seed)
        assert total == pytest.approx(-info["peak_decel_g"], rel=1e-5, abs=1e-5)
        assert info["peak_decel_g"] >= 0


def test_reset_options_are_honoured_and_seeds_repeat():
    env = TrainCollisionEnv(action_mode="both")
    obs, info = env.reset(seed=3, options={"speed_kmh": 42.0, "gap_m": 12.5})
    assert info["speed_kmh"] == 42.0 and info["gap_m"] == 12.5
    v0 = obs[0] * 60 / 3.6  # velocities are scaled by the top of the speed range
    assert v0 == pytest.approx(42 / 3.6, rel=1e-6)
    o1, i1 = env.reset(seed=11)
    o2, i2 = env.reset(seed=11)
    np.testing.assert_array_equal(o1, o2)
    assert 20 <= i1["speed_kmh"] <= 60 and 5 <= i1["gap_m"] <= 30
    o3, _ = env.reset(seed=12)
    assert not np.array_equal(o1, o3)
    # Damping mode: a short approach before contact.
    _, info = TrainCollisionEnv().reset(seed=0)
    assert info["gap_m"] == 0.5 and not info["impacted"]


def test_info_keys_and_episode_end():
    env = TrainCollisionEnv()
    total, info, steps, term = run_episode(env, env.passive_action(), seed=1)
    for k in ("peak_decel_g", "impact_speed_kmh", "stroke_used", "end_stop_hit", "energy", "runout_m"):
        assert k in info
    assert info["impacted"] and term
    assert info["impact_speed_kmh"] == pytest.approx(info["speed_kmh"], rel=0.01)
    assert info["stroke_used"].shape == (3,)
    assert abs(info["energy"]["relative_error"]) < 2e-2
    # Truncation at max_time.
    env = TrainCollisionEnv(max_time=0.05)
    _, _, steps, term = run_episode(env, env.passive_action(), seed=1)
    assert steps == 5 and not term


def test_braking_before_impact_lowers_impact_speed():
    env = TrainCollisionEnv(action_mode="braking")
    _, free, _, _ = run_episode(env, np.array([-1, -1], np.float32), options={"speed_kmh": 40, "gap_m": 30})
    _, braked, _, _ = run_episode(env, np.array([1, -1], np.float32), options={"speed_kmh": 40, "gap_m": 30})
    assert braked["impact_speed_kmh"] < free["impact_speed_kmh"] - 3
    assert braked["energy"]["brake"] > 0


def test_optional_reward_terms():
    env = TrainCollisionEnv(reward_runout=0.1, reward_jerk=0.01)
    total, info, _, _ = run_episode(env, env.passive_action(), seed=2)
    assert total < -info["peak_decel_g"] - 0.1 * info["runout_m"] + 1e-4
    assert info["runout_m"] > 0


def test_observe_accel_appends_each_carriages_acceleration():
    """observe_accel adds accel[i] = the carriage's velocity change over the step / dt / 10 g after
    `time`, and leaves every other entry's bits as they are without it."""
    plain, extra = TrainCollisionEnv(action_mode="braking"), TrainCollisionEnv(action_mode="braking", observe_accel=True)
    n = extra.scenario.n_carriages
    assert extra.core.obs_names == plain.core.obs_names + [f"accel[{i}]" for i in range(n)]
    assert extra.observation_space.shape == (plain.observation_space.shape[0] + n,)
    a, _ = plain.reset(seed=3)
    b, _ = extra.reset(seed=3)
    assert np.array_equal(a, b[:-n]) and np.all(b[-n:] == 0)
    scale = crash_env._core.PEAK_SCALE_G * extra.scenario.compiled()["g"]
    v_idx = [extra.core.obs_names.index(f"v[{i}]") for i in range(n)]
    v_scale = extra.core.obs_scales[v_idx[0]]
    seen = 0.0
    for _ in range(400):
        act = np.array([1.0, -1.0], np.float32)
        a2, *_ = plain.step(act)
        b2, _, te, tr, _ = extra.step(act)
        assert np.array_equal(a2, b2[:-n])
        dv = (b2[v_idx].astype(float) - b[v_idx].astype(float)) * v_scale
        np.testing.assert_allclose(b2[-n:], dv / extra.core.control_dt / scale, atol=2e-4)
        seen = max(seen, float(np.abs(b2[-n:]).max()))
        b = b2
        if te or tr:
            break
    assert seen > 0.01  # braking and the impact show up


def test_make_vec_returns_native_vector_env():
    venv = gym.make_vec(ENV_ID, num_envs=4, autoreset_mode="same_step")
    assert isinstance(venv.unwrapped, TrainCollisionVectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    obs, info = venv.reset(seed=0)
    assert obs.shape == (4, 18)
    obs, r, te, tr, info = venv.step(venv.action_space.sample())
    assert r.shape == (4,) and te.dtype == bool


def single_trajectory(seed, n_steps, actions, **kwargs):
    env = TrainCollisionEnv(**kwargs)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rewards, dones = [], []
    for k in range(n_steps):
        obs, r, te, tr, _ = env.step(actions[k])
        if te or tr:
            obs, _ = env.reset()
        out.append(obs)
        rewards.append(r)
        dones.append(te or tr)
    return np.array(out), np.array(rewards, np.float32), np.array(dones)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("mode", ["damping", "both"])
def test_batch_env_i_reproduces_single_env_seeded_s_plus_i(threads, mode):
    n, steps, seed = 5, 400, 100
    venv = TrainCollisionVectorEnv(autoreset_mode="same_step", num_envs=n, num_threads=threads, action_mode=mode,
                                   speed_range_kmh=(20, 60), max_time=1.5)
    rng = np.random.default_rng(1)
    acts = rng.uniform(-1.2, 1.2, (steps, n, venv.single_action_space.shape[0])).astype(np.float32)
    obs, _ = venv.reset(seed=seed)
    vo, vr, vd = [obs], [], []
    for k in range(steps):
        obs, r, te, tr, info = venv.step(acts[k])
        vo.append(obs)
        vr.append(r)
        vd.append(te | tr)
    vo, vr, vd = np.array(vo), np.array(vr, np.float32), np.array(vd)
    assert vd.sum() >= n, "episodes must end and auto-reset during the run"
    for i in range(n):
        so, sr, sd = single_trajectory(seed + i, steps, acts[:, i], action_mode=mode, speed_range_kmh=(20, 60),
                                       max_time=1.5)
        np.testing.assert_array_equal(so, vo[:, i])
        np.testing.assert_array_equal(sr, vr[:, i])
        np.testing.assert_array_equal(sd, vd[:, i])


def test_vector_final_obs_and_info_on_autoreset():
    venv = TrainCollisionVectorEnv(autoreset_mode="same_step", num_envs=3, max_time=0.2)
    venv.reset(seed=0)
    for _ in range(19):
        _, _, te, tr, info = venv.step(np.zeros((3, 3), np.float32))
        assert not (te | tr).any()
    obs, _, te, tr, info = venv.step(np.zeros((3, 3), np.float32))
    assert tr.all()
    assert info["_final_obs"].all()
    assert info["final_obs"][0].shape == (18,)
    assert info["final_info"]["peak_decel_g"].shape == (3,)
    # The returned observation is the new episode's first: time is back to 0.
    np.testing.assert_array_equal(obs[:, -1], 0.0)
    assert info["final_obs"][0][-1] == pytest.approx(1.0)


def test_vector_final_info_is_scattered_per_env():
    """Envs end at different steps: ``final_info`` holds each ended env's own summary in its row,
    zeros elsewhere, with ``_key`` masks; the energy ledger too."""
    n = 6
    venv = TrainCollisionVectorEnv(autoreset_mode="same_step", num_envs=n, speed_range_kmh=(20.0, 60.0))
    venv.reset(seed=3)
    seen = np.zeros(n, bool)
    for _ in range(400):
        _, _, te, tr, info = venv.step(np.zeros((n, 3), np.float32))
        done = te | tr
        if not done.any():
            continue
        fi = info["final_info"]
        np.testing.assert_array_equal(fi["_peak_decel_g"], done)
        np.testing.assert_array_equal(fi["energy"]["_damper"], done)
        assert fi["max_deflection_m"].shape == (n, 3)
        for i in range(n):
            if done[i]:
                one = venv.info(i, final_episode=True)
                assert fi["peak_decel_g"][i] == one["peak_decel_g"]
                assert fi["time"][i] == one["time"]
                np.testing.assert_array_equal(fi["max_deflection_m"][i], one["max_deflection_m"])
                assert fi["energy"]["damper"][i] == one["energy"]["damper"]
                np.testing.assert_array_equal(info["final_obs"][i], venv._final[i])
            else:
                assert fi["peak_decel_g"][i] == 0.0 and not fi["impacted"][i]
                assert info["final_obs"][i] is None
        seen |= done
        if seen.all() and not done.all():
            break
    assert seen.all()


def test_vector_reset_mask_and_options():
    venv = TrainCollisionVectorEnv(autoreset_mode="same_step", num_envs=3)
    obs, _ = venv.reset(seed=0, options={"speed_kmh": 30.0})
    np.testing.assert_allclose(obs[:, 0] * 60 / 3.6, 30 / 3.6, rtol=1e-6)
    venv.step(np.zeros((3, 3), np.float32))
    obs2, _ = venv.reset(options={"speed_kmh": 50.0, "reset_mask": np.array([False, True, False])})
    assert obs2[1, 0] * 60 / 3.6 == pytest.approx(50 / 3.6, rel=1e-6)
    assert obs2[0, -1] > 0 and obs2[1, -1] == 0


def test_rgb_array_render_and_episode_plot(tmp_path):
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    frames = []
    for _ in range(10):
        env.step(env.action_space.sample())
        frames.append(env.render())
    assert frames[-1].shape == (200, 640, 3) and frames[-1].dtype == np.uint8
    assert not np.array_equal(frames[0], frames[-1])
    path = tmp_path / "episode.png"
    fig, runs = crash_env.plot_episode(TrainCollisionEnv(), policy=None, seed=0, path=str(path), compare=np.zeros(3))
    assert path.stat().st_size > 10_000
    assert runs[0]["return"] == pytest.approx(-runs[0]["info"]["peak_decel_g"], abs=1e-5)


def test_env_pickles_and_deepcopies_fresh():
    import copy
    import pickle

    env = TrainCollisionEnv(action_mode="both", speed_range_kmh=(30, 40))
    env2 = pickle.loads(pickle.dumps(env))
    env3 = copy.deepcopy(env)
    for e in (env2, env3):
        assert e.action_space == env.action_space
        o1, _ = e.reset(seed=5)
        o0, _ = env.reset(seed=5)
        np.testing.assert_array_equal(o0, o1)


def test_termination_never_cuts_a_peak_short():
    # The env ends an episode once the collision is over; the same crash simulated open-loop for
    # much longer must not reach a higher deceleration afterwards.
    env = TrainCollisionEnv()
    for c in (2e4, 3e5, 3e6):
        a = np.array([env.core.action_of_damping(j, c) for j in range(3)], np.float32)
        for seed in range(3):
            _, info, steps, term = run_episode(env, a, seed=seed)
            assert term and steps < env.core.max_steps
            d = crash_env.Scenario.preset("default-2v2").to_dict()
            d["trains"][0]["speed_kmh"], d["gap"] = info["speed_kmh"], info["gap_m"]
            sim = crash_env.simulate(d, 4.0, controls={"damping": [c, c, c]})
            assert np.abs(sim.a).max() / 9.81 == pytest.approx(info["peak_decel_g"], rel=1e-6)


def test_damping_range_narrower_than_its_logarithm_resolves():
    """c_max one ulp above c_min: the two logarithms are equal, and the normalised damping in the
    observation is 0 (as for c_max == c_min), not 0/0. Found by the property test."""
    d = crash_env.Scenario.preset("default-2v2").to_dict()
    for s in [d["contact"], *(t["coupler"] for t in d["trains"])]:
        if s.get("semi_active"):
            s["semi_active"]["c_min"] = s["damping"] = 1e5
            s["semi_active"]["c_max"] = float(np.nextafter(1e5, np.inf))
    env = crash_env.TrainCollisionEnv(scenario=d)
    obs, _ = env.reset(seed=0)
    for _ in range(50):
        assert np.all(np.isfinite(obs)), obs
        obs, *_ = env.step(env.action_space.sample())
    assert np.all(np.isfinite(obs))


def test_info_layout_matches_info_and_infos_into_checks_blocks():
    venv = TrainCollisionVectorEnv(autoreset_mode="same_step", num_envs=5)
    venv.reset(seed=1)
    core = venv.core
    one = core.info(2)
    flat = [k for k, v in one.items() if not isinstance(v, dict)]
    flat += [f"energy.{k}" for k in one["energy"]]
    layout = core.info_layout()
    assert sorted(name for name, _ in layout) == sorted(flat)
    kinds = {kind: [name for name, k in layout if k == kind] for kind in ("float", "flag", "per_interface")}
    fl = np.zeros((len(kinds["float"]), 5))
    fg = np.zeros((len(kinds["flag"]), 5), bool)
    pi = np.zeros((len(kinds["per_interface"]), 5, 3))
    core.infos_into([2], fl, fg, pi)
    assert fl[kinds["float"].index("time"), 2] == one["time"]
    np.testing.assert_array_equal(pi[kinds["per_interface"].index("max_deflection_m"), 2], one["max_deflection_m"])
    assert not fl[:, [0, 1, 3, 4]].any()  # only the listed env's rows are written
    with pytest.raises(ValueError, match=r"floats has shape \[.*\], expected"):
        core.infos_into([2], np.zeros((2, 5)), fg, pi)
    with pytest.raises(ValueError, match="env index"):
        core.infos_into([7], fl, fg, pi)
