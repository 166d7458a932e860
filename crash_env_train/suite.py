"""The benchmark suite: train every task's baselines over several seeds, evaluate each run on its
task's evaluation set against the reference controllers (:mod:`crash_env_train.scores`), and write one
leaderboard in Markdown and JSON.

    python -m crash_env_train.suite --out runs/suite            # everything in hyperparams/suite.yml
    python -m crash_env_train.suite --tasks Damping1v1-v0 --algos ppo --seeds 0 1 2 --jobs 2
    python -m crash_env_train.suite --out runs/suite --leaderboard-only   # rewrite from finished runs
    python -m crash_env_train.suite --rescore docs/leaderboard.json      # its scores against today's oracle

Runs are ordinary run folders (``OUT/runs/<algo>_<task>_seed<s>/<algo>/<task>_<n>``), trained by
``crash_env_train.train`` in ``--jobs`` parallel processes (one core each); a finished run (one with its
task report) of the same algorithm, task and seed is reused. Per task and algorithm the leaderboard gives the
mean and spread (sample standard deviation) over seeds of the mean peak, the normalised score
and the ratio to the oracle, and states the task's target as met or missed:

* damping tasks: the policy's mean over the oracle's ≤ 1.03, and no grid speed above 1.08
  (the per-speed ratio, averaged over seeds);
* braking-only tasks: the policy's mean over the oracle's ≤ 1.02;
* ``both`` tasks: the policy's mean below the better of full braking and full braking + the
  best fixed damping, and below the damping-only policy (same scenario and algorithm) at every
  grid speed.
"""

from __future__ import annotations

import datetime
import json
import subprocess
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from crash_env.tasks import TASKS, Task, task

from . import reference
from .cli import command, parser
from .config import hyperparams_file, load_yaml
from .distributed import run_all
from .runs import write_report
from .scores import compare, task_report

#: Targets (mean ratio to the oracle; worst grid ratio) by task kind.
DAMPING_TARGET = (1.03, 1.08)
BRAKING_TARGET = 1.02


def load_suite(path: str | Path | None = None) -> dict[str, Any]:
    src = Path(path) if path else hyperparams_file("suite")
    suite = load_yaml(src.read_text(), str(src))
    if not isinstance(suite, dict) or not isinstance(suite.get("tasks"), dict):
        raise ValueError(f"{src}: a suite file is a mapping with a 'tasks' mapping")
    return suite


def damping_twin(t: Task) -> Task | None:
    """The damping-only task on the same scenario as ``both`` task ``t``."""
    return next((u for u in TASKS.values() if u.action_mode == "damping" and u.kwargs["scenario"] == t.kwargs["scenario"]),
                None)


def _slot(root: Path, algo: str, t: Task, seed: int) -> Path:
    """The runs root of one (algorithm, task, seed): its own, so parallel runs never race for a
    run folder's name."""
    return root / f"{algo}_{t.name}_seed{seed}"


def find_run(root: Path, algo: str, t: Task, seed: int) -> Path | None:
    """The finished (evaluated) run of this algorithm, task and seed under ``root``, if any."""
    for d in sorted((_slot(root, algo, t, seed) / algo).glob(f"{t.name}_*")):
        cfg_file, rep = d / "config.yml", d / "task_report.json"
        if cfg_file.exists() and rep.exists():
            cfg = load_yaml(cfg_file.read_text(), str(cfg_file))
            if isinstance(cfg, dict) and cfg.get("algo") == algo and cfg.get("task") == t.id and cfg.get("seed") == seed:
                return d
    return None


