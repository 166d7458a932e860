"""The bad-input matrix (the table in docs/robustness.md), row by row.

Every invalid scenario field, env argument, reset option, action and call order must raise
``ValueError`` (Gymnasium's own ``ResetNeeded`` for a step before reset through ``gymnasium.make``'s
``OrderEnforcing``) whose message names the field and the allowed range. Calls on a live env that
are rejected must leave it untouched: after the rejected call the env is stepped beside a twin that
never saw it (same seed, same actions) and their observations and physical state must be identical.

``python tests/test_bad_input.py`` prints the README's bad-input table from the same rows.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import yaml

import crash_env
from crash_env import ENV_ID, Scenario, TrainCollisionEnv, TrainCollisionVectorEnv
from crash_env.sb3 import TrainCollisionVecEnv

NAN, INF = float("nan"), float("inf")
BASE = Scenario.preset("default-2v2").to_dict()

# Known gaps. The fix each needs:
# * TOML message: src/scenario.rs `path_error` keeps only the first line of a toml::de::Error
#   ("TOML parse error at line L, column C"), dropping the message on its last line ("unknown field
#   `x`, expected one of ...", "invalid type: ..., expected ...", "missing field ..."). Keep the
#   message (toml::de::Error::message(), or the last non-empty line) and append the location.
# * SB3 dtype: crash_env/sb3.py `step_wait` runs np.asarray(actions, dtype=float32) before
#   check_actions, so a non-numeric action raises numpy's unnamed ValueError. Hand the raw actions
#   to check_actions (after the act_dim == 1 reshape).
# * SB3 seed: crash_env/sb3.py stores any seed and reset() passes it to the core as u64
#   (OverflowError for -1). Validate with _common.check_seed in a seed() override.
# * SB3 partial reset: crash_env/sb3.py `reset` parses and applies per-env options env by env, so a
#   bad option for env 1 fires after env 0 was reset. Parse every env's options and seeds first.
# * Vector options type: crash_env/vector.py `reset` runs dict(options) before validating; a
#   non-dict raises dict()'s unnamed ValueError. Check isinstance(options, dict) first.


def raises_named(fn: Callable[[], Any], *fragments: str, exc: type[BaseException] = ValueError) -> str:
    """``fn()`` raises ``exc`` whose message contains every fragment; returns the message."""
    with pytest.raises(exc) as ei:
        fn()
    msg = str(ei.value)
    assert type(ei.value) is not RuntimeError, msg  # a Rust panic surfaces as RuntimeError
    for f in fragments:
        assert f in msg, f"{f!r} not in message {msg!r}"
    return msg


# --------------------------------------------------------------------------------------------
# Scenario documents: every field, through every loader.
# --------------------------------------------------------------------------------------------


def at(d: dict, path: tuple) -> Any:
    for k in path:
        d = d[k]
    return d


def mutated(path: tuple, value: Any) -> dict:
    d = copy.deepcopy(BASE)
    at(d, path[:-1])[path[-1]] = value
    return d


CAR = ("trains", 0, "carriages", 1)
CPL = ("trains", 1, "coupler")

# (row id, document, field named in the message, allowed-range fragments)
VALUE_ROWS: list[tuple[str, dict, str, tuple[str, ...]]] = []


def vrow(path: tuple, value: Any, field: str, *allowed: str) -> None:
    VALUE_ROWS.append((f"{field}={value!r}", mutated(path, value), field, allowed))


for v in (0.0, -80000.0, NAN, INF, 9.2e-309, 0.5, 2e7):
    vrow(CAR + ("mass",), v, "trains[0].carriages[1].mass", ">= 1 and <= 1e7", "kg")
for v in (0.0, -25.0, NAN):
    vrow(CAR + ("length",), v, "trains[0].carriages[1].length", "> 0", "m")
for v in (-1.0, NAN, INF):
    vrow(CAR + ("brake_force",), v, "trains[0].carriages[1].brake_force", ">= 0", "N")
for v in (-1.0, INF):
    vrow(CAR + ("brake_lag",), v, "trains[0].carriages[1].brake_lag", ">= 0", "s")
for v in (-1.0, NAN):
    vrow(CPL + ("stiffness",), v, "trains[1].coupler.stiffness", ">= 0", "N/m")
vrow(CPL + ("damping",), -1.0, "trains[1].coupler.damping", ">= 0")
vrow(CPL + ("damping",), 5e6, "trains[1].coupler.damping", "inside its range [20000, 3000000]")
for v in (0.0, -0.25, NAN):
    vrow(CPL + ("stroke",), v, "trains[1].coupler.stroke", "> 0", "unlimited")
for v in (-1.0, INF):
    vrow(CPL + ("end_stop_stiffness",), v, "trains[1].coupler.end_stop_stiffness", ">= 0")
vrow(CPL + ("end_stop_damping",), -1.0, "trains[1].coupler.end_stop_damping", ">= 0")
for v in (0.0, -2e4, NAN):
    vrow(CPL + ("semi_active", "c_min"), v, "trains[1].coupler.semi_active.c_min", "> 0")
vrow(CPL + ("semi_active", "c_max"), 1e4, "trains[1].coupler.semi_active.c_max", ">= c_min = 20000")
vrow(CPL + ("semi_active", "c_max"), INF, "trains[1].coupler.semi_active.c_max", "> 0")
for v in (-0.02, NAN):
    vrow(CPL + ("semi_active", "lag"), v, "trains[1].coupler.semi_active.lag", ">= 0", "s")
vrow(("contact", "stiffness"), -5.0, "contact.stiffness", ">= 0")
vrow(("contact", "damping"), NAN, "contact.damping", ">= 0")
vrow(("contact", "stroke"), 0.0, "contact.stroke", "> 0")
vrow(("contact", "semi_active", "c_min"), 4e6, "contact.semi_active.c_max", ">= c_min = 4000000")
vrow(("barrier",), {"damping": -5.0}, "barrier.damping", ">= 0")
vrow(("barrier",), {"damping": 1e5, "stroke": -1.0}, "barrier.stroke", "> 0")
for v in (NAN, INF, -INF):
    vrow(("trains", 0, "speed_kmh"), v, "trains[0].speed_kmh", "finite")
vrow(("resistance", "mu_k"), 0.2, "resistance.mu_k", "<= mu_s = 0.15")
vrow(("resistance", "mu_k"), -0.01, "resistance.mu_k", ">= 0")
for v in (-1.0, NAN):
    vrow(("resistance", "mu_s"), v, "resistance.mu_s", ">= 0")
vrow(("resistance", "davis_a"), -1.0, "resistance.davis_a", ">= 0")
vrow(("resistance", "davis_b"), NAN, "resistance.davis_b", ">= 0")
vrow(("resistance", "davis_c"), INF, "resistance.davis_c", ">= 0")
for v in (-0.1, NAN):
    vrow(("adhesion",), v, "adhesion", ">= 0")
for v in (0.0, -9.81, NAN):
    vrow(("g",), v, "g", "> 0", "m/s^2")
for v in (0.0, -1e-3, NAN, INF):
    vrow(("substep",), v, "substep", "> 0", "s")
vrow(("substep",), 0.05, "substep", "stability limit", "largest stable substep is 1.034451e-2 s")
for v in (-1.0, NAN):
    vrow(("gap",), v, "gap", ">= 0", "m")
vrow(("trains",), [], "trains", "1 to 8 trains")
vrow(("trains",), [copy.deepcopy(BASE["trains"][1]) for _ in range(9)], "trains", "1 to 8 trains")
vrow(("trains", 0, "carriages"), [], "trains[0].carriages", "1 to 32 carriages")
vrow(("trains", 0, "carriages"), [copy.deepcopy(BASE["trains"][0]["carriages"][0]) for _ in range(33)],
     "trains[0].carriages", "1 to 32 carriages")

# Parse errors: unknown / misspelled fields and wrong types. (id, document, fragments)
PARSE_ROWS: list[tuple[str, dict, tuple[str, ...]]] = []


def prow(rid: str, doc: dict, *fragments: str) -> None:
    PARSE_ROWS.append((rid, doc, fragments))


def with_key(path: tuple, key: str, value: Any) -> dict:
    d = copy.deepcopy(BASE)
    at(d, path)[key] = value
    return d


prow("unknown top-level substpe", with_key((), "substpe", 1e-3), "substpe", "unknown field", "substep")
prow("unknown carriage masss", with_key(CAR, "masss", 1.0), "trains[0].carriages[1]", "masss", "unknown field", "`mass`")
prow("unknown coupler stifness", with_key(CPL, "stifness", 1.0), "trains[1].coupler", "stifness", "unknown field", "`stiffness`")
prow("unknown semi_active cmin", with_key(CPL + ("semi_active",), "cmin", 1.0), "semi_active", "cmin", "unknown field", "`c_min`")
prow("unknown resistance mu", with_key(("resistance",), "mu", 0.1), "resistance", "unknown field", "`mu_s`")
prow("unknown train speed", with_key(("trains", 0), "speed", 50.0), "trains[0]", "unknown field", "`speed_kmh`")
prow("mass is a string", mutated(CAR + ("mass",), "heavy"), "trains[0].carriages[1].mass", "invalid type", "expected f64")
prow("mass is a bool", mutated(CAR + ("mass",), True), "trains[0].carriages[1].mass", "invalid type", "expected f64")
prow("substep is a list", mutated(("substep",), [1e-3]), "substep", "invalid type", "expected f64")
prow("trains is a string", mutated(("trains",), "abc"), "trains", "invalid type", "expected a sequence")
prow("carriages is a table", mutated(("trains", 0, "carriages"), {"mass": 1.0}), "trains[0].carriages", "invalid type", "expected a sequence")
prow("name is a number", mutated(("name",), 5), "name", "invalid type", "expected a string")
prow("semi_active is a string", mutated(CPL + ("semi_active",), "yes"), "trains[1].coupler.semi_active", "invalid type")
_no_mass = copy.deepcopy(BASE)
del _no_mass["trains"][0]["carriages"][1]["mass"]
prow("mass missing", _no_mass, "trains[0].carriages[1]", "missing field `mass`")
prow("trains missing", {"name": "x"}, "missing field `trains`")


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == INF else "-inf" if v == -INF else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[ " + ", ".join(toml_value(x) for x in v) + " ]"
    raise TypeError(v)


def to_toml(d: dict) -> str:
    return "".join(f"{k} = {toml_value(v)}\n" for k, v in d.items())


def finite_doc(d: Any) -> bool:
    if isinstance(d, float):
        return math.isfinite(d)
    if isinstance(d, dict):
        return all(finite_doc(x) for x in d.values())
    if isinstance(d, list):
        return all(finite_doc(x) for x in d)
    return True


def load_file(tmp_path, doc: dict, ext: str) -> Scenario:
    p = tmp_path / f"scenario{ext}"
    if ext == ".toml":
        p.write_text(to_toml(doc))
    elif ext == ".yaml":
        p.write_text(yaml.safe_dump(doc))
    else:
        p.write_text(json.dumps(doc, allow_nan=False))
    return Scenario.from_file(str(p))


LOADERS = ["from_dict", "from_toml", "from_file.toml", "from_file.yaml", "from_file.json", "env(scenario=dict)"]


def load(loader: str, doc: dict, tmp_path) -> Any:
    if loader == "from_dict":
        return Scenario.from_dict(doc)
    if loader == "from_toml":
        return Scenario.from_toml(to_toml(doc))
    if loader.startswith("from_file"):
        return load_file(tmp_path, doc, loader.split("from_file")[1])
    return TrainCollisionEnv(scenario=doc)


def test_base_document_loads_through_every_loader(tmp_path):
    want = Scenario.preset("default-2v2")
    for loader in LOADERS[:-1]:
        assert load(loader, BASE, tmp_path) == want, loader


#: Every loader x every out-of-range value, but JSON files with NaN/inf, which JSON cannot write
#: (test_json_nan_literal_names_the_field covers those).
VALUE_CASES = [(loader, *row) for row in VALUE_ROWS for loader in LOADERS
               if not (loader == "from_file.json" and not finite_doc(row[1]))]


@pytest.mark.parametrize("loader,rid,doc,field,allowed", VALUE_CASES, ids=[f"{c[1]}-{c[0]}" for c in VALUE_CASES])
def test_scenario_value_out_of_range(loader, rid, doc, field, allowed, tmp_path):
    raises_named(lambda: load(loader, doc, tmp_path), field, *allowed)


@pytest.mark.parametrize(
    "loader",
    LOADERS,
)
@pytest.mark.parametrize("rid,doc,fragments", PARSE_ROWS, ids=[r[0] for r in PARSE_ROWS])
def test_scenario_unknown_field_or_wrong_type(loader, rid, doc, fragments, tmp_path):
    raises_named(lambda: load(loader, doc, tmp_path), *fragments)


#: The parse rows with a field path to name (a top-level missing field has none).
PATH_ROWS = [r for r in PARSE_ROWS if "`" not in r[2][0]]


@pytest.mark.parametrize("loader", ["from_toml", "from_file.toml"])
@pytest.mark.parametrize("rid,doc,fragments", PATH_ROWS, ids=[r[0] for r in PATH_ROWS])
def test_scenario_toml_parse_error_at_least_names_the_path(loader, rid, doc, fragments, tmp_path):
    """What the TOML path gives today: the field's path (the first fragment), no panic."""
    raises_named(lambda: load(loader, doc, tmp_path), fragments[0])


