"""Reference controllers of every task, on its evaluation set, and the normalised score.

For each task of :mod:`crash_env.tasks`: the passive dampers, the best global fixed damping
(one constant for the whole task, searched on a log grid), the feedback law of
:mod:`crash_env_train.baselines` (stroke margin tuned on the evaluation set), full emergency braking
where braking is an action, full braking + the best fixed damping and full braking + the
feedback law (``both`` tasks), the braking law (braking modes), the oracle
(:mod:`crash_env_train.oracle`) and the physical lower bound where one is derived (damping tasks:
:mod:`crash_env_train.bounds`, exact for the single interface). Episodes run through
:func:`crash_env.run_episodes`.

The **normalised score** of a policy is ``(passive − policy) / (passive − oracle)``: 0 for the
passive dampers, 1 for the oracle (:func:`normalised_score`).

Regenerate the versioned data file (merged per task into an existing file)::

    python -m crash_env_train.reference --tasks Damping1v1-v0 Damping2v2-v0 --out crash_env_train/data/reference_scores.json

The oracle only improves afterwards, by passes recorded in the file: ``--improve-from RUN...``
(a search around trained policies' actions where they beat it, SB3 or policy-search runs),
``--controllers`` (the braking controllers' rows added to existing entries, the oracle improved
around them where they beat it), ``--resolve`` (the search
again with the task's current settings, keeping the lower peak per episode); ``--convergence 2``
checks it at twice the budget.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
import platform
import sys
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

import crash_env
from crash_env.tasks import TASKS, Task, task

from . import baselines, bounds, oracle
from .baselines import Layout
from .cli import command, parser
from .config import plain
from .evaluation import C_GRID_SIZE, best_global

#: The shipped data file, and its path in the repository (as reports and recorded commands name it).
REFERENCE_FILE = Path(__file__).resolve().parent / "data" / "reference_scores.json"
REFERENCE_PATH = "crash_env_train/data/reference_scores.json"
#: The data file's ``version`` numbers its reference peaks: every write that changes any of them
#: (an oracle pass above all) adds one (:func:`_write`), and ``peaks_sha256`` records the peaks it
#: numbers, so a peak edited by hand without a new version is caught. Every report scored against
#: the file names its version.
DIGEST_KEY = "peaks_sha256"

PASSIVE, FIXED, FEEDBACK, BRAKING, BRAKING_FIXED, BRAKING_FEEDBACK, BRAKING_LAW, ORACLE, BOUND = (
    "passive", "best fixed (global)", "feedback law", "full braking", "full braking + best fixed (global)",
    "full braking + feedback law", "braking law", "oracle", "lower bound")
#: The braking law's parameter grid (:func:`crash_env_train.baselines.braking_law`), searched on the
#: evaluation set as the feedback law's margin is: release before the contact (s of time to
#: contact), the stop-short safety factor, the other train's brakes.
RELEASE_TTC = (None, 0.0, 0.1, 0.25, 0.5)
SAFETY = (0.85, 1.0, 1.2, 1.5, 2.0)
STRUCK_BRAKE = (-1.0, 1.0)

#: Peaks (g) closer than this count as equal: a policy beats the oracle on an episode only by more.
PEAK_TOL = 1e-6


def normalised_score(passive: Any, policy: Any, oracle_: Any) -> Any:
    """``(passive − policy) / (passive − oracle)``: 0 at the passive dampers, 1 at the oracle
    (scalars or arrays, e.g. task means or per-episode peaks)."""
    passive, policy, oracle_ = (np.asarray(x, dtype=float) for x in (passive, policy, oracle_))
    with np.errstate(divide="ignore", invalid="ignore"):
        out = (passive - policy) / (passive - oracle_)
    return float(out) if out.ndim == 0 else out


def eval_episodes(t: Task, controller: baselines.Controller | np.ndarray, **kw: Any) -> crash_env.Episodes:
    """``controller`` on the task's evaluation set, in its order (the speed grid, then the seeded
    random episodes), one native batch (:func:`crash_env.run_episodes`, given ``kw``)."""
    es = t.eval_set()
    return crash_env.run_episodes(t.kwargs, controller, seeds=[s for s, _ in es], speeds_kmh=[v for _, v in es], **kw)


def eval_peaks(t: Task, controller: baselines.Controller | np.ndarray) -> np.ndarray:
    """Peaks (g) of ``controller`` on the task's evaluation set (:func:`eval_episodes`)."""
    return eval_episodes(t, controller, summaries=False).peaks


