"""Python-level fuzzing of crash_env's public API (beside the Rust fuzzing in tests/fuzz_scenario.rs).

The promise under test: every call either succeeds or raises ``ValueError`` (crash_env's
``ValidationError``, ``ScenarioError``, ``EnvConfigError``, ``ActionError`` and ``StateError`` all
subclass it); ``TypeError`` only for Python's calling convention (an unknown keyword, a wrong
number of positional arguments), and only in cases generated to break it. Never a crash of the
interpreter, a hang, runaway memory, a ``RuntimeError`` (a Rust panic), ``OverflowError``,
``RecursionError``, ``MemoryError``, ``KeyError``, ``AttributeError``, ``IndexError``,
``ZeroDivisionError`` or any other exception, and no non-finite observation or reward after a
successful step (or non-finite series after a successful simulation).

Hypothesis draws the cases: arbitrary JSON-like values (recursive; huge and negative integers,
NaN, inf, 1e300, -0.0, subnormals, strings, non-string keys, numpy scalars and arrays), scenario
documents that are mutations of every preset's ``to_dict()`` (fields replaced, deleted, added,
lists repeated or emptied, at random paths), their TOML / JSON / YAML text (and mutations of the
text), file contents with every suffix, keyword arguments for every entry point, and sequences
of calls on built envs (reset seeds and options, actions of any shape and dtype, SB3's seed,
set_options, env_method, get_attr and set_attr, ``core.restore`` of mutated snapshots).
Each test first collects its cases, then runs them in batches in a subprocess
(``tests/fuzz_probe.py``), which prints each case before running it; a signal, a nonzero exit,
a hang (per-case watchdog) or a batch timeout fails the test and names the case.

Profiles: the short one runs in ``make test`` (derandomized, no example database); the long one
is ``CRASH_ENV_FUZZ=long pytest tests/test_fuzz_api.py`` (thousands of cases per test).
``CRASH_ENV_FUZZ_REPORT=path`` appends one JSON line of counts per test to ``path``.

Findings not fixed yet are in ``KNOWN``: the fuzz tests count a matching outcome as known, and
``test_known_finding_is_fixed`` runs each one's reproducer as a strict xfail, so a fix turns it into
a failure until its entry is deleted.
"""

from __future__ import annotations

import copy
import json
import math
import os
import pickle
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium
import gymnasium.utils.passive_env_checker
import numpy as np
import pytest
import yaml
from fuzz_cases import LONG, PROFILE, collect
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import crash_env
import crash_env.tasks
from crash_env import Scenario

PROBE = Path(__file__).with_name("fuzz_probe.py")
ROOT = Path(__file__).resolve().parents[1]
BATCH = 400  # cases per probe subprocess
RSS_LIMIT_MB = 1536  # peak resident memory of a probe process that counts as runaway

#: examples per test: (short, long)
EXAMPLES = {
    "scenario": (150, 4000),
    "file": (80, 2500),
    "simulate": (50, 1500),
    "env": (40, 2000),  # per face
    "restore": (100, 3000),
    "report": (12, 600),
    "task": (25, 1500),
    "layout": (20, 1500),
}


def n_examples(kind: str) -> int:
    return EXAMPLES[kind][1 if LONG else 0]


# --------------------------------------------------------------------------------------------
# Findings not fixed yet (see the module docstring). Each matches outcomes by op and exception
# class and a regex on "<message> @ <file:line function>"; the reproducer must end in a
# ValueError (or succeed) once fixed.
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Known:
    id: str
    ops: tuple[str, ...]
    exc: tuple[str, ...]
    pattern: str
    reproducer: str
    symptom: str

    def matches(self, where: str, res: dict) -> bool:
        text = f"{res.get('msg', '')} @ {res.get('where', '')}"
        return where in self.ops and res.get("exc") in self.exc and re.search(self.pattern, text) is not None


def entry_of(case: tuple) -> str:
    """``op:method`` for scenario cases, ``op:face`` for env and restore cases, ``op`` otherwise."""
    op, payload, _ = case
    return f"{op}:{payload[0]}" if op in ("scenario", "env", "restore", "task", "layout") else op


_ENV = "import crash_env\nenv = crash_env.TrainCollisionEnv()\nenv.reset(seed=0)\n"
_SB3 = "import crash_env\nfrom crash_env.sb3 import TrainCollisionVecEnv\nv = TrainCollisionVecEnv(num_envs=2)\n"

# Fixed since they were found: wrong-typed arguments to the Scenario loaders, replace and restore;
# simulate's controls; max_episode_steps beyond range; a seed list on the single env; SB3's
# env_method('reset', options=<not a dict>) and step(None); SB3 indices out of range or not integers. Their cases stay in the strategies.
KNOWN: list[Known] = [
    # Not crash_env's: Gymnasium 1.4's PassiveEnvChecker (what gym.make wraps every env in) marks its
    # first reset as checked before running it, so when that reset is refused (a ValueError), the
    # first step after a later reset compares against data it never stored. CartPole does the same.
    *([Known(
        id="gymnasium-passive-checker-after-a-refused-first-reset",
        ops=("env:make",),
        exc=("TypeError",),
        pattern=r"cannot unpack non-iterable NoneType object @ passive_env_checker\.py:\d+ env_data_reuse_passive_checker",
        reproducer=("import gymnasium as gym\nenv = gym.make('CartPole-v1')\ntry:\n    env.reset(seed=-1)\n"
                    "except Exception:\n    pass\nenv.reset(seed=0)\nenv.step(0)\n"),
        symptom="gym.make's PassiveEnvChecker fails a step after its first reset was refused",
    )] if hasattr(gymnasium.utils.passive_env_checker, "env_data_reuse_passive_checker") else []),
]


# --------------------------------------------------------------------------------------------
# Running cases in the probe.
# --------------------------------------------------------------------------------------------

CALL_CONVENTION = re.compile(r"unexpected keyword argument|positional argument|got multiple values for argument")