def test_json_nan_literal_names_the_field():
    text = json.dumps(mutated(CAR + ("mass",), NAN))  # NaN is not JSON
    raises_named(lambda: Scenario.from_json(text), "trains[0].carriages[1].mass")


def test_toml_syntax_error_names_the_line():
    raises_named(lambda: Scenario.from_toml("trains = [ { carriages = [ { mass = } ] } ]"), "scenario TOML", "line 1")


def test_unknown_file_extension_and_missing_file(tmp_path):
    p = tmp_path / "scenario.txt"
    p.write_text("x")
    raises_named(lambda: Scenario.from_file(str(p)), "unknown extension", ".toml, .json, .yaml")
    raises_named(lambda: Scenario.from_file(str(tmp_path / "nope.toml")), "scenario file", "nope.toml")


def test_yaml_file_that_is_not_a_mapping(tmp_path):
    p = tmp_path / "scenario.yaml"
    p.write_text("- 1\n- 2\n")
    raises_named(lambda: Scenario.from_file(str(p)), "scenario", "expected a dict")


def test_from_dict_non_dict_and_bad_keys():
    raises_named(lambda: Scenario.from_dict([1, 2]), "scenario", "expected a dict")
    raises_named(lambda: Scenario.from_dict({**BASE, 3: 1.0}), "keys must be strings")
    raises_named(lambda: Scenario.from_dict(mutated(CAR + ("mass",), object())), "trains[0].carriages[1].mass", "unsupported type")