def _entry(p: np.ndarray, **extra: Any) -> dict[str, Any]:
    p = np.asarray(p, dtype=float)
    return {"mean_g": float(np.mean(p)), "peaks_g": [round(float(x), 6) for x in p], **extra}


def _best_fixed(t: Task, layout: Layout, brake: float) -> tuple[float, np.ndarray]:
    grid = layout.c_grid(C_GRID_SIZE)
    table = np.stack([eval_peaks(t, baselines.constant_damping(layout, c, brake=brake)) for c in grid])
    k, c = best_global(table, grid)
    return c, table[k]


def _tuned_feedback(t: Task, layout: Layout, brake: float) -> dict[str, Any]:
    """The feedback law's entry at the stroke margin best on the evaluation set, brakes at ``brake``."""
    m, _ = baselines.tune_margin(lambda m: np.mean(eval_peaks(t, baselines.feedback_law(layout, m, brake=brake))))
    return _entry(eval_peaks(t, baselines.feedback_law(layout, m, brake=brake)), margin=m)


def task_references(t: Task, settings: oracle.OracleSettings, progress: bool = True,
                    address: str | None = None) -> dict[str, Any]:
    """Every reference controller of task ``t`` on its evaluation set (the oracle's episodes as
    Ray tasks given a Ray ``address``)."""
    t0 = time.perf_counter()
    layout = Layout(t.kwargs)
    mode = layout.action_mode
    es = t.eval_set()
    ctrl: dict[str, Any] = {}
    passive = eval_episodes(t, layout.passive)
    ctrl[PASSIVE] = _entry(passive.peaks)
    if mode in ("damping", "both"):
        c, p = _best_fixed(t, layout, -1.0)
        ctrl[FIXED] = _entry(p, damping_N_s_per_m=c)
        ctrl[FEEDBACK] = _tuned_feedback(t, layout, -1.0)
    if mode in ("braking", "both"):
        ctrl[BRAKING] = _entry(eval_peaks(t, baselines.emergency_braking(layout)))
    if mode == "both":
        c, p = _best_fixed(t, layout, 1.0)
        ctrl[BRAKING_FIXED] = _entry(p, damping_N_s_per_m=c)
    ctrl |= braking_references(t, layout)
    t_ref = time.perf_counter() - t0
    res = oracle.oracle_peaks(t, settings, layout=layout, progress=progress, address=address)
    p_oracle = np.array([r["peak_g"] for r in res])
    ctrl[ORACLE] = _entry(p_oracle, evaluations=[r["evaluations"] for r in res],
                          source=[r["source"] for r in res])
    # Safety net: the oracle replays every warm start, so it is never above them per episode.
    for label, e in ctrl.items():
        worse = p_oracle > np.asarray(e["peaks_g"]) + PEAK_TOL
        if worse.any():
            print(f"warning: oracle above {label} on episodes {np.flatnonzero(worse).tolist()}", file=sys.stderr)
    bound_note = None
    if mode == "damping":
        b = bounds.lower_bounds_g(t.kwargs["scenario"], [i["impact_speed_kmh"] for i in passive.infos])
        if b is not None:
            ctrl[BOUND] = _entry(b, kind=bounds.bound_kind(t.kwargs["scenario"]))
    else:
        bound_note = "not derived: braking acts on the trains during the impact, outside the bound's assumptions"
    for e in ctrl.values():
        e["normalised_score"] = normalised_score(ctrl[PASSIVE]["mean_g"], e["mean_g"], ctrl[ORACLE]["mean_g"])
    return {"status": "ok", "task": t.id, "kwargs": plain(t.kwargs),
            "episodes": [{"seed": s, "speed_kmh": v} for s, v in es], "controllers": ctrl, "bound_note": bound_note,
            "oracle_settings": oracle.settings_dict(settings),
            "wall_time_s": {"baselines": round(t_ref, 1), "oracle": round(time.perf_counter() - t0 - t_ref, 1),
                            "total": round(time.perf_counter() - t0, 1)}}


