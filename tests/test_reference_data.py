"""The reference data file is validated when it is loaded: a file with NaN, non-positive or
missing peaks, or an oracle above the passive dampers, is refused by name rather than turned
into ``nan`` scores (``suite --rescore`` printed them and exited 0)."""

from __future__ import annotations

import copy
import json

import pytest

from crash_env_train import reference

GOOD = reference.load()
TASK = next(t for t, e in GOOD["tasks"].items() if e.get("status") == "ok")


def _with(edit) -> dict:
    d = copy.deepcopy(GOOD)
    edit(d["tasks"][TASK]["controllers"])
    return d


def _set(controller: str, field: str, value, k: int | None = None):
    def edit(c):
        if k is None:
            c[controller][field] = value
        else:
            c[controller][field][k] = value
    return edit


BAD = [
    ("oracle peak NaN", _set(reference.ORACLE, "peaks_g", float("nan"), 3), ("oracle", "peaks_g", "finite")),
    ("oracle mean NaN", _set(reference.ORACLE, "mean_g", float("nan")), ("oracle", "mean_g", "finite number > 0")),
    ("passive peak inf", _set(reference.PASSIVE, "peaks_g", float("inf"), 0), ("passive", "peaks_g")),
    ("negative peak", _set(reference.PASSIVE, "peaks_g", -1.0, 0), ("passive", "peaks_g", "> 0")),
    ("zero mean", _set(reference.PASSIVE, "mean_g", 0.0), ("passive", "mean_g", "> 0")),
    ("oracle above passive", lambda c: c[reference.ORACLE]["peaks_g"].__setitem__(
        2, c[reference.PASSIVE]["peaks_g"][2] + 0.5), ("oracle", "peaks_g[2]", "<= the passive peak")),
    ("a peak short", lambda c: c[reference.ORACLE]["peaks_g"].pop(), ("oracle", "one peak per episode")),
    ("peaks not numbers", _set(reference.ORACLE, "peaks_g", "fast"), ("oracle", "peaks_g")),
    ("no oracle", lambda c: c.pop(reference.ORACLE), ("controllers", "oracle")),
]


def test_the_shipped_data_is_valid():
    reference.validate(GOOD)


@pytest.mark.parametrize("rid,edit,fragments", BAD, ids=[b[0] for b in BAD])
def test_bad_reference_data_is_refused_on_load(tmp_path, rid, edit, fragments):
    p = tmp_path / "reference.json"
    p.write_text(json.dumps(_with(edit)))
    with pytest.raises(ValueError) as ei:
        reference.load(p)
    msg = str(ei.value)
    assert str(p) in msg and TASK in msg, msg
    for f in fragments:
        assert f in msg, (f, msg)


def test_unfinished_tasks_are_not_judged(tmp_path):
    d = _with(_set(reference.ORACLE, "peaks_g", float("nan"), 0))
    d["tasks"][TASK]["status"] = "running"
    p = tmp_path / "reference.json"
    p.write_text(json.dumps(d))
    reference.load(p)
