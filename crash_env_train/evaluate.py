"""Evaluate a trained policy against honest baselines and the physical lower bound.

    python -m crash_env_train.evaluate --run runs/ppo/latest [--episodes 100] [--seed 10000]

The policy (with the normalisation statistics saved with it) runs on ``--episodes`` seeded
random initial speeds (env seeds ``seed .. seed+N-1``, drawn from the run's speed range; training
never uses these seeds' sequence) and on a fixed speed grid, beside

* ``passive``: the seed's passive dampers (200 kN·s/m) held constant, brakes released;
* ``best fixed (per speed)``: every semi-active damper held at one constant value, the best of a
  log grid over the whole range chosen separately for every episode (an oracle that knows the
  speed);
* ``best fixed (global)``: the single constant damping that minimises the mean over the
  random-speed set (chosen on that set: optimistic for the baseline);
* ``feedback law``: "spend the remaining stroke at constant force" (see
  :func:`crash_env_train.baselines.feedback_law`), its stroke margin tuned on the random-speed set;
* ``emergency braking``: brakes fully on from the start, dampers passive (only where braking is
  an action);
* ``lower bound``: the ideal constant-force bound (see :func:`crash_env_train.bounds.lower_bound_g`);
  exact for a single interface (``single-1v1``), a loose centre-of-mass bound for multi-carriage
  trains.

Writes ``report.json``, ``report.md`` and the plots ``peak_vs_speed.png`` and ``episode.png``
into the run folder (or ``--out``) and prints the table.

A run trained on a task (``train --task``) is evaluated on that task's evaluation set instead,
against the task's reference controllers and oracle (:mod:`crash_env_train.scores`): the controller
table with normalised scores and ratios to the oracle (``task_report.md`` / ``.json``) and the
peak-vs-speed plot with the oracle's curve (``task_peak_vs_speed.png``). ``--task`` evaluates any
run on a task whose spaces match its policy's.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .cli import command, parser
from .evaluation import C_GRID_SIZE, evaluate


def parse_args(argv=None) -> argparse.Namespace:
    p = parser("crash_env_train.evaluate", __doc__)
    p.add_argument("--run", required=True, help="run folder (runs/<algo>/latest works) or a model file in one")
    p.add_argument("--episodes", type=int, default=100, help="random-speed episodes")
    p.add_argument("--seed", type=int, default=10_000, help="first env seed of the random-speed set")
    p.add_argument("--grid", type=float, nargs="*", default=None, help="speed grid, km/h (default every 2.5 km/h)")
    p.add_argument("--which", choices=("best", "final"), default="best", help="best-on-eval model or the final one")
    p.add_argument("--c-grid-size", type=int, default=C_GRID_SIZE, help="points of the fixed-damping log grid")
    p.add_argument("--threads", type=int, default=1, help="native threads per batch")
    p.add_argument("--out", default=None, help="output folder (default: the run folder)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--task", default=None,
                   help="evaluate on this task's evaluation set against its reference scores (default for runs "
                        "trained on a task: their own)")
    return p.parse_args(argv)


@command("crash_env_train.evaluate")
def main(argv=None) -> None:
    a = parse_args(argv)
    from .runs import model_path_of, read_config

    run_dir, model_path = model_path_of(a.run, a.which)
    if a.which == "best" and Path(a.run).suffix != ".zip" and model_path.name == "model.zip":
        print(f"{run_dir} has no best_model.zip (no evaluation ran during training): scoring the final model.zip",
              flush=True)
    if a.task or read_config(run_dir).get("task"):
        from .scores import task_report

        task_report(a.run, a.task, a.which, Path(a.out) if a.out else None, plots=not a.no_plots)
        return
    evaluate(a.run, a.episodes, a.seed, None if a.grid is None else np.asarray(a.grid), a.which,
             Path(a.out) if a.out else None, a.c_grid_size, not a.no_plots, a.threads)


if __name__ == "__main__":
    raise SystemExit(main())