def verdict(case: tuple, res: dict) -> str:
    """``ok``, ``refused`` (a ValueError, or a calling-convention TypeError where one was
    generated), ``known:<id>`` or ``BUG``."""
    op, _, meta = case
    if res["status"] == "ok":
        return "ok"
    if res["status"] != "raised":
        return "BUG"
    if "ValueError" in res["mro"] and res["exc"] != "RuntimeError":
        return "refused"
    if res["exc"] == "TypeError" and meta.get("bad_call") and CALL_CONVENTION.search(res["msg"]):
        return "refused"
    for k in KNOWN:
        if k.matches(entry_of(case), res):
            return f"known:{k.id}"
    return "BUG"


def _run_batch(cases: list) -> tuple[list[dict | None], str, int | None, str]:
    """Run ``cases`` in one probe; (outcome per case or None if not reached, stdout tail, return
    code or None on timeout, stderr tail)."""
    timeout = 120 + 2.0 * len(cases)
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        proc = subprocess.Popen([sys.executable, str(PROBE)], stdin=subprocess.PIPE, stdout=out, stderr=err,
                                cwd=ROOT)
        try:
            proc.communicate(pickle.dumps(cases), timeout=timeout)
            rc: int | None = proc.returncode
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            rc = None
        out.seek(0)
        err.seek(0)
        text = out.read().decode("utf-8", "replace")
        errtext = err.read().decode("utf-8", "replace")[-3000:]
    results: list[dict | None] = [None] * len(cases)
    for line in text.splitlines():
        if line.startswith("= "):
            _, i, js = line.split(" ", 2)
            results[int(i)] = json.loads(js)
    return results, text[-2000:], rc, errtext


def short(x: Any, limit: int = 600) -> str:
    r = repr(x)
    return r if len(r) <= limit else r[: limit - 3] + "..."


def dedup(problems: list[str]) -> list[str]:
    """One problem per (exception, message shape): the first case of each."""
    seen, out = set(), []
    for p in problems:
        key = re.sub(r"\d+", "N", p.split(" for case ")[0].split("'rss'")[0])
        if key not in seen:
            seen.add(key)
            out.append(p)
    return out


def run_cases(name: str, cases: list) -> dict[str, int]:
    """Run every case in probes of ``BATCH``; fail on a bug, a crash, a hang or runaway memory."""
    t0 = time.perf_counter()
    counts: dict[str, int] = {}
    problems: list[str] = []
    for start in range(0, len(cases), BATCH):
        batch = cases[start : start + BATCH]
        results, tail, rc, errtext = _run_batch(batch)
        for case, res in zip(batch, results, strict=True):
            if res is None:
                break
            v = verdict(case, res)
            kind = v.split(":")[0]
            counts[kind] = counts.get(kind, 0) + 1
            if kind == "known":
                counts[v] = counts.get(v, 0) + 1
            if v == "BUG":
                problems.append(f"{res} for case {short(case)}")
            if res.get("rss", 0) > RSS_LIMIT_MB:
                problems.append(f"runaway memory ({res['rss']} MiB peak) after case {short(case)}")
        missing = [i for i, r in enumerate(results) if r is None]
        if rc != 0 or missing:
            what = "timed out" if rc is None else f"exited with {rc}"
            at = batch[missing[0]] if missing else None
            problems.append(f"probe {what} while running case {short(at)}\nstdout tail:\n{tail}\nstderr tail:\n{errtext}")
            break
    counts["cases"] = sum(v for k, v in counts.items() if k in ("ok", "refused", "known", "BUG"))
    counts["seconds"] = round(time.perf_counter() - t0, 1)
    report = os.environ.get("CRASH_ENV_FUZZ_REPORT")
    if report:
        with open(report, "a") as f:
            f.write(json.dumps({"test": name, "profile": PROFILE, **counts}) + "\n")
    assert not problems, f"{len(problems)} problem(s) in {name}:\n" + "\n".join(dedup(problems)[:15])
    return counts


# --------------------------------------------------------------------------------------------
# Strategies: values.
# --------------------------------------------------------------------------------------------

NAN, INF = float("nan"), float("inf")
HUGE_INTS = [10**400, -(10**400), 2**63, 2**63 - 1, 2**64, 2**64 - 1, -(2**63) - 1, 2**70, 2**128, -1]
SPECIAL_FLOATS = [NAN, INF, -INF, 1e300, -1e300, -0.0, 0.0, 5e-324, 2.2250738585072014e-308, 1e-300,
                  1.7976931348623157e308, 1e30, -1e30]

PRESETS = crash_env.presets()
PRESET_DOCS = {name: Scenario.preset(name).to_dict() for name in PRESETS}


def _keys(d: Any, acc: set) -> set:
    if isinstance(d, dict):
        for k, v in d.items():
            acc.add(k)
            _keys(v, acc)
    elif isinstance(d, list):
        for v in d:
            _keys(v, acc)
    return acc


FIELD_NAMES = sorted(_keys(list(PRESET_DOCS.values()), set()) | {"barrier", "semi_active", "contact", "gap",
                                                                 "stroke", "c_min", "c_max", "lag"})

numbers = st.one_of(st.integers(), st.sampled_from(HUGE_INTS), st.floats(), st.sampled_from(SPECIAL_FLOATS))
np_scalars = st.one_of(
    st.floats().map(np.float64),
    st.floats(width=32).map(np.float32),
    st.floats(width=16).map(np.float16),
    st.integers(-(2**63), 2**63 - 1).map(np.int64),
    st.integers(0, 2**64 - 1).map(np.uint64),
    st.integers(-128, 127).map(np.int8),
    st.booleans().map(np.bool_),
)
np_dtypes = st.one_of(
    hnp.floating_dtypes(), hnp.integer_dtypes(), hnp.unsigned_integer_dtypes(), hnp.boolean_dtypes(),
    hnp.complex_number_dtypes(), hnp.datetime64_dtypes(), hnp.byte_string_dtypes(max_len=3),
    hnp.unicode_string_dtypes(max_len=3),
)
np_arrays = hnp.arrays(np_dtypes, hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4))
base_values = st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=12), st.binary(max_size=8),
                        np_scalars, np_arrays)
dict_keys = st.one_of(st.text(max_size=8), st.sampled_from(FIELD_NAMES), st.integers(), st.none(), st.booleans(),
                      st.floats())
json_like = st.recursive(
    base_values,
    lambda c: st.one_of(st.lists(c, max_size=4), st.tuples(c, c), st.dictionaries(dict_keys, c, max_size=4)),
    max_leaves=12,
)