def braking_references(t: Task, layout: Layout | None = None) -> dict[str, dict[str, Any]]:
    """The closed-loop controllers that use the brakes, on task ``t``'s evaluation set (none in
    damping mode): ``both`` tasks, full braking with the feedback law's damping (margin tuned);
    braking and ``both`` tasks, the braking law (:func:`crash_env_train.baselines.braking_law`, its
    brake parameters the best of the grid, in ``both`` mode at the margin of full braking + the
    feedback law, then the margin the best at those and the brake parameters again)."""
    layout = layout or Layout(t.kwargs)
    mode = layout.action_mode
    out: dict[str, dict[str, Any]] = {}
    if mode == "damping":
        return out
    margin = None
    if mode == "both":
        out[BRAKING_FEEDBACK] = _tuned_feedback(t, layout, 1.0)
        margin = out[BRAKING_FEEDBACK]["margin"]
    best: tuple[float, dict[str, Any], np.ndarray] | None = None

    def offer(par: dict[str, Any]) -> None:
        nonlocal best
        p = eval_peaks(t, baselines.braking_law(layout, **par))
        if best is None or p.mean() < best[0]:
            best = (float(p.mean()), par, p)

    # The brake parameters at the margin of full braking + the feedback law; in both tasks then the
    # margin at the best of them, and the brake parameters again at that margin.
    for rnd in range(2 if mode == "both" else 1):
        if rnd:
            for m in baselines.MARGINS:
                offer(best[1] | {"margin": m})
            margin = best[1]["margin"]
        for ttc in RELEASE_TTC:
            for safety in SAFETY:
                for struck in STRUCK_BRAKE:
                    offer({"release_ttc": ttc, "safety": safety, "struck_brake": struck, "margin": margin})
    assert best is not None
    out[BRAKING_LAW] = _entry(best[2], **best[1])
    return out


def add_braking_references(t: Task, entry: dict[str, Any]) -> dict[str, Any]:
    """Compute :func:`braking_references` into an existing entry of task ``t`` (its oracle kept);
    where one of them ends an episode below the oracle, the oracle is improved around its actions
    (:func:`improve_entry`). Returns the pass's record (``None`` if no episode changed)."""
    t0 = time.perf_counter()
    layout = Layout(t.kwargs)
    new = braking_references(t, layout)
    entry["controllers"] = _ordered(entry["controllers"] | new)
    settings = oracle.OracleSettings(**entry["oracle_settings"])
    laws = {}
    if BRAKING_LAW in new:
        laws[BRAKING_LAW] = baselines.tuned_braking_law(layout, new[BRAKING_LAW])
    if BRAKING_FEEDBACK in new:
        laws[BRAKING_FEEDBACK] = baselines.feedback_law(layout, new[BRAKING_FEEDBACK]["margin"], brake=1.0)
    changed = improve_entry(t, entry, laws, settings)
    _set_oracle(entry, np.asarray(entry["controllers"][ORACLE]["peaks_g"], dtype=float))
    rec = _pass_record(entry, "baselines", t0, controllers=list(laws), episodes=changed)
    return rec if changed else {}


def _ordered(ctrl: dict[str, Any]) -> dict[str, Any]:
    """Controllers in the table's order (the columns, then anything else)."""
    return {k: ctrl[k] for k in COLUMNS if k in ctrl} | {k: v for k, v in ctrl.items() if k not in COLUMNS}


def convergence(t: Task, entry: dict[str, Any], factor: float, episodes: list[int] | None = None,
                address: str | None = None) -> dict[str, Any]:
    """The oracle at ``factor`` × the budget of ``entry`` on ``episodes`` of the evaluation set
    (default all), against the entry's oracle peaks there: the means and their relative change
    (the better of the two runs per episode is what a larger budget would keep)."""
    settings = oracle.OracleSettings(**entry["oracle_settings"])
    idx = list(range(len(t.eval_set()))) if episodes is None else [int(i) for i in episodes]
    t0 = time.perf_counter()
    res = oracle.oracle_peaks(t, settings.scaled(factor), episodes=idx, address=address)
    at_f = np.array([r["peak_g"] for r in res])
    return {"factor": factor, "episodes": idx, **_compare(entry, idx, at_f),
            "peaks_at_factor_g": [round(float(x), 6) for x in at_f],
            "wall_time_s": round(time.perf_counter() - t0, 1), "date": datetime.date.today().isoformat()}


