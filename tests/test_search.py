"""The direct policy search (crash_env_train.search) and the braking reference law: a short learning
test on a tiny batch, the policy's round trip through a run folder, and its batched evaluation
against the suite's episode runner."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cma")

from crash_env import run_episodes  # noqa: E402
from crash_env.tasks import TASKS  # noqa: E402
from crash_env_train import baselines, reference, search  # noqa: E402

BRAKING = TASKS["crash_env/Braking2v2-v0"]
BOTH = TASKS["crash_env/Both2v2-v0"]
EN15227 = TASKS["crash_env/DampingEN15227-v0"]
TINY = search.SearchSettings(popsize=6, episodes=4, generations=4, eval_every=2, validation_episodes=3, sigma0=0.5)


def test_search_improves_on_its_initial_policy():
    """A few generations on a tiny batch lower the mean peak of the training episodes below the
    initial policy's (zero parameters: every action 0), on the same episodes."""
    res = search.search(BRAKING, TINY, progress=False)
    pol = res["policy"]
    seeds = np.arange(100, 108)
    batch = search.Batch(BRAKING, 2, len(seeds))
    f = batch.peaks(pol, np.stack([np.zeros(pol.n_params), pol.params]), seeds).mean(axis=1)
    assert f[1] < f[0]
    assert res["env_steps"] > 0 and len(res["history"]) == TINY.generations
    assert np.isfinite(res["best_validation_g"])


@pytest.mark.parametrize("t, features", [(BOTH, False), (BOTH, True), (EN15227, False)],
                         ids=["both", "both-features", "damping"])
def test_batch_matches_the_episode_runner(t, features):
    """The search's batch (candidates × episodes in one native vector env) gives, lane for lane,
    the peaks the suite's runner gives the same policy on the same seeds: on a braking task and on a
    damping task alike."""
    rng = np.random.default_rng(0)
    probe = search.Batch(t, 1, 1)
    spec = search.approach_spec(t) if features else None
    d = probe.obs_dim + (2 if features else 0)
    pol = search.SearchPolicy(np.zeros(d), np.ones(d), probe.act_dim, "mlp", 4, features=spec)
    theta = rng.normal(0, 0.5, size=(2, pol.n_params))
    seeds = np.array([11, 12, 13])
    got = search.Batch(t, 2, 3).peaks(pol, theta, seeds)
    for p in range(2):
        want = run_episodes(t.kwargs, pol.with_params(theta[p]), seeds=list(seeds)).peaks
        np.testing.assert_allclose(got[p], want, rtol=1e-12)


def test_approach_features():
    """Required deceleration over capacity and inverse time to contact, from the observation."""
    spec = search.approach_spec(BRAKING)
    iv0, iv1, ig = (int(k) for k in spec[:3])
    obs = np.zeros((2, int(ig) + 3))
    obs[:, iv0] = 10.0 / spec[3]  # 10 m/s closing
    obs[0, ig] = 20.0 / spec[4]  # 20 m open
    f = search.approach_features(obs, spec)
    np.testing.assert_allclose(f[0], [min(100 / 40 / spec[5], 4.0), 0.5])
    np.testing.assert_array_equal(f[1], [0.0, 0.0])  # gap closed


def test_policy_predict_and_save_load(tmp_path):
    pol = search.SearchPolicy(np.arange(3.0), np.ones(3), 2, "linear", params=np.arange(8.0) / 10)
    a, state = pol.predict(np.ones(3))
    assert a.shape == (2,) and state is None
    assert pol.predict(np.ones((5, 3)))[0].shape == (5, 2)
    pol.save(tmp_path / "p.npz")
    back = search.SearchPolicy.load(tmp_path / "p.npz")
    np.testing.assert_array_equal(back(np.ones((4, 3))), pol(np.ones((4, 3))))
    with pytest.raises(ValueError, match="params"):
        search.SearchPolicy(np.zeros(3), np.ones(3), 2, params=np.zeros(5))


