"""Env-steps per second of every way to step crash_env, side by side, in one run on one machine.

Paths measured (``kind`` in the results):

* ``make``: one env through ``gymnasium.make("crash_env/TrainCollision-v0")`` (wrappers included);
  ``unwrapped``: the same env without wrappers;
* ``gym_sync`` / ``gym_async``: Gymnasium ``SyncVectorEnv`` / ``AsyncVectorEnv`` of single envs;
* ``sb3_dummy`` / ``sb3_subproc``: Stable-Baselines3 ``DummyVecEnv`` / ``SubprocVecEnv``;
* ``native_vector``: ``crash_env.TrainCollisionVectorEnv`` (Gymnasium ``VectorEnv``), per thread count;
* ``native_sb3``: ``crash_env.sb3.TrainCollisionVecEnv`` (SB3 ``VecEnv``), per thread count;
* ``numpy``: ``NumpyVecEnv`` of ``benchmarks/numpy_model.py``, the same model and episode logic in numpy;
* ``cartpole_make``: CartPole-v1 through ``gymnasium.make``; ``cartpole_vector``: Gymnasium's
  ``CartPoleVectorEnv`` (outside yardsticks).

Every measurement: build, reset, warm-up, then ``--rounds`` timed rounds of a fixed number of
steps (sized from the warm-up to take about ``--round-time`` seconds); the median and the spread
(min, max) of steps/s over the rounds are reported. All paths at one ``num_envs`` are built
together and measured in alternating rounds (path A's round 1, path B's round 1, ..., then
round 2), so ratios within a column compare rounds taken under the same conditions even as the
host's load drifts. Actions are drawn once beforehand. Finished episodes reset the usual way for
each path (inside ``step`` for vector envs, ``reset()`` for single envs). Process-based paths are
skipped where they make no sense on a small machine (one process per env): the table says so.

Each row also records the share of the machine's CPU time the host stole during each round
(``/proc/stat``; a shared VM loses 0-40 % here), and, for paths whose work all runs on the
calling thread, env-steps per second of that thread's CPU time, which steal does not inflate:
the fair per-thread figure.

Outputs in ``--out`` (default ``benchmarks/results/``): ``bench_envs.json``, ``bench_envs.md``,
``bench_envs.png``. ``--quick`` is the CI mode: small batches, short rounds, every row kind.

Usage::

    python benchmarks/bench_envs.py            # full sweep (several minutes)
    python benchmarks/bench_envs.py --quick    # < 1 minute
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ENV_ID = "crash_env/TrainCollision-v0"

#: Row kinds in table order: (kind, label, sweeps num_envs, uses threads).
KINDS: list[tuple[str, str, bool, bool]] = [
    ("make", "single env, gymnasium.make", False, False),
    ("unwrapped", "single env, unwrapped", False, False),
    ("gym_sync", "Gymnasium SyncVectorEnv", True, False),
    ("gym_async", "Gymnasium AsyncVectorEnv", True, False),
    ("sb3_dummy", "SB3 DummyVecEnv", True, False),
    ("sb3_subproc", "SB3 SubprocVecEnv", True, False),
    ("native_vector", "native TrainCollisionVectorEnv", True, True),
    ("native_sb3", "native SB3 TrainCollisionVecEnv", True, True),
    ("numpy", "numpy NumpyVecEnv", True, False),
    ("cartpole_make", "CartPole-v1, gymnasium.make", False, False),
    ("cartpole_vector", "CartPoleVectorEnv", True, False),
]
LABEL = {k: label for k, label, _, _ in KINDS}


@dataclass
class Row:
    kind: str
    label: str
    num_envs: int
    threads: int | None = None
    steps_per_s: float | None = None  # env-steps per second, median over rounds
    min: float | None = None
    max: float | None = None
    rounds: list[float] = field(default_factory=list)
    steps_per_round: int = 0
    skipped: str | None = None
    #: Env-steps per second of the calling thread's CPU time (median over rounds), for paths whose
    #: work all runs on that thread (single-threaded, in-process). A virtual machine's CPU time
    #: leaves out the time the host took the CPU away ("steal"), so this is the per-thread rate
    #: the path would reach on a CPU of its own.
    cpu_steps_per_s: float | None = None
    #: Share of the machine's CPU time stolen by the host during each round (Linux; else empty).
    steal: list[float] = field(default_factory=list)


# --- how to build and step each path ---------------------------------------------------------
# A "stepper" is (step_fn, close_fn): step_fn() advances every env of the path by one step.


def _actions(space_shape: tuple[int, ...], n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1, 1, size=space_shape).astype(np.float32) for _ in range(n)]


def _single(make: Callable[[], Any], discrete: bool = False):
    """A step closure over one env, cycling through 64 pre-drawn actions (0/1 when ``discrete``)."""
    env = make()
    env.reset(seed=0)
    if discrete:
        acts = [int(a) for a in np.random.default_rng(0).integers(0, 2, 64)]
    else:
        acts = _actions(env.action_space.shape, 64)
    k = 0

    def step():
        nonlocal k
        k += 1
        _, _, term, trunc, _ = env.step(acts[k & 63])
        if term or trunc:
            env.reset()

    return step, env.close


def _gym_vector(env, discrete: bool = False):
    env.reset(seed=0)
    n = env.num_envs
    if discrete:
        acts = list(np.random.default_rng(0).integers(0, 2, (16, n)))
    else:
        acts = _actions((n,) + env.single_action_space.shape, 16)
    k = 0

    def step():
        nonlocal k
        k += 1
        env.step(acts[k & 15])

    return step, env.close


def _sb3_vector(env):
    env.seed(0)
    env.reset()
    acts = _actions((env.num_envs,) + env.action_space.shape, 16)
    k = 0

    def step():
        nonlocal k
        k += 1
        env.step(acts[k & 15])

    return step, env.close


def _numpy_env(n: int):
    from numpy_model import NumpyVecEnv  # beside this script (benchmarks/ is sys.path[0])

    env = NumpyVecEnv(n, seed=0)
    env.reset()
    acts = _actions((n, env.act_dim), 16)
    k = 0

    def step():
        nonlocal k
        k += 1
        env.step(acts[k & 15])

    return step, lambda: None


def build(kind: str, n: int, threads: int | None):
    import gymnasium as gym

    import crash_env  # noqa: F401  (registers the env id)

    if kind == "make":
        return _single(lambda: gym.make(ENV_ID))
    if kind == "unwrapped":
        return _single(lambda: gym.make(ENV_ID).unwrapped)
    if kind == "cartpole_make":
        return _single(lambda: gym.make("CartPole-v1"), discrete=True)
    if kind == "gym_sync":
        return _gym_vector(gym.vector.SyncVectorEnv([lambda: gym.make(ENV_ID)] * n))
    if kind == "gym_async":
        return _gym_vector(gym.vector.AsyncVectorEnv([lambda: gym.make(ENV_ID)] * n, context="fork"))
    if kind == "native_vector":
        return _gym_vector(crash_env.TrainCollisionVectorEnv(autoreset_mode="same_step", num_envs=n, num_threads=threads))
    if kind == "cartpole_vector":
        from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

        return _gym_vector(CartPoleVectorEnv(num_envs=n), discrete=True)
    if kind in ("sb3_dummy", "sb3_subproc"):
        from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

        fns = [lambda: gym.make(ENV_ID)] * n
        vec = DummyVecEnv(fns) if kind == "sb3_dummy" else SubprocVecEnv(fns, start_method="fork")
        return _sb3_vector(vec)
    if kind == "native_sb3":
        from crash_env.sb3 import TrainCollisionVecEnv

        return _sb3_vector(TrainCollisionVecEnv(num_envs=n, num_threads=threads))
    if kind == "numpy":
        return _numpy_env(n)
    raise ValueError(kind)


def _steal_counters() -> tuple[int, int] | None:
    """(stolen, total) jiffies of the whole machine so far, from /proc/stat; None off Linux."""
    try:
        with open("/proc/stat") as f:
            ticks = [int(x) for x in f.readline().split()[1:9]]
    except (OSError, ValueError):
        return None
    return ticks[7], sum(ticks)


def _single_thread(kind: str, threads: int | None) -> bool:
    """Does all of this path's stepping run on the calling thread?"""
    return kind not in ("gym_async", "sb3_subproc") and threads in (None, 1)


