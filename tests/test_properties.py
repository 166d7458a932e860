"""Property tests (hypothesis) of the physics through the Python API (the invariants listed in
docs/robustness.md).

Random valid scenarios (1-2 trains of 1-6 carriages; random masses, couplers, contact, strokes,
end stops, semi-active ranges, barrier, friction, Davis terms, brakes, gaps and speeds; substep
``min(1 ms, 0.5 * max_stable_substep)``) and random open-loop commands (damping and brakes held for
10 ms each), simulated for up to 1 s and sampled at every substep. Checked at every substep:

* all state finite;
* resistance never accelerates a carriage: ``|v| <= |v*|`` and no sign change against the
  friction-free velocity ``v* = v_prev + h·f/m`` (``f``: the interface forces of that substep);
* contacts never pull (force >= 0);
* a carriage at rest under a net force within its static capacity (friction plus brake) stays
  exactly at rest;
* the energy ledger balances: relative error <= ``LEDGER_TOL`` = 0.15 at h <= 1 ms (first order in h;
  median about 1e-4, 99th percentile 1.5e-2), and at h/4 it is at most half the error at h; checked
  when the initial energy is at least 1 J (the ledger charges friction ``m·(v* − v)·v`` with the
  new velocity, so a carriage that stops within a substep drops its last ``½·m·v*²``: negligible
  unless the whole initial energy is that small);
* momentum is conserved to 1e-9 (relative) without friction, brakes and barrier.

Examples per test: 15 by default; ``HYPOTHESIS_PROFILE=long`` runs 400.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, note, settings
from hypothesis import strategies as st

import crash_env
from crash_env import Scenario

LEDGER_TOL = 0.15
MOMENTUM_TOL = 1e-9
#: The ledger is checked relative to the initial energy when that is at least 1 J.
MIN_ENERGY = 1.0
DURATION = 1.0
MAX_SAMPLES = 20_000

_LONG = os.environ.get("HYPOTHESIS_PROFILE") == "long"
PROFILE = settings(
    max_examples=400 if _LONG else 15,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def log_uniform(lo: float, hi: float):
    return st.floats(math.log(lo), math.log(hi)).map(math.exp)


@st.composite
def interfaces(draw, semi: bool | None = None):
    d = {
        "stiffness": draw(st.one_of(st.just(0.0), log_uniform(1e4, 2e7))),
        "damping": draw(st.one_of(st.just(0.0), log_uniform(1e3, 1e6))),
        "end_stop_stiffness": draw(log_uniform(1e6, 1e8)),
        "end_stop_damping": draw(st.one_of(st.just(0.0), log_uniform(1e3, 1e6))),
    }
    if draw(st.booleans()):
        d["stroke"] = draw(st.floats(0.05, 1.0))
    if semi if semi is not None else draw(st.booleans()):
        c_min = draw(log_uniform(1e3, 1e5))
        c_max = c_min * draw(log_uniform(1.0, 100.0))
        d["damping"] = min(max(c_min * (c_max / c_min) ** draw(st.floats(0.0, 1.0)), c_min), c_max)
        d["semi_active"] = {"c_min": c_min, "c_max": c_max, "lag": draw(st.floats(0.0, 0.05))}
    return d


@st.composite
def carriages(draw):
    return {
        "mass": draw(log_uniform(5e3, 1e5)),
        "length": draw(st.floats(5.0, 30.0)),
        "brake_force": draw(st.one_of(st.just(0.0), st.floats(0.0, 3e5))),
        "brake_lag": draw(st.floats(0.0, 2.0)),
    }


@st.composite
def scenarios(draw, frictionless: bool = False, semi_contact: bool | None = None):
    n_trains = draw(st.integers(2 if semi_contact else 1, 2))
    trains = []
    for t in range(n_trains):
        trains.append(
            {
                "carriages": draw(st.lists(carriages(), min_size=1, max_size=6)),
                "coupler": draw(interfaces()),
                "speed_kmh": draw(st.floats(0.0, 100.0) if t == 0 else st.floats(-30.0, 30.0)),
            }
        )
    mu_k = draw(st.floats(0.0, 0.2))
    d = {
        "name": "hypothesis",
        "trains": trains,
        "contact": draw(interfaces(semi=semi_contact)),
        "resistance": {"mu_k": mu_k, "mu_s": mu_k + draw(st.floats(0.0, 0.2))},
        "adhesion": draw(st.floats(0.0, 0.3)),
        "gap": draw(st.one_of(st.just(0.0), st.floats(0.0, 1.0))),
        "substep": 1e-7,  # replaced below by the stable substep
    }
    if draw(st.booleans()):
        d["resistance"].update(
            davis_a=draw(st.floats(0.0, 20.0)), davis_b=draw(st.floats(0.0, 1.0)), davis_c=draw(st.floats(0.0, 0.05))
        )
    if draw(st.integers(0, 2)) == 0:
        d["barrier"] = draw(interfaces())
    if frictionless:
        d["resistance"] = {"mu_s": 0.0, "mu_k": 0.0}
        d.pop("barrier", None)
        for t in trains:
            for c in t["carriages"]:
                c["brake_force"] = 0.0
    sc = Scenario.from_dict(d)
    return sc.replace({"substep": min(1e-3, 0.5 * sc.max_stable_substep())})


commands = st.lists(st.floats(0.0, 1.0), min_size=1, max_size=40)


def controls(sc: Scenario, cmd: list[float], rows: int, per_step: int) -> dict:
    """Damping (log-scaled over each semi-active range) and brake commands, held per control step."""
    semi = sc.semi_active_interfaces
    d = sc.to_dict()
    specs = [t["coupler"] for t in d["trains"]]
    ranges = []
    for j in semi:
        kind = sc.interface_kinds[j]
        if kind == "coupler":
            train = sc.train_of[j]
            sa = specs[train]["semi_active"]
        elif j == sc.n_carriages - 1:
            sa = d["barrier"]["semi_active"]
        else:
            sa = d["contact"]["semi_active"]
        ranges.append((sa["c_min"], sa["c_max"]))
    n_cmd = len(semi) + sc.n_trains
    k = np.arange(rows) // per_step
    idx = (k[:, None] * n_cmd + np.arange(n_cmd)[None, :]) % len(cmd)
    u = np.asarray(cmd)[idx]
    out = {"brake": u[:, len(semi):]}
    if semi:
        lo = np.array([r[0] for r in ranges])
        hi = np.array([r[1] for r in ranges])
        out["damping"] = lo * (hi / lo) ** u[:, : len(semi)]
    return out


def run(sc: Scenario, cmd: list[float], sample_every: int = 1):
    """Simulate, sampling every ``sample_every`` substeps; commands held for 10 ms."""
    h = sc.substep
    dt = h * sample_every
    n = int(min(DURATION / dt, MAX_SAMPLES))
    per_step = max(1, round(0.01 / dt))
    return crash_env.simulate(sc, duration=n * dt, controls=controls(sc, cmd, n, per_step), sample_dt=dt)


def net_force(force: np.ndarray, n_car: int) -> np.ndarray:
    """Net interface force on every carriage, summed as the core sums it (left minus right)."""
    n_if = force.shape[1]
    f = np.zeros((force.shape[0], n_car))
    for i in range(n_car):
        left = force[:, i - 1] if i > 0 else 0.0
        right = force[:, i] if i < n_if else 0.0
        f[:, i] = (0.0 + left) - right
    return f


def carriage_params(sc: Scenario):
    d = sc.to_dict()
    cars = [c for t in d["trains"] for c in t["carriages"]]
    m = np.array([c["mass"] for c in cars])
    r = d["resistance"]
    g = d["g"]
    r_static = r["mu_s"] * m * g + r.get("davis_a", 0.0) * (m / 1000.0)
    bmax = np.minimum([c["brake_force"] for c in cars], d["adhesion"] * m * g)
    return m, 1.0 / m, r_static, bmax


@PROFILE
@given(scenarios(), commands)
def test_every_substep_invariants(sc, cmd):
    note(sc.to_toml())
    sim = run(sc, cmd)
    h = sc.substep
    for name in ("x", "v", "a", "force", "deflection", "damping", "brake"):
        assert np.all(np.isfinite(getattr(sim, name))), name
    for k, e in sim.energy.items():
        assert np.all(np.isfinite(e)), k
    # Contacts never pull.
    for j in sc.contact_interfaces:
        assert sim.force[:, j].min() >= 0.0, f"contact {j} pulls: {sim.force[:, j].min()} N"
    # Resistance never accelerates: against the friction-free velocity of the same substep.
    m, m_inv, r_static, bmax = carriage_params(sc)
    f = net_force(sim.force[1:], sc.n_carriages)
    v_prev, v_new = sim.v[:-1], sim.v[1:]
    v_star = v_prev + h * f * m_inv
    assert np.all(np.abs(v_new) <= np.abs(v_star)), "resistance accelerated a carriage"
    assert np.all(v_new * v_star >= 0.0), "resistance reversed a carriage"
    # At rest under a force within the static capacity: stays exactly at rest.
    capacity = r_static + sim.brake[1:] * bmax
    stuck = (v_prev == 0.0) & (np.abs(f) <= capacity * (1 - 1e-12))
    assert np.all(v_new[stuck] == 0.0), "a carriage below its static capacity moved"
    # Energy ledger, relative to the initial energy when there is at least MIN_ENERGY of it.
    e0 = sim.energy["initial"]
    if e0 >= MIN_ENERGY:
        err = np.max(np.abs(sim.energy["balance_error"])) / e0
        assert err <= LEDGER_TOL, f"relative ledger error {err:.3e} at h = {h}"


@PROFILE
@given(scenarios(), commands)
def test_ledger_error_shrinks_with_substep(sc, cmd):
    coarse = run(sc, cmd)
    fine = run(sc.replace({"substep": sc.substep / 4}), cmd, sample_every=4)
    e0 = coarse.energy["initial"]
    if e0 < MIN_ENERGY:
        return
    e1 = np.max(np.abs(coarse.energy["balance_error"])) / e0
    e4 = np.max(np.abs(fine.energy["balance_error"])) / e0
    assert e4 <= 0.5 * e1 or e1 < 1e-6, f"{e1:.3e} at h, {e4:.3e} at h/4"


def momentum_check(sc: Scenario, cmd: list[float]) -> None:
    sim = run(sc, cmd)
    m, _, _, _ = carriage_params(sc)
    p = sim.v @ m
    scale = max(float(np.abs(sim.v[0]) @ m), 1.0)
    np.testing.assert_allclose(p, p[0], rtol=0, atol=MOMENTUM_TOL * scale)


def rebound_scenario() -> Scenario:
    """Frictionless seed 2+2 with springy couplers and contact, the struck train backing at 20 km/h:
    carriages reverse within substeps (a projection that stopped them at zero lost 1.5e-2 of the
    momentum here)."""
    d = Scenario.preset("seed-2v2").to_dict()
    d["resistance"] = {"mu_s": 0.0, "mu_k": 0.0}
    for t in d["trains"]:
        t["coupler"]["stiffness"] = 2e7
    d["contact"].update(stiffness=5e7, damping=1e3)
    d["trains"][1]["speed_kmh"] = -20.0
    return Scenario.from_dict(d)


@settings(PROFILE)
@example(rebound_scenario(), [0.5])
@given(scenarios(frictionless=True), commands)
def test_momentum_conserved_without_friction(sc, cmd):
    momentum_check(sc, cmd)


@PROFILE
@given(scenarios(semi_contact=True), st.lists(st.floats(-3.0, 3.0), min_size=1, max_size=64), st.integers(0, 2**32))
def test_env_random_actions_finite_and_return_is_minus_peak(sc, acts, seed):
    env = crash_env.TrainCollisionEnv(scenario=sc, action_mode="damping", max_time=1.0, control_dt=round(0.01 / sc.substep) * sc.substep)
    obs, _ = env.reset(seed=seed)
    ret, info = 0.0, {}
    dim = env.action_space.shape[0]
    for k in range(200):
        a = np.array([acts[(k * dim + q) % len(acts)] for q in range(dim)], dtype=np.float32)
        obs, r, term, trunc, info = env.step(a)
        assert np.all(np.isfinite(obs)) and math.isfinite(r)
        ret += r
        if term or trunc:
            break
    # The reward telescopes: the undiscounted return is minus the peak deceleration in g.
    assert ret == pytest.approx(-info["peak_decel_g"], rel=1e-4, abs=1e-5)
    assert abs(info["energy"]["relative_error"]) <= LEDGER_TOL
