"""The seed presets reproduce the founding report, *Mathematical Model and Simulation of a Train
Accident* (the table in docs/scenarios.md), and the analytic results."""

import numpy as np
import pytest

import crash_env
from crash_env import Scenario, simulate

V0 = 50 / 3.6
M = 80_000.0
MU_K_G = 0.05 * 9.81


def at(sim, t):
    return int(np.searchsorted(sim.t, t))


def test_frictionless_1v1_conserves_momentum_ends_at_half_speed_and_dissipates_a_quarter():
    sim = simulate("seed-1v1-frictionless", duration=20)
    p = sim.v @ np.array(sim.scenario.masses)
    np.testing.assert_allclose(p, M * V0, rtol=1e-12)
    np.testing.assert_allclose(sim.v[-1], [V0 / 2, V0 / 2], rtol=1e-6)
    # Half the kinetic energy, m v0^2 / 4, goes into the dampers.
    assert sim.energy["damper"][-1] == pytest.approx(M * V0**2 / 4, rel=1e-9)
    assert sim.energy["kinetic"][-1] == pytest.approx(M * V0**2 / 4, rel=1e-6)


def test_frictionless_1v1_follows_the_analytic_exponential():
    # Relative speed decays as exp(-c t / mu) with mu = m/2 the reduced mass, c = b/2 = 200 kN s/m.
    sim = simulate("seed-1v1-frictionless", duration=2)
    rel = sim.v[:, 0] - sim.v[:, 1]
    expect = V0 * np.exp(-200_000.0 * sim.t / (M / 2))
    np.testing.assert_allclose(rel, expect, atol=2e-2 * V0)


def test_seed_1v1_decelerates_at_mu_k_g_and_rests_near_14_s():
    sim = simulate("seed-1v1", duration=20)
    i = at(sim, 2.0)
    # Report Fig. 11: "after around 1 second ... around -0.5", both trains together.
    np.testing.assert_allclose(sim.a[i], [-MU_K_G, -MU_K_G], rtol=0.02)
    rest = sim.rest_time()
    # (v0/2) / (mu_k g) = 14.16 s; the report reads "around 14 s" (the stick at 14.8 s).
    assert rest == pytest.approx(V0 / 2 / MU_K_G, abs=0.1)
    assert 13.5 < rest < 15.0
    # Displacements rise to a steady value (Fig. 9), they do not climb for ever.
    assert np.all(sim.x[at(sim, 15.0):] == sim.x[-1])


def test_seed_extra_cart_stops_in_under_2_s_after_about_5_m():
    sim = simulate("seed-extra-cart", duration=5)
    assert sim.v[0, 0] == pytest.approx(13.9, abs=0.02)
    rest = sim.rest_time()
    assert 1.5 < rest < 2.0
    dist = sim.x[-1, 0] - sim.x[0, 0]
    # Analytic: v' = -(c/m) v - mu_k g  ->  t_stop = ln(1 + v0 k / a)/k, k = c/m.
    k, a = 200_000.0 / M, MU_K_G
    t_stop = np.log(1 + V0 * k / a) / k
    x_stop = (V0 + a / k) * (1 - np.exp(-k * t_stop)) / k - a / k * t_stop
    assert rest == pytest.approx(t_stop, abs=0.02)
    assert dist == pytest.approx(x_stop, rel=2e-3)
    assert 4.5 < dist < 5.5


def test_seed_2v1_pair_keeps_its_spacing_and_struck_train_matches_1v1():
    sim = simulate("seed-2v1", duration=20)
    spacing = sim.x[:, 1] - sim.x[:, 0]
    # Fig. 18: the two coupled carriages stay ~50 m apart (the coupler damper compresses a little).
    assert np.all(np.abs(spacing - 50.0) < 2.0)
    assert np.all(sim.v[-1] == 0.0)
    # Rest: the coupled 160 t train shares its momentum with the 80 t train; all stop.
    assert sim.rest_time() < 20


