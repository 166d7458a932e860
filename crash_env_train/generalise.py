"""Generalisation: a policy trained on one task, evaluated on episodes outside its training
distribution, with the spaces unchanged: faster collisions than it trained on, or lighter and
heavier carriages.

    python -m crash_env_train.generalise --run runs/suite/runs/ppo_Damping2v2-v0_seed0/ppo/Damping2v2-v0_1

Each variant is the run's task with one change (a higher speed range, or every carriage's mass
scaled), evaluated on its own set (a speed grid plus seeded random episodes). The reference
controllers and the oracle are recomputed on that set (:func:`crash_env_train.reference.task_references`,
the oracle at ``--budget-factor`` × its budget, then improved around the policy's own actions
where the policy is below it, :func:`crash_env_train.reference.improve_entry`), so the policy's
normalised score on a variant means the same as on its task. Writes ``generalisation.json`` and ``generalisation.md`` into the
run folder (or ``--out``).
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

import crash_env
from crash_env.tasks import Task, task

from . import oracle, reference
from .cli import command, parser
from .runs import model_path_of, run_policy, write_report
from .scores import check_spaces, compare


def speed_variant(t: Task, lo: float, hi: float, n_grid: int = 9, n_random: int = 8) -> Task:
    """Task ``t`` with initial speeds in ``[lo, hi]`` km/h."""
    return replace(t, id=f"{t.id} @ {lo:g}-{hi:g} km/h", kwargs=t.kwargs | {"speed_range_kmh": (lo, hi)},
                   eval_speeds_kmh=tuple(float(v) for v in np.linspace(lo, hi, n_grid)), eval_random_episodes=n_random)


def mass_variant(t: Task, factor: float, n_grid: int = 9, n_random: int = 8) -> Task:
    """Task ``t`` with every carriage's mass scaled by ``factor`` (brake forces unchanged)."""
    sc = crash_env.as_scenario(t.kwargs["scenario"]).to_dict()
    for tr in sc["trains"]:
        for c in tr["carriages"]:
            c["mass"] *= factor
    sc["name"] = f"{sc['name']}-mass-x{factor:g}"
    v = speed_variant(t, *t.kwargs["speed_range_kmh"], n_grid, n_random)  # the task's speeds, on a smaller set
    return replace(v, id=f"{t.id} @ masses x{factor:g}", kwargs=v.kwargs | {"scenario": sc})


def default_variants(t: Task) -> list[Task]:
    """The run's own task on a smaller set (the in-distribution row), 20 km/h above its speed
    range, and masses × 0.75 and × 1.25."""
    lo, hi = t.kwargs["speed_range_kmh"]
    return [speed_variant(t, lo, hi), speed_variant(t, hi, hi + 20.0), mass_variant(t, 0.75), mass_variant(t, 1.25)]


def generalise(run: str | Path, budget_factor: float = 0.25, which: str = "best", out: Path | None = None,
               variants: list[Task] | None = None, quiet: bool = False) -> dict[str, Any]:
    policy, cfg = run_policy(run, which)
    if not cfg.get("task"):
        raise ValueError(f"{run}: not trained on a task (train --task)")
    t = task(cfg["task"])
    settings = oracle.settings_for(t.id).scaled(budget_factor)
    rows = []
    for v in variants or default_variants(t):
        check_spaces(t.kwargs, v)
        ref = reference.task_references(v, settings, progress=False)
        # Where the policy beats the variant's oracle, search around the policy's actions too.
        t0 = time.perf_counter()
        improved = reference.improve_entry(v, ref, {"policy": policy}, settings)
        ref["wall_time_s"]["oracle_improvement"] = round(time.perf_counter() - t0, 1)
        p = reference.eval_peaks(v, policy)
        rep = compare(v, p, ref)
        rows.append({"variant": v.id, "kwargs": {k: val for k, val in v.kwargs.items() if k != "scenario"},
                     "episodes": len(p), "policy": rep["policy"], "reference": rep["reference"],
                     "oracle_improved_episodes": len(improved), "wall_time_s": ref["wall_time_s"]})
        if not quiet:
            print(f"  {v.id}: policy {rep['policy']['mean_g']:.3f} g, normalised "
                  f"{rep['policy']['normalised_score']:.3f}, / oracle {rep['policy']['ratio_to_oracle_mean']:.3f}",
                  flush=True)
    run_dir, _ = model_path_of(run, which)
    result = {"run": str(run_dir), "task": t.id, "algo": cfg["algo"], "seed": cfg.get("seed"),
              "oracle_budget_factor": budget_factor, "variants": rows}
    write_report(out or run_dir, "generalisation", result, markdown(result), quiet)
    return result


def markdown(result: dict[str, Any]) -> str:
    lines = [f"### {result['algo'].upper()} (seed {result['seed']}) trained on {result['task'].split('/', 1)[1]}, "
             f"evaluated off its training distribution (oracle at {result['oracle_budget_factor']:g} × budget)", "",
             "| evaluated on | episodes | passive (g) | feedback law (g) | oracle (g) | policy (g) | normalised score | "
             "mean / oracle's mean | mean ratio to oracle |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in result["variants"]:
        ref, p = r["reference"], r["policy"]
        fb = ref.get(reference.FEEDBACK, {}).get("mean_g")
        lines.append(f"| {r['variant'].split('/', 1)[1]} | {r['episodes']} | {ref[reference.PASSIVE]['mean_g']:.3f} | "
                     f"{'–' if fb is None else f'{fb:.3f}'} | {ref[reference.ORACLE]['mean_g']:.3f} | {p['mean_g']:.3f} | "
                     f"{p['normalised_score']:.3f} | {p['over_oracle']:.3f} | {p['ratio_to_oracle_mean']:.3f} |")
    return "\n".join(lines) + "\n"


@command("crash_env_train.generalise")
def main(argv: list[str] | None = None) -> None:
    ap = parser("crash_env_train.generalise", __doc__)
    ap.add_argument("--run", required=True, help="a run trained on a task (train --task)")
    ap.add_argument("--budget-factor", type=float, default=0.25, help="the oracle's budget on the variants")
    ap.add_argument("--which", choices=("best", "final"), default="best")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    generalise(a.run, a.budget_factor, a.which, Path(a.out) if a.out else None)


if __name__ == "__main__":
    raise SystemExit(main())