class _Timed:
    """One path under measurement: built, warmed up, and its rounds sized."""

    def __init__(self, kind: str, n: int, threads: int | None, round_time: float, warmup_time: float):
        self.row = Row(kind=kind, label=LABEL[kind], num_envs=n, threads=threads)
        self.step, self.close = build(kind, n, threads)
        self.cpu: list[float] = []
        # Warm-up: at least 3 steps and about `warmup_time`; it also sizes the rounds.
        t0 = time.perf_counter()
        k = 0
        while k < 3 or time.perf_counter() - t0 < warmup_time:
            self.step()
            k += 1
        self.row.steps_per_round = max(1, int(round_time / ((time.perf_counter() - t0) / k)))

    def round(self) -> None:
        r, step = self.row, self.step
        s0 = _steal_counters()
        c0, t0 = time.thread_time(), time.perf_counter()
        for _ in range(r.steps_per_round):
            step()
        wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
        s1 = _steal_counters()
        r.rounds.append(r.num_envs * r.steps_per_round / wall)
        if cpu > 0:
            self.cpu.append(r.num_envs * r.steps_per_round / cpu)
        if s0 and s1 and s1[1] > s0[1]:
            r.steal.append((s1[0] - s0[0]) / (s1[1] - s0[1]))

    def finish(self) -> Row:
        r = self.row
        r.steps_per_s = statistics.median(r.rounds)
        r.min, r.max = min(r.rounds), max(r.rounds)
        if _single_thread(r.kind, r.threads) and self.cpu:
            r.cpu_steps_per_s = statistics.median(self.cpu)
        return r


