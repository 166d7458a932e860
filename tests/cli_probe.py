"""Run command-line cases in this one process (so torch is imported once) and report how each
ended: ``python tests/cli_probe.py < cases.json`` with a JSON list of ``{"module": "train",
"argv": [...], "files": {path: text}}``; prints one JSON line per case: the exit code (0 when
``main`` returned), what went to stderr, and the traceback of any exception that escaped
``main`` (a command must never let one out)."""

from __future__ import annotations

import contextlib
import importlib
import io
import json
import os
import sys
import traceback
from pathlib import Path


def run(case: dict) -> dict:
    for path, text in case.get("files", {}).items():
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(text, str):
            p.write_text(text)
        else:
            p.write_bytes(bytes(text))
    mod = importlib.import_module(f"crash_env_train.{case['module']}")
    err, out = io.StringIO(), io.StringIO()
    code, escaped = 0, None
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = mod.main(case["argv"]) or 0
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 1
        except BaseException:  # noqa: BLE001 - what escaped is the finding
            escaped = traceback.format_exc()
    return {"code": code, "stderr": err.getvalue()[-2000:], "escaped": escaped}


def main() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    for case in json.load(sys.stdin):
        print(json.dumps(run(case)), flush=True)


if __name__ == "__main__":
    main()
