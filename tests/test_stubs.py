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


def _functions():
    tree = _stub_tree()
    for name, node in tree.items():
        if isinstance(node, ast.FunctionDef):
            yield name, getattr(_core, name), node
        elif isinstance(node, ast.ClassDef):
            for sub in node.body:
                if isinstance(sub, ast.FunctionDef) and (not sub.name.startswith("__") or sub.name == "__init__"):
                    target = getattr(_core, name)
                    obj = target if sub.name == "__init__" else getattr(target, sub.name, None)
                    if obj is not None and not isinstance(inspect.getattr_static(target, sub.name, None), property):
                        yield f"{name}.{sub.name}", obj, sub


@pytest.mark.parametrize(("name", "obj", "node"), list(_functions()), ids=lambda x: x if isinstance(x, str) else "")
def test_signatures_match(name, obj, node):
    got = _runtime_params(obj)
    if got is None:
        pytest.skip(f"{name}: the module reports no signature")
    assert _params(node) == got, f"{name}: stub parameters {_params(node)} != module {got}"