def _compare(entry: dict[str, Any], idx: list[int], at_f: np.ndarray) -> dict[str, float]:
    """A convergence check's figures: the entry's oracle on episodes ``idx`` against the search's
    peaks ``at_f`` there at the larger budget."""
    at_b = np.asarray(entry["controllers"][ORACLE]["peaks_g"])[idx]
    return {"mean_at_budget_g": float(at_b.mean()), "mean_at_factor_g": float(at_f.mean()),
            "relative_change": float(at_f.mean() / at_b.mean() - 1),
            "largest_episode_change": float(np.max(np.abs(at_f / at_b - 1))),
            "mean_of_best_g": float(np.minimum(at_b, at_f).mean())}


def recompare_convergence(entry: dict[str, Any]) -> None:
    """After the entry's oracle changed, its convergence check compared again with the stored peaks of
    its larger-budget search (deterministic given its settings and seed, so not run again); the
    date of the comparison is recorded as ``compared``."""
    c = entry.get("convergence")
    if c:
        c.update(_compare(entry, c["episodes"], np.asarray(c["peaks_at_factor_g"], dtype=float)))
        c["compared"] = datetime.date.today().isoformat()


def improve_entry(t: Task, entry: dict[str, Any], policies: dict[str, Any],
                  settings: oracle.OracleSettings) -> list[dict[str, Any]]:
    """Improve the oracle of task ``t``'s reference ``entry`` where the ``policies`` (name ->
    controller) beat it: on every evaluation episode where one is below the oracle,
    :func:`crash_env_train.oracle.improve` searches around their action sequences (replayed open loop);
    a lower peak replaces the oracle's there, and every controller's normalised score is
    recomputed. Returns the episodes changed."""
    layout = Layout(t.kwargs)
    peaks = {name: eval_peaks(t, pol) for name, pol in policies.items()}
    p_oracle = np.asarray(entry["controllers"][ORACLE]["peaks_g"], dtype=float)
    results, best = {}, {}
    for i, (seed, speed) in enumerate(t.eval_set()):
        below = [n for n, p in peaks.items() if p[i] < p_oracle[i] - 1e-9]
        if below:
            ep = oracle.Episode(t, seed, speed, layout)
            results[i] = oracle.improve(ep, {n: ep.rollout(policies[n])["actions"] for n in below}, settings)
            best[i] = {"best_policy_g": float(min(peaks[n][i] for n in below))}
    return _lower_oracle(entry, results, "around a policy's actions", best)


def _lower_oracle(entry: dict[str, Any], results: dict[int, dict[str, Any]], how: str,
                  extra: dict[int, dict[str, Any]] | None = None) -> list[dict[str, Any]]:
    """The oracle searches' ``results`` (by episode) into the entry's oracle: the evaluations added,
    a lower peak in place of its own (source ``how``); returns the episodes changed (+ ``extra``)."""
    o = entry["controllers"][ORACLE]
    p_oracle = np.asarray(o["peaks_g"], dtype=float)
    changed = []
    for i, r in results.items():
        if r["peak_g"] < p_oracle[i]:
            changed.append({"episode": i, "before_g": float(p_oracle[i]), "after_g": r["peak_g"],
                            **(extra or {}).get(i, {})})
            p_oracle[i] = r["peak_g"]
            o["source"][i] = f"{how} ({r['source']})"
        o["evaluations"][i] += r["evaluations"]
    _set_oracle(entry, p_oracle)
    if changed:
        recompare_convergence(entry)
    return changed


def _set_oracle(entry: dict[str, Any], p_oracle: np.ndarray) -> None:
    """New per-episode oracle peaks for ``entry``: its mean and every controller's normalised score."""
    o = entry["controllers"][ORACLE]
    o["peaks_g"] = [round(float(x), 6) for x in p_oracle]
    o["mean_g"] = float(np.mean(p_oracle))
    for e in entry["controllers"].values():
        e["normalised_score"] = normalised_score(entry["controllers"][PASSIVE]["mean_g"], e["mean_g"], o["mean_g"])


def _pass_record(entry: dict[str, Any], key: str, t0: float, **fields: Any) -> dict[str, Any]:
    """The record of a pass over ``entry`` that began at ``t0``: ``fields``, its wall time (s,
    rounded; added to the entry's ``key`` and total) and today's date."""
    wall = round(time.perf_counter() - t0, 1)
    w = entry["wall_time_s"]
    w[key] = round(w.get(key, 0.0) + wall, 1)
    w["total"] = round(w["total"] + wall, 1)
    return fields | {"wall_time_s": wall, "date": datetime.date.today().isoformat()}


