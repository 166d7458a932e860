"""Batched episodes on the native core, their summaries, and the evaluation report of a run:
the policy beside the baselines (:mod:`crash_env_train.baselines`) and the lower bound
(:mod:`crash_env_train.bounds`)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import crash_env
from crash_env.sb3 import TrainCollisionVecEnv

from . import baselines, bounds
from .baselines import Controller, Layout
from .config import GRID_SEED, env_kwargs_of, scenario_name
from .runs import load_run, model_path_of, policy_fn, write_report

#: Default log grid of constant damping values searched for the fixed-damping baselines.
C_GRID_SIZE = 41
MARGINS = (0.6, 0.7, 0.8, 0.9, 1.0)

POLICY, PASSIVE, FIXED_SPEED, FIXED_GLOBAL, FEEDBACK, BRAKING, BOUND = (
    "policy", "passive", "best fixed (per speed)", "best fixed (global)", "feedback law", "emergency braking",
    "lower bound")


# --------------------------------------------------------------------------------------------
# Batched episodes
# --------------------------------------------------------------------------------------------
def run_episodes(
    env_kwargs: dict[str, Any],
    controller: Controller | np.ndarray,
    speeds_kmh: Sequence[float] | None = None,
    seeds: Sequence[int] | None = None,
    num_threads: int = 1,
) -> list[dict[str, Any]]:
    """One episode per entry of ``speeds_kmh`` (fixed initial speeds) or of ``seeds`` (env reset
    with that seed: a seeded random speed, the same as ``TrainCollisionEnv.reset(seed=s)``), all
    stepped together in one native batch. With fixed speeds, env ``i`` is also seeded with
    ``GRID_SEED + i`` so whatever else is drawn (the gap in braking modes) is reproducible.
    ``controller`` maps the batch's observations ``(n, obs_dim)`` to actions ``(n, act_dim)``,
    or is one constant action. Returns the final ``info`` of every episode, in order."""
    if speeds_kmh is None and seeds is None:
        raise ValueError("give speeds_kmh or seeds")
    n = len(speeds_kmh) if speeds_kmh is not None else len(seeds)
    if seeds is None:
        seeds = [GRID_SEED + i for i in range(n)]
    if len(seeds) != n:
        raise ValueError("speeds_kmh and seeds must have the same length")
    venv = TrainCollisionVecEnv(n, num_threads, **env_kwargs)
    if speeds_kmh is not None:
        venv.set_options([{"speed_kmh": float(v)} for v in speeds_kmh])
    venv.seed([int(s) for s in seeds])  # one seed per env
    obs = venv.reset()
    if not callable(controller):
        const = np.broadcast_to(np.asarray(controller, dtype=np.float32), (n, venv.core.act_dim)).copy()

        def controller(_obs, _c=const):
            return _c

    infos: list[dict[str, Any] | None] = [None] * n
    left = n
    while left:
        obs, _, dones, step_infos = venv.step(np.asarray(controller(obs), dtype=np.float32))
        for i in np.nonzero(dones)[0]:
            if infos[i] is None:
                infos[i] = step_infos[i]
                left -= 1
    return infos  # type: ignore[return-value]


def peaks(infos: Sequence[dict[str, Any]]) -> np.ndarray:
    return np.array([i["peak_decel_g"] for i in infos])


def summarise(infos: Sequence[dict[str, Any]], bound: np.ndarray | None = None) -> dict[str, Any]:
    p = peaks(infos)
    out: dict[str, Any] = {
        "mean_g": float(np.mean(p)),
        "median_g": float(np.median(p)),
        "worst_g": float(np.max(p)),
        "end_stop_hits": int(sum(bool(i["end_stop_hit"]) for i in infos)),
        "episodes": len(p),
    }
    if bound is not None and np.all(np.isfinite(bound)):
        r = p / bound
        out["ratio_to_bound_mean"] = float(np.mean(r))
        out["ratio_to_bound_worst"] = float(np.max(r))
        out["mean_over_mean_bound"] = float(np.mean(p) / np.mean(bound))
    return out


# --------------------------------------------------------------------------------------------
# Fixed-damping search
# --------------------------------------------------------------------------------------------
def fixed_damping_search(env_kwargs: dict, layout: Layout, c_grid: np.ndarray, sets: dict[str, dict],
                         num_threads: int = 1) -> dict[str, np.ndarray]:
    """Peaks ``[len(c_grid), n]`` of every constant damping on every evaluation set (``sets``:
    name -> ``{"speeds_kmh": ...}`` or ``{"seeds": ...}``)."""
    out = {}
    for name, spec in sets.items():
        rows = [peaks(run_episodes(env_kwargs, baselines.constant_damping(layout, c), num_threads=num_threads, **spec))
                for c in c_grid]
        out[name] = np.asarray(rows)
    return out


def best_per_episode(table: np.ndarray, c_grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per column (episode) the grid minimum and the damping achieving it."""
    k = np.argmin(table, axis=0)
    return table[k, np.arange(table.shape[1])], c_grid[k]


