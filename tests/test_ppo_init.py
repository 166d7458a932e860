"""The study's training options: potential-based shaping, the initial action mean, and PPO started
from a teacher (behaviour cloning). Short runs only (a few hundred env steps)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

from crash_env.sb3 import TrainCollisionVecEnv
from crash_env.tasks import task
from crash_env_train import agent, config, pretrain, search, train
from crash_env_train.wrappers import ShapingVecEnv

BRAKING = task("Braking2v2-v0")


def _episode_returns(venv, action: np.ndarray) -> tuple[np.ndarray, list[dict], np.ndarray]:
    """Every lane's first episode under a constant action: summed rewards, final infos and the
    first observations."""
    obs0 = venv.reset()
    n = venv.num_envs
    ret, infos, live = np.zeros(n), [None] * n, np.ones(n, dtype=bool)
    while live.any():
        _, rew, dones, inf = venv.step(np.tile(action, (n, 1)))
        ret[live] += rew[live]
        for i in np.nonzero(dones & live)[0]:
            infos[i], live[i] = inf[i], False
    return ret, infos, obs0


@pytest.mark.parametrize("action", [[1.0, -1.0], [-1.0, -1.0]])
def test_shaping_keeps_the_peak_as_the_return(action):
    # gamma 1: the shaped return telescopes to -peak - Phi(s0), Phi(s0) = -kappa * initial closing speed.
    plain = TrainCollisionVecEnv(3, 1, **BRAKING.kwargs)
    plain.seed(5)
    venv = ShapingVecEnv(TrainCollisionVecEnv(3, 1, **BRAKING.kwargs), gamma=1.0, kappa=0.3)
    venv.seed(5)
    ret, infos, obs0 = _episode_returns(venv, np.asarray(action, dtype=np.float32))
    ret_plain, infos_plain, _ = _episode_returns(plain, np.asarray(action, dtype=np.float32))
    phi0 = venv.potential(obs0)
    peaks = np.array([i["peak_decel_g"] for i in infos])
    assert peaks.tolist() == [i["peak_decel_g"] for i in infos_plain]  # the env is untouched
    assert all(not i.get("TimeLimit.truncated") for i in infos)
    np.testing.assert_allclose(ret, -peaks - phi0, atol=1e-3)
    np.testing.assert_allclose(ret_plain, -peaks, atol=1e-3)
    assert np.all(phi0 < 0)  # the trains close at the start: the potential prices the impact to come


def test_shaping_passes_through_when_disabled_and_refuses_bad_settings():
    a = np.ones((2, 2), dtype=np.float32)
    venv = ShapingVecEnv(TrainCollisionVecEnv(2, 1, **BRAKING.kwargs), gamma=0.999, enabled=False)
    plain = TrainCollisionVecEnv(2, 1, **BRAKING.kwargs)
    for v in (venv, plain):
        v.seed(1)
        v.reset()
    for _ in range(20):
        assert np.array_equal(venv.step(a)[1], plain.step(a)[1])
    with pytest.raises(ValueError, match="kappa"):
        ShapingVecEnv(plain, gamma=0.99, kappa=-1.0)
    with pytest.raises(ValueError, match="gamma"):
        ShapingVecEnv(plain, gamma=0.0)


def _args(tmp_path: Path, *extra: str):
    # Without the task's own teacher (ppo.yml clones the braking law on 300 k env steps).
    return train.parse_args(["--task", "Braking2v2-v0", "--runs", str(tmp_path / "runs"), "--n-envs", "4",
                             "--n-timesteps", "256", "--no-progress", "--hp", "n_steps=64", "--hp",
                             "batch_size=128", "--hp", "n_epochs=1", "--hp", "eval_speeds_kmh=[30]",
                             "--hp", "init_from=null", *extra])


def test_action_mean_init_sets_the_initial_mean():
    cfg = config.resolve_config(_args(Path("."), "--hp", "action_mean_init=[1, -1]"))
    env = agent.make_train_env(cfg, config.env_kwargs_of(cfg))
    model = agent.make_model(cfg, env)
    obs = env.reset()
    act, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(act, np.tile([1.0, -1.0], (4, 1)), atol=0.05)
    for bad in ("[1, -1, 0]", "[nan, 0]", "yes", "'12'"):
        with pytest.raises(ValueError, match="action_mean_init"):
            cfg = config.resolve_config(_args(Path("."), "--hp", f"action_mean_init={bad}"))
            agent.make_model(cfg, env)


@pytest.fixture(scope="module")
def teacher(tmp_path_factory) -> Path:
    """A policy-search run folder whose policy is the constant action tanh(b) = [0.8, -0.6]."""
    import yaml

    d = tmp_path_factory.mktemp("teacher") / "search" / "Braking2v2-v0_1"
    d.mkdir(parents=True)
    (d / "config.yml").write_text(yaml.safe_dump(search.run_config(BRAKING, search.SearchSettings()), sort_keys=False))
    obs_dim = TrainCollisionVecEnv(1, 1, **BRAKING.kwargs).observation_space.shape[0]
    p = search.SearchPolicy(np.zeros(obs_dim), np.ones(obs_dim), 2)
    p = p.with_params(np.concatenate([np.zeros(obs_dim * 2), np.arctanh([0.8, -0.6])]))
    p.save(d / "best_model.npz")
    return d


def test_cloning_fits_the_actor_to_the_teacher(teacher: Path):
    cfg = config.resolve_config(_args(Path(".")))
    env = agent.make_train_env(cfg, config.env_kwargs_of(cfg))
    model = agent.make_model(cfg, env)
    out = pretrain.clone_into(model, env, {"run": str(teacher), "steps": 400, "epochs": 40, "batch_size": 64,
                                           "learning_rate": 3e-3})
    assert out["env_steps"] == 400 and out["action_mse"] < 0.01
    act, _ = model.predict(env.reset(), deterministic=True)
    np.testing.assert_allclose(act, np.tile([0.8, -0.6], (4, 1)), atol=0.1)
    with pytest.raises(ValueError, match="unknown keys"):
        pretrain.settings({"run": str(teacher), "stepz": 1})
    with pytest.raises(ValueError, match="steps"):
        pretrain.settings({"run": str(teacher), "steps": 0})


def test_cloning_a_reference_controller_of_the_task():
    # The braking law as the reference data tuned it: the struck train's brakes held released (at
    # the bound -1, so fitted at -1.5 with saturated 1.5: the clipped action is the bound itself).
    import torch

    cfg = config.resolve_config(_args(Path(".")))
    env = agent.make_train_env(cfg, config.env_kwargs_of(cfg))
    model = agent.make_model(cfg, env)
    out = pretrain.clone_into(model, env, {"controller": "braking law", "steps": 400, "epochs": 40,
                                           "batch_size": 64, "learning_rate": 3e-3, "saturated": 1.5},
                              task_id=BRAKING.id)
    assert out["teacher"] == "braking law (crash_env/Braking2v2-v0)" and out["env_steps"] == 400
    assert out["action_mse"] < 0.05
    obs, struck = env.reset(), []
    for _ in range(20):
        with torch.no_grad():
            struck.append(model.policy.get_distribution(torch.as_tensor(obs)).distribution.mean[:, 1].numpy())
        obs = env.step(model.predict(obs, deterministic=True)[0])[0]
    assert np.median(struck) < -1.2  # beyond the bound, where the teacher's action is at it
    for bad in (0.5, True, "2", 11):
        with pytest.raises(ValueError, match="saturated"):
            pretrain.settings({"controller": "braking law", "saturated": bad})
    for spec, match in (({"controller": "braking law"}, "only for a task"),
                        ({"controller": "passive"}, "init_from.controller"),
                        ({"controller": "braking law", "run": "x"}, "one teacher"), ({}, "one teacher")):
        with pytest.raises(ValueError, match=match):
            pretrain.clone_into(model, env, spec, task_id=None if match == "only for a task" else BRAKING.id)


def test_discounted_returns_stop_at_episode_ends():
    r = np.array([[1.0], [1.0], [1.0], [1.0]])
    d = np.array([[False], [True], [False], [False]])
    ret, known = pretrain.discounted_returns(r, d, 0.5)
    assert ret[:2, 0].tolist() == [1.5, 1.0] and known[:, 0].tolist() == [True, True, False, False]


def test_train_with_shaping_and_a_teacher(teacher: Path, tmp_path: Path):
    run = train.train(_args(tmp_path, "--hp", "shaping={kappa: 0.3}", "--hp",
                            f"init_from={{run: {teacher}, steps: 256, epochs: 2}}"))
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["init_from"]["env_steps"] == 256
    import yaml

    cfg = yaml.safe_load((run / "config.yml").read_text())
    assert cfg["shaping"] == {"kappa": 0.3} and cfg["init_from"]["run"] == str(teacher)


def test_approach_features_extractor_matches_the_search_features(tmp_path: Path):
    import torch

    from crash_env_train import runs
    from crash_env_train.features import ApproachFeatures

    spec = search.approach_spec(BRAKING)
    venv = TrainCollisionVecEnv(4, 1, **BRAKING.kwargs)
    venv.seed(2)
    obs = [venv.reset()]
    for _ in range(30):
        obs.append(venv.step(np.ones((4, 2), dtype=np.float32))[0])
    obs = np.concatenate(obs)
    ext = ApproachFeatures(venv.observation_space, list(spec))
    out = ext(torch.as_tensor(obs)).numpy()
    np.testing.assert_allclose(out[:, :-2], obs)
    np.testing.assert_allclose(out[:, -2:], search.approach_features(obs.astype(np.float64), spec), rtol=1e-5, atol=1e-6)
    assert out[:, -1].max() > 0  # the gap is open and closing: a finite time to contact
    # A run with it trains, saves and loads (the class by its module path).
    run = train.train(_args(tmp_path, "--hp", "normalize.norm_obs=false", "--hp",
                            "policy_kwargs.features_extractor_class=approach"))
    model, _, _, _ = runs.load_run(run)
    assert isinstance(model.policy.features_extractor, ApproachFeatures)
    with pytest.raises(ValueError, match="only for a task"):
        from crash_env_train.features import resolve

        resolve({"features_extractor_class": "approach"}, None)