@pytest.mark.parametrize("make", [Scenario.preset, lambda s: TrainCollisionEnv(scenario=s), crash_env.as_scenario])
def test_unknown_preset(make):
    raises_named(lambda: make("seed-9v9"), "unknown preset", '"seed-9v9"', "default-2v2", "seed-1v1-frictionless")


def test_scenario_of_wrong_type():
    raises_named(lambda: TrainCollisionEnv(scenario=42), "scenario = 42", "preset name")
    raises_named(lambda: TrainCollisionEnv(scenario="missing.toml"), "scenario file", "missing.toml")


# --------------------------------------------------------------------------------------------
# Env arguments, through every constructor.
# --------------------------------------------------------------------------------------------

# (id, kwargs, fragments, constructors it applies to: None = all)
ARG_ROWS: list[tuple[str, dict, tuple[str, ...], tuple[str, ...] | None]] = []


def arow(kwargs: dict, *fragments: str, only: tuple[str, ...] | None = None) -> None:
    ARG_ROWS.append((",".join(f"{k}={v!r}" for k, v in kwargs.items()), kwargs, fragments, only))


for v in ("dampnig", "Damping", 3):
    arow({"action_mode": v}, "action_mode", '"damping", "braking", "both"')
arow({"scenario": "seed-2v2", "action_mode": "damping"}, "action_mode", "no semi-active interface")
arow({"scenario": "seed-2v2", "action_mode": "braking"}, "action_mode", "no brakes")
for v in ((60.0, 20.0), (-10.0, 20.0), (NAN, 60.0), (20.0, INF), (20.0,), (1, 2, 3), "fast", ("a", "b"), 50.0):
    arow({"speed_range_kmh": v}, "speed_range_kmh", "0 <= low <= high", "km/h")
for v in ((5.0, 1.0), (-1.0, 1.0), (NAN, 1.0), (0.0, INF), (1.0, 2.0, 3.0), "near"):
    arow({"gap_range_m": v}, "gap_range_m", "0 <= low <= high", "(m)")
for v in (0.0, -0.01, NAN, INF, "x"):
    arow({"control_dt": v}, "control_dt", "> 0")
arow({"control_dt": 0.0005}, "control_dt", "whole multiple (>= 1) of the scenario's substep 0.001 s")
arow({"control_dt": 0.0105}, "control_dt", "whole multiple (>= 1) of the scenario's substep 0.001 s")
for v in (0.0, -1.0, NAN, INF, 0.005, "x"):
    arow({"max_time": v}, "max_time", ">= control_dt")
for name in ("reward_runout", "reward_jerk"):
    for v in (-1.0, NAN, INF, "x"):
        arow({name: v}, name, ">= 0")
for v in (1, 0.0, "yes", [True]):
    arow({"observe_accel": v}, "observe_accel", "True or False")
for v in (0, -1, 2.5, True, "4"):
    arow({"num_envs": v}, "num_envs", ">= 1", only=("vector", "make_vec", "sb3"))
for v in (-1, 1.5, "2"):
    arow({"num_threads": v}, "num_threads", ">= 0", only=("vector", "sb3"))
arow({"render_mode": "human"}, "render_mode", "rgb_array", only=("env", "vector", "make_vec", "sb3"))
arow({"render_mode": "rgb"}, "render_mode", "rgb_array")

CONSTRUCTORS: dict[str, Callable[..., Any]] = {
    "env": lambda **kw: TrainCollisionEnv(**kw),
    "gym.make": lambda **kw: gym.make(ENV_ID, **kw),
    "vector": lambda **kw: TrainCollisionVectorEnv(**{"num_envs": 2, **kw}),
    "make_vec": lambda **kw: gym.make_vec(ENV_ID, **{"num_envs": 2, **kw}),
    "sb3": lambda **kw: TrainCollisionVecEnv(**{"num_envs": 2, **kw}),
}