def best_global(table: np.ndarray, c_grid: np.ndarray) -> tuple[int, float]:
    """Index and value of the damping with the lowest mean peak over the set."""
    k = int(np.argmin(table.mean(axis=1)))
    return k, float(c_grid[k])


# --------------------------------------------------------------------------------------------
# The report
# --------------------------------------------------------------------------------------------
def evaluate(run: str | Path, episodes: int = 100, seed: int = 10_000, grid: np.ndarray | None = None,
             which: str = "best", out: Path | None = None, c_grid_size: int = C_GRID_SIZE, plots: bool = True,
             num_threads: int = 1, episode_seed: int = 1, quiet: bool = False) -> dict[str, Any]:
    """Evaluate a run's policy (``which``: best-on-eval or final model, with its normalisation
    statistics) on ``episodes`` seeded random speeds and a speed ``grid``, beside the baselines and
    the lower bound. Writes ``report.json``, ``report.md`` (and the plots) into ``out`` (default:
    the run folder); returns the report."""
    t0 = time.time()
    model, cfg, norm, model_path = load_run(run, which)
    run_dir, _ = model_path_of(run, which)
    out = Path(out) if out else run_dir
    out.mkdir(parents=True, exist_ok=True)
    env_kwargs = env_kwargs_of(cfg)
    layout = Layout(env_kwargs)
    lo, hi = layout.core.speed_range_kmh
    grid = np.asarray(grid if grid is not None else np.arange(lo, hi + 1e-9, 2.5), dtype=float)
    sets = {"random": {"seeds": list(range(seed, seed + episodes))}, "grid": {"speeds_kmh": list(grid)}}
    damping = cfg["action_mode"] in ("damping", "both")
    braking = cfg["action_mode"] in ("braking", "both")

    infos: dict[str, dict[str, list[dict]]] = {name: {} for name in sets}
    policy = policy_fn(model, norm)

    def run_all(label: str, controller) -> None:
        for name, spec in sets.items():
            infos[name][label] = run_episodes(env_kwargs, controller, num_threads=num_threads, **spec)

    run_all(POLICY, policy)
    run_all(PASSIVE, layout.passive)
    extra: dict[str, Any] = {}
    if damping:
        lo_c = min(r[0] for r in layout.c_range)
        hi_c = max(r[1] for r in layout.c_range)
        c_grid = np.geomspace(lo_c, hi_c, c_grid_size)
        tables = fixed_damping_search(env_kwargs, layout, c_grid, sets, num_threads)
        k_glob, c_glob = best_global(tables["random"], c_grid)
        extra["fixed_damping_grid_N_s_per_m"] = [float(c) for c in c_grid]
        extra["best_global_damping_N_s_per_m"] = c_glob
        for name in sets:
            best, best_c = best_per_episode(tables[name], c_grid)
            extra[f"best_per_speed_damping_{name}"] = [float(c) for c in best_c]
            # Re-run each episode at its best constant for the full info (end stops etc.).
            per = run_episodes(env_kwargs, baselines.per_env_constant(layout, best_c), num_threads=num_threads,
                               **sets[name])
            assert np.allclose(peaks(per), best), "constant-damping episodes must be deterministic"
            infos[name][FIXED_SPEED] = per
        run_all(FIXED_GLOBAL, baselines.constant_damping(layout, c_glob))
        # Feedback law: stroke margin tuned on the random set.
        scores = {}
        for m in MARGINS:
            scores[m] = float(np.mean(peaks(run_episodes(
                env_kwargs, baselines.feedback_law(layout, m), num_threads=num_threads, **sets["random"]))))
        m_best = min(scores, key=scores.get)
        extra["feedback_margin"] = m_best
        extra["feedback_margin_scores"] = scores
        run_all(FEEDBACK, baselines.feedback_law(layout, m_best))
    if braking:
        run_all(BRAKING, baselines.emergency_braking(layout))

    # Lower bound per episode, from an impact speed no controller can go below: in damping mode
    # the approach does not depend on the controller (passive run); with braking, full braking
    # from the start gives the lowest impact speed. (Per controller, "ratio to bound" uses the
    # bound at that controller's own impact speed.)
    ref_label = BRAKING if braking else PASSIVE
    results: dict[str, Any] = {}
    for name in sets:
        b = bounds.lower_bounds_g(env_kwargs["scenario"], [i["impact_speed_kmh"] for i in infos[name][ref_label]])
        res = {}
        for label, inf in infos[name].items():
            own = bounds.lower_bounds_g(env_kwargs["scenario"], [i["impact_speed_kmh"] for i in inf])
            s = summarise(inf, own)
            s["peaks_g"] = [float(x) for x in peaks(inf)]
            s["impact_speed_kmh"] = [float(i["impact_speed_kmh"]) for i in inf]
            s["speed_kmh"] = [float(i["speed_kmh"]) for i in inf]
            res[label] = s
        if b is not None:
            res[BOUND] = {
                "mean_g": float(np.mean(b)), "median_g": float(np.median(b)), "worst_g": float(np.max(b)),
                "end_stop_hits": None, "episodes": len(b), "ratio_to_bound_mean": 1.0, "ratio_to_bound_worst": 1.0,
                "mean_over_mean_bound": 1.0, "peaks_g": [float(x) for x in b],
                "impact_speed_kmh": res[ref_label]["impact_speed_kmh"], "speed_kmh": res[ref_label]["speed_kmh"],
            }
        results[name] = res

    r = results["random"]
    goals: dict[str, Any] = {}
    if FIXED_GLOBAL in r:
        # Positive: the policy is lower; negative: it is higher.
        goals["policy_vs_best_global_fixed_pct_lower"] = 100 * (1 - r[POLICY]["mean_g"] / r[FIXED_GLOBAL]["mean_g"])
    if BOUND in r:
        goals["policy_mean_over_bound_mean"] = r[POLICY]["mean_g"] / r[BOUND]["mean_g"]
        goals["policy_ratio_to_bound_mean"] = r[POLICY]["ratio_to_bound_mean"]
        goals["bound_kind"] = "exact (single interface)" if bounds.is_exact(env_kwargs["scenario"]) \
            else "loose (centre of mass)"
    report = {
        "run": str(run_dir),
        "model": str(model_path),
        "algo": cfg["algo"],
        "scenario": scenario_name(cfg["scenario"]),
        "action_mode": cfg["action_mode"],
        "speed_range_kmh": [lo, hi],
        "random_set": {"episodes": episodes, "seeds": [seed, seed + episodes - 1]},
        "grid_kmh": [float(v) for v in grid],
        "controllers": list(r),
        "results": results,
        "goals": goals,
        "baselines": extra,
        "eval_wall_time_s": None,
    }
    if plots:
        plot_peaks(results, out / "peak_vs_speed.png", f"{report['scenario']} ({cfg['algo'].upper()}, {cfg['action_mode']})",
                   goals.get("bound_kind"))
        plot_crash(env_kwargs, model, norm, out / "episode.png", episode_seed)
        report["plots"] = [str(out / "peak_vs_speed.png"), str(out / "episode.png")]
    report["eval_wall_time_s"] = time.time() - t0
    write_report(out, "report", report, markdown(report), quiet)
    return report