def train_one(root: Path, extra: list[str], ref_file: str | Path, search_extra: list[str],
              job: tuple[str, Task, int]) -> Path:
    """Train (in a subprocess, so runs are isolated and parallel) and evaluate the run of one
    ``(algo, task, seed)`` (what a local worker or a Ray task runs)."""
    algo, t, seed = job
    done = find_run(root, algo, t, seed)
    if done is not None:
        return done
    slot = _slot(root, algo, t, seed)
    slot.mkdir(parents=True, exist_ok=True)
    before = set((slot / algo).glob(f"{t.name}_*"))
    if algo == "search":  # the policy search, at the task's settings of hyperparams/search.yml
        cmd = [sys.executable, "-m", "crash_env_train.search", "--task", t.name, "--seed", str(seed),
               "--runs", str(slot), "--quiet", "--no-evaluate", *search_extra]
    else:
        cmd = [sys.executable, "-m", "crash_env_train.train", "--algo", algo, "--task", t.name, "--seed", str(seed),
               "--runs", str(slot), "--no-progress", *extra]
    log = slot / "train.log"
    with open(log, "w") as f:
        r = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed (exit {r.returncode}); see {log}")
    (run_dir,) = set((slot / algo).glob(f"{t.name}_*")) - before
    task_report(run_dir, ref_file=ref_file, quiet=True)
    return run_dir


def improve_oracle(root: Path, suite: dict[str, Any], ref_file: str | Path, command: str) -> list[str]:
    """Where a finished run of the suite beats its task's oracle on an episode, improve the oracle
    of ``ref_file`` there around the run's policy (``reference --improve-from``), then score that
    task's runs again, so that no published ratio to the oracle is below 1. Returns the tasks
    whose oracle changed (the file, its version raised, is written once at the end)."""
    data = reference.load(ref_file)
    changed, runs_of = [], {}
    for name, algos in suite["tasks"].items():
        t = task(name)
        entry = data["tasks"].get(t.id)
        if not entry or entry.get("status") != "ok":
            continue
        runs = runs_of[t.id] = [d for a in algos for s in suite["seeds"] if (d := find_run(root, a, t, int(s)))]
        # Judged against the oracle being improved (a reused run's report may predate it).
        oracle = np.asarray(entry["controllers"][reference.ORACLE]["peaks_g"], dtype=float)
        below = [d for d in runs if np.any(np.asarray(_report(d)["policy"]["peaks_g"]) < oracle - reference.PEAK_TOL)]
        if not below:
            continue
        imp = reference.improve_from(entry, below)
        imp["runs"] = [_rel(str(d)) for d in below]
        reference._add_pass(t, entry, imp, command + " (the suite's automatic oracle improvement)")
        if imp["episodes"]:
            changed.append(t.id)
    if changed:
        reference._write(Path(ref_file), data)
        for d in (d for tid in changed for d in runs_of[tid]):
            task_report(d, ref_file=ref_file, quiet=True)
    return changed


def _report(run_dir: Path) -> dict[str, Any]:
    """A finished run's task report."""
    return json.loads((run_dir / "task_report.json").read_text())