def _burn(seconds: float) -> float:
    """Spin for ``seconds`` of wall time; the CPU time this process got meanwhile."""
    t0, c0 = time.perf_counter(), time.process_time()
    while time.perf_counter() - t0 < seconds:
        pass
    return time.process_time() - c0


def cpu_capacity(rounds: int, seconds: float) -> dict[str, Any]:
    """How much CPU the machine gives two busy processes, against one: each round spins one
    process, then two, for ``seconds`` and sums the CPU time they got per second of wall time.
    A dedicated 2-core machine gives 2.0; a shared VM whose host takes CPU back once both vCPUs
    are busy gives less, and that is the ceiling for any 2-thread speed-up measured here."""
    import multiprocessing as mp

    one, two = [], []
    with mp.get_context("fork").Pool(2) as pool:
        for _ in range(rounds):
            one.append(sum(pool.map(_burn, [seconds])) / seconds)
            two.append(sum(pool.map(_burn, [seconds] * 2)) / seconds)
    return {"one_process": statistics.median(one), "two_processes": statistics.median(two),
            "two_over_one": statistics.median(b / a for a, b in zip(one, two, strict=True))}


def measure(items: list[tuple[str, int, int | None]], rounds: int, round_time: float,
            warmup_time: float) -> list[Row]:
    """One row per (kind, num_envs, threads). All of them are built first and then measured in
    alternating rounds, so that ratios between them compare rounds taken under the same
    conditions: on a shared machine the host's load drifts over a run."""
    timed: list[_Timed] = []
    try:
        for kind, n, t in items:
            timed.append(_Timed(kind, n, t, round_time, warmup_time))
        for _ in range(rounds):
            for tm in timed:
                tm.round()
    finally:
        for tm in timed:
            tm.close()
    return [tm.finish() for tm in timed]


# --- the plan ------------------------------------------------------------------------------


def plan(args) -> list[list[Row | tuple[str, int, int | None]]]:
    """Groups of what to measure together, one per num_envs: (kind, num_envs, threads), or a
    skipped Row saying why. Paths that fork worker processes come before any native thread pool
    is started in their group (table order puts them there)."""
    groups: dict[int, list[Row | tuple[str, int, int | None]]] = {}
    for kind, label, sweeps, threaded in KINDS:
        if args.only and kind not in args.only:
            continue
        for n in args.num_envs if sweeps else [1]:
            group = groups.setdefault(n, [])
            if kind in ("gym_async", "sb3_subproc") and n > args.max_procs:
                group.append(Row(kind, label, n, skipped=f"one process per env; skipped above {args.max_procs}"))
            elif kind in ("gym_sync", "sb3_dummy") and n > args.max_python_envs:
                group.append(Row(kind, label, n, skipped=f"Python loop over envs; skipped above {args.max_python_envs}"))
            else:
                group.extend((kind, n, t) for t in (args.threads if threaded else [None]))
    return [groups[n] for n in sorted(groups)]