ARG_CASES = [
    pytest.param(ctor, kwargs, fragments, id=f"{ctor}-{rid}")
    for rid, kwargs, fragments, only in ARG_ROWS
    for ctor in CONSTRUCTORS
    if only is None or ctor in only
]


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("ctor,kwargs,fragments", ARG_CASES)
def test_env_argument_out_of_range(ctor, kwargs, fragments):
    raises_named(lambda: CONSTRUCTORS[ctor](**kwargs), *fragments)


# --------------------------------------------------------------------------------------------
# Calls on a live env: rejected, and the env untouched (compared with a twin that never saw it).
# --------------------------------------------------------------------------------------------

N = 3  # envs in the vector faces
SEED = 11


class Face:
    """One way of driving the core: the single env (raw or through gymnasium.make), the native
    Gymnasium vector env or the SB3 VecEnv, with a common reset/step/state interface."""

    def __init__(self, kind: str, **kw: Any):
        self.kind = kind
        if kind == "env":
            self.env = TrainCollisionEnv(**kw)
        elif kind == "gym.make":
            self.env = gym.make(ENV_ID, **kw)
        elif kind == "vector":
            self.env = TrainCollisionVectorEnv(num_envs=N, **kw)
        else:
            self.env = TrainCollisionVecEnv(num_envs=N, **kw)
        self.core = self.env.unwrapped.core if kind == "gym.make" else self.env.core
        self.single = kind in ("env", "gym.make")
        self.act_dim = self.core.act_dim
        self.shape = (self.act_dim,) if self.single else (N, self.act_dim)

    def reset(self, seed: int = SEED, options: dict | None = None) -> np.ndarray:
        if self.kind == "sb3":
            self.env.seed(seed)
            if options is not None:
                self.env.set_options(options)
            return self.env.reset()
        return self.env.reset(seed=seed, options=options)[0]

    def step(self, a: Any):
        if self.kind == "sb3":
            obs, rew, done, _ = self.env.step(a)
            return obs, rew, done
        obs, rew, term, trunc, _ = self.env.step(a)
        return obs, rew, np.logical_or(term, trunc)

    def state(self) -> list[dict]:
        return [self.core.state(i) for i in range(self.core.num_envs)]


def actions_for(face: Face, k: int) -> np.ndarray:
    return np.random.default_rng(k).uniform(-1, 1, size=face.shape).astype(np.float32)


def assert_same_state(a: Face, b: Face) -> None:
    for sa, sb in zip(a.state(), b.state(), strict=True):
        assert sa.keys() == sb.keys()
        for k in sa:
            np.testing.assert_array_equal(sa[k], sb[k], err_msg=k)


def assert_twins(a: Face, b: Face, steps: int = 5, start: int = 100) -> None:
    """The env that saw the rejected call and its untouched twin stay identical."""
    assert_same_state(a, b)
    for k in range(steps):
        act = actions_for(a, start + k)
        oa, ra, da = a.step(act)
        ob, rb, db = b.step(act)
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(da, db)
    assert_same_state(a, b)


def twins(kind: str, warm: int = 3, **kw: Any) -> tuple[Face, Face]:
    a, b = Face(kind, **kw), Face(kind, **kw)
    np.testing.assert_array_equal(a.reset(), b.reset())
    for k in range(warm):
        a.step(actions_for(a, k))
        b.step(actions_for(b, k))
    return a, b


FACES = ["env", "gym.make", "vector", "sb3"]


def bad_actions(shape: tuple[int, ...]) -> list[tuple[str, Any, tuple[str, ...]]]:
    good = np.zeros(shape, dtype=np.float32)
    n_flat = int(np.prod(shape))

    def with_value(x):
        a = good.copy()
        a.flat[n_flat - 1] = x
        return a

    rows = [
        ("too few entries", np.zeros(shape[:-1] + (shape[-1] - 1,), np.float32), ("action", "shape", "expected")),
        ("too many entries", np.zeros(shape[:-1] + (shape[-1] + 1,), np.float32), ("action", "shape", "expected")),
        ("extra leading axis", good[None], ("action", "shape", "expected")),
        ("scalar", np.float32(0.5), ("action", "shape", "expected")),
        ("empty", np.zeros((0,), np.float32), ("action", "shape", "expected")),
        ("strings", np.full(shape, "a"), ("action", "numeric")),
        ("list of strings", np.full(shape, "up").tolist(), ("action", "numeric")),
        ("None entries", np.full(shape, None, dtype=object), ("action", "finite")),  # numpy reads None as NaN
        ("NaN", with_value(np.nan), ("action", "NaN or inf", "finite")),
        ("+inf", with_value(np.inf), ("action", "NaN or inf", "finite")),
        ("-inf", with_value(-np.inf), ("action", "NaN or inf", "finite")),
        ("float64 NaN", with_value(np.nan).astype(np.float64), ("action", "NaN or inf", "finite")),
        ("digit strings", np.full(shape, "1"), ("action", "numeric")),
        ("complex", with_value(0).astype(np.complex128) + 1j, ("action", "numeric")),
        ("objects", np.full(shape, object(), dtype=object), ("action", "numeric")),
    ]
    if len(shape) == 2:
        rows.append(("one env missing", np.zeros((shape[0] - 1, shape[1]), np.float32), ("action", "shape", "expected")))
        rows.append(("flat batch", np.zeros(shape[0] * shape[1], np.float32), ("action", "shape", "expected")))
    return rows


ACTION_CASES = []
for face in FACES:
    shape = (3,) if face in ("env", "gym.make") else (N, 3)
    for rid, a, frags in bad_actions(shape):
        ACTION_CASES.append(pytest.param(face, a, frags, id=f"{face}-{rid}"))


@pytest.mark.filterwarnings("ignore:Casting complex values")
@pytest.mark.parametrize("face,action,fragments", ACTION_CASES)
def test_bad_action_rejected_and_state_untouched(face, action, fragments):
    a, b = twins(face)
    raises_named(lambda: a.step(action), *fragments)
    assert_twins(a, b)