def test_run_folder_loads_like_an_sb3_run(tmp_path):
    """A search run folder is read by the run tools (load_run, the task report)."""
    from crash_env_train.runs import load_run

    s = search.SearchSettings(popsize=4, episodes=2, generations=2, eval_every=1, validation_episodes=2)
    out = search.train(BRAKING, s, tmp_path, progress=False, evaluate=True, quiet=True)
    model, cfg, norm, path = load_run(out["run"])
    assert cfg["algo"] == "search" and norm is None and path.name == "best_model.npz"
    rep = out["report"]
    p = reference.eval_peaks(BRAKING, model)
    np.testing.assert_allclose(rep["policy"]["peaks_g"], p)
    assert rep["policy"]["over_oracle"] >= 0.99  # a two-generation policy is nowhere near the oracle


def test_settings_file_has_every_suite_task_valid():
    for t in TASKS.values():
        s = search.settings_for(t)
        assert s.popsize > 1 and s.episodes > 0
    with pytest.raises(ValueError, match="unknown keys"):
        search.SearchSettings.from_dict({"popsiz": 3})


@pytest.mark.parametrize("text, message", [
    ("- 1\n- 2\n", "a hyperparameter file is a mapping of env ids, not list"),
    ("default: 3\n", "entry 'default' must be a mapping of settings, not int"),
    ("Braking2v2-v0: [1, 2]\n", "entry 'Braking2v2-v0' must be a mapping of settings, not list"),
])
def test_a_malformed_settings_file_is_a_value_error_naming_it(tmp_path: Path, text: str, message: str):
    f = tmp_path / "search.yml"
    f.write_text(text)
    with pytest.raises(ValueError, match=re.escape(message)) as e:
        search.settings_for(BRAKING, f)
    assert str(f) in str(e.value)


def _episode(env_kwargs, controller, speed_kmh, gap_m):
    import crash_env

    env = crash_env.TrainCollisionEnv(**env_kwargs)
    obs, _ = env.reset(seed=1, options={"speed_kmh": speed_kmh, "gap_m": gap_m})
    while True:
        a = controller(obs[None])[0] if callable(controller) else controller
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            return info


def test_braking_law_stops_short_with_less_deceleration_than_full_braking():
    """At 20 km/h with a 30 m gap the train can stop short: the law stops it without a contact,
    with a peak below full braking's and not below the mean deceleration that stops it in the gap,
    v²/(2·gap)."""
    layout = baselines.Layout(BRAKING.kwargs)
    law = _episode(BRAKING.kwargs, baselines.braking_law(layout, None, 1.0, -1.0), 20.0, 30.0)
    full = _episode(BRAKING.kwargs, baselines.emergency_braking(layout), 20.0, 30.0)
    v = 20.0 / 3.6
    assert law["impact_speed_kmh"] == 0.0 and full["impact_speed_kmh"] == 0.0
    assert v**2 / (2 * 30.0) / 9.80665 <= law["peak_decel_g"] < full["peak_decel_g"]


def test_braking_law_needs_brakes():
    with pytest.raises(ValueError, match="braking action mode"):
        baselines.braking_law(baselines.Layout(TASKS["crash_env/Damping2v2-v0"].kwargs))


def test_restarts_double_the_population():
    s = search.SearchSettings(popsize=4, episodes=2, generations=4, restarts=1, eval_every=2, validation_episodes=2)
    res = search.search(BRAKING, s, progress=False)
    assert [h["restart"] for h in res["history"]] == [0, 0, 1, 1]
    steps = np.diff([0] + [h["env_steps"] for h in res["history"]])
    assert steps[2] > steps[1]  # twice the candidates per generation after the restart


