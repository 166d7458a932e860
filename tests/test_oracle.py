"""The oracle (crash_env_train.oracle), the normalised score and the reference data file
(crash_env_train.reference): fast checks with a tiny search budget."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("cma")

from crash_env import run_episodes  # noqa: E402
from crash_env.tasks import TASKS  # noqa: E402
from crash_env_train import baselines, bounds, oracle, reference  # noqa: E402

#: The env reports peaks of 10 ms means, which may dip a few % below the continuous-time bound
#: (crash_env_train/bounds.py); the allowance for the oracle on the single interface.
BOUND_ALLOWANCE = 0.03

TINY = oracle.OracleSettings(budget=240, refine_budget=120, n_constants=9, restarts=1)
D1 = TASKS["crash_env/Damping1v1-v0"]


def _episode_baselines(t, seed, speed):
    """Passive and the best constant damping (log grid) of one episode, via run_episodes."""
    layout = baselines.Layout(t.kwargs)
    lo, hi = layout.c_range[0]
    grid = np.geomspace(lo, hi, 41)
    fixed = run_episodes(t.kwargs, baselines.per_env_constant(layout, grid), seeds=[seed] * len(grid),
                         speeds_kmh=speed).peaks
    one = run_episodes(t.kwargs, layout.passive, seeds=[seed], speeds_kmh=speed)
    return layout, float(one.peaks[0]), float(fixed.min()), one.infos[0]


@pytest.mark.parametrize("task_id, k", [("crash_env/Damping1v1-v0", 8), ("crash_env/Damping2v2-v0", 30)])
def test_oracle_beats_passive_and_best_fixed(task_id, k):
    t = TASKS[task_id]
    seed, speed = t.eval_set()[k]
    layout, passive, fixed, _ = _episode_baselines(t, seed, speed)
    res = oracle.solve(oracle.Episode(t, seed, speed, layout), TINY)
    assert res["peak_g"] <= passive + 1e-9
    assert res["peak_g"] <= fixed + 1e-9
    # The best schedule replayed gives the peak reported.
    ep = oracle.Episode(t, seed, speed, layout)
    assert ep.peaks(res["actions"][None])[0] == pytest.approx(res["peak_g"], abs=1e-9)


def test_oracle_respects_the_exact_bound_on_the_single_interface():
    for k in (0, 16, 20):
        seed, speed = D1.eval_set()[k]
        layout, _, _, info = _episode_baselines(D1, seed, speed)
        bound = bounds.lower_bound_g(D1.kwargs["scenario"], info["impact_speed_kmh"])
        res = oracle.solve(oracle.Episode(D1, seed, speed, layout), TINY)
        assert res["peak_g"] >= (1 - BOUND_ALLOWANCE) * bound, (k, res["peak_g"], bound)


def test_candidates_are_evaluated_as_one_batch():
    seed, speed = D1.eval_set()[4]
    ep = oracle.Episode(D1, seed, speed)
    settings = oracle.OracleSettings(budget=120, refine_budget=0, restarts=0, n_constants=5)
    oracle.solve(ep, settings)
    lam = 4 + int(3 * math.log(settings.knots))  # CMA-ES population of the 8-knot schedule
    gens = [n for n in ep.batch_sizes if n == lam]
    assert len(gens) >= 5
    assert ep.env(lam).num_envs == lam
    assert sum(gens) >= 0.8 * settings.budget
    # Every lane of a batch replays the same episode: one schedule copied P times gives P equal peaks.
    sched = np.repeat(np.asarray(ep.layout.passive, np.float32)[None, None], lam, axis=0)
    p = ep.peaks(sched)
    assert np.all(p == p[0])


def test_normalised_score():
    ns = reference.normalised_score
    assert ns(10.0, 10.0, 4.0) == 0.0
    assert ns(10.0, 4.0, 4.0) == 1.0
    assert ns(10.0, 7.0, 4.0) == pytest.approx(0.5)
    np.testing.assert_allclose(ns([10.0, 8.0], [10.0, 5.0], [4.0, 5.0]), [0.0, 1.0])


def test_data_file():
    data = reference.load()
    assert data["version"] >= 1 and data[reference.DIGEST_KEY] == reference.peaks_digest(data)
    assert "python -m crash_env_train.reference" in data["command"]
    assert set(data["tasks"]) == set(TASKS)
    ok = [tid for tid, e in data["tasks"].items() if e["status"] == "ok"]
    assert {"crash_env/Damping1v1-v0", "crash_env/Damping2v2-v0"} <= set(ok)
    for tid, e in data["tasks"].items():
        assert e["status"] in ("ok", "missing")
        if e["status"] != "ok":
            assert "controllers" not in e  # missing means no numbers, not placeholders
            continue
        n = len(TASKS[tid].eval_set())
        assert [(x["seed"], x["speed_kmh"]) for x in e["episodes"]] == TASKS[tid].eval_set()
        for c in ("date", "machine", "command", "wall_time_s"):
            assert e[c]
        ctrl = e["controllers"]
        p_oracle = np.asarray(ctrl["oracle"]["peaks_g"])
        for label, s in ctrl.items():
            assert len(s["peaks_g"]) == n, (tid, label)
            assert s["mean_g"] == pytest.approx(np.mean(s["peaks_g"]), abs=1e-5), (tid, label)
            assert s["normalised_score"] == pytest.approx(
                reference.normalised_score(ctrl["passive"]["mean_g"], s["mean_g"], ctrl["oracle"]["mean_g"]))
            if label != "lower bound":
                assert np.all(p_oracle <= np.asarray(s["peaks_g"]) + 1e-5), (tid, label)
        assert ctrl["passive"]["normalised_score"] == 0.0 and ctrl["oracle"]["normalised_score"] == 1.0
        # The settings recorded are the ones the code solves the task with now.
        assert oracle.OracleSettings(**e["oracle_settings"]) == oracle.settings_for(tid), tid
        for imp in e.get("oracle_improvements", []):
            if "runs" in imp:  # around trained policies: by hand, or at the end of the suite
                assert imp["command"].startswith(("python -m crash_env_train.reference --improve-from",
                                                  "python -m crash_env_train.suite "))
            elif "controllers" in imp:
                assert imp["command"].startswith("python -m crash_env_train.reference --controllers")
                assert set(imp["controllers"]) <= set(ctrl)
            else:
                assert imp["command"].startswith("python -m crash_env_train.reference --resolve")
                # A pass searched the task's schedule as it is now: its settings differ from the
                # entry's at most in the seed (a restart, --seed) and the budgets (passes run
                # before the task's budget was raised).
                same = ("seed", "budget", "refine_budget")
                assert {k: v for k, v in imp["settings"].items() if k not in same} == \
                    {k: v for k, v in e["oracle_settings"].items() if k not in same}, tid
                restart = imp["settings"]["seed"] != e["oracle_settings"]["seed"]
                assert (f"--seed {imp['settings']['seed']}" in imp["command"]) == restart
            for c in imp["episodes"]:
                assert c["after_g"] < c["before_g"]
                assert c["after_g"] <= c.get("best_policy_g", c["after_g"]) * (1 + 1e-6)
                assert p_oracle[c["episode"]] <= c["after_g"] + 1e-6
        if "convergence" in e:
            c = e["convergence"]
            assert c["factor"] > 1 and abs(c["relative_change"]) < 0.1
            # Measured against the oracle the file holds now.
            assert c["mean_at_budget_g"] == pytest.approx(p_oracle[c["episodes"]].mean(), abs=1e-6), tid
        if TASKS[tid].exact_bound:
            assert np.all(p_oracle >= (1 - BOUND_ALLOWANCE) * np.asarray(ctrl["lower bound"]["peaks_g"]))
    table = reference.improvements_markdown(data)
    assert table.count("\n") == 2 + sum(len(e.get("oracle_improvements", [])) for e in data["tasks"].values())


def test_convergence_check_against_the_data_file():
    """--convergence reruns the oracle on chosen episodes and compares with the stored peaks there."""
    t = TASKS["crash_env/Damping1v1-v0"]
    entry = reference.load()["tasks"][t.id]
    conv = reference.convergence(t, entry, 0.02, [0, 16])
    stored = np.asarray(entry["controllers"]["oracle"]["peaks_g"])[[0, 16]]
    assert conv["episodes"] == [0, 16] and conv["mean_at_budget_g"] == pytest.approx(stored.mean())
    assert conv["mean_at_factor_g"] == pytest.approx(np.mean(conv["peaks_at_factor_g"]), abs=1e-5)
    assert conv["relative_change"] == pytest.approx(conv["mean_at_factor_g"] / conv["mean_at_budget_g"] - 1)
    assert conv["mean_of_best_g"] <= min(conv["mean_at_budget_g"], conv["mean_at_factor_g"]) + 1e-9


def test_improve_searches_around_given_sequences():
    """improve() starts from the best given sequence exactly (a zero change is the sequence itself)
    and never ends above it."""
    t = TASKS["crash_env/Damping2v2-v0"]
    ep = oracle.Episode(t, *t.eval_set()[6])
    fb = ep.rollout(baselines.feedback_law(ep.layout, 0.9))
    passive = np.repeat(np.asarray(ep.layout.passive, np.float32)[None], ep.max_steps, axis=0)
    sched = oracle.episode_schedule(ep, TINY, ep.rollout(ep.layout.passive)).doubled()
    full = oracle._pad([fb["actions"]], ep.max_steps)[0]
    base = oracle.Residual(full, sched).actions(np.zeros((1, sched.dim)))[0]
    assert np.array_equal(base, np.clip(full, -1, 1))
    out = oracle.improve(ep, {"feedback": fb["actions"], "passive": passive}, TINY, budget=200)
    assert out["peak_g"] <= fb["peak"] + 1e-12 and out["evaluations"] > 100
    assert float(ep.peaks(out["actions"][None])[0]) == pytest.approx(out["peak_g"], abs=1e-12)


@pytest.mark.slow
def test_improve_from_a_run_only_lowers_the_oracle(tmp_path):
    """--improve-from keeps the file consistent: oracle peaks never rise, scores are recomputed."""
    from crash_env_train import train

    run = train.train(train.parse_args(["--task", "Damping1v1-v0", "--runs", str(tmp_path), "--no-progress",
                                        "--n-envs", "8", "--n-timesteps", "1024", "--eval-freq", "1024",
                                        "--hp", "n_steps=128", "--hp", "batch_size=256"]))
    data = reference.load()
    entry = data["tasks"][D1.id]
    before = np.asarray(entry["controllers"]["oracle"]["peaks_g"])
    # Pretend the oracle were poor on two episodes: there the tiny policy beats it and improve() runs.
    entry["controllers"]["oracle"]["peaks_g"] = list(before * np.where(np.arange(len(before)) < 2, 10.0, 1.0))
    imp = reference.improve_from(entry, [run], budget_factor=0.01)
    after = np.asarray(entry["controllers"]["oracle"]["peaks_g"])
    assert [e["episode"] for e in imp["episodes"]] == [0, 1]
    assert np.all(after[:2] < 10 * before[:2]) and np.array_equal(after[2:], before[2:])
    # The policy's own sequence replayed open loop (its batched closed-loop inference can differ
    # in the last bits of an action) is the search's start, so it ends at or below the policy.
    assert all(e["after_g"] <= e["best_policy_g"] * (1 + 1e-6) for e in imp["episodes"])
    assert entry["controllers"]["oracle"]["mean_g"] == pytest.approx(after.mean())
    assert entry["controllers"]["oracle"]["normalised_score"] == 1.0


def test_task_settings_name_tasks():
    assert set(oracle.TASK_SETTINGS) <= set(TASKS)
    assert oracle.settings_for("crash_env/Damping1v1-v0") == oracle.OracleSettings()


def test_focused_knots_cover_the_peak_then_the_window():
    """With ``focus``, ``knots`` knots span focus x (peak step - start), then ``tail_knots`` reach
    the even spread's last knot; brakes after the contact share them (``both`` tasks)."""
    t = TASKS["crash_env/Both2v2-v0"]
    ep = oracle.Episode(t, *t.eval_set()[16])
    ref = ep.rollout(baselines.emergency_braking(ep.layout))
    even = oracle.episode_schedule(ep, oracle.OracleSettings(), ref)
    fs = oracle.OracleSettings(focus=2.0, tail_knots=3)
    focused = oracle.episode_schedule(ep, fs, ref)
    start, last = even.knots[0][0], even.knots[0][-1]
    assert ref["contact_step"] is not None and start < ref["peak_step"] < last
    damp = focused.knots[0]
    assert len(damp) == fs.knots + fs.tail_knots and np.all(np.diff(damp) > 0)
    assert damp[0] == start and damp[-1] == last
    assert damp[fs.knots - 1] == pytest.approx(start + 2.0 * (ref["peak_step"] - start))
    brake = focused.knots[-1]
    assert np.array_equal(brake[-len(damp):], damp) and np.all(brake[:-len(damp)] < start)
    # The even spread is unchanged without focus.
    assert np.allclose(even.knots[0], np.linspace(start, last, 8))