@pytest.mark.parametrize("face", FACES)
def test_finite_out_of_range_actions_are_clipped(face):
    a, b = twins(face)
    ones = np.ones(a.shape, dtype=np.float32)
    for k in range(6):
        s = 1.0 if k % 2 else -1.0
        oa = a.step(7.5 * s * ones)[0]
        ob = b.step(s * ones)[0]
        np.testing.assert_array_equal(oa, ob)
    assert_same_state(a, b)


@pytest.mark.parametrize("face", FACES[:4])
def test_float64_beyond_float32_range_is_clipped_not_inf(face):
    a, b = twins(face)
    big = np.full(a.shape, 1e300)
    with np.errstate(over="ignore"):
        np.testing.assert_array_equal(a.step(big)[0], b.step(np.ones(a.shape, np.float32))[0])
    assert_same_state(a, b)


def test_float64_and_list_actions_are_accepted():
    a, b = twins("env")
    act = actions_for(a, 42)
    np.testing.assert_array_equal(a.step(act.astype(np.float64).tolist())[0], b.step(act)[0])


BAD_OPTIONS = [
    ("unknown key", {"speed": 30.0}, ("options", "unknown keys ['speed']", "speed_kmh", "gap_m")),
    ("misspelled key", {"speed_kph": 30.0}, ("options", "speed_kph", "speed_kmh")),
    ("negative speed", {"speed_kmh": -5.0}, ('options["speed_kmh"]', ">= 0", "km/h")),
    ("NaN speed", {"speed_kmh": NAN}, ('options["speed_kmh"]', "finite", ">= 0")),
    ("inf speed", {"speed_kmh": INF}, ('options["speed_kmh"]', "finite", ">= 0")),
    ("string speed", {"speed_kmh": "fast"}, ('options["speed_kmh"]', ">= 0")),
    ("negative gap", {"gap_m": -1.0}, ('options["gap_m"]', ">= 0", "(m)")),
    ("NaN gap", {"gap_m": NAN}, ('options["gap_m"]', "finite")),
    ("good speed, bad gap", {"speed_kmh": 30.0, "gap_m": -INF}, ('options["gap_m"]', "finite")),
]


@pytest.mark.parametrize("face", FACES)
@pytest.mark.parametrize("rid,options,fragments", BAD_OPTIONS, ids=[r[0] for r in BAD_OPTIONS])
def test_bad_reset_options_rejected_and_state_untouched(face, rid, options, fragments):
    a, b = twins(face)
    raises_named(lambda: a.reset(seed=SEED + 1, options=options), *fragments)
    if face == "sb3":
        a.env.set_options(None)  # SB3 keeps set_options until a reset succeeds
    assert_twins(a, b)


@pytest.mark.parametrize(
    "face", ["env", "gym.make", "vector"]
)
def test_reset_options_not_a_dict(face):
    a, b = twins(face)
    raises_named(lambda: a.env.reset(options="fast"), "options", "speed_kmh")
    assert_twins(a, b)


@pytest.mark.parametrize("seed", [-1, 2**64, 1.5, "7", True])
@pytest.mark.parametrize("face", ["env", "gym.make", "vector"])
def test_bad_reset_seed_rejected_and_state_untouched(face, seed):
    a, b = twins(face)
    raises_named(lambda: a.env.reset(seed=seed), "seed", "[0, 2**64)")
    assert_twins(a, b)


@pytest.mark.parametrize("seed", [[1, 2], [1, 2, 3, 4], "abc", [0, -1, 2], [0, None, 2]])
def test_bad_vector_seed_list(seed):
    a, b = twins("vector")
    raises_named(lambda: a.env.reset(seed=seed), "seed")
    assert_twins(a, b)


def test_sb3_negative_seed():
    a, b = twins("sb3")

    def bad():
        a.env.seed(-1)
        a.env.reset()

    raises_named(bad, "seed", "[0, 2**64)")
    assert_twins(a, b)


def test_vector_reset_mask_of_wrong_shape():
    a, b = twins("vector")
    raises_named(lambda: a.env.reset(options={"reset_mask": np.ones(N + 1, bool)}), "reset_mask", f"({N},)")
    assert_twins(a, b)


def test_sb3_per_env_options_one_bad_resets_nothing():
    a, b = twins("sb3")

    def bad():
        a.env.set_options([{"speed_kmh": 30.0}, {"speed_kmh": -5.0}, {}])
        a.env.reset()

    raises_named(bad, 'options["speed_kmh"]', ">= 0")
    a.env.set_options(None)
    assert_twins(a, b)


# --------------------------------------------------------------------------------------------
# Call order.
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("face", ["env", "vector", "sb3"])
def test_step_before_reset(face):
    f = Face(face)
    raises_named(lambda: f.step(np.zeros(f.shape, np.float32)), "step() before reset()")
    twin = Face(face)
    np.testing.assert_array_equal(f.reset(), twin.reset())
    assert_twins(f, twin)


def test_step_before_reset_through_gymnasium_make_is_gymnasiums_error():
    env = gym.make(ENV_ID)
    raises_named(lambda: env.step(np.zeros(3, np.float32)), "reset", exc=gym.error.ResetNeeded)


def test_step_before_reset_through_make_vec():
    env = gym.make_vec(ENV_ID, num_envs=2)
    raises_named(lambda: env.step(np.zeros((2, 3), np.float32)), "step() before reset()")


def run_to_end(face: Face, options: dict) -> int:
    face.reset(options=options)
    for k in range(2000):
        if face.step(actions_for(face, k))[2]:
            return k
    raise AssertionError("episode did not end")


@pytest.mark.parametrize(
    "face,options",
    [
        ("env", {"speed_kmh": 40.0}),  # terminated
        ("gym.make", {"speed_kmh": 40.0}),
        ("env", {"speed_kmh": 0.0, "gap_m": 1000.0}),  # everything at rest: terminated at once
    ],
)
def test_step_after_the_episode_ended(face, options):
    a, b = Face(face), Face(face)
    assert run_to_end(a, options) == run_to_end(b, options)
    obs_before = a.core.state(0)
    raises_named(lambda: a.step(np.zeros(3, np.float32)), "after the episode ended", "reset()")
    for k, v in a.core.state(0).items():
        np.testing.assert_array_equal(v, obs_before[k])
    assert_same_state(a, b)
    np.testing.assert_array_equal(a.reset(), b.reset())
    assert_twins(a, b)


