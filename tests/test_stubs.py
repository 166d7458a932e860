"""The type stubs ``crash_env/_core.pyi`` against the native module: the same public names, and
for every function and method the same parameter names, in order, as the module reports."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import pytest

from crash_env import _core

STUBS = Path(__file__).resolve().parent.parent / "crash_env" / "_core.pyi"


def _stub_tree() -> dict[str, ast.AST]:
    tree = ast.parse(STUBS.read_text(encoding="utf-8"))
    out: dict[str, ast.AST] = {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            out[node.name] = node
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            out[node.target.id] = node
    return out


def _params(fn: ast.FunctionDef) -> list[str]:
    a = fn.args
    return [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs if x.arg not in ("self", "cls")]


def _runtime_params(obj) -> list[str] | None:
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return None
    return [p for p in sig.parameters if p not in ("self", "cls", "$self", "$cls")]


def test_module_names_match():
    stub = set(_stub_tree())
    runtime = {n for n in dir(_core) if (not n.startswith("__") or n == "__version__") and n != "_core"}
    assert runtime - stub == set(), f"in the module but not the stubs: {sorted(runtime - stub)}"
    assert stub - runtime == set(), f"in the stubs but not the module: {sorted(stub - runtime)}"


@pytest.mark.parametrize("cls", ["Scenario", "BatchEnv"])
def test_class_members_match(cls):
    node = _stub_tree()[cls]
    assert isinstance(node, ast.ClassDef)
    stub = {n.name for n in node.body if isinstance(n, ast.FunctionDef) and not n.name.startswith("__")}
    runtime = {n for n in vars(getattr(_core, cls)) if not n.startswith("__")}
    assert runtime - stub == set(), f"{cls}: in the module but not the stubs: {sorted(runtime - stub)}"
    assert stub - runtime == set(), f"{cls}: in the stubs but not the module: {sorted(stub - runtime)}"


def _is_getter(obj) -> bool:
    """A pyo3 ``#[getter]`` (a ``getset_descriptor``) or a Python property."""
    return inspect.isdatadescriptor(obj) and not inspect.isroutine(obj)


def _stub_is_property(node: ast.FunctionDef) -> bool:
    return any(isinstance(d, ast.Name) and d.id == "property" for d in node.decorator_list)


def _members():
    """Every function and method of the stubs with the module's object: (name, object, stub node)."""
    tree = _stub_tree()
    for name, node in tree.items():
        if isinstance(node, ast.FunctionDef):
            yield name, getattr(_core, name), node
        elif isinstance(node, ast.ClassDef):
            for sub in node.body:
                if isinstance(sub, ast.FunctionDef) and (not sub.name.startswith("__") or sub.name == "__init__"):
                    target = getattr(_core, name)
                    obj = target if sub.name == "__init__" else inspect.getattr_static(target, sub.name, None)
                    if obj is not None:
                        yield f"{name}.{sub.name}", obj, sub


FUNCTIONS = [(n, o, s) for n, o, s in _members() if not _is_getter(o)]
GETTERS = [(n, o, s) for n, o, s in _members() if _is_getter(o)]


@pytest.mark.parametrize(("name", "obj", "node"), FUNCTIONS, ids=[n for n, _, _ in FUNCTIONS])
def test_signatures_match(name, obj, node):
    if isinstance(obj, (staticmethod, classmethod)):
        obj = obj.__func__
    got = _runtime_params(obj)
    assert got is not None, f"{name}: the module reports no signature (give it a text_signature)"
    assert not _stub_is_property(node), f"{name}: a method in the module, a property in the stubs"
    assert _params(node) == got, f"{name}: stub parameters {_params(node)} != module {got}"


@pytest.mark.parametrize(("name", "obj", "node"), GETTERS, ids=[n for n, _, _ in GETTERS])
def test_getters_are_read_only_properties_in_the_stubs(name, obj, node):
    """A getter is a ``@property`` taking only ``self`` in the stubs, with a return annotation,
    and read-only in the module as in the stubs (no setter declared)."""
    assert _stub_is_property(node), f"{name}: a getter in the module, a method in the stubs"
    assert _params(node) == [] and node.returns is not None, f"{name}: a property takes self alone and says its type"
    cls = name.split(".")[0]
    with pytest.raises(AttributeError):
        setattr(_instance(cls), node.name, None)


def _instance(cls: str):
    if cls == "Scenario":
        return _core.Scenario.preset("default-2v2")
    return _core.BatchEnv(scenario="default-2v2", num_envs=1)


def test_every_getter_is_checked():
    """The getter check covers the module's getters (it once matched none of them)."""
    assert len(GETTERS) >= 10, [n for n, _, _ in GETTERS]
    runtime = {f"{c}.{n}" for c in ("Scenario", "BatchEnv") for n, o in vars(getattr(_core, c)).items()
               if not n.startswith("__") and _is_getter(o)}
    assert runtime == {n for n, _, _ in GETTERS}


def test_env_keywords_come_from_the_core():
    """The env keyword names are the core's (``ENV_KEYS``): its config dict, the binding's
    signature, the single env's signature and the faces' keyword check all name the same ones."""
    import crash_env
    from crash_env._common import ENV_KWARGS

    keys = list(_core.ENV_KEYS)
    assert keys[0] == "scenario" and keys[1:] == list(_core.env_defaults("damping"))
    assert _runtime_params(_core.BatchEnv)[: len(keys)] == keys
    assert list(inspect.signature(crash_env.TrainCollisionEnv).parameters)[: len(keys)] == keys
    assert ENV_KWARGS == tuple(keys)
    stub_init = next(n for n in _stub_tree()["BatchEnv"].body if isinstance(n, ast.FunctionDef) and n.name == "__init__")
    assert _params(stub_init)[: len(keys)] == keys