def fmt_rate(x: float | None) -> str:
    if x is None:
        return "-"
    for unit, s in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if x >= s:
            return f"{x / s:.3g}{unit}"
    return f"{x:.3g}"


def table(rows: list[Row], num_envs: list[int]) -> str:
    """Markdown: one line per path (and thread count), one column per num_envs."""
    keys: list[tuple[str, int | None]] = []
    for r in rows:
        if (r.kind, r.threads) not in keys:
            keys.append((r.kind, r.threads))
    # Skipped rows carry no thread count; fold them into every thread line of their kind.
    cols = sorted({r.num_envs for r in rows} | set(num_envs))
    lines = [
        "| path | threads | " + " | ".join(f"N={n}" for n in cols) + " |",
        "|---|---|" + "---|" * len(cols),
    ]
    for kind, threads in keys:
        if threads is None and any(r.kind == kind and r.threads is not None for r in rows):
            continue
        cells = []
        for n in cols:
            match = [r for r in rows if r.kind == kind and r.num_envs == n and (r.threads == threads or r.skipped)]
            if not match:
                cells.append("")
                continue
            r = match[0]
            if r.skipped:
                cells.append("skipped")
            else:
                spread = (r.max - r.min) / r.steps_per_s * 100 if r.steps_per_s else 0.0
                cells.append(f"{fmt_rate(r.steps_per_s)} (±{spread / 2:.0f}%)")
        lines.append(f"| {LABEL[kind]} | {threads if threads is not None else '-'} | " + " | ".join(cells) + " |")
    notes = sorted({f"{LABEL[r.kind]}: {r.skipped}" for r in rows if r.skipped})
    text = "\n".join(lines)
    text += "\n\nEnv-steps per second, median over rounds (± half the min-max spread, % of the median)."
    steal = [x for r in rows for x in r.steal]
    if steal:
        text += (f"\nCPU time stolen by the host during the rounds: median {100 * statistics.median(steal):.0f}%,"
                 f" max {100 * max(steal):.0f}% (of the whole machine; /proc/stat).")
    if notes:
        text += "\nSkipped: " + "; ".join(notes) + "."
    return text


def ratios(rows: list[Row]) -> dict[str, float | None]:
    """The headline ratios of the targets, where both sides were measured."""

    def find(kind, n=None, threads=None) -> Row | None:
        for r in rows:
            if r.kind == kind and not r.skipped and (n is None or r.num_envs == n) and (threads is None or r.threads == threads):
                return r
        return None

    def get(kind, n=None, threads=None, what="steps_per_s"):
        r = find(kind, n, threads)
        return None if r is None else getattr(r, what)

    def ratio(a, b):
        return None if a is None or b is None else a / b

    nmax = max((r.num_envs for r in rows if r.kind == "native_vector" and not r.skipped), default=None)
    nsync = max((r.num_envs for r in rows if r.kind == "gym_sync" and not r.skipped), default=None)
    nat1 = get("native_vector", nmax, 1)
    nat2 = get("native_vector", nmax, 2)
    return {
        "num_envs": nmax,
        "native_vector_over_gym_sync": ratio(nat1, get("gym_sync", nsync)),
        "gym_sync_num_envs": nsync,
        "native_vector_over_numpy": ratio(nat1, get("numpy", nmax)),
        "native_vector_over_numpy_per_cpu_second": ratio(
            get("native_vector", nmax, 1, "cpu_steps_per_s"), get("numpy", nmax, what="cpu_steps_per_s")),
        "native_vector_2_threads_over_1": ratio(nat2, nat1),
        # The best round of each: the rounds the host disturbed least.
        "native_vector_2_threads_over_1_best_rounds": ratio(
            get("native_vector", nmax, 2, "max"), get("native_vector", nmax, 1, "max")),
        "native_sb3_2_threads_over_1": ratio(get("native_sb3", nmax, 2), get("native_sb3", nmax, 1)),
        "make_over_cartpole_make": ratio(get("make"), get("cartpole_make")),
        "native_vector_over_cartpole_vector": ratio(nat1, get("cartpole_vector", nmax)),
    }