def test_zero_residual_on_a_base_is_the_base():
    """With a base controller, zero parameters reproduce it exactly, and it survives save/load."""
    import tempfile
    from pathlib import Path

    spec = search.base_spec(BRAKING, reference.BRAKING_LAW)
    probe = search.Batch(BRAKING, 1, 1)
    pol = search.SearchPolicy(np.zeros(probe.obs_dim), np.ones(probe.obs_dim), probe.act_dim, base=spec)
    law = search.base_controller(spec)
    seeds = [5, 6, 7]
    np.testing.assert_array_equal(run_episodes(BRAKING.kwargs, pol, seeds=seeds).peaks,
                                  run_episodes(BRAKING.kwargs, law, seeds=seeds).peaks)
    with tempfile.TemporaryDirectory() as d:
        pol.save(Path(d) / "p.npz")
        assert search.SearchPolicy.load(Path(d) / "p.npz").base == spec


def test_peak_vs_gap_at_no_offset_is_the_evaluation_episode():
    """The gap scan of the sensitivity study replays the grid episode itself at offset 0, and a
    shifted gap changes the peak."""
    from crash_env_train import braking_study

    layout = baselines.Layout(BRAKING.kwargs)
    law = baselines.braking_law(layout, None, 1.0, -1.0)
    p, gap, speed = braking_study.peak_vs_gap(BRAKING, law, 15, np.array([0.0, 0.06]))
    seed, want_speed = BRAKING.eval_set()[15]
    assert speed == want_speed and gap > 0
    assert p[0] == run_episodes(BRAKING.kwargs, law, seeds=[seed], speeds_kmh=speed).peaks[0]
    assert p[1] != p[0]
    with pytest.raises(ValueError, match="speed-grid episode"):
        braking_study.peak_vs_gap(BRAKING, law, len(BRAKING.eval_set()) - 1, np.zeros(1))


def test_contact_only_residual_leaves_the_approach_to_the_base():
    """With ``contact_only`` the policy's output is zero while the gap is open (the base alone) and
    reaches every action in the contact; zero parameters are the base."""
    spec = search.base_spec(BRAKING, reference.BRAKING_LAW, contact_only=True)
    probe = search.Batch(BRAKING, 1, 1)
    d = probe.obs_dim
    pol = search.SearchPolicy(np.zeros(d), np.ones(d), probe.act_dim, base=spec)
    law = search.base_controller(spec)
    ig = int(search.approach_spec(BRAKING)[2])
    obs = np.full((2, d), 0.3)
    obs[1, ig] = 0.0  # gap closed
    np.testing.assert_array_equal(pol(obs), law(obs))
    bias = np.zeros(pol.n_params)
    bias[-probe.act_dim:] = -10.0  # tanh(−10) ≈ −1: twice that releases every brake from full
    a = pol.with_params(bias)(obs)
    np.testing.assert_allclose(a[0], law(obs)[0], atol=1e-6)
    np.testing.assert_allclose(a[1], -1.0, atol=1e-6)
    with pytest.raises(ValueError, match="contact_only"):
        search.SearchSettings(contact_only=True)


def test_a_search_starts_from_an_earlier_run(tmp_path):
    """``init``: the new search starts from the run's best policy (never ends worse than it on the
    validation set) and refuses a run of another policy form or task."""
    s = search.SearchSettings(popsize=4, episodes=2, generations=1, eval_every=1, validation_episodes=2)
    first = search.train(EN15227, s, tmp_path, progress=False, evaluate=False)
    pol = search.initial_policy(first["run"], EN15227, s)
    np.testing.assert_array_equal(pol.params, search.SearchPolicy.load(Path(first["run"]) / "best_model.npz").params)
    again = search.train(EN15227, s, tmp_path, progress=False, evaluate=False, init=first["run"])
    assert again["best_validation_g"] <= first["best_validation_g"]
    with pytest.raises(ValueError, match=r"differs from the settings in \['hidden', 'policy'\]"):
        search.initial_policy(first["run"], EN15227, search.SearchSettings(policy="mlp"))
    with pytest.raises(ValueError, match="a policy search run of crash_env/Both2v2-v0 is needed"):
        search.initial_policy(first["run"], BOTH, s)
