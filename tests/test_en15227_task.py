"""DampingEN15227-v0 is EN 15227 scenario 1: the formation of ``en15227-s1-units-36`` (two
identical four-car units with their absorber stacks) with semi-active dampers at the colliding
interface and the inter-vehicle couplers, scored on the survival spaces (crush-zone masses left
out of the peak)."""

from __future__ import annotations

import numpy as np

import crash_env
from crash_env.tasks import task

TASK = task("DampingEN15227-v0")


def _without_dampers(d: dict) -> dict:
    """A scenario dict with every semi-active damper removed (and its passive setting zeroed)."""
    d = {k: v for k, v in d.items() if k not in ("name", "description")}
    for itf in [d["contact"], *(t["coupler"] for t in d["trains"])]:
        if itf.pop("semi_active", None) is not None:
            itf["damping"] = 0.0
    return d


def test_the_task_is_scenario_1_with_semi_active_dampers():
    sc = crash_env.Scenario.preset(TASK.kwargs["scenario"])
    s1 = crash_env.Scenario.preset("en15227-s1-units-36")
    # The same formation: two identical units, masses, vehicles, stacks; only the dampers added.
    assert _without_dampers(sc.to_dict()) == _without_dampers(s1.to_dict())
    assert sc.n_trains == 2 and sc.masses == s1.masses
    d = sc.to_dict()
    assert len(d["trains"][0]["vehicles"]) == 4 and d["trains"][0]["speed_kmh"] == 36.0
    assert d["trains"][1]["speed_kmh"] == 0.0
    assert [v["masses"] for v in d["trains"][0]["vehicles"]] == [v["masses"] for v in d["trains"][1]["vehicles"]][::-1]
    # Controllable: the colliding interface and every inter-vehicle coupler, not the cab cars'
    # structure.
    kinds = sc.interface_kinds
    couplers = [j for j, k in enumerate(kinds) if k == "coupler"]
    # A cab car's structure joins its 3 t nose and its 42 t body.
    structure = [j for j in couplers if {sc.masses[j], sc.masses[j + 1]} == {3_000.0, 42_000.0}]
    assert sc.semi_active_interfaces == sorted(sc.contact_interfaces + [j for j in couplers if j not in structure])
    assert len(sc.semi_active_interfaces) == 7 and len(structure) == 4
    lo, hi = TASK.kwargs["speed_range_kmh"]
    assert lo < 36.0 < hi


def test_the_peak_is_the_survival_spaces():
    """The episode's peak is the largest step-mean deceleration of the masses outside the crush
    zones: the cab cars' 3 t noses are left out."""
    env = crash_env.TrainCollisionEnv(**TASK.kwargs, observe_accel=True)
    obs, _ = env.reset(seed=TASK.eval_set()[8][0], options={"speed_kmh": 36.0})
    names = env.unwrapped.obs_names
    acc = [i for i, n in enumerate(names) if n.startswith("accel")]
    masses = np.asarray(env.unwrapped.scenario.masses)
    noses = masses == 3_000.0
    assert noses.sum() == 4
    peak = np.zeros(len(acc))
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(np.full(env.action_space.shape, -1.0, dtype=np.float32))
        peak = np.maximum(peak, np.abs(obs[acc]) * 10.0)  # observed in units of 10 g
        done = term or trunc
    assert abs(info["peak_decel_g"] - peak[~noses].max()) < 1e-4
    # The noses do see more (the 3 t mass between the crash boxes and the cab's structure).
    assert peak[noses].max() > peak[~noses].max() + 1.0