def _rel(path: str) -> str:
    """A run folder relative to the current directory where it lies below it."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def _stats(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs, dtype=float)
    return {"mean": float(a.mean()), "std": float(a.std(ddof=1)) if len(a) > 1 else 0.0,
            "min": float(a.min()), "max": float(a.max())}


def leaderboard(root: Path, suite: dict[str, Any], ref_file: str | Path = reference.REFERENCE_FILE) -> dict[str, Any]:
    """The leaderboard of the finished runs under ``root``."""
    data = reference.load(ref_file)
    refs = data["tasks"]
    seeds = [int(s) for s in suite["seeds"]]
    board: dict[str, Any] = {"date": datetime.date.today().isoformat(), "machine": reference.machine(),
                             "reference_version": data.get("version"), "seeds": seeds, "tasks": {}}
    per_grid: dict[tuple[str, str], np.ndarray] = {}
    for name, algos in suite["tasks"].items():
        t = task(name)
        ref = refs.get(t.id, {})
        entry: dict[str, Any] = {"kind": t.action_mode, "reference_status": ref.get("status", "missing"), "algos": {}}
        if ref.get("status") == "ok":
            entry["reference"] = {k: {"mean_g": v["mean_g"], "normalised_score": v["normalised_score"]}
                                  for k, v in ref["controllers"].items()}
        for algo in algos:
            reps = []
            for s in seeds:
                d = find_run(root, algo, t, s)
                if d is not None:
                    rep = _report(d)
                    # Scored against this leaderboard's reference data, whichever the run's report used.
                    rep["policy"] = compare(t, np.asarray(rep["policy"]["peaks_g"], dtype=float), ref)["policy"]
                    rep["train_wall_time_s"] = json.loads((d / "train_summary.json").read_text())["wall_time_s"]
                    reps.append(rep)
            if not reps:
                continue
            pol = [r["policy"] for r in reps]
            a: dict[str, Any] = {"runs": [_rel(r["run"]) for r in reps], "seeds": [r["seed"] for r in reps],
                                 "mean_peak_g": _stats([p["mean_g"] for p in pol]),
                                 "train_wall_time_s": _stats([r["train_wall_time_s"] for r in reps])}
            grid = np.mean([np.asarray(p["peaks_g"])[: len(t.eval_speeds_kmh)] for p in pol], axis=0)
            per_grid[(t.name, algo)] = grid
            if "normalised_score" in pol[0]:
                for key in ("normalised_score", "over_oracle", "ratio_to_oracle_mean", "ratio_to_oracle_grid_worst"):
                    a[key] = _stats([p[key] for p in pol])
            entry["algos"][algo] = a
        board["tasks"][t.name] = entry
    # Targets, once every policy is in.
    for name, entry in board["tasks"].items():
        t = task(name)
        for algo, a in entry["algos"].items():
            if "ratio_to_oracle_mean" not in a:
                a["target"] = {"status": "no reference data"}
                continue
            m, w = a["over_oracle"]["mean"], a["ratio_to_oracle_grid_worst"]["mean"]
            if t.action_mode == "damping":
                a["target"] = {"rule": f"mean / oracle's mean <= {DAMPING_TARGET[0]}, worst grid ratio <= "
                                       f"{DAMPING_TARGET[1]}", "met": bool(m <= DAMPING_TARGET[0] and w <= DAMPING_TARGET[1])}
            elif t.action_mode == "braking":
                a["target"] = {"rule": f"mean / oracle's mean <= {BRAKING_TARGET}", "met": bool(m <= BRAKING_TARGET)}
            else:
                ref = entry["reference"]
                better = min(ref[reference.BRAKING]["mean_g"], ref[reference.BRAKING_FIXED]["mean_g"])
                beats_fixed = a["mean_peak_g"]["mean"] < better
                twin = damping_twin(t)
                g = per_grid.get((twin.name, algo)) if twin else None
                lower = None if g is None else int(np.sum(per_grid[(name, algo)] < g))
                a["target"] = {"rule": "mean below min(full braking, full braking + best fixed); below the damping-only "
                                       "policy at every grid speed",
                               "beats_braking_and_fixed": bool(beats_fixed),
                               "grid_speeds_below_damping_policy": lower, "grid_speeds": len(t.eval_speeds_kmh),
                               "met": bool(beats_fixed and lower == len(t.eval_speeds_kmh))}
    return board


def _affine(st: dict[str, float], f: Callable[[float], float]) -> dict[str, float]:
    """The statistics over the seeds of ``f(x)``, ``f`` affine, from those of ``x``."""
    lo, hi = sorted((f(st["min"]), f(st["max"])))
    return {"mean": f(st["mean"]), "std": abs(f(1.0) - f(0.0)) * st["std"], "min": lo, "max": hi}


def rescore(board: dict[str, Any], refs: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """A finished leaderboard's figures that depend on the reference data only through its means,
    again against the reference entries ``refs`` (task id -> entry): per task and algorithm, the
    normalised score and the mean over the oracle's mean, each linear in a seed's mean peak, so
    their mean and spread over the seeds follow exactly from the board's. (The per-episode ratios
    and the verdicts need the runs.)"""
    out: dict[str, dict[str, Any]] = {}
    for name, e in board["tasks"].items():
        ref = refs.get(task(name).id, {})
        if ref.get("status") != "ok":
            continue
        passive, orc = ref["controllers"][reference.PASSIVE]["mean_g"], ref["controllers"][reference.ORACLE]["mean_g"]
        for algo, a in e["algos"].items():
            x = a["mean_peak_g"]
            out.setdefault(name, {})[algo] = {
                "oracle_mean_g": orc,
                "normalised_score": _affine(x, lambda m, p=passive, o=orc: reference.normalised_score(p, m, o)),
                "over_oracle": _affine(x, lambda m, o=orc: m / o)}
    return out


def rescore_markdown(board: dict[str, Any], refs: dict[str, Any], version: Any = None) -> str:
    """:func:`rescore` as a table beside the board's own figures (``version``: that of the
    reference data ``refs`` come from)."""
    lines = [f"Leaderboard of {board['date']} (scored against reference data version "
             f"{board.get('reference_version', 'unrecorded')}) rescored against the reference data as it stands "
             f"(version {'unrecorded' if version is None else version}).", "",
             "| task | algorithm | oracle's mean then (g) | now (g) | normalised score then | now | "
             "mean / oracle's mean then | now |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for name, algos in rescore(board, refs).items():
        then = board["tasks"][name]["reference"][reference.ORACLE]["mean_g"]
        for algo, r in algos.items():
            a = board["tasks"][name]["algos"][algo]
            lines.append(f"| {name} | {algo.upper()} | {then:.3f} | {r['oracle_mean_g']:.3f} | "
                         f"{_pm(a.get('normalised_score'))} | {_pm(r['normalised_score'])} | "
                         f"{_pm(a.get('over_oracle'))} | {_pm(r['over_oracle'])} |")
    return "\n".join(lines) + "\n"


def _pm(s: dict[str, float] | None, fmt: str = ".3f") -> str:
    return "–" if s is None else f"{s['mean']:{fmt}} ± {s['std']:{fmt}}"


def markdown(board: dict[str, Any]) -> str:
    lines = [f"Leaderboard of {board['date']} on {board['machine']}; training seeds {board['seeds']}; "
             "figures are mean ± standard deviation over the seeds; scored against reference data version "
             f"{board.get('reference_version', 'unrecorded')}.", "",
             "| task | controller | mean peak (g) | normalised score | mean / oracle's mean | worst grid ratio | "
             "target | train time (s) |",
             "|---|---|---:|---:|---:|---:|---|---:|"]
    for name, e in board["tasks"].items():
        ref = e.get("reference") or {}
        for label in (reference.PASSIVE, reference.FIXED, reference.FEEDBACK, reference.BRAKING,
                      reference.BRAKING_FIXED, reference.ORACLE, reference.BOUND):
            if label in ref:
                lines.append(f"| {name} | {label} | {ref[label]['mean_g']:.3f} | {ref[label]['normalised_score']:.3f} "
                             f"| | | | |")
        for algo, a in e["algos"].items():
            tg = a.get("target", {})
            if "met" not in tg:
                verdict = tg.get("status", "–")
            elif "grid_speeds_below_damping_policy" in tg:
                below = tg["grid_speeds_below_damping_policy"]
                verdict = (f"{'met' if tg['met'] else 'missed'} (beats braking + fixed: "
                           f"{'yes' if tg['beats_braking_and_fixed'] else 'no'}; below damping policy at "
                           f"{'–' if below is None else below}/{tg['grid_speeds']} speeds)")
            else:
                verdict = "met" if tg["met"] else "missed"
            lines.append(f"| {name} | **{algo.upper()}** ({len(a['seeds'])} seeds) | {_pm(a['mean_peak_g'])} | "
                         f"{_pm(a.get('normalised_score'))} | {_pm(a.get('over_oracle'))} | "
                         f"{_pm(a.get('ratio_to_oracle_grid_worst'))} | {verdict} | "
                         f"{a['train_wall_time_s']['mean']:.0f} |")
    return "\n".join(lines) + "\n"


@command("crash_env_train.suite")
def main(argv: list[str] | None = None) -> None:
    ap = parser("crash_env_train.suite", __doc__)
    ap.add_argument("--suite", default=None, help="suite file (default: the packaged hyperparams/suite.yml)")
    ap.add_argument("--tasks", nargs="+", default=None, help="only these tasks of the suite")
    ap.add_argument("--algos", nargs="+", default=None, help="only these algorithms")
    ap.add_argument("--seeds", nargs="+", type=int, default=None, help="training seeds (default: the suite's)")
    ap.add_argument("--jobs", type=int, default=2, help="runs trained at once here (one core each)")
    ap.add_argument("--address", default=None, metavar="RAY_ADDRESS",
                    help="train the runs as Ray tasks (one CPU each) on this cluster (host:6379, ray://host:10001, or "
                         "'local'); --out must be on a file system every node shares")
    ap.add_argument("--out", default="runs/suite", help="output folder: runs/ and the leaderboard files")
    ap.add_argument("--reference", default=str(reference.REFERENCE_FILE), help="reference data file")
    ap.add_argument("--leaderboard-only", action="store_true", help="only rewrite the leaderboard from finished runs")
    ap.add_argument("--keep-oracle", action="store_true",
                    help="do not improve --reference's oracle where a run beats it (by default it is, and the runs "
                         "of that task are scored again, so that no ratio to the oracle is below 1)")
    ap.add_argument("--rescore", default=None, metavar="LEADERBOARD_JSON",
                    help="instead: print a finished leaderboard's normalised scores and mean / oracle's mean "
                         "against --reference as it stands")
    ap.add_argument("--train-arg", action="append", default=[], metavar="ARG",
                    help="extra argument passed to every training run (repeatable, e.g. --train-arg=--n-timesteps=50000)")
    ap.add_argument("--search-arg", action="append", default=[], metavar="ARG",
                    help="extra argument passed to every policy search (repeatable, e.g. --search-arg=--generations=50)")
    args = ap.parse_args(argv)
    if args.rescore:
        board = json.loads(Path(args.rescore).read_text(encoding="utf-8"))
        data = reference.load(args.reference)
        print(rescore_markdown(board, data["tasks"], data.get("version")), end="")
        return 0
    suite = load_suite(args.suite)
    if args.tasks:
        missing = [n for n in args.tasks if n not in suite["tasks"]]
        if missing:
            raise ValueError(f"--tasks: not in the suite: {missing} (have {list(suite['tasks'])})")
        suite["tasks"] = {n: suite["tasks"][n] for n in args.tasks}
    if args.algos:
        suite["tasks"] = {n: [a for a in al if a in args.algos] for n, al in suite["tasks"].items()}
    if args.seeds:
        suite["seeds"] = args.seeds
    out = Path(args.out).resolve()
    root = out / "runs"
    if not args.leaderboard_only:
        jobs = [(algo, task(n), int(s)) for n, al in suite["tasks"].items() for algo in al for s in suite["seeds"]]
        t0 = time.time()
        where = f"as Ray tasks on {args.address}" if args.address else f"{args.jobs} at a time"
        print(f"{len(jobs)} runs, {where} -> {root}", flush=True)
        dirs = run_all(partial(train_one, root, args.train_arg, str(Path(args.reference).resolve()), args.search_arg), jobs,
                       args.address, jobs=max(1, args.jobs))
        for (a, t, s), d in zip(jobs, dirs, strict=True):
            print(f"  {a} {t.name} seed {s}: {d}", flush=True)
        print(f"{len(jobs)} runs in {time.time() - t0:.0f} s", flush=True)
    command = "python -m crash_env_train.suite " + " ".join(argv if argv is not None else sys.argv[1:])
    if not args.leaderboard_only and not args.keep_oracle:
        changed = improve_oracle(root, suite, args.reference, command)
        if changed:
            print(f"oracle improved around the runs on {', '.join(changed)}; their runs scored again", flush=True)
    board = leaderboard(root, suite, args.reference)
    board["command"] = command
    write_report(out, "leaderboard", board, markdown(board))


if __name__ == "__main__":
    raise SystemExit(main())
