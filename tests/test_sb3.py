"""The native SB3 VecEnv: protocol, wrappers, and a short real PPO run."""

import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

from crash_env import TrainCollisionEnv
from crash_env.sb3 import TrainCollisionVecEnv


def test_is_a_vecenv_with_same_step_reset_and_terminal_observation():
    venv = TrainCollisionVecEnv(num_envs=4, max_time=0.3)
    assert isinstance(venv, VecEnv)
    venv.seed(7)
    obs = venv.reset()
    assert obs.shape == (4, 18)
    done_seen = False
    for _ in range(40):
        obs, r, dones, infos = venv.step(np.zeros((4, 3), np.float32))
        assert r.dtype == np.float32 and dones.dtype == bool and len(infos) == 4
        for i in np.nonzero(dones)[0]:
            done_seen = True
            assert infos[i]["terminal_observation"].shape == (18,)
            assert "TimeLimit.truncated" in infos[i]
            assert "peak_decel_g" in infos[i]
            assert obs[i, -1] == 0.0  # the returned obs is the new episode's first
    assert done_seen


def test_seed_matches_single_env():
    venv = TrainCollisionVecEnv(num_envs=3)
    venv.seed(40)
    obs = venv.reset()
    for i in range(3):
        o, _ = TrainCollisionEnv().reset(seed=40 + i)
        np.testing.assert_array_equal(obs[i], o)


def test_attr_methods_and_options():
    venv = TrainCollisionVecEnv(num_envs=2)
    assert venv.get_attr("render_mode") == [None, None]
    assert venv.get_attr("action_mode", indices=[1]) == ["damping"]
    venv.set_attr("tag", "x", indices=0)
    assert venv.get_attr("tag", indices=[0]) == ["x"]
    assert venv.env_is_wrapped(VecMonitor) == [False, False]
    venv.set_options({"speed_kmh": 25.0})
    venv.reset()
    infos = venv.env_method("info")
    assert [i["speed_kmh"] for i in infos] == [25.0, 25.0]
    assert venv.env_method("state", indices=[1])[0]["v"].shape == (4,)


def test_monitor_and_normalize_wrappers():
    venv = VecNormalize(VecMonitor(TrainCollisionVecEnv(num_envs=4)), gamma=1.0)
    venv.seed(0)
    venv.reset()
    episodes = []
    rng = np.random.default_rng(0)
    for _ in range(200):
        _, _, dones, infos = venv.step(rng.uniform(-1, 1, (4, 3)).astype(np.float32))
        episodes += [i["episode"] for i in infos if "episode" in i]
    assert episodes, "VecMonitor reports finished episodes"
    assert all(e["r"] < 0 for e in episodes)
    raw = venv.get_original_reward()
    assert raw.shape == (4,)


def test_ppo_trains_a_few_thousand_steps_on_the_native_vecenv():
    venv = VecMonitor(TrainCollisionVecEnv(num_envs=8, num_threads=2))
    venv.seed(0)
    model = PPO("MlpPolicy", venv, n_steps=128, batch_size=256, n_epochs=2, seed=0, verbose=0, device="cpu")
    model.learn(total_timesteps=3072)
    assert model.num_timesteps >= 3072
    assert len(model.ep_info_buffer) > 0
    obs = venv.reset()
    act, _ = model.predict(obs, deterministic=True)
    assert act.shape == (8, 3)
    assert np.all(np.abs(np.asarray(model.ep_info_buffer[0]["r"])) < 100)


@pytest.mark.parametrize("mode", ["braking", "both"])
def test_other_action_modes(mode):
    venv = TrainCollisionVecEnv(num_envs=2, action_mode=mode)
    venv.reset()
    _, _, _, _ = venv.step(np.ones((2, venv.action_space.shape[0]), np.float32))


def test_rgb_array_frames_from_both_vector_faces():
    from crash_env import TrainCollisionVectorEnv

    v = TrainCollisionVectorEnv(num_envs=2, render_mode="rgb_array")
    v.reset(seed=0)
    assert v.render().shape == (200, 640, 3)
    s = TrainCollisionVecEnv(num_envs=2, render_mode="rgb_array")
    s.reset()
    assert s.render().shape == (200, 640, 3)
    assert [f.shape for f in s.get_images()] == [(200, 640, 3)] * 2