def compare_pct(pct_lower: float) -> str:
    """``"x % lower"`` for a positive percentage lower, ``"x % higher"`` for a negative one."""
    return f"{abs(pct_lower):.1f} % {'lower' if pct_lower >= 0 else 'higher'}"


def markdown(report: dict) -> str:
    r, g = report["results"]["random"], report["results"]["grid"]
    lines = [
        f"### {report['algo'].upper()} on `{report['scenario']}` ({report['action_mode']}), "
        f"{report['random_set']['episodes']} random speeds in {report['speed_range_kmh'][0]:g}–"
        f"{report['speed_range_kmh'][1]:g} km/h + grid of {len(report['grid_kmh'])}",
        "",
        "| controller | mean (g) | median (g) | worst (g) | end-stop hits | mean ratio to bound | grid mean (g) | grid worst (g) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for label, s in r.items():
        gs = g.get(label, {})
        hits = "–" if s["end_stop_hits"] is None else f"{s['end_stop_hits']}/{s['episodes']}"
        ratio = f"{s['ratio_to_bound_mean']:.2f}" if "ratio_to_bound_mean" in s else "–"
        lines.append(f"| {label} | {s['mean_g']:.2f} | {s['median_g']:.2f} | {s['worst_g']:.2f} | {hits} | {ratio} | "
                     f"{gs.get('mean_g', float('nan')):.2f} | {gs.get('worst_g', float('nan')):.2f} |")
    go = report["goals"]
    lines.append("")
    if "policy_vs_best_global_fixed_pct_lower" in go:
        lines.append(f"- policy mean peak is **{compare_pct(go['policy_vs_best_global_fixed_pct_lower'])}** than the "
                     f"best global fixed damping ({report['baselines']['best_global_damping_N_s_per_m']:.3g} N·s/m)")
    if "policy_ratio_to_bound_mean" in go:
        lines.append(f"- policy / lower bound: {go['policy_ratio_to_bound_mean']:.3f} on average per episode "
                     f"(bound: {go['bound_kind']})")
    if report["action_mode"] == "damping":
        lines.append("- emergency braking: not applicable (braking is not an action in damping mode)")
    if "policy_ratio_to_bound_mean" not in go:
        lines.append("- lower bound: none derived for this scenario (barrier or more than two trains)")
    if "feedback_margin" in report["baselines"]:
        lines.append(f"- feedback law stroke margin {report['baselines']['feedback_margin']:g} (tuned on the random set)")
    return "\n".join(lines) + "\n"


def plot_peaks(results: dict, path: Path, title: str, bound_kind: str | None = None) -> None:
    from crash_env.plotting import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    for k, (label, s) in enumerate(results["grid"].items()):
        colour = "k" if label == BOUND else f"C{k}"
        style = "--" if label == BOUND else "-"
        name = f"{label}, {bound_kind}" if label == BOUND and bound_kind else label
        ax.plot(s["impact_speed_kmh"], s["peaks_g"], style, color=colour, lw=1.6, label=name)
        rs = results["random"].get(label)
        if rs is not None and label != BOUND:
            ax.plot(rs["impact_speed_kmh"], rs["peaks_g"], ".", color=colour, ms=3, alpha=0.5)
    ax.set_xlabel("impact speed (km/h)")
    ax.set_ylabel("peak deceleration (g)")
    ax.set_title(title + ": lines = speed grid, dots = random speeds", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_crash(env_kwargs: dict, model, norm, path: Path, seed: int = 1) -> None:
    """One crash with the policy (its normalisation statistics applied) and with passive dampers."""
    env = crash_env.TrainCollisionEnv(**env_kwargs)
    crash_env.plot_episode(env, model, seed=seed, compare="passive", path=str(path), vecnormalize=norm)