def test_step_after_truncation():
    kw = {"max_time": 0.05}
    a, b = Face("env", **kw), Face("env", **kw)
    a.reset()
    b.reset()
    for k in range(5):
        _, _, term, trunc, _ = a.env.step(actions_for(a, k))
        b.env.step(actions_for(b, k))
    assert trunc and not term
    raises_named(lambda: a.step(np.zeros(3, np.float32)), "after the episode ended")
    assert_same_state(a, b)


# --------------------------------------------------------------------------------------------
# The README table, from the rows above: `python tests/test_bad_input.py` prints it.
# --------------------------------------------------------------------------------------------


def readme_table() -> str:
    lines = ["| input | error (`ValueError` unless noted) |", "|---|---|"]

    def msg_of(fn):
        try:
            fn()
        except Exception as e:  # noqa: BLE001
            return f"{type(e).__name__}: {str(e).splitlines()[0]}"
        return "(accepted)"

    seen = set()
    for rid, doc, _, _ in VALUE_ROWS:
        key = rid.split("=")[0]
        if key in seen:
            continue
        seen.add(key)
        lines.append(f"| scenario `{rid}` | `{msg_of(lambda doc=doc: Scenario.from_dict(doc))}` |")
    for rid, doc, _ in PARSE_ROWS:
        lines.append(f"| scenario: {rid} | `{msg_of(lambda doc=doc: Scenario.from_dict(doc))}` |")
    lines.append(f"| `Scenario.preset(\"seed-9v9\")` | `{msg_of(lambda: Scenario.preset('seed-9v9'))}` |")
    seen = set()
    for rid, kwargs, _, _ in ARG_ROWS:
        key = next(iter(kwargs))
        if key in seen:
            continue
        seen.add(key)
        lines.append(f"| env `{rid}` | `{msg_of(lambda kwargs=kwargs: TrainCollisionVectorEnv(**{'num_envs': 2, **kwargs}))}` |")
    env = TrainCollisionEnv()
    lines.append(f"| `step` before `reset` | `{msg_of(lambda: env.step(np.zeros(3, np.float32)))}` |")
    lines.append("| `step` before `reset` via `gymnasium.make` | `ResetNeeded` (Gymnasium's OrderEnforcing) |")
    env.reset(seed=0)
    for rid, a, _ in bad_actions((3,)):
        lines.append(f"| action: {rid} | `{msg_of(lambda a=a: env.step(a))}` |")
    for rid, o, _ in BAD_OPTIONS:
        lines.append(f"| reset options: {rid} `{o}` | `{msg_of(lambda o=o: env.reset(options=o))}` |")
    lines.append(f"| reset `seed=-1` | `{msg_of(lambda: env.reset(seed=-1))}` |")
    return "\n".join(x.replace("nan", "NaN") if x.startswith("| scenario `") else x for x in lines)


if __name__ == "__main__":
    print(readme_table())


def test_peak_decel_out_buffer_checked():
    from crash_env import _core

    core = _core.BatchEnv(num_envs=4)
    assert isinstance(core, _core.BatchEnv)
    with pytest.raises(ValueError, match="out holds 3 values, expected num_envs = 4"):
        core.peak_decel_g(out=np.zeros(3))
    with pytest.raises(ValueError, match="C-contiguous"):
        core.peak_decel_g(out=np.zeros(8)[::2])
    with pytest.raises(TypeError):
        core.peak_decel_g(out=np.zeros(4, np.float32))
    out = np.full(4, np.nan)
    assert core.peak_decel_g(out=out) is out
    np.testing.assert_array_equal(out, core.peak_decel_g())


@pytest.mark.parametrize("ctor", ["env", "vector", "sb3"])
def test_none_means_the_core_default(ctor):
    """Every env keyword defaults to None, which the core reads as its own default."""
    names = ("action_mode", "speed_range_kmh", "gap_range_m", "control_dt", "max_time", "reward_runout", "reward_jerk")
    env = CONSTRUCTORS[ctor](**{k: None for k in names})
    core = env.unwrapped.core if hasattr(env, "unwrapped") and not hasattr(env, "core") else env.core
    assert core.config == crash_env.env_defaults("damping")
    assert core.scenario == Scenario.preset(crash_env._core.DEFAULT_SCENARIO)


# --------------------------------------------------------------------------------------------
# Structured errors and resource guards.
# --------------------------------------------------------------------------------------------
def test_structured_errors_carry_field_value_allowed():
    with pytest.raises(crash_env.EnvConfigError) as ei:
        TrainCollisionEnv(speed_range_kmh=(60.0, 20.0))
    e = ei.value
    assert isinstance(e, ValueError) and isinstance(e, crash_env.ValidationError)
    assert (e.field, e.value) == ("speed_range_kmh", "(60, 20)")
    assert "0 <= low <= high" in e.allowed
    with pytest.raises(crash_env.ScenarioError) as ei:
        Scenario.preset("seed-9v9")
    assert ei.value.field == "preset"
    env = TrainCollisionEnv()
    env.reset(seed=0)
    with pytest.raises(crash_env.ActionError) as ei:
        env.step(np.array([np.nan, 0.0, 0.0], dtype=np.float32))
    assert ei.value.field == "action"


def test_huge_values_are_value_errors_shown_compactly():
    with pytest.raises(crash_env.EnvConfigError, match=r"1e300"):
        TrainCollisionEnv(reward_jerk=1e300)
    for kw in ({"num_envs": 2**40}, {"num_envs": 2**70}, {"num_threads": 10**6}, {"num_threads": 2**64}):
        with pytest.raises(crash_env.EnvConfigError):
            TrainCollisionVectorEnv(**kw)
    with pytest.raises(crash_env.EnvConfigError):
        TrainCollisionEnv(control_dt=10**400)
    env = TrainCollisionEnv()
    for opt in ({"speed_kmh": 1e300}, {"speed_kmh": 1e6}, {"gap_m": 1e300}, {"speed_kmh": 10**400}):
        with pytest.raises(crash_env.EnvConfigError):
            env.reset(options=opt)