#: Line style per path: (colour, linestyle, marker). Paths of one family share a colour and differ
#: in linestyle and marker, so every line of the plot has its own combination.
STYLE: dict[tuple[str, int | None], tuple[str, str, str]] = {
    ("make", None): ("C0", "none", "o"),
    ("unwrapped", None): ("C0", "none", "s"),
    ("gym_sync", None): ("C1", "-", "o"),
    ("gym_async", None): ("C1", "--", "s"),
    ("sb3_dummy", None): ("C2", "-", "o"),
    ("sb3_subproc", None): ("C2", "--", "s"),
    ("native_vector", 1): ("C3", "-", "o"),
    ("native_vector", 2): ("C3", "--", "D"),
    ("native_sb3", 1): ("C4", "-", "^"),
    ("native_sb3", 2): ("C4", "--", "v"),
    ("numpy", None): ("C5", "-.", "P"),
    ("cartpole_make", None): ("0.45", "none", "*"),
    ("cartpole_vector", None): ("0.45", ":", "X"),
}
_EXTRA_STYLES = [(f"C{c}", ls, m) for m in "h*pd<>" for c in (6, 8, 9) for ls in ("-", "--")]


def _style(kind: str, threads: int | None, used: set) -> tuple[str, str, str]:
    st = STYLE.get((kind, threads))
    if st is None or st in used:  # another thread count, or a path added later
        st = next(x for x in _EXTRA_STYLES if x not in used)
    used.add(st)
    return st