def resolve_entry(t: Task, entry: dict[str, Any], settings: oracle.OracleSettings,
                  progress: bool = False, seed: int | None = None, address: str | None = None) -> dict[str, Any]:
    """Solve the oracle of every evaluation episode of ``t`` again with ``settings`` and keep, per
    episode, the lower of that and ``entry``'s peak; the entry's oracle settings become
    ``settings`` (the ones a convergence check then doubles). With ``seed``, the pass is an
    independent restart: the same settings with that search seed (recorded in the pass's
    settings, not in the entry's). Returns the pass's record."""
    t0 = time.perf_counter()
    run = settings if seed is None else replace(settings, seed=int(seed))
    res = oracle.oracle_peaks(t, run, progress=progress, address=address)
    changed = _lower_oracle(entry, dict(enumerate(res)), "solved again")
    entry["oracle_settings"] = oracle.settings_dict(settings)
    return _pass_record(entry, "oracle_resolve", t0, settings=oracle.settings_dict(run), episodes=changed)


def improve_from(entry: dict[str, Any], runs: list[str | Path], budget_factor: float = 1.0) -> dict[str, Any]:
    """:func:`improve_entry` with the policies of trained runs of the entry's task; records the
    wall time in the entry and returns what changed."""
    from .runs import run_policy

    t = task(entry["task"])
    settings = oracle.OracleSettings(**entry["oracle_settings"]).scaled(budget_factor)
    pols = {str(r): run_policy(r, task_id=t.id)[0] for r in runs}
    t0 = time.perf_counter()
    changed = improve_entry(t, entry, pols, settings)
    return _pass_record(entry, "oracle_improvement", t0, runs=[str(r) for r in runs], budget_factor=budget_factor,
                        episodes=changed)


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()} vCPUs, {cpu}; {platform.system()} {platform.release()}; Python {platform.python_version()}"


#: Columns of the reference table (docs/tasks.md).
COLUMNS = (PASSIVE, FIXED, FEEDBACK, BRAKING, BRAKING_FIXED, BRAKING_FEEDBACK, BRAKING_LAW, ORACLE, BOUND)


def markdown(data: dict[str, Any]) -> str:
    """The reference table: mean peak (g) per task and controller, normalised score in brackets."""
    head = "| task | " + " | ".join(COLUMNS) + " | generated in |"
    lines = [head, "|---|" + "---:|" * (len(COLUMNS) + 1)]
    for tid, e in data["tasks"].items():
        name = tid.split("/", 1)[1]
        if e.get("status") != "ok":
            lines.append(f"| {name} | " + " | ".join(["missing"] * len(COLUMNS)) + " | – |")
            continue
        cells = [f"{s['mean_g']:.3f} ({s['normalised_score']:.2f})" if (s := e["controllers"].get(c)) else "–"
                 for c in COLUMNS]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {e['wall_time_s']['total']:.0f} s |")
    return "\n".join(lines) + "\n"


#: The oracle has converged on a task when doubling its search budget moves its mean by less than this.
CONVERGED = 0.01


def oracle_change(c: dict[str, Any]) -> float:
    """The relative change of the oracle's mean over a convergence check's episodes: the file's
    peaks against the better, per episode, of them and the search rerun at the larger budget
    (what an oracle given that budget as well would keep)."""
    return c["mean_of_best_g"] / c["mean_at_budget_g"] - 1


def convergence_markdown(data: dict[str, Any]) -> str:
    """The convergence table, per task with a ``convergence`` entry: the oracle's mean at its
    budget, the search alone at the larger budget, the oracle given both, and whether that moved
    by less than :data:`CONVERGED`."""
    lines = ["| task | episodes | budget factor | oracle at B (g) | search alone at factor × B (g) | its change | "
             "largest change on one episode | oracle at both (g) | oracle's change | converged | wall time |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---|---:|"]
    for tid, e in data["tasks"].items():
        c = e.get("convergence")
        if not c:
            continue
        n = len(e.get("episodes", []))
        eps = "all" if len(c["episodes"]) == n else f"{len(c['episodes'])} of {n} ({', '.join(map(str, c['episodes']))})"
        now = float(np.mean(np.asarray(e["controllers"][ORACLE]["peaks_g"])[c["episodes"]]))
        if abs(now - c["mean_at_budget_g"]) > PEAK_TOL:
            raise ValueError(f"{tid}: the oracle changed after its convergence check; run it again")
        d = oracle_change(c)
        lines.append(f"| {tid.split('/', 1)[1]} | {eps} | {c['factor']:g} | {c['mean_at_budget_g']:.4f} | "
                     f"{c['mean_at_factor_g']:.4f} | {100 * c['relative_change']:+.2f} % | "
                     f"{100 * c['largest_episode_change']:.2f} % | {c['mean_of_best_g']:.4f} | {100 * d:+.2f} % | "
                     f"{'yes' if abs(d) < CONVERGED else 'no'} | {c['wall_time_s']:.0f} s |")
    return "\n".join(lines) + "\n"


