"""The numpy twin of the model (written from the equations) against the Rust trajectories."""

from __future__ import annotations

import numpy as np
import pytest
from twin import nm

import crash_env

DURATION = 4.0

# (preset, damping command per semi-active interface or None, brake command per train or None)
CASES = [
    ("default-2v2", [3e5, 6e5, 3e5], None),
    ("default-2v2", 2e4, None),  # soft: the 1 m stroke runs out, end stops engage
    ("default-2v2", [1e6, 3e6, 1e6], [1.0, 0.0]),  # brakes on the striking train
    ("seed-2v2", None, None),
    ("seed-1v1", None, None),
    ("seed-1v1-frictionless", None, None),
    ("seed-extra-cart", None, None),
    ("seed-2v1", None, None),
    ("realistic", 4e5, None),
    ("realistic", [2e6] * 9, [1.0, 1.0]),
]


def _schedule(value, cols):
    if value is None:
        return None
    return np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=float), (1, cols)))


def _run(name, damping, brake, **changes):
    sc = crash_env.Scenario.preset(name)
    if changes:
        sc = sc.replace(changes)
    dmp = _schedule(damping, len(sc.semi_active_interfaces))
    brk = _schedule(brake, sc.n_trains)
    controls = {k: v for k, v in (("damping", dmp), ("brake", brk)) if v is not None}
    rust = crash_env.simulate(sc, DURATION, controls=controls or None)
    ref = nm.simulate(sc, DURATION, damping=dmp, brake=brk)
    return sc, rust, ref


def _rel(a, b, scale):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) / max(scale, 1e-300)


@pytest.mark.parametrize(("name", "damping", "brake"), CASES)
def test_trajectories_match(name, damping, brake):
    sc, rust, ref = _run(name, damping, brake)
    v_scale = float(np.abs(rust.v).max())
    assert _rel(rust.v, ref["v"], v_scale) < 1e-9
    assert _rel(rust.x, ref["x"], float(np.abs(rust.x).max())) < 1e-9
    assert _rel(rust.deflection, ref["deflection"], float(np.abs(rust.deflection).max())) < 1e-9
    f_scale = max(float(np.abs(rust.force).max()), 1.0)
    assert _rel(rust.force, ref["force"], f_scale) < 1e-9
    assert _rel(rust.damping, ref["damping"], max(float(np.abs(rust.damping).max()), 1.0)) < 1e-9
    assert _rel(rust.brake, ref["brake"], 1.0) < 1e-9
    e0 = rust.energy["initial"]
    assert abs(ref["energy"]["initial"] - e0) <= 1e-12 * e0
    for k in ("kinetic", "spring", "damper", "friction", "brake"):
        assert _rel(rust.energy[k], ref["energy"][k], e0) < 1e-9, k


def test_with_an_approach_gap():
    """A 2 m gap at the contact: the trains close it before anything happens."""
    _, rust, ref = _run("default-2v2", [3e5, 6e5, 3e5], None, gap=2.0)
    assert rust.deflection[0, 1] == pytest.approx(-2.0)
    assert _rel(rust.v, ref["v"], float(np.abs(rust.v).max())) < 1e-9
    assert _rel(rust.x, ref["x"], float(np.abs(rust.x).max())) < 1e-9


def test_batched_lanes_are_independent():
    """The numpy batch: every env of a batch equals the same env run alone."""
    one = nm.NumpyModel("default-2v2", 1)
    many = nm.NumpyModel("default-2v2", 5)
    speeds = np.array([[20.0, 0.0], [35.0, 0.0], [50.0, 0.0], [60.0, 0.0], [50.0, 0.0]])
    many.reset(np.ones(5, dtype=bool), speeds, np.full(5, 0.5))
    one.reset(np.ones(1, dtype=bool), speeds[2:3], np.full(1, 0.5))
    one.advance(1500)
    many.advance(1500)
    np.testing.assert_array_equal(many.v[:, 2], one.v[:, 0])
    np.testing.assert_array_equal(many.v[:, 2], many.v[:, 4])


def test_numpy_vec_env_runs_episodes():
    env = nm.NumpyVecEnv(8, seed=0)
    obs = env.reset()
    assert obs.shape == (8, env.obs_dim) and obs.dtype == np.float32
    native = crash_env.TrainCollisionVectorEnv(num_envs=1)
    assert env.obs_dim == native.single_observation_space.shape[0]
    assert env.act_dim == native.single_action_space.shape[0]
    total = np.zeros(8)
    ended = 0
    for _ in range(400):
        obs, r, term, trunc = env.step(np.zeros((8, env.act_dim), dtype=np.float32))
        total += r
        ended += int((term | trunc).sum())
        assert np.all(np.isfinite(obs))
    assert ended >= 8
    assert np.all(total <= 0.0)


def test_frictionless_rebound_conserves_momentum():
    d = crash_env.Scenario.preset("seed-1v1-frictionless").to_dict()
    d["contact"] = {"stiffness": 5e6, "damping": 2e4}
    d["trains"][1]["carriages"][0]["mass"] = 160_000.0  # the lighter striking carriage rebounds
    sc = crash_env.Scenario.from_dict(d)
    r = crash_env.simulate(sc, 3.0, sample_dt=0.001)
    p = r.v @ np.array(sc.masses)
    assert np.any(r.v[:, 0] < 0.0), "the striking carriage rebounds"
    assert abs(p[-1] - p[0]) <= 1e-9 * abs(p[0])
