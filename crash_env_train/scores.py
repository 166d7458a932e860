"""A trained policy on a task's evaluation set, beside the task's reference controllers
(:mod:`crash_env_train.reference`): mean peak, **normalised score** ``(passive − policy) / (passive −
oracle)``, and the ratio to the oracle per episode (its mean over the set and its worst speed
on the grid), as a table and a peak-vs-speed plot with the oracle's curve.

``evaluate --run R`` writes this report for a run trained on a task (``train --task``);
``--task T`` evaluates the policy on another task whose spaces match.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from crash_env.tasks import Task, task

from . import reference
from .baselines import Layout
from .config import env_kwargs_of, task_of
from .evaluation import POLICY, peak_plot
from .runs import model_path_of, run_policy, write_report


def check_spaces(trained: dict[str, Any], t: Task) -> None:
    """A policy trained with env kwargs ``trained`` runs on task ``t`` only when the observation
    entries and the action size are the same."""
    a, b = Layout(trained), Layout(t.kwargs)
    if a.names != b.names or a.act_dim != b.act_dim:
        raise ValueError(f"{t.id}: its observation ({len(b.names)} entries) or action ({b.act_dim}) space differs "
                         f"from the policy's ({len(a.names)}, {a.act_dim})")


def policy_peaks(run: str | Path, t: Task | None = None, which: str = "best") -> tuple[Task, np.ndarray, dict]:
    """Peaks (g) of a run's policy on the evaluation set of ``t`` (default: the run's own task)."""
    policy, cfg = run_policy(run, which)
    if t is None:
        if not cfg.get("task"):
            raise ValueError(f"{run}: not trained on a task (train --task); give the task to evaluate on")
        t = task(cfg["task"])
    check_spaces(env_kwargs_of(cfg), t)
    return t, reference.eval_peaks(t, policy), cfg


def compare(t: Task, p_policy: np.ndarray, ref: dict[str, Any] | None) -> dict[str, Any]:
    """The policy's figures on ``t`` against the task's reference entry ``ref`` (``None``: no data)."""
    n_grid = len(t.eval_speeds_kmh)
    out: dict[str, Any] = {"task": t.id, "episodes": len(p_policy), "grid_kmh": list(t.eval_speeds_kmh),
                           "policy": {"mean_g": float(np.mean(p_policy)), "peaks_g": [float(x) for x in p_policy]}}
    if ref is None or ref.get("status") != "ok":
        out["reference"] = None
        return out
    ctrl = ref["controllers"]
    passive = np.asarray(ctrl[reference.PASSIVE]["peaks_g"])
    oracle = np.asarray(ctrl[reference.ORACLE]["peaks_g"])

    def vs_oracle(pk: np.ndarray) -> dict[str, float]:
        # The mean over the oracle's mean (the targets' measure: episodes the oracle ends with
        # almost no deceleration, e.g. a train braked to a stop before the contact, would dominate
        # a mean of per-episode ratios), the mean of the per-episode ratios, the worst on the grid.
        r = pk / oracle
        return {"over_oracle": float(pk.mean() / oracle.mean()), "ratio_to_oracle_mean": float(np.mean(r)),
                "ratio_to_oracle_grid_worst": float(np.max(r[:n_grid]))}

    ratio = p_policy / oracle
    out["policy"] |= {
        "normalised_score": reference.normalised_score(passive.mean(), p_policy.mean(), oracle.mean()),
        **vs_oracle(p_policy),
        "ratio_to_oracle_grid_worst_kmh": float(t.eval_speeds_kmh[int(np.argmax(ratio[:n_grid]))]),
        # Where the policy is below the oracle, the oracle has not converged on that episode.
        "episodes_below_oracle": int(np.sum(p_policy < oracle - reference.PEAK_TOL)),
    }
    out["reference"] = {label: {"mean_g": float(np.mean(e["peaks_g"])), "normalised_score": e["normalised_score"],
                                **vs_oracle(np.asarray(e["peaks_g"]))} for label, e in ctrl.items()}
    out["reference_date"] = ref.get("date")
    return out


def markdown(rep: dict[str, Any], title: str) -> str:
    """The report: the reference controllers and the policy against the oracle, and the policy's ratios."""
    lines = [f"### {title}", "", reference.version_line({"version": rep.get("reference_version", "unrecorded")}), "",
             "| controller | mean / oracle's mean | mean ratio to oracle | worst grid ratio | mean peak (g) | "
             "normalised score |", "|---|---:|---:|---:|---:|---:|"]
    if rep["reference"] is None:
        lines.append(f"| {POLICY} | – | – | – | {rep['policy']['mean_g']:.3f} | – |")
        return "\n".join(lines) + "\n\n(no reference data for this task)\n"
    p = rep["policy"]
    lines += [f"| {label} | {s['over_oracle']:.3f} | {s['ratio_to_oracle_mean']:.3f} | "
              f"{s['ratio_to_oracle_grid_worst']:.3f} | {s['mean_g']:.3f} | {s['normalised_score']:.3f} |"
              for label, s in [*rep["reference"].items(), (f"**{POLICY}**", p)]]
    lines += ["", f"- policy / oracle: {p['over_oracle']:.3f} (means); {p['ratio_to_oracle_mean']:.3f} on average per "
              f"episode, worst on the grid {p['ratio_to_oracle_grid_worst']:.3f} at {p['ratio_to_oracle_grid_worst_kmh']:g} km/h",
              f"- episodes where the policy is below the oracle (the oracle not converged there): "
              f"{p['episodes_below_oracle']} of {rep['episodes']}"]
    return "\n".join(lines) + "\n"


