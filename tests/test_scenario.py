"""Scenario structure: presets, dict / TOML / YAML / JSON loading, validation messages."""

import subprocess
import sys

import numpy as np
import pytest

import crash_env
from crash_env import Scenario

TOML = """
name = "my-1v1"
substep = 0.001
gap = 0.2

[[trains]]
speed_kmh = 40.0
carriages = [{ mass = 50000.0, length = 20.0 }]

[[trains]]
carriages = [{ mass = 60000 }]

[contact]
damping = 3e5
stroke = 0.8

[resistance]
mu_s = 0.1
mu_k = 0.04
"""


def test_presets_round_trip_through_dict_toml_json():
    for name in crash_env.presets():
        sc = Scenario.preset(name)
        assert Scenario.from_dict(sc.to_dict()) == sc
        assert Scenario.from_toml(sc.to_toml()) == sc
        assert Scenario.from_json(sc.to_json()) == sc
        assert sc.max_stable_substep() >= sc.substep


def test_toml_file_with_defaults(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(TOML)
    sc = Scenario.from_file(p)
    d = sc.to_dict()
    assert sc.name == "my-1v1" and sc.n_carriages == 2
    assert d["trains"][1]["carriages"][0]["length"] == 25.0  # default
    assert d["contact"]["end_stop_stiffness"] == 1e8  # default
    assert d["g"] == 9.81
    sim = crash_env.simulate(p, duration=3)
    assert sim.x[0, 1] - sim.x[0, 0] == pytest.approx(0.2 + 10 + 12.5)


def test_yaml_and_json_files(tmp_path):
    import json

    import yaml

    d = Scenario.preset("seed-2v1").to_dict()
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(d))
    (tmp_path / "s.json").write_text(json.dumps(d))
    assert Scenario.from_file(tmp_path / "s.yaml") == Scenario.preset("seed-2v1")
    assert crash_env.as_scenario(str(tmp_path / "s.json")) == Scenario.preset("seed-2v1")


@pytest.mark.parametrize(
    "path, value, words",
    [
        (("trains", 0, "carriages", 0, "mass"), -1.0, ["trains[0].carriages[0].mass", ">= 1 and <= 1e7", "kg"]),
        (("trains", 0, "carriages", 0, "mass"), float("nan"), ["trains[0].carriages[0].mass", "finite"]),
        (("trains", 1, "carriages", 0, "length"), 0.0, ["trains[1].carriages[0].length", "> 0"]),
        (("contact", "stroke"), -0.5, ["contact.stroke", "> 0"]),
        (("resistance", "mu_k"), 0.3, ["resistance.mu_k", "mu_s"]),
        (("resistance", "mu_s"), -0.1, ["resistance.mu_s", ">= 0"]),
        (("contact", "semi_active", "c_max"), 1e3, ["contact.semi_active.c_max", "c_min"]),
        (("contact", "semi_active", "lag"), -1.0, ["contact.semi_active.lag", ">= 0"]),
        (("trains", 0, "carriages", 0, "brake_lag"), -1.0, ["brake_lag", ">= 0"]),
        (("substep",), 0.0, ["substep", "> 0"]),
        (("substep",), 0.5, ["substep", "largest stable substep"]),
        (("trains", 0, "carriages"), [], ["trains[0].carriages", "1 to 32"]),
        (("trains", 0, "carriages"), [{"mass": 1e4}] * 33, ["trains[0].carriages", "1 to 32"]),
        (("trains", 0, "carriages", 0, "masss"), 1.0, ["masss", "trains[0].carriages[0]"]),
        (("contact", "stifness"), 1.0, ["stifness", "contact"]),
        (("trains", 0, "carriages", 0, "mass"), "heavy", ["trains[0].carriages[0].mass", "invalid type"]),
    ],
)
def test_bad_fields_are_named(path, value, words):
    d = Scenario.preset("default-2v2").to_dict()
    node = d
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    with pytest.raises(ValueError) as e:
        Scenario.from_dict(d)
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_unknown_preset_lists_the_known_ones():
    with pytest.raises(ValueError, match="seed-2v2"):
        Scenario.preset("seed-9v9")
    with pytest.raises(ValueError, match="unknown preset"):
        crash_env.simulate("nope")


def test_bad_toml_and_unknown_field_in_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(TOML.replace("mu_k = 0.04", "mu_kk = 0.04"))
    with pytest.raises(ValueError, match="mu_kk"):
        Scenario.from_file(p)
    with pytest.raises(ValueError, match="TOML"):
        Scenario.from_toml("[[trains]\n")


def test_stability_limit_from_the_eigenvalues():
    sc = Scenario.preset("seed-1v1").replace({"contact": {"stiffness": 4e6, "damping": 0.0}})
    w = sc.highest_natural_frequency()
    assert w == pytest.approx(np.sqrt(4e6 * 2 / 80_000), rel=1e-12)
    assert sc.max_stable_substep() == pytest.approx(2 / w, rel=1e-12)
    d = sc.to_dict()
    d["contact"]["stiffness"] = 1e12  # 2/omega = 0.4 ms < 1 ms
    with pytest.raises(ValueError, match=r"largest stable substep is 4\.0+e-4 s"):
        crash_env.simulate(d)


def test_simulate_controls_and_errors():
    sim = crash_env.simulate("default-2v2", duration=2, controls={"damping": 1e6})
    assert np.allclose(sim.damping[-1], 1e6)
    sim = crash_env.simulate("default-2v2", duration=2, controls={"damping": [3e6, 1e6, 3e6], "brake": [1, 0]})
    assert sim.brake[-1, 0] > 0.8 and sim.brake[-1, 3] == 0
    with pytest.raises(ValueError, match="controls"):
        crash_env.simulate("default-2v2", controls={"dampin": 1.0})
    with pytest.raises(ValueError, match="duration"):
        crash_env.simulate("default-2v2", duration=-1)
    with pytest.raises(ValueError, match="sample_dt"):
        crash_env.simulate("default-2v2", sample_dt=0.0015)


def test_pickle_scenario():
    import pickle

    sc = Scenario.preset("realistic")
    assert pickle.loads(pickle.dumps(sc)) == sc


def test_cli_simulate_plots_and_writes_csv(tmp_path):
    png, csv = tmp_path / "f.png", tmp_path / "f.csv"
    r = subprocess.run(
        [sys.executable, "-m", "crash_env", "simulate", "seed-1v1", "--duration", "16", "--plot", str(png), "--csv", str(csv)],
        capture_output=True, text=True, check=True,
    )
    assert "peak deceleration" in r.stdout and "balance error" in r.stdout and "at rest from t = 14" in r.stdout
    assert png.stat().st_size > 20_000
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert data.shape == (1601, 1 + 3 * 2 + 2 * 1 + 6)
    r = subprocess.run([sys.executable, "-m", "crash_env", "simulate", "nope"], capture_output=True, text=True)
    assert r.returncode == 2 and "unknown preset" in r.stderr
