"""The numpy twin, ``benchmarks/numpy_model.py`` (outside the package), for the tests that
compare it with the Rust core: imported by file path, once."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path


def load_twin():
    if "numpy_model" not in sys.modules:
        path = Path(__file__).resolve().parents[1] / "benchmarks" / "numpy_model.py"
        spec = importlib.util.spec_from_file_location("numpy_model", path)
        module = importlib.util.module_from_spec(spec)
        sys.modules["numpy_model"] = module
        spec.loader.exec_module(module)
    return sys.modules["numpy_model"]


nm = load_twin()