def test_memory_is_estimated_before_allocating():
    sc = Scenario.from_dict({"trains": [{"carriages": [{"mass": 8e4}] * 32}] * 8})
    with pytest.raises(crash_env.EnvConfigError, match="memory limit"):
        crash_env.simulate(sc, 1e5, sample_dt=0.01)
    with pytest.raises(crash_env.EnvConfigError, match="memory limit"):
        TrainCollisionVectorEnv(num_envs=2**24)


def test_nested_input_is_refused_without_recursion():
    x: list = []
    for _ in range(20000):
        x = [x]
    with pytest.raises(crash_env.ScenarioError, match="nested"):
        Scenario.from_dict({"name": x})
    loop: list = []
    loop.append(loop)
    with pytest.raises(crash_env.ScenarioError, match="nested"):
        Scenario.from_dict({"trains": loop})


def test_yaml_alias_bomb_is_refused(tmp_path):
    lines = ['a: &a ["x","x","x","x","x","x","x","x","x"]']
    for i in range(1, 9):
        prev = chr(ord("a") + i - 1)
        cur = chr(ord("a") + i)
        lines.append(f"{cur}: &{cur} [*{prev},*{prev},*{prev},*{prev},*{prev},*{prev},*{prev},*{prev},*{prev}]")
    p = tmp_path / "bomb.yaml"
    p.write_text("\n".join(lines))
    with pytest.raises(crash_env.ScenarioError):
        Scenario.from_file(p)


def test_substep_bounded_below():
    with pytest.raises(crash_env.ScenarioError, match="substep"):
        Scenario.preset("default-2v2").replace({"substep": 1e-12})


def test_seeds_are_checked_not_coerced():
    env = TrainCollisionEnv()
    env.reset(seed=np.int64(5))  # numpy integers are integers
    for bad in ("7", 1.9, True, -1, 2**64):
        with pytest.raises(crash_env.EnvConfigError):
            env.reset(seed=bad)
    venv = TrainCollisionVecEnv(num_envs=2)
    with pytest.raises(crash_env.EnvConfigError):
        venv.env_method("reset", seed="7")
    with pytest.raises(crash_env.EnvConfigError):
        venv.set_options({"speed_kmh": -5})
    venv.reset()  # the rejected options left nothing behind


def test_restore_checks_every_array_and_value():
    import json

    env = TrainCollisionEnv()
    env.reset(seed=1)
    good = env.core.snapshot()
    state = json.loads(good)
    short = json.loads(good)
    short[0]["phys"]["x"] = short[0]["phys"]["x"][:2]
    fast = json.loads(good)
    fast[0]["phys"]["v"][0] = 1e308
    for bad in (short, fast):
        with pytest.raises(crash_env.StateError, match="does not fit"):
            env.core.restore(json.dumps(bad).encode())
    env.core.restore(json.dumps(state).encode())
    env.step(env.action_space.sample())


def test_pickles_load_with_another_thread_count():
    import pickle

    venv = TrainCollisionVectorEnv(num_envs=300, num_threads=1)
    venv.reset(seed=3)
    blob = venv.core.snapshot()
    other = TrainCollisionVectorEnv(num_envs=300, num_threads=3)
    other.core.restore(blob)
    a = np.zeros((300, venv.core.act_dim), dtype=np.float32)
    assert np.array_equal(venv.step(a)[0], other.step(a)[0])
    again = pickle.loads(pickle.dumps(venv))
    assert np.array_equal(again.step(a)[0], venv.step(a)[0])


def test_observations_stay_inside_the_declared_box():
    for kw in (
        {"action_mode": "braking", "gap_range_m": (1e4, 1e4)},
        {"scenario": "realistic", "action_mode": "both", "speed_range_kmh": (1000.0, 1000.0)},
    ):
        env = TrainCollisionEnv(**kw)
        obs, _ = env.reset(seed=0)
        box = env.observation_space
        for _ in range(50):
            assert box.contains(obs), kw
            obs, _, term, trunc, _ = env.step(env.action_space.sample())
            if term or trunc:
                break


def test_unaligned_float32_actions_are_accepted():
    env = TrainCollisionEnv()
    env.reset(seed=0)
    raw = np.zeros(3 * 4 + 1, dtype=np.uint8)[1:].view(np.float32)
    assert not raw.flags.aligned
    env.step(raw)


def test_wrong_keyword_names_the_class_and_the_closest():
    with pytest.raises(TypeError, match=r"TrainCollisionVecEnv\(\) got an unexpected keyword argument 'n_envs'.*num_envs"):
        TrainCollisionVecEnv(n_envs=2)
    with pytest.raises(TypeError, match=r"TrainCollisionVectorEnv\(\).*'actionmode'.*action_mode"):
        TrainCollisionVectorEnv(actionmode="damping")


# --------------------------------------------------------------------------------------------
# Actions in any memory order, index and limit arguments, reset masks, the report's arguments.
# --------------------------------------------------------------------------------------------