def improvements_markdown(data: dict[str, Any]) -> str:
    """The oracle improvements from trained policies: per pass, the episodes improved and the
    oracle's mean before and after."""
    lines = ["| task | pass | episodes improved | oracle mean before (g) | after (g) | change | wall time |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for tid, e in data["tasks"].items():
        if not e.get("oracle_improvements"):
            continue
        after = np.asarray(e["controllers"][ORACLE]["peaks_g"], dtype=float)
        # Undo the passes from the last one back, to give each pass's before and after means.
        rows = []
        for imp in reversed(e["oracle_improvements"]):
            before = after.copy()
            for c in imp["episodes"]:
                before[c["episode"]] = c["before_g"]
            rows.append((imp, before.mean(), after.mean()))
            after = before
        for imp, b, a in reversed(rows):
            if "runs" in imp:
                how = f"around {len(imp['runs'])} policies"
            elif "controllers" in imp:
                how = "around the " + " and the ".join(imp["controllers"])
            else:
                how = "solved again (seed {seed}, budget {budget} + {refine_budget})".format(**imp["settings"])
            lines.append(f"| {tid.split('/', 1)[1]} | {how} | {len(imp['episodes'])} of "
                         f"{len(e['episodes'])} | {b:.4f} | {a:.4f} | {100 * (a / b - 1):+.2f} % | "
                         f"{imp['wall_time_s']:.0f} s |")
    return "\n".join(lines) + "\n"


def load(path: str | Path = REFERENCE_FILE) -> dict[str, Any]:
    """The reference data file (default: the shipped one), validated (:func:`validate`)."""
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    validate(data, str(path))
    return data


def validate(data: Any, where: str = "reference data") -> None:
    """A ``ValueError`` naming the file, task, controller and field unless every finished task
    (``status`` "ok") has, for every controller, a finite positive ``mean_g`` and finite positive
    ``peaks_g`` (one per episode), and the oracle's peaks are nowhere above the passive ones
    (the search starts from the passive dampers; NaN or a worse oracle would pass into every
    normalised score)."""
    def bad(field: str, value: Any, allowed: str) -> ValueError:
        return ValueError(f"{where}: {field} = {str(value)[:60]}: {allowed}")

    tasks = data.get("tasks") if isinstance(data, dict) else None
    if not isinstance(tasks, dict):
        raise bad("tasks", type(tasks).__name__, "must be a dict of task id -> entry")
    for tid, e in tasks.items():
        if not isinstance(e, dict) or e.get("status") != "ok":
            continue
        ctrl = e.get("controllers")
        if not isinstance(ctrl, dict) or PASSIVE not in ctrl or ORACLE not in ctrl:
            raise bad(f"tasks[{tid!r}].controllers", ctrl, f"must hold {PASSIVE!r} and {ORACLE!r}")
        n = None
        for name, c in ctrl.items():
            at = f"tasks[{tid!r}].controllers[{name!r}]"
            try:
                mean = float(c["mean_g"])
                p = np.asarray(c["peaks_g"], dtype=float)
            except (KeyError, TypeError, ValueError):
                raise bad(at, c, "must hold a number mean_g and a list of numbers peaks_g") from None
            if not (np.isfinite(mean) and mean > 0):
                raise bad(f"{at}.mean_g", mean, "must be a finite number > 0 (g)")
            if p.ndim != 1 or len(p) == 0 or (n is not None and len(p) != n):
                raise bad(f"{at}.peaks_g", f"{p.shape} values", f"must be one peak per episode ({n})")
            n = len(p)
            if not np.all(np.isfinite(p) & (p > 0)):
                raise bad(f"{at}.peaks_g", p[~(np.isfinite(p) & (p > 0))][0], "must be finite numbers > 0 (g)")
        passive = np.asarray(ctrl[PASSIVE]["peaks_g"], dtype=float)
        orc = np.asarray(ctrl[ORACLE]["peaks_g"], dtype=float)
        if np.any(orc > passive + PEAK_TOL):
            k = int(np.argmax(orc - passive))
            raise bad(f"tasks[{tid!r}].controllers[{ORACLE!r}].peaks_g[{k}]", orc[k],
                      f"must be <= the passive peak {passive[k]} (the oracle is never above the passive dampers)")


def peaks_digest(data: dict[str, Any]) -> str:
    """SHA-256 of every reference peak in ``data`` (per task and controller), what its
    ``version`` numbers."""
    h = hashlib.sha256()
    for tid in sorted(data["tasks"]):
        e = data["tasks"][tid]
        for label in sorted(e.get("controllers") or {}):
            h.update(json.dumps([tid, label, [float(x) for x in e["controllers"][label]["peaks_g"]]]).encode())
    return h.hexdigest()


def version_line(data: dict[str, Any]) -> str:
    """The sentence every report scored against ``data`` carries."""
    return f"Reference data version {data.get('version', 'unrecorded')} ({REFERENCE_PATH})."


@command("crash_env_train.reference")
def main(argv: list[str] | None = None) -> int:
    ap = parser("crash_env_train.reference", __doc__)
    ap.add_argument("--tasks", nargs="+", default=[t.split("/", 1)[1] for t in TASKS])
    ap.add_argument("--out", default=str(REFERENCE_FILE))
    ap.add_argument("--budget-factor", type=float, default=1.0, help="scale the oracle's search budgets")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--table", action="store_true",
                    help="print the reference and convergence tables of --out and exit")
    ap.add_argument("--convergence", type=float, default=None, metavar="FACTOR",
                    help="instead: rerun the oracle at FACTOR x the budget on --episodes of each task and store the "
                         "change of its mean against the file's oracle (in the task's 'convergence' entry)")
    ap.add_argument("--improve-from", nargs="+", default=None, metavar="RUN",
                    help="instead: improve the oracle of each run's task where the run's policy beats it "
                         "(a search around the policy's own actions); the file's entries are updated")
    ap.add_argument("--resolve", action="store_true",
                    help="instead: solve the oracle of each task again with its current settings "
                         "(crash_env_train.oracle.TASK_SETTINGS) and keep the lower peak per episode")
    ap.add_argument("--controllers", action="store_true",
                    help="instead: compute the braking controllers (full braking + feedback law, the braking law) of "
                         "each task into its entry, the oracle kept (improved around them where they beat it)")
    ap.add_argument("--seed", type=int, default=None,
                    help="with --resolve: the search's seed instead of the settings' one (an independent restart)")
    ap.add_argument("--episodes", type=int, nargs="+", default=None,
                    help="with --convergence: indices into the evaluation set (default: all)")
    ap.add_argument("--address", default=None, metavar="RAY_ADDRESS",
                    help="solve the oracle's episodes as Ray tasks on this cluster (host:6379, ray://host:10001, "
                         "or 'local' for a new local instance): the same results as the local run")
    args = ap.parse_args(argv)
    if args.table:
        data = load(args.out)
        print(version_line(data) + "\n\n" + markdown(data) + "\n" + convergence_markdown(data) + "\n" + improvements_markdown(data), end="")
        return 0
    if args.improve_from:
        from .runs import model_path_of, read_config

        by_task: dict[str, list[str]] = {}
        for r in args.improve_from:
            by_task.setdefault(read_config(model_path_of(r)[0])["task"], []).append(r)
        for t, entry in _each_entry(Path(args.out), list(by_task), "improve"):
            rs = by_task[t.id]
            _add_pass(t, entry, improve_from(entry, rs, args.budget_factor), _command("--improve-from", *rs))
        return 0
    if args.controllers:
        for t, entry in _each_entry(Path(args.out), args.tasks, "add controllers to"):
            rec = add_braking_references(t, entry)
            if rec:
                _add_pass(t, entry, rec, _command("--controllers --tasks", t.name))
            print(f"  {t.id}: " + ", ".join(f"{k} {entry['controllers'][k]['mean_g']:.3f}"
                                            for k in (BRAKING_FEEDBACK, BRAKING_LAW) if k in entry["controllers"]),
                  flush=True)
        return 0
    if args.resolve:
        for t, entry in _each_entry(Path(args.out), args.tasks, "solve again"):
            res = resolve_entry(t, entry, oracle.settings_for(t.id).scaled(args.budget_factor), not args.quiet,
                                args.seed, args.address)
            _add_pass(t, entry, res, _command("--resolve --tasks", t.name, "" if args.seed is None else f"--seed {args.seed}",
                                              _factor_flag(args.budget_factor)))
        return 0
    if args.convergence is not None:
        for t, entry in _each_entry(Path(args.out), args.tasks, "compare with"):
            conv = convergence(t, entry, args.convergence, args.episodes, args.address)
            conv["command"] = _command(f"--convergence {args.convergence:g} --tasks", t.name,
                                       "" if args.episodes is None else "--episodes " + " ".join(map(str, args.episodes)))
            entry["convergence"] = conv
            print(f"  {t.id}: mean {conv['mean_at_budget_g']:.4f} -> {conv['mean_at_factor_g']:.4f} g "
                  f"({100 * conv['relative_change']:+.2f} %), {conv['wall_time_s']:.0f} s", flush=True)
        return 0
    out = Path(args.out)
    data = load(out) if out.exists() else {}
    data.setdefault("tasks", {})
    for tid in TASKS:
        data["tasks"].setdefault(tid, {"status": "missing", "task": tid})
    for name in args.tasks:
        t = task(name)
        print(f"{t.id} ...", flush=True)
        entry = task_references(t, oracle.settings_for(t.id).scaled(args.budget_factor), progress=not args.quiet,
                                address=args.address)
        entry["date"] = datetime.date.today().isoformat()
        entry["machine"] = machine()
        entry["command"] = _command("--tasks", t.name, _factor_flag(args.budget_factor))
        data["tasks"][t.id] = entry
        print(f"  {t.id}: " + ", ".join(f"{k} {v['mean_g']:.3f}" for k, v in entry["controllers"].items())
              + f"  ({entry['wall_time_s']['total']:.0f} s)", flush=True)
        _write(out, data)
    return 0