class _Quadratic:
    """A stand-in episode and schedule: the 'peak' of a point is its squared distance to ``c``."""

    def __init__(self, c):
        self.c, self.dim, self.evaluations = np.asarray(c, float), len(c), 0

    def actions(self, x):
        return np.atleast_2d(x)

    def peaks(self, X):
        self.evaluations += len(X)
        return ((np.atleast_2d(X) - self.c) ** 2).sum(axis=1)


@pytest.mark.parametrize("combine", [False, True])
def test_pattern_search_descends(combine):
    q = _Quadratic(np.linspace(-0.3, 0.3, 24))
    x0 = np.zeros(q.dim)
    best = oracle._Best()
    x = oracle._pattern(q, q, x0, q.peaks(x0[None])[0], 2000, best, [], combine=combine)
    f = q.peaks(x[None])[0]
    assert f < q.peaks(x0[None])[0] and best.peak == pytest.approx(f)
    if combine:
        # Moving every improving coordinate at once: most of the way within the same budget,
        # where single moves change one coordinate per batch of 2 x 24 evaluations.
        single = oracle._pattern(q, q, x0, q.peaks(x0[None])[0], 2000, oracle._Best(), [])
        assert f < 0.2 * q.peaks(single[None])[0]


@pytest.mark.slow
def test_resolve_only_lowers_the_oracle():
    """--resolve keeps the lower peak per episode and records the settings it solved with."""
    data = reference.load()
    entry = data["tasks"][D1.id]
    before = np.asarray(entry["controllers"]["oracle"]["peaks_g"])
    entry["controllers"]["oracle"]["peaks_g"] = list(before * np.where(np.arange(len(before)) < 2, 10.0, 1.0))
    res = reference.resolve_entry(D1, entry, TINY)
    after = np.asarray(entry["controllers"]["oracle"]["peaks_g"])
    assert {0, 1} <= {c["episode"] for c in res["episodes"]}
    assert np.all(after <= np.where(np.arange(len(before)) < 2, 10.0, 1.0) * before + 1e-9)
    assert np.all(after[:2] < 10 * before[:2])
    assert entry["oracle_settings"] == res["settings"] == oracle.settings_dict(TINY)
    assert entry["controllers"]["oracle"]["mean_g"] == pytest.approx(after.mean())
    assert entry["controllers"]["oracle"]["normalised_score"] == 1.0