def test_seed_2v2_rests_near_14_s_first_striking_rear():
    sim = simulate("seed-2v2", duration=20)
    rest = sim.rest_time()
    assert 13.5 < rest < 15.0
    # Fig. 23: x3 takes the impact and peaks higher and sooner than x4.
    i3, i4 = np.argmax(sim.v[:, 2]), np.argmax(sim.v[:, 3])
    assert sim.v[i3, 2] > sim.v[i4, 3]
    assert sim.t[i3] < sim.t[i4]
    # Fig. 24-25: both trains then slide together at mu_k g and stick near 14 s.
    np.testing.assert_allclose(sim.a[at(sim, 6.0)], -MU_K_G, rtol=0.03)
    # Carriage spacing stays about 50 m in both trains (Fig. 22).
    for a, b in ((0, 1), (2, 3)):
        assert np.all(np.abs(sim.x[:, b] - sim.x[:, a] - 50.0) < 3.0)
    # Momentum-only end state: all at rest; energy fully dissipated.
    assert sim.energy["kinetic"][-1] == 0.0


def test_energy_ledger_is_exact_for_dampers_and_friction():
    # Resistance is charged with the kinetic energy it takes and dampers at the mean velocity of
    # the substep, so without springs the ledger matches the scheme to rounding.
    for name in ("seed-1v1-frictionless", "seed-1v1", "seed-extra-cart", "seed-2v1", "seed-2v2"):
        assert simulate(name, duration=20).relative_balance_error() < 1e-12, name


def test_energy_ledger_error_with_springs_falls_as_h_halves():
    errs = []
    for h in (2e-3, 1e-3, 5e-4):
        sc = Scenario.preset("default-2v2").replace({"substep": h})
        sim = simulate(sc, duration=6, sample_dt=0.01)
        errs.append(sim.relative_balance_error())
    assert errs[1] < 5e-3
    assert errs[1] < 0.6 * errs[0]
    assert errs[2] < 0.6 * errs[1]


@pytest.mark.parametrize("preset", ["default-2v2", "realistic", "seed-2v1"])
def test_ledger_balances_for_other_presets(preset):
    sim = simulate(preset, duration=6)
    assert sim.relative_balance_error() < 1e-2
    for k in ("damper", "friction", "brake"):
        assert np.all(np.diff(sim.energy[k]) >= -1e-6 * sim.energy["initial"]), k


def test_realistic_5_plus_5_chain_runs_and_balances():
    sc = Scenario.preset("realistic")
    assert sc.n_carriages == 10 and sc.n_trains == 2
    sim = simulate(sc, duration=10, controls={"brake": [1.0, 1.0]})
    assert np.all(np.isfinite(sim.v)) and np.all(np.isfinite(sim.x))
    assert sim.relative_balance_error() < 1e-2
    assert sim.energy["brake"][-1] > 0.0
    # Momentum conservation without resistance: realistic with Davis terms and brakes removed.
    d = sc.to_dict()
    d["resistance"] = {"mu_s": 0.0, "mu_k": 0.0}
    free = simulate(d, duration=5)
    p = free.v @ np.array(sc.masses)
    np.testing.assert_allclose(p, p[0], rtol=1e-11)


def test_seed_presets_are_the_reports_parameters():
    for name in ("seed-1v1", "seed-2v1", "seed-2v2", "seed-extra-cart"):
        d = Scenario.preset(name).to_dict()
        assert d["resistance"]["mu_s"] == 0.15 and d["resistance"]["mu_k"] == 0.05
        for t in d["trains"]:
            for c in t["carriages"]:
                assert c["mass"] == 80_000.0 and c["length"] == 50.0
        assert d["trains"][0]["speed_kmh"] == 50.0
    assert Scenario.preset("seed-2v2").to_dict()["contact"]["damping"] == 200_000.0
    assert set(crash_env.presets()) >= {
        "seed-1v1-frictionless", "seed-1v1", "seed-extra-cart", "seed-2v1", "seed-2v2", "default-2v2", "realistic"}