def _add_pass(t: Task, entry: dict[str, Any], record: dict[str, Any], command: str) -> None:
    """Append an oracle pass's record, with the ``command`` that ran it, to the entry and report it."""
    record["command"] = command
    entry.setdefault("oracle_improvements", []).append(record)
    print(f"  {t.id}: {len(record['episodes'])} episodes improved, oracle mean now "
          f"{entry['controllers'][ORACLE]['mean_g']:.4f} g ({record['wall_time_s']:.0f} s)", flush=True)


def _factor_flag(factor: float) -> str:
    return f"--budget-factor {factor:g}" if factor != 1 else ""


def _command(*args: str) -> str:
    """The command line that wrote (a pass of) the shipped data file: ``args`` (empty ones left out)."""
    return " ".join(["python -m crash_env_train.reference", *(a for a in args if a), "--out", REFERENCE_PATH])


def _each_entry(out: Path, names: list[str], what: str) -> Iterator[tuple[Task, dict[str, Any]]]:
    """The tasks ``names`` with their entries in the data file ``out``, which is written again
    after each has been handled."""
    data = load(out)
    for name in names:
        t = task(name)
        entry = data["tasks"][t.id]
        if entry.get("status") != "ok":
            raise ValueError(f"{t.id}: no oracle in {out} to {what}")
        yield t, entry
        _write(out, data)


def _write(out: Path, data: dict[str, Any]) -> None:
    done = [tid for tid, e in data["tasks"].items() if e.get("status") == "ok"]
    digest = peaks_digest(data)
    if digest != data.get(DIGEST_KEY):  # new peaks (an oracle pass, a task generated again): a new version
        data["version"] = int(data.get("version", 0)) + 1
    data[DIGEST_KEY] = digest
    data["description"] = ("Reference controllers of every crash_env task on its evaluation set: per-episode peak "
                           "decelerations (g) and their means; normalised score = (passive - policy) / "
                           "(passive - oracle). Tasks with status 'missing' have not been generated. 'version' "
                           "goes up by one with every change of any peak (the oracle's above all); "
                           f"'{DIGEST_KEY}' is the digest of the peaks it numbers.")
    data["command"] = _command("--tasks", *(t.split("/", 1)[1] for t in TASKS))
    data["total_wall_time_s"] = round(sum(data["tasks"][t]["wall_time_s"]["total"] for t in done), 1)
    data = {k: data[k] for k in ("version", DIGEST_KEY, "description", "command", "total_wall_time_s", "tasks")}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")


if __name__ == "__main__":
    raise SystemExit(main())