def plot(rows: list[Row] | list[dict[str, Any]], path: Path, title: str | None = None) -> None:
    """Log-log plot of env-steps/s against num_envs, one line per path (median, min-max bars),
    each with its own colour / linestyle / marker, the legend to the right of the axes.
    ``rows``: :class:`Row` objects or their ``asdict`` form (the ``rows`` of the JSON)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r if isinstance(r, Row) else Row(**r) for r in rows]
    fig, ax = plt.subplots(figsize=(11, 5.8), layout="constrained")
    keys = []
    for r in rows:
        if not r.skipped and r.steps_per_s and (r.kind, r.threads) not in keys:
            keys.append((r.kind, r.threads))
    used: set = set()
    for kind, threads in keys:
        pts = sorted((r.num_envs, r.steps_per_s, r.min, r.max) for r in rows
                     if r.kind == kind and r.threads == threads and not r.skipped and r.steps_per_s)
        n, y, lo, hi = (np.array(c, dtype=float) for c in zip(*pts, strict=True))
        label = LABEL.get(kind, kind) + (f", {threads} thread{'s' if threads > 1 else ''}" if threads else "")
        colour, line, marker = _style(kind, threads, used)
        native = kind.startswith("native")
        ax.errorbar(n, y, yerr=[y - lo, hi - y], color=colour, linestyle=line if len(n) > 1 else "none",
                    marker=marker, markersize=7 if native else 6, lw=2.0 if native else 1.3, capsize=2, label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("num_envs (envs stepped per call)")
    ax.set_ylabel("env-steps per second")
    ax.set_title(title or "crash_env default-2v2, damping mode: env-steps/s by path (median of rounds, min-max bars)",
                 fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_json(json_path: Path | str, path: Path | str) -> None:
    """Redraw the plot from a results file ``bench_envs.json`` written by an earlier run, e.g.
    ``python -c "import sys; sys.path.insert(0, 'benchmarks'); import bench_envs;
    bench_envs.plot_json('benchmarks/results/bench_envs.json', 'docs/bench_envs.png')"``."""
    data = json.loads(Path(json_path).read_text())
    meta = data.get("meta", {})
    when = meta.get("date_utc", "")[:10]
    title = ("crash_env default-2v2, damping mode: env-steps/s by path (median of rounds, min-max bars)"
             + (f"\n{when}, {meta.get('cpu_count')} CPUs, {meta.get('platform', '')}" if when else ""))
    plot(data["rows"], Path(path), title=title)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="CI mode: small batches, short rounds (< 1 min)")
    ap.add_argument("--out", type=Path, default=HERE / "results", help="output directory (default benchmarks/results)")
    ap.add_argument("--num-envs", type=int, nargs="+", help="batch sizes to sweep (default 1 16 256 4096; quick: 1 4)")
    ap.add_argument("--threads", type=int, nargs="+", help="native thread counts (default 1 2)")
    ap.add_argument("--rounds", type=int, help="timed rounds per measurement (default 7; quick 3)")
    ap.add_argument("--round-time", type=float, help="seconds per round (default 0.3; quick 0.02)")
    ap.add_argument("--max-procs", type=int, help="largest num_envs for process-based paths (default 16; quick 2)")
    ap.add_argument("--max-python-envs", type=int, default=4096,
                    help="largest num_envs for Python-loop vector envs (default 4096)")
    ap.add_argument("--only", nargs="+", choices=[k for k, *_ in KINDS], help="measure only these paths")
    args = ap.parse_args(argv)
    q = args.quick
    args.num_envs = args.num_envs or ([1, 4] if q else [1, 16, 256, 4096])
    args.threads = args.threads or [1, 2]
    args.rounds = args.rounds or (3 if q else 7)
    args.round_time = args.round_time or (0.02 if q else 0.3)
    args.max_procs = args.max_procs or (2 if q else 16)
    warmup_time = 0.02 if q else 0.3

    args.out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    # Before any native thread pool exists (the pool forks its workers).
    capacity = cpu_capacity(args.rounds, 0.05 if q else 1.0)
    print(f"CPU the machine gives: one busy process {capacity['one_process']:.2f}, two "
          f"{capacity['two_processes']:.2f} ({capacity['two_over_one']:.2f}x one)", flush=True)
    rows: list[Row] = []
    for group in plan(args):
        measured = iter(measure([x for x in group if not isinstance(x, Row)], args.rounds, args.round_time,
                                warmup_time))
        for item in group:
            r = item if isinstance(item, Row) else next(measured)
            rows.append(r)
            if r.skipped:
                print(f"{r.label:38s} N={r.num_envs:<5d} skipped: {r.skipped}", flush=True)
                continue
            th = f" threads={r.threads}" if r.threads else ""
            cpu = f", per CPU-second {fmt_rate(r.cpu_steps_per_s)}" if r.cpu_steps_per_s else ""
            steal = f", steal {100 * statistics.median(r.steal):.0f}%" if r.steal else ""
            print(f"{r.label:38s} N={r.num_envs:<5d}{th:10s} {fmt_rate(r.steps_per_s):>8s} steps/s "
                  f"(min {fmt_rate(r.min)}, max {fmt_rate(r.max)}, {r.steps_per_round} steps x {args.rounds}"
                  f"{cpu}{steal})", flush=True)

    import crash_env

    meta = {
        "quick": q,
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None,
        "crash_env": crash_env.__version__,
        "rounds": args.rounds,
        "round_time_s": args.round_time,
        "wall_time_s": time.perf_counter() - t_start,
        "cpu_capacity": capacity,
    }
    summary = ratios(rows)
    (args.out / "bench_envs.json").write_text(json.dumps(
        {"meta": meta, "ratios": summary, "rows": [asdict(r) for r in rows]}, indent=1))
    md = "# crash_env environment benchmark\n\n" + table(rows, args.num_envs) + "\n\n## Ratios\n\n"
    md += "\n".join(f"- {k}: {v:.3g}" if isinstance(v, float) else f"- {k}: {v}" for k, v in summary.items())
    md += (f"\n\nCPU the machine gives two busy processes: {capacity['two_processes']:.2f} CPUs, "
           f"{capacity['two_over_one']:.2f}x one busy process (the ceiling for a 2-thread speed-up here).")
    md += f"\n\n{meta['platform']}, {meta['cpu_count']} CPUs, load average {meta['load_average']}, {meta['date_utc']}.\n"
    (args.out / "bench_envs.md").write_text(md)
    plot(rows, args.out / "bench_envs.png")
    print("\n" + md)
    print(f"wrote {args.out}/bench_envs.json, .md, .png in {meta['wall_time_s']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