def layouts(a: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """``a`` (C-contiguous) in every memory layout numpy can give it, the same logical values."""
    out = [("C", a), ("float64", a.astype(np.float64)), ("F", np.asfortranarray(a)),
           ("F float64", np.asfortranarray(a.astype(np.float64)))]
    if a.ndim == 2:
        out.append(("transpose of a C array", np.ascontiguousarray(a.T).T))
        out.append(("stack of columns .T", np.stack([a[:, j] for j in range(a.shape[1])]).T))
    big = np.zeros((*a.shape[:-1], 2 * a.shape[-1]), a.dtype)
    big[..., ::2] = a
    out.append(("strided", big[..., ::2]))
    out.append(("negative strides", np.ascontiguousarray(a[::-1, ::-1] if a.ndim == 2 else a[::-1])[::-1, ::-1]
                if a.ndim == 2 else np.ascontiguousarray(a[::-1])[::-1]))
    raw = np.zeros(a.nbytes + 1, np.uint8)[1:].view(a.dtype).reshape(a.shape)
    raw[...] = a
    out.append(("unaligned", raw))
    raw_f = np.zeros(a.nbytes + 1, np.uint8)[1:].view(a.dtype).reshape(a.shape[::-1]).T
    raw_f[...] = a
    out.append(("unaligned F", raw_f))
    for name, x in out:
        assert np.array_equal(x, a), name
    return out


def clone(face: Face) -> Face:
    """An exact copy of a face and its env (through the env's pickling)."""
    c = copy.copy(face)
    c.env = copy.deepcopy(face.env)
    c.core = c.env.unwrapped.core if hasattr(c.env, "unwrapped") else c.env.core
    return c


@pytest.mark.parametrize("face", FACES + ["make_vec"])
def test_actions_in_any_memory_order_act_as_their_c_copy(face):
    if face == "make_vec":
        a, b = Face("vector"), Face("vector")
        a.env, b.env = gym.make_vec(ENV_ID, num_envs=N), gym.make_vec(ENV_ID, num_envs=N)
        a.core, b.core = a.env.unwrapped.core, b.env.unwrapped.core
        a.reset(), b.reset()
    else:
        a, b = twins(face)
    for k in range(8):
        act = np.random.default_rng(k).uniform(-1, 1, a.shape).astype(np.float32)
        want = b.step(act)
        for name, x in layouts(act):
            got = clone(a).step(x)
            for g, w in zip(got, want, strict=True):
                np.testing.assert_array_equal(g, w, err_msg=f"{face}: {name}")
        a.step(act)
    assert_same_state(a, b)


@pytest.mark.parametrize("call,fragments", [
    (lambda v: crash_env.set_memory_limit(-1), ("max_bytes", ">= 1048576", "2**64")),
    (lambda v: crash_env.set_memory_limit(2**64), ("max_bytes", "< 2**64")),
    (lambda v: crash_env.set_memory_limit(1.5e9), ("max_bytes",)),
    (lambda v: crash_env.set_memory_limit("1000000000"), ("max_bytes",)),
    (lambda v: v.info(-1), ("env index", "num_envs = 3")),
    (lambda v: v.info(2**70), ("env index", "num_envs = 3")),
    (lambda v: v.info(1.9), ("env index",)),
    (lambda v: v.info(3), ("env index", "< num_envs = 3")),
    (lambda v: v.core.state(-1), ("env index",)),
    (lambda v: v.core.state(2**64), ("env index",)),
    (lambda v: v.core.info(-1), ("env index",)),
    (lambda v: v.core.damping_of_action(-1, 0.0), ("interface", "< 3")),
    (lambda v: v.core.damping_of_action(2**70, 0.0), ("interface",)),
    (lambda v: v.core.action_of_damping(3, 1e5), ("interface", "< 3")),
    (lambda v: v.core.action_of_damping(0.5, 1e5), ("interface",)),
    (lambda v: v.core.infos_into([-1], np.zeros((1, 3)), np.zeros((1, 3), bool), np.zeros((1, 3, 3))),
     ("envs",)),
], ids=lambda x: "" if callable(x) else None)
def test_index_and_limit_arguments_are_value_errors(call, fragments):
    """Never OverflowError, never a float silently truncated to an index."""
    venv = TrainCollisionVectorEnv(num_envs=N)
    venv.reset(seed=0)
    limit = crash_env.memory_limit()
    try:
        msg = raises_named(lambda: call(venv), *fragments)
    finally:
        crash_env.set_memory_limit(limit)
    assert "Overflow" not in msg


@pytest.mark.parametrize("mask", [
    np.ones(N, int), np.ones(N, float), np.array([1.0, np.nan, 0.0]), np.array([True, False, True], dtype=object),
    np.ones((N, 1), bool), np.ones((1, N), bool), [1, 0, 1], [1.0, 0.0, 1.0], "TFT", 1, True, 0,
    np.ones(N + 1, bool), np.ones(N - 1, bool), np.bool_(True),
], ids=repr)
def test_reset_mask_must_be_a_boolean_array_of_shape_n(mask):
    a, b = twins("vector")
    raises_named(lambda: a.env.reset(options={"reset_mask": mask}), "reset_mask", f"boolean array of shape ({N},)")
    assert_twins(a, b)


def test_reset_mask_of_booleans_resets_just_those():
    for mask in (np.array([True, False, True]), [True, False, True], (True, False, True)):
        a, b = twins("vector")
        a.env.reset(seed=SEED, options={"reset_mask": mask})
        b.env.reset(seed=SEED, options={"reset_mask": np.array([True, False, True])})
        assert_twins(a, b)


@pytest.mark.parametrize("kwargs,fragments", [
    ({"sample_dt": 0.25}, ("sample_dt = 0.25", "cannot resolve the impact", "substep")),
    ({"sample_dt": 0.05}, ("sample_dt = 0.05", "cannot resolve the impact")),
    ({"sample_dt": NAN}, ("sample_dt", "finite number > 0")),
    ({"sample_dt": -1e-3}, ("sample_dt", "> 0")),
    ({"assess_trains": [5]}, ("assess_trains = [5]", "< 2")),
    ({"assess_trains": [-1]}, ("assess_trains", ">= 0")),
    ({"assess_trains": []}, ("assess_trains", "non-empty")),
    ({"assess_trains": [0.5]}, ("assess_trains",)),
    ({"assess_trains": "0"}, ("assess_trains",)),
    ({"assess_trains": 0}, ("assess_trains",)),
    ({"limit_g": NAN}, ("limit_g = nan", "finite number > 0 (g)")),
    ({"limit_g": -5.0}, ("limit_g = -5.0", "> 0")),
    ({"limit_g": 0.0}, ("limit_g", "> 0")),
    ({"limit_g": INF}, ("limit_g = inf", "finite")),
    ({"limit_g": "5"}, ("limit_g",)),
    ({"limit_g": True}, ("limit_g",)),
    ({"duration": -1.0}, ("duration",)),
    ({"duration": NAN}, ("duration",)),
])
def test_crashworthiness_report_arguments(kwargs, fragments):
    """A report cannot pass by accident: an impact between samples, a train that is not there, a
    limit that is not a number."""
    from crash_env.crashworthiness import report

    raises_named(lambda: report("en15227-s2-wagon-36", **kwargs), *fragments)


def test_crashworthiness_cli_refuses_a_nan_limit(capsys):
    from crash_env.crashworthiness import main

    with pytest.raises(SystemExit) as ei:
        main(["en15227-s2-wagon-36", "--limit-g", "nan"])
    assert ei.value.code == 2 and "limit_g" in capsys.readouterr().err