def plot(t: Task, rep: dict[str, Any], ref: dict[str, Any] | None, path: Path, title: str) -> None:
    """Peak against speed on the task's grid: the reference controllers, the oracle (bold) and
    the policy."""
    n = len(t.eval_speeds_kmh)
    v = np.asarray(t.eval_speeds_kmh)
    styles = ["-", "--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1))]
    with peak_plot(path, "initial speed (km/h)", title) as ax:
        if ref is not None and ref.get("status") == "ok":
            k = 0
            for label, e in ref["controllers"].items():
                pk = np.asarray(e["peaks_g"])[:n]
                if label == reference.ORACLE:
                    ax.plot(v, pk, "-", color="k", lw=2.4, label="oracle (open loop, per episode)")
                else:
                    ax.plot(v, pk, linestyle=styles[k % len(styles)], color=f"C{k + 1}", lw=1.3, label=label)
                    k += 1
        ax.plot(v, np.asarray(rep["policy"]["peaks_g"])[:n], "o-", color="C0", lw=1.8, ms=4, label=POLICY)


def task_report(run: str | Path, task_id: str | None = None, which: str = "best", out: Path | None = None,
                ref_file: str | Path = reference.REFERENCE_FILE, plots: bool = True,
                quiet: bool = False) -> dict[str, Any]:
    """Evaluate a run's policy on a task (default: its own) against the reference data; writes
    ``task_report.json``, ``task_report.md`` and ``task_peak_vs_speed.png`` into ``out`` (default:
    the run folder, files suffixed with the task's name when it is not the run's own)."""
    run_dir, _ = model_path_of(run, which)
    t, p, cfg = policy_peaks(run, task_of(task_id or None), which)
    own = cfg.get("task") == t.id
    data = reference.load(ref_file)
    ref = data["tasks"].get(t.id)
    rep = compare(t, p, ref) | {"reference_version": data.get("version"), "run": str(run_dir), "algo": cfg["algo"], "trained_on": cfg.get("task") or cfg["scenario"],
                                "seed": cfg.get("seed")}
    out = Path(out) if out else run_dir
    stem = "task_report" if own else f"task_report_{t.name}"
    title = f"{cfg['algo'].upper()} (seed {cfg.get('seed')}) on {t.name}" + ("" if own else f", trained on {rep['trained_on']}")
    if plots:
        out.mkdir(parents=True, exist_ok=True)
        png = out / ("task_peak_vs_speed.png" if own else f"task_peak_vs_speed_{t.name}.png")
        plot(t, rep, ref, png, title + ": the task's speed grid")
        rep["plot"] = str(png)
    write_report(out, stem, rep, markdown(rep, title), quiet)
    return rep