@pytest.mark.slow
def test_resolve_with_a_seed_is_a_restart():
    """--resolve --seed runs the same settings with another search seed: the pass records that
    seed, the entry keeps the settings a convergence check doubles."""
    data = reference.load()
    entry = data["tasks"][D1.id]
    res = reference.resolve_entry(D1, entry, TINY, seed=TINY.seed + 6)
    assert res["settings"] == {**oracle.settings_dict(TINY), "seed": TINY.seed + 6}
    assert entry["oracle_settings"] == oracle.settings_dict(TINY)


def test_convergence_table_refuses_a_stale_check():
    data = reference.load()
    tid = next(t for t, e in data["tasks"].items() if "convergence" in e)
    reference.convergence_markdown(data)
    i = data["tasks"][tid]["convergence"]["episodes"][0]
    data["tasks"][tid]["controllers"]["oracle"]["peaks_g"][i] *= 0.5
    with pytest.raises(ValueError, match="changed after its convergence check"):
        reference.convergence_markdown(data)


def test_split_constants_warm_start_the_contact_and_the_couplers_apart():
    """With ``split_constants`` the warm starts also hold the contact's damper at one constant of
    the grid and the couplers' at another, every pair; without it only every damper alike."""
    t = TASKS["crash_env/Damping2v2-v0"]  # dampers: coupler, contact, coupler
    ep = oracle.Episode(t, 1_000_000, 40.0)
    plain = oracle._warm_sequences(ep, oracle.OracleSettings(n_constants=3))
    split = oracle._warm_sequences(ep, oracle.OracleSettings(n_constants=3, split_constants=True))
    extra = {k: v for k, v in split.items() if k not in plain}
    assert set(plain) <= set(split) and len(extra) == 9
    grid = ep.layout.c_grid(3)
    pairs = set()
    for seq in extra.values():
        c = [float(ep.layout.core.damping_of_action(j, seq[:, k])[0]) for k, j in enumerate(ep.layout.semi)]
        assert c[0] == pytest.approx(c[2])  # the two couplers alike
        pairs.add((int(np.argmin(abs(grid - c[1]))), int(np.argmin(abs(grid - c[0])))))
    assert pairs == {(a, b) for a in range(3) for b in range(3)}