@st.composite
def near_number(draw, x: Any = 1.0) -> Any:
    """A number near ``x`` or at the edges: scaled, negated, non-finite, huge, subnormal, retyped."""
    try:
        x = float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else 1.0
    except OverflowError:
        x = 1e300
    kind = draw(st.sampled_from(["scale", "special", "huge", "int", "str", "np", "float"]))
    if kind == "scale":
        f = draw(st.sampled_from([0.0, -1.0, 1e-300, 1e300, 2.0, 0.5, 10.0, 1e6, 1e-6, 1.0000001, -0.0]))
        with np.errstate(all="ignore"):
            return x * f
    if kind == "special":
        return draw(st.sampled_from(SPECIAL_FLOATS))
    if kind == "huge":
        return draw(st.sampled_from(HUGE_INTS))
    if kind == "int":
        return int(x) if math.isfinite(x) else 0
    if kind == "str":
        return str(x)
    if kind == "np":
        return draw(st.sampled_from([np.float64(x), np.float32(x), np.array(x), np.array([x])]))
    return draw(st.floats())


# --------------------------------------------------------------------------------------------
# Strategies: scenario documents mutated from the presets, and their text.
# --------------------------------------------------------------------------------------------


def paths(d: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(d, dict):
        for k, v in d.items():
            out += paths(v, prefix + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out += paths(v, prefix + (i,))
    return out


def get(d: Any, path: tuple) -> Any:
    for k in path:
        d = d[k]
    return d


@st.composite
def mutate_tree(draw, doc: Any, max_mutations: int = 3, numbers_only: bool = False) -> Any:
    """``doc`` with 1..max_mutations random edits at random paths."""
    doc = copy.deepcopy(doc)
    for _ in range(draw(st.integers(1, max_mutations))):
        p = draw(st.sampled_from(paths(doc)))
        node = get(doc, p)
        ops = ["number"] if numbers_only else ["number", "replace", "delete", "add", "repeat", "retype"]
        if isinstance(node, (int, float)) and not isinstance(node, bool):
            ops += ["number", "number"]
        op = draw(st.sampled_from(ops))
        if op == "number":
            value = draw(near_number(node))
        elif op == "replace":
            value = draw(st.one_of(near_number(), st.sampled_from([None, True, "", [], {}]),
                                   st.sampled_from(list(PRESET_DOCS.values())).map(copy.deepcopy)))
        elif op == "retype":
            value = draw(json_like)
        elif op == "delete":
            if p:
                del get(doc, p[:-1])[p[-1]]
            continue
        elif op == "add":
            if isinstance(node, dict):
                key = draw(st.one_of(st.sampled_from(FIELD_NAMES), st.text(max_size=8), st.integers(),
                                     st.sampled_from([None, 1.5, True, ("a",)])))
                node[key] = draw(st.one_of(near_number(), json_like))
            elif isinstance(node, list):
                extra = copy.deepcopy(node[draw(st.integers(0, len(node) - 1))]) if node else draw(json_like)
                node.insert(draw(st.integers(0, len(node))), extra)
            continue
        else:  # repeat: a list of k copies of one element (bounds: 8 trains, 32 carriages)
            if isinstance(node, list):
                k = draw(st.sampled_from([0, 1, 2, 7, 8, 9, 31, 32, 33, 100]))
                node[:] = [copy.deepcopy(node[0]) for _ in range(k)] if node else []
            continue
        if p:
            get(doc, p[:-1])[p[-1]] = value
        else:
            doc = value
    return doc


preset_doc = st.sampled_from(PRESETS).map(lambda n: copy.deepcopy(PRESET_DOCS[n]))
mutated_doc = preset_doc.flatmap(lambda d: mutate_tree(d))
scenario_doc = st.one_of(mutated_doc, mutated_doc, mutated_doc, preset_doc, json_like)


def toml_value(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return "nan" if math.isnan(v) else ("inf" if v == INF else "-inf" if v == -INF else repr(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(str(k))} = {toml_value(x)}" for k, x in v.items() if x is not None) + " }"
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, (list, tuple)):
        return "[ " + ", ".join(toml_value(x) for x in v if x is not None) + " ]"
    return json.dumps(str(v))


def to_toml(d: Any) -> str:
    if not isinstance(d, dict):
        return f"x = {toml_value(d)}\n"
    return "".join(f"{json.dumps(str(k))} = {toml_value(v)}\n" for k, v in d.items() if v is not None)


def to_json(d: Any) -> str:
    try:
        return json.dumps(d)
    except (TypeError, ValueError):
        return json.dumps(d, default=repr, skipkeys=True)


def to_yaml(d: Any) -> str:
    try:
        return yaml.safe_dump(d)
    except yaml.YAMLError:
        return yaml.dump(d)  # python/object tags, which the Rust YAML parser must refuse


SERIALIZERS = {"toml": to_toml, "json": to_json, "yaml": to_yaml}


@st.composite
def mutate_text(draw, text: str) -> str:
    """``text`` truncated, cut, duplicated, nested or with random characters spliced in."""
    for _ in range(draw(st.integers(1, 3))):
        n = len(text)
        op = draw(st.sampled_from(["truncate", "cut", "insert", "replace", "dup", "nest"]))
        i = draw(st.integers(0, n))
        j = draw(st.integers(i, n))
        if op == "truncate":
            text = text[:i]
        elif op == "cut":
            text = text[:i] + text[j:]
        elif op == "insert":
            text = text[:i] + draw(st.one_of(st.text(max_size=8), st.sampled_from(
                ["[", "]", "{", "}", "=", ":", ",", "\n", "\"", "'", "&a", "*a", "!!", "\x00", "1e999", "-", "#"])))\
                + text[i:]
        elif op == "replace":
            text = text[:i] + draw(st.text(min_size=1, max_size=3)) + text[min(n, i + 1):]
        elif op == "dup":
            text = text[:j] + text[i:j] * draw(st.integers(1, 4)) + text[j:]
        else:
            k = draw(st.sampled_from([10, 100, 1000, 20000]))
            text = draw(st.sampled_from(["[" * k + "]" * k, "{\"a\":" * k + "1" + "}" * k, "- " * k + "1",
                                         "a = " + "[" * k + "]" * k])) + "\n" + text
    return text


def document_text(fmt: str) -> st.SearchStrategy[str]:
    ser = SERIALIZERS[fmt]
    text = scenario_doc.map(ser)
    return st.one_of(text, text.flatmap(lambda t: mutate_text(t)), st.text(max_size=50))


# --------------------------------------------------------------------------------------------
# Scenario entry points (in the probe: parsing may crash, and must not).
# --------------------------------------------------------------------------------------------


def case(op: str, payload: Any, bad_call: bool = False) -> tuple:
    return (op, payload, {"bad_call": bad_call})


@st.composite
def bad_call(draw, args: tuple, kwargs: dict) -> tuple[tuple, dict, bool]:
    """Usually ``(args, kwargs)`` as given; sometimes broken by Python's calling convention."""
    how = draw(st.sampled_from(["none"] * 12 + ["extra", "missing", "keyword"]))
    if how == "extra":
        return (*args, draw(json_like)), kwargs, True
    if how == "missing":
        return args[:-1] if args else args, kwargs, True
    if how == "keyword":
        return args, {**kwargs, draw(st.sampled_from(["nmae", "path_", "scenarios", "changes_"])): 1}, True
    return args, kwargs, False


@st.composite
def scenario_case(draw) -> tuple:
    method = draw(st.sampled_from(["from_dict", "from_json", "from_toml", "from_yaml", "preset", "replace",
                                   "as_scenario", "coerce_from", "from_file"]))
    if method == "from_dict":
        args: tuple = (draw(scenario_doc),)
    elif method in ("from_json", "from_toml", "from_yaml"):
        fmt = method.split("_")[1]
        args = (draw(st.one_of(document_text(fmt), document_text(fmt), json_like)),)
    elif method == "preset":
        args = (draw(st.one_of(st.sampled_from(PRESETS), st.sampled_from(PRESETS).flatmap(mutate_text),
                               json_like)),)
    elif method == "replace":
        base = draw(st.sampled_from(PRESETS))
        doc = draw(mutate_tree(PRESET_DOCS[base]))
        if isinstance(doc, dict) and doc:
            keep = draw(st.lists(st.sampled_from(sorted(doc, key=str)), max_size=3, unique=True))
            doc = {k: doc[k] for k in keep}
        args = (base, draw(st.one_of(st.just(doc), json_like)))
    else:
        args = (draw(st.one_of(scenario_doc, st.sampled_from(PRESETS), st.text(max_size=20),
                               st.sampled_from(["x.toml", "/nonexistent/a.yaml", "", ".", "/", "\x00"]))),)
    kwargs: dict = {}
    if method != "replace":
        args, kwargs, broken = draw(bad_call(args, kwargs))
    else:
        broken = False
    return case("scenario", (method, args, kwargs), bad_call=broken)


@pytest.mark.slow
def test_fuzz_scenario_entry_points():
    """Scenario.from_dict/from_json/from_toml/from_yaml/preset/replace/coerce_from and
    crash_env.as_scenario over mutated presets, their text and arbitrary values."""
    run_cases("scenario", collect(scenario_case(), n_examples("scenario")))


SUFFIXES = [".toml", ".json", ".yaml", ".yml", ".txt", "", ".TOML", ".json.bak", ".toml.yaml"]


@st.composite
def file_case(draw) -> tuple:
    suffix = draw(st.sampled_from(SUFFIXES))
    fmt = {".toml": "toml", ".json": "json", ".yaml": "yaml", ".yml": "yaml"}.get(suffix)
    fmt = draw(st.sampled_from([fmt] * 4 + ["toml", "json", "yaml"])) if fmt else draw(st.sampled_from(
        ["toml", "json", "yaml"]))
    content = draw(st.one_of(
        document_text(fmt).map(lambda t: t.encode("utf-8", "surrogatepass")),
        document_text(fmt).map(lambda t: t.encode("utf-8", "surrogatepass")),
        st.binary(max_size=200),
        preset_doc.map(lambda d: SERIALIZERS[fmt](d).encode()).flatmap(
            lambda b: st.tuples(st.just(b), st.integers(0, len(b)), st.binary(min_size=1, max_size=4)).map(
                lambda t: t[0][: t[1]] + t[2] + t[0][t[1] + 1 :])),
        st.sampled_from([b"", b"\xef\xbb\xbf", b"\xff\xfe", "\ufeff[[trains]]\n".encode()]),
    ))
    how = draw(st.sampled_from(["str", "str", "path", "env"]))
    return case("file", (suffix, content, how))


def test_fuzz_scenario_files():
    """Scenario.from_file (str and Path) and TrainCollisionEnv(scenario=path) over TOML / JSON / YAML
    text, mutated documents and random bytes, with matching and mismatching suffixes."""
    run_cases("file", collect(file_case(), n_examples("file")))


# --------------------------------------------------------------------------------------------
# The simulator.
# --------------------------------------------------------------------------------------------


def _as_real(x: Any) -> float | None:
    try:
        a = np.asarray(x)
        if a.size == 1 and a.dtype.kind in "biuf":
            return float(a.reshape(()))
    except Exception:  # noqa: BLE001
        return None
    return None


def refused_or_small(limit: float):
    """A wild value unless it is a number in (limit, 1e6]: accepted, that would be real work."""
    def ok(x: Any) -> bool:
        r = _as_real(x)
        return r is None or not (limit < r <= 1e6)
    return ok


durations = st.one_of(
    st.floats(0.0, 3.0), st.sampled_from([0.001, 0.01, 0.5, 3.0]),
    st.sampled_from([-1.0, 0.0, NAN, INF, -INF, 1e6 + 1, 1e7, 1e30, 1e300, 10**400, -(10**400), 2**64, "1", None,
                     [1.0], True]),
    json_like.filter(refused_or_small(3.0)),
)
sample_dts = st.one_of(st.sampled_from([0.001, 0.002, 0.01, 0.1, 1.0, 0.0015, 1e-9, 0.0, -0.01, NAN, INF, 1e30,
                                        10**400, "0.01", None]),
                       st.floats(), json_like)


def control_values(cols_hint: int) -> st.SearchStrategy:
    finite = st.floats(-1e7, 1e7)
    return st.one_of(
        finite,
        hnp.arrays(np.float64, st.sampled_from([(cols_hint,), (3, cols_hint), (1, cols_hint), (cols_hint + 1,),
                                                 (2, 2, 2), (0,), (0, cols_hint)]),
                   elements=st.one_of(finite, st.sampled_from([NAN, INF, 1e300]))),
        st.lists(finite, max_size=4),
        json_like,
    )


@st.composite
def simulate_case(draw) -> tuple:
    scenario = draw(st.one_of(st.sampled_from(PRESETS), mutated_doc, json_like))
    controls = draw(st.one_of(
        st.none(), st.just({}),
        st.fixed_dictionaries({}, optional={"damping": control_values(1), "brake": control_values(2)}),
        st.dictionaries(st.one_of(st.sampled_from(["damping", "brake", "brakes"]), dict_keys),
                        control_values(2), max_size=3),
        json_like,
    ))
    kwargs: dict = {}
    if draw(st.booleans()):
        kwargs["controls"] = controls
    if draw(st.booleans()):
        kwargs["sample_dt"] = draw(sample_dts)
    args, kwargs, broken = draw(bad_call((scenario, draw(durations)), kwargs))
    return case("simulate", (args, kwargs), bad_call=broken)


def test_fuzz_simulate():
    """crash_env.simulate(scenario, duration, controls=..., sample_dt=...)."""
    run_cases("simulate", collect(simulate_case(), n_examples("simulate")))


# --------------------------------------------------------------------------------------------
# Env faces: construction keywords and calls on the built env.
# --------------------------------------------------------------------------------------------


VALID: dict[int, st.SearchStrategy] = {}


def wild(valid: st.SearchStrategy, *edges: Any, keep=None) -> st.SearchStrategy:
    """Mostly valid values, sometimes edge values or anything at all (``VALID[id(result)]``:
    the valid part alone)."""
    anything = json_like if keep is None else json_like.filter(keep)
    out = st.one_of(valid, valid, valid, st.sampled_from(list(edges) or [None]), anything)
    VALID[id(out)] = valid
    return out


pairs = st.tuples(st.floats(0, 1000), st.floats(0, 1000)).map(lambda t: (min(t), max(t)))
SMALL_ENVS = 64


def _not_moderately_big(lo: int, hi: int):
    def ok(x: Any) -> bool:
        r = _as_real(x)
        return r is None or not (lo < r < hi)
    return ok


ENV_KWARG_STRATEGIES: dict[str, st.SearchStrategy] = {
    "scenario": st.one_of(st.sampled_from(PRESETS), st.sampled_from(PRESETS), mutated_doc, json_like,
                          st.sampled_from(["missing.toml", "", "seed-9v9"])),
    "action_mode": wild(st.sampled_from(["damping", "braking", "both"]), "Damping", "", "damping ", b"damping"),
    "speed_range_kmh": wild(pairs, (60.0, 20.0), (NAN, 1.0), (0.0, 1e300), (1.0,), (1, 2, 3), [10, 20],
                            np.array([10.0, 20.0]), (10**400, 10**400)),
    "gap_range_m": wild(st.tuples(st.floats(0, 5), st.floats(5, 10)), (5.0, 1.0), (0.0, INF), (1e200, 1e200)),
    "control_dt": wild(st.sampled_from([None, 0.001, 0.01, 0.02, 0.05, 1.0]), 0.0, -0.01, 10.0, 10.001, 0.0105,
                       1e-300, 10**400, NAN),
    "max_time": wild(st.sampled_from([None, 0.05, 0.5, 3.0, 1e5]), 0.0, 1e5 + 1, 1e300, NAN, -1.0),
    "reward_runout": wild(st.floats(0, 100), -1.0, 1e6, 1e6 + 1, NAN, 1e300),
    "reward_jerk": wild(st.floats(0, 100), -1.0, 1e6, NAN, INF),
    "observe_accel": wild(st.sampled_from([None, False, True]), 1, 0.0, "True", np.bool_(True), [True]),
}
NUM_ENVS = wild(st.integers(1, 4), 0, -1, 2**24, 2**24 + 1, 2**31, 2**63, 2**64, 2**70, 10**400, -(10**400), 1.5,
                2.0, "2", True, np.int64(2), np.uint64(3), [2],
                keep=_not_moderately_big(SMALL_ENVS, 2**24))
NUM_THREADS = wild(st.sampled_from([None, 0, 1, 2]), -1, 10**6, 2**64, 2**70, 10**400, 1.5, "2", True,
                   keep=_not_moderately_big(2, 10**5))
MAX_EPISODE_STEPS = wild(st.sampled_from([None, 1, 5, 1000]), 0, -1, 2**63, 2**64, 10**400, 1.5, "5", True)
RENDER_MODES = st.sampled_from([None, None, None, None, "rgb_array", "human", "rgb", ""])

FACES = ["env", "make", "vector", "make_vec", "sb3"]


@st.composite
def env_kwargs(draw, face: str) -> tuple[dict, bool]:
    # Half the cases build with valid keywords only, so that the calls on the env get fuzzed too.
    clean = draw(st.booleans())

    def pick(strat: st.SearchStrategy) -> Any:
        return draw(VALID.get(id(strat), strat) if clean else strat)

    kw: dict = {}
    for k, strat in ENV_KWARG_STRATEGIES.items():
        if draw(st.integers(0, 2)) == 0:
            kw[k] = draw(st.sampled_from(PRESETS)) if clean and k == "scenario" else pick(strat)
    if clean and kw.get("action_mode") is not None:
        # A mode the scenario supports: the default's, or "both" on the presets that have both.
        sc = kw.get("scenario", "default-2v2")
        kw["action_mode"] = kw["action_mode"] if sc in ("default-2v2", "single-1v1", "realistic") else None
    if face in ("vector", "make_vec", "sb3"):
        kw["num_envs"] = pick(NUM_ENVS)
    if face != "make" and draw(st.booleans()):
        kw["num_threads"] = pick(NUM_THREADS)
    if face == "vector" and draw(st.booleans()):
        kw["max_episode_steps"] = pick(MAX_EPISODE_STEPS)
    if draw(st.integers(0, 5)) == 0:
        # Gymnasium's make() calls render_mode.endswith() and wraps "human" in its HumanRendering
        # (pygame): only None, "rgb_array" and wrong strings through it.
        kw["render_mode"] = draw(st.sampled_from([None, "rgb_array", "rgb", ""]) if face in ("make", "make_vec")
                                 else st.one_of(RENDER_MODES, json_like))
    broken = False
    if draw(st.integers(0, 10)) == 0:
        kw[draw(st.sampled_from(["action_modes", "n_envs", "scenarios", "speed_range", "seed"]))] = 1
        broken = True
    return kw, broken


seeds = st.one_of(st.none(), st.integers(0, 2**64 - 1), st.integers(0, 100),
                  st.sampled_from([-1, 2**64, 10**400, -(10**400), 1.5, "7", True, np.uint64(2**64 - 1), np.int64(-1),
                                   np.float64(1.0), [1], [1, 2], [1, 2, 3], [0, None], [], (1, 2)]),
                  json_like)
#: Reset masks of every dtype and of shapes around (n,) and (n, 1), and lists of bools and numbers.
reset_masks = st.one_of(
    hnp.arrays(st.one_of(np_dtypes, st.just(np.dtype(bool))),
               st.sampled_from([(0,), (1,), (2,), (3,), (4,), (5,), (2, 1), (3, 1), (1, 3), (2, 2), ()])),
    st.lists(st.one_of(st.booleans(), st.integers(0, 1), st.floats(0, 1), st.none()), max_size=5),
    hnp.arrays(np.float64, st.integers(1, 4), elements=st.sampled_from([0.0, 1.0, NAN])),
)
options = st.one_of(
    st.none(), st.just({}), st.fixed_dictionaries({"reset_mask": reset_masks}),
    st.fixed_dictionaries({}, optional={"speed_kmh": st.one_of(st.floats(0, 1000), near_number(50.0)),
                                        "gap_m": st.one_of(st.floats(0, 10), near_number(0.5)),
                                        "reset_mask": st.one_of(hnp.arrays(np.bool_, st.integers(0, 5)),
                                                                reset_masks, json_like)}),
    st.dictionaries(st.one_of(st.sampled_from(["speed_kmh", "gap_m", "reset_mask", "speed"]), dict_keys),
                    st.one_of(near_number(), json_like), max_size=3),
    json_like,
)


def actions(shape: tuple[int, ...]) -> st.SearchStrategy:
    elems = st.one_of(st.floats(-2, 2, width=32), st.sampled_from([1e300, -1e300, 1e38, 3.5e38, -0.0, 5e-324]))
    bad = st.sampled_from([NAN, INF, -INF])
    return st.one_of(
        hnp.arrays(np.float32, shape, elements=st.floats(-1, 1, width=32)),
        hnp.arrays(np.float64, shape, elements=st.one_of(elems, elems, elems, bad)),
        hnp.arrays(st.sampled_from([np.float16, np.int8, np.int64, np.uint64, np.bool_, np.longdouble,
                                    np.complex64]), shape),
        hnp.arrays(np_dtypes, st.sampled_from([shape, shape[1:] or (1,), (*shape, 1), (0,), (), shape[::-1],
                                               (shape[0] + 1, *shape[1:])])),
        st.lists(st.floats(), min_size=shape[-1], max_size=shape[-1]),
        json_like,
    )


INDICES = st.one_of(st.none(), st.integers(-3, 3), st.lists(st.integers(-3, 3), max_size=3),
                    st.sampled_from([10**400, 2**64, 1.5, "0", range(2), slice(0, 1)]), json_like)
VIEW_ATTRS = ["render_mode", "observation_space", "action_space", "scenario", "action_mode", "obs_names",
              "action_names", "index", "info", "state", "passive_action"]


@st.composite
def calls(draw, face: str, n_envs: int, act_dim: int) -> list:
    shape = (act_dim,) if face in ("env", "make") else (n_envs, act_dim)
    methods = ["reset", "step", "step", "step", "roundtrip_snapshot", "pickle"]
    if face == "sb3":
        methods += ["seed", "set_options", "env_method", "get_attr", "set_attr"]
    out = []
    for _ in range(draw(st.integers(1, 6))):
        m = draw(st.sampled_from(methods))
        if m == "reset":
            kw = {}
            if face != "sb3":
                if draw(st.booleans()):
                    kw["seed"] = draw(seeds)
                if draw(st.booleans()):
                    kw["options"] = draw(options)
            out.append(("reset", (), kw))
        elif m == "step":
            out.append(("step", (draw(actions(shape)),), {}))
        elif m == "seed":
            out.append(("seed", (draw(seeds),), {}))
        elif m == "set_options":
            out.append(("set_options", (draw(st.one_of(options, st.lists(options, max_size=n_envs + 1))),), {}))
        elif m == "env_method":
            kw = {"indices": draw(INDICES)} if draw(st.booleans()) else {}
            if draw(st.booleans()):
                kw["seed"] = draw(seeds)
            if draw(st.booleans()):
                kw["options"] = draw(options)
            name = draw(st.sampled_from(["reset", "reset", "info", "state", "passive_action"]))
            if name != "reset":
                kw = {k: v for k, v in kw.items() if k == "indices"}
            out.append(("env_method", (name,), kw))
        elif m == "get_attr":
            out.append(("get_attr", (draw(st.sampled_from(VIEW_ATTRS)),),
                        {"indices": draw(INDICES)} if draw(st.booleans()) else {}))
        elif m == "set_attr":
            name = draw(st.sampled_from(["render_mode", "action_mode", "obs_names", "custom_field"]))
            out.append(("set_attr", (name, draw(json_like)), {"indices": draw(INDICES)} if draw(st.booleans()) else {}))
        else:
            out.append((m, (), {}))
    return out


def _dims(kw: dict) -> tuple[int, int]:
    """(num_envs, act_dim) the calls should aim at when the env builds (a guess otherwise)."""
    n = kw.get("num_envs")
    n = int(n) if isinstance(n, (int, np.integer)) and not isinstance(n, bool) and 1 <= n <= SMALL_ENVS else 2
    mode = kw.get("action_mode")
    sc = kw.get("scenario")
    try:
        s = Scenario.preset(sc) if isinstance(sc, str) and sc in PRESETS else Scenario.preset("default-2v2")
        mode = mode if mode in ("damping", "braking", "both") else "damping"
        act = {"damping": len(s.semi_active_interfaces), "braking": s.n_trains}.get(
            mode, len(s.semi_active_interfaces) + s.n_trains)
    except ValueError:
        act = 3
    return n, max(act, 1)


@st.composite
def env_case(draw, face: str) -> tuple:
    kw, broken = draw(env_kwargs(face))
    n, act = _dims(kw)
    return case("env", (face, kw, draw(calls(face, n, act))), bad_call=broken)


@pytest.mark.filterwarnings("ignore")
@pytest.mark.parametrize("face", FACES)
def test_fuzz_env_faces(face):
    """TrainCollisionEnv, gymnasium.make, TrainCollisionVectorEnv, gymnasium.make_vec and SB3's
    TrainCollisionVecEnv built with fuzzed keywords, then reset / step / snapshot / pickle (and SB3's
    seed, set_options, env_method, get_attr, set_attr) with fuzzed arguments; after the calls the env
    must still reset and step finitely."""
    run_cases(f"env[{face}]", collect(env_case(face), n_examples("env")))


# --------------------------------------------------------------------------------------------
# The crashworthiness report, task ids with keyword overrides, actions in every memory layout.
# --------------------------------------------------------------------------------------------

numbers_mutated_doc = preset_doc.flatmap(lambda d: mutate_tree(d, numbers_only=True))


@st.composite
def report_case(draw) -> tuple:
    sc = draw(st.one_of(st.sampled_from(PRESETS), st.sampled_from(PRESETS), numbers_mutated_doc, mutated_doc,
                        json_like))
    kwargs: dict = {}
    if draw(st.integers(0, 3)):
        kwargs["duration"] = draw(st.one_of(st.floats(0.01, 1.5), st.sampled_from([0.05, 0.3, 1.0]),
                                            near_number(0.5), st.sampled_from(SPECIAL_FLOATS + [0, -1, "1", True]),
                                            json_like))
    if draw(st.booleans()):
        kwargs["sample_dt"] = draw(st.one_of(st.sampled_from([None, 1e-4, 2e-4, 1e-3, 5e-3, 0.01, 0.02, 0.25, 1.0]),
                                             near_number(1e-3), st.sampled_from(SPECIAL_FLOATS), json_like))
    if draw(st.booleans()):
        kwargs["limit_g"] = draw(st.one_of(st.floats(0.1, 50), near_number(5.0), st.sampled_from(
            SPECIAL_FLOATS + [0, -5, True, "5", None]), json_like))
    if draw(st.booleans()):
        kwargs["assess_trains"] = draw(st.one_of(
            st.lists(st.integers(-2, 9), max_size=3), st.sampled_from([[0], [1], [0, 1], [], [5], (0,), {0}, "0", 0,
                                                                       [True], [0.0], [np.int64(0)], range(2)]),
            json_like))
    args, kwargs, broken = draw(bad_call((sc,), kwargs))
    return case("report", (args, kwargs), bad_call=broken)


@pytest.mark.filterwarnings("ignore")
def test_fuzz_crashworthiness_report():
    """crash_env.crashworthiness.report over presets and mutated scenarios with fuzzed duration,
    sample_dt, limit_g and assess_trains: refused with a ValueError or a verdict that is what its
    finite numbers say, on at least one assessed carriage."""
    run_cases("report", collect(report_case(), n_examples("report")))


TASK_IDS = sorted(crash_env.tasks.TASKS)
task_names = st.sampled_from(TASK_IDS + [t.split("/", 1)[1] for t in TASK_IDS])


@st.composite
def task_case(draw) -> tuple:
    how = draw(st.sampled_from(["task", "make", "make_vec"]))
    ids = st.one_of(task_names, task_names, task_names.flatmap(mutate_text), st.sampled_from(
        ["crash_env/TrainCollision-v0", "crash_env/Damping1v1-v1", "Damping1v1", "", "crash_env/"]))
    task_id = draw(st.one_of(ids, json_like) if how == "task" else ids)
    if how != "task":
        # Gymnasium's own id syntax is not fuzzed: "module:id" imports the module.
        task_id = task_id.replace(":", "")
        if "/" not in task_id:
            task_id = "crash_env/" + task_id
    overrides: dict = {}
    for k, strat in ENV_KWARG_STRATEGIES.items():
        if draw(st.integers(0, 3)) == 0:
            overrides[k] = draw(strat)
    if how == "make_vec":
        overrides["num_envs"] = draw(st.one_of(st.integers(1, 4), NUM_ENVS))
    elif draw(st.integers(0, 4)) == 0:
        # gymnasium.make's own keyword (its TimeLimit asserts on anything but a positive int).
        overrides["max_episode_steps"] = draw(st.integers(1, 1000))
    broken = False
    if draw(st.integers(0, 8)) == 0:
        overrides[draw(st.sampled_from(["action_modes", "scenarios", "speed_range", "n_envs"]))] = 1
        broken = True
    return case("task", (how, task_id, overrides, draw(st.integers(0, 3))), bad_call=broken)


@pytest.mark.filterwarnings("ignore")
def test_fuzz_task_ids_with_keyword_overrides():
    """crash_env.tasks.task and gymnasium.make / make_vec of every task id (and mutated ones) with
    fuzzed keyword overrides; whatever builds resets and steps finitely."""
    run_cases("task", collect(task_case(), n_examples("task")))


LAYOUTS = ["C", "F", "float64 F", "transposed", "strided", "negative", "unaligned", "unaligned F", "list", "readonly"]


@st.composite
def layout_case(draw) -> tuple:
    face = draw(st.sampled_from(FACES))
    sc = draw(st.sampled_from(["default-2v2", "single-1v1", "realistic", "seed-2v1"]))
    kw: dict = {"scenario": sc}
    if sc != "seed-2v1":
        kw["action_mode"] = draw(st.sampled_from(["damping", "braking", "both"]))
    else:
        kw["action_mode"] = "braking"
    if face in ("vector", "make_vec", "sb3"):
        kw["num_envs"] = draw(st.integers(1, 5))
    n, act = _dims(kw)
    shape = (act,) if face in ("env", "make") else (n, act)
    values = hnp.arrays(st.sampled_from([np.float32, np.float32, np.float64]), shape, elements=st.one_of(
        st.floats(-1.5, 1.5, width=32), st.floats(-1.5, 1.5, width=32), st.sampled_from([NAN, 2.0**100, -0.0])))
    steps = draw(st.lists(st.tuples(values, st.sampled_from(LAYOUTS)), min_size=1, max_size=4))
    return case("layout", (face, kw, steps))


@pytest.mark.filterwarnings("ignore")
def test_fuzz_action_layouts():
    """Actions in every memory layout (C, Fortran, transposed, strided, negative strides,
    unaligned, lists, read-only; float32 and float64) step every face exactly as their
    C-contiguous copy steps a twin (and are refused exactly when it is)."""
    run_cases("layout", collect(layout_case(), n_examples("layout")))


# --------------------------------------------------------------------------------------------
# core.restore with mutated snapshots.
# --------------------------------------------------------------------------------------------

RESTORE_CONFIGS = [
    ("env", {"scenario": "default-2v2"}),
    ("vector", {"num_envs": 3, "scenario": "default-2v2", "action_mode": "braking"}),
    ("vector", {"num_envs": 2, "scenario": "realistic", "action_mode": "both"}),
    ("sb3", {"num_envs": 2, "scenario": "single-1v1"}),
]


def _snapshot(face: str, kw: dict) -> bytes:
    env = crash_env.TrainCollisionEnv(**kw) if face == "env" else crash_env.TrainCollisionVectorEnv(**kw)
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, np.float32)
    for _ in range(3):
        env.step(zero)
    return env.core.snapshot()


_SNAPSHOTS: dict[int, bytes] = {}


def snapshot_of(i: int) -> bytes:
    if i not in _SNAPSHOTS:
        _SNAPSHOTS[i] = _snapshot(*RESTORE_CONFIGS[i])
    return _SNAPSHOTS[i]


snapshot_numbers = st.one_of(st.sampled_from([1e308, -1e308, 2**128, 2**128 - 1, 2**64, -1, 10**400, 0, 1e-320,
                                              3.4e38, 1e300, 2**53 + 1, 0.5, True, None]),
                             st.floats(allow_nan=False), st.integers())


@st.composite
def mutate_snapshot(draw, blob: bytes) -> bytes:
    doc = json.loads(blob)
    how = draw(st.sampled_from(["tree", "tree", "tree", "numbers", "bytes", "nonfinite"]))
    if how == "bytes":
        b = bytearray(blob)
        for _ in range(draw(st.integers(1, 4))):
            i = draw(st.integers(0, len(b) - 1))
            b[i : i + draw(st.integers(0, 3))] = draw(st.binary(max_size=3))
        return bytes(b)
    if how == "nonfinite":
        p = draw(st.sampled_from([q for q in paths(doc) if isinstance(get(doc, q), float)]))
        get(doc, p[:-1])[p[-1]] = draw(st.sampled_from([NAN, INF, -INF]))
        return json.dumps(doc).encode()
    if how == "numbers":
        for _ in range(draw(st.integers(1, 3))):
            p = draw(st.sampled_from([q for q in paths(doc) if isinstance(get(doc, q), (int, float)) and q]))
            get(doc, p[:-1])[p[-1]] = draw(snapshot_numbers)
        return json.dumps(doc).encode()
    return to_json(draw(mutate_tree(doc))).encode()


@st.composite
def restore_case(draw) -> tuple:
    i = draw(st.integers(0, len(RESTORE_CONFIGS) - 1))
    face, kw = RESTORE_CONFIGS[i]
    blob = draw(st.one_of(
        mutate_snapshot(snapshot_of(i)), mutate_snapshot(snapshot_of(i)), mutate_snapshot(snapshot_of(i)),
        st.integers(0, len(RESTORE_CONFIGS) - 1).map(snapshot_of),  # another batch's snapshot
        st.binary(max_size=64),
        st.sampled_from([b"", b"[]", b"null", b"[{}]", b"{}", b"[" * 10000, b"[" * 200000 + b"]" * 200000]),
    ))
    return case("restore", (face, kw, blob, 3))


def test_fuzz_restore():
    """core.restore of mutated snapshots (numbers, lengths, keys, types, bytes), other batches'
    snapshots and random bytes; whatever is accepted must step finitely with finite state."""
    run_cases("restore", collect(restore_case(), n_examples("restore")))


def test_fuzz_restore_non_bytes():
    """core.restore with arguments that are not bytes."""
    values = collect(json_like, 30 if not LONG else 500)
    values += [bytearray(b"[]"), "[]", None]
    face, kw = RESTORE_CONFIGS[0]
    run_cases("restore[non-bytes]", [case("restore", (face, kw, v, 1)) for v in values])


# --------------------------------------------------------------------------------------------
# Findings: each reproducer, in a subprocess, must raise ValueError or succeed.
# --------------------------------------------------------------------------------------------


def run_reproducer(code: str) -> str:
    wrapped = (
        "import warnings; warnings.simplefilter('ignore')\n"
        "try:\n" + "".join(f"    {line}\n" for line in code.strip().splitlines()) +
        "except ValueError:\n    print('VALUEERROR')\n"
        "except BaseException as e:\n    print('OTHER', type(e).__name__, e)\n"
        "else:\n    print('OK')\n"
    )
    r = subprocess.run([sys.executable, "-c", wrapped], capture_output=True, text=True, timeout=120, cwd=ROOT)
    return (r.stdout.strip().splitlines() or [f"rc={r.returncode} {r.stderr[-500:]}"])[-1]


if KNOWN:  # (none open now: an empty parametrisation would be a test that always skips)

    @pytest.mark.parametrize(
        "known",
        [pytest.param(k, id=k.id, marks=pytest.mark.xfail(strict=True, reason=k.symptom)) for k in KNOWN],
    )
    def test_known_finding_is_fixed(known: Known):
        out = run_reproducer(known.reproducer)
        assert out in ("OK", "VALUEERROR"), out
