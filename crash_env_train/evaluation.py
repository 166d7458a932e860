"""Batched episodes on the native core, their summaries, and the evaluation report of a run:
the policy beside the baselines (:mod:`crash_env_train.baselines`) and the lower bound
(:mod:`crash_env_train.bounds`)."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import crash_env
from crash_env.tasks import eval_seeds

from . import baselines, bounds
from .baselines import Controller, Layout
from .config import env_kwargs_of, scenario_name
from .runs import load_run, model_path_of, policy_fn, write_report

#: Default log grid of constant damping values searched for the fixed-damping baselines.
C_GRID_SIZE = 41

POLICY, PASSIVE, FIXED_SPEED, FIXED_GLOBAL, FEEDBACK, BRAKING, BOUND = (
    "policy", "passive", "best fixed (per speed)", "best fixed (global)", "feedback law", "emergency braking",
    "lower bound")


# --- Episodes (all through crash_env.run_episodes) ---
def episode_infos(env_kwargs: dict[str, Any], controller: Controller | np.ndarray, spec: dict[str, Any],
                  num_threads: int = 1) -> list[dict[str, Any]]:
    """The final infos of ``controller`` on an evaluation set ``spec`` (``{"seeds": [...]}``,
    with ``"speeds_kmh"`` for a fixed-speed set), one native batch."""
    return crash_env.run_episodes(env_kwargs, controller, num_threads=num_threads, **spec).infos


def peaks(infos: Sequence[dict[str, Any]]) -> np.ndarray:
    return np.array([i["peak_decel_g"] for i in infos])


def summarise(p: np.ndarray, end_stop_hits: int | None, bound: np.ndarray | None, impact_kmh: list[float],
              speed_kmh: list[float]) -> dict[str, Any]:
    """A controller's row of a set: its peaks ``p`` (g) summarised, its end-stop hits, the ratios to
    the lower bound ``bound`` at its own impact speeds (where one is derived), and the per-episode
    peaks and speeds."""
    out: dict[str, Any] = {"mean_g": float(np.mean(p)), "median_g": float(np.median(p)), "worst_g": float(np.max(p)),
                           "end_stop_hits": end_stop_hits, "episodes": len(p)}
    if bound is not None and np.all(np.isfinite(bound)):
        r = p / bound
        out |= {"ratio_to_bound_mean": float(np.mean(r)), "ratio_to_bound_worst": float(np.max(r)),
                "mean_over_mean_bound": float(np.mean(p) / np.mean(bound))}
    return out | {"peaks_g": [float(x) for x in p], "impact_speed_kmh": impact_kmh, "speed_kmh": speed_kmh}


# --- Fixed-damping search ---
def fixed_damping_search(env_kwargs: dict, layout: Layout, c_grid: np.ndarray, sets: dict[str, dict],
                         num_threads: int = 1) -> dict[str, np.ndarray]:
    """Peaks ``[len(c_grid), n]`` of every constant damping on every evaluation set (``sets``:
    name -> ``{"speeds_kmh": ...}`` or ``{"seeds": ...}``)."""
    return {name: np.asarray([crash_env.run_episodes(env_kwargs, baselines.constant_damping(layout, c), summaries=False,
                                                     num_threads=num_threads, **spec).peaks for c in c_grid])
            for name, spec in sets.items()}


def best_per_episode(table: np.ndarray, c_grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per column (episode) the grid minimum and the damping achieving it."""
    k = np.argmin(table, axis=0)
    return table[k, np.arange(table.shape[1])], c_grid[k]


def best_global(table: np.ndarray, c_grid: np.ndarray) -> tuple[int, float]:
    """Index and value of the damping with the lowest mean peak over the set."""
    k = int(np.argmin(table.mean(axis=1)))
    return k, float(c_grid[k])


# --- The report ---
def evaluation_sets(episodes: int, seed: int, grid: np.ndarray) -> dict[str, dict[str, Any]]:
    """The two evaluation sets of a report: ``random`` (env seeds ``seed .. seed+N-1``, drawn
    speeds) and ``grid`` (fixed speeds, env ``i`` seeded ``EVAL_SEED + i`` so whatever else is
    drawn, the gap in braking modes, repeats)."""
    return {"random": {"seeds": list(range(seed, seed + episodes))},
            "grid": {"seeds": eval_seeds(len(grid)), "speeds_kmh": [float(v) for v in grid]}}


def damping_baselines(env_kwargs: dict[str, Any], layout: Layout, sets: dict[str, dict], c_grid_size: int,
                      num_threads: int = 1) -> tuple[dict[str, dict[str, list[dict]]], dict[str, Any]]:
    """The damping baselines on every set: the best constant damping per episode and as one
    global value (a log grid of ``c_grid_size`` values), and the feedback law (its stroke margin
    tuned on the random set). Returns their infos per set and label, and what was chosen."""
    infos: dict[str, dict[str, list[dict]]] = {name: {} for name in sets}
    c_grid = layout.c_grid(c_grid_size)
    tables = fixed_damping_search(env_kwargs, layout, c_grid, sets, num_threads)
    _, c_glob = best_global(tables["random"], c_grid)
    chosen: dict[str, Any] = {"fixed_damping_grid_N_s_per_m": [float(c) for c in c_grid],
                              "best_global_damping_N_s_per_m": c_glob}
    m_best, scores = baselines.tune_margin(lambda m: np.mean(peaks(episode_infos(
        env_kwargs, baselines.feedback_law(layout, m), sets["random"], num_threads))))
    for name, spec in sets.items():
        best, best_c = best_per_episode(tables[name], c_grid)
        chosen[f"best_per_speed_damping_{name}"] = [float(c) for c in best_c]
        # Re-run each episode at its best constant for the full info (end stops etc.).
        per = episode_infos(env_kwargs, baselines.per_env_constant(layout, best_c), spec, num_threads)
        if not np.allclose(peaks(per), best):
            raise RuntimeError("constant-damping episodes must be deterministic")
        infos[name][FIXED_SPEED] = per
        infos[name][FIXED_GLOBAL] = episode_infos(env_kwargs, baselines.constant_damping(layout, c_glob), spec,
                                                  num_threads)
        infos[name][FEEDBACK] = episode_infos(env_kwargs, baselines.feedback_law(layout, m_best), spec, num_threads)
    return infos, chosen | {"feedback_margin": m_best, "feedback_margin_scores": scores}


def results_with_bounds(scenario: Any, infos: dict[str, dict[str, list[dict]]], ref_label: str) -> dict[str, Any]:
    """Per set and controller the summary (:func:`summarise`, ratios to the lower bound at the
    controller's own impact speeds) and the peaks; the lower bound's own row, from the impact
    speeds of ``ref_label`` (the lowest any controller can reach), where one exists."""
    results: dict[str, Any] = {}
    for name, by_label in infos.items():
        res = results[name] = {}
        for label, inf in by_label.items():
            impact = [float(i["impact_speed_kmh"]) for i in inf]
            res[label] = summarise(peaks(inf), sum(bool(i["end_stop_hit"]) for i in inf),
                                   bounds.lower_bounds_g(scenario, impact), impact, [float(i["speed_kmh"]) for i in inf])
        ref = res[ref_label]
        b = bounds.lower_bounds_g(scenario, ref["impact_speed_kmh"])
        if b is not None:
            res[BOUND] = summarise(b, None, b, ref["impact_speed_kmh"], ref["speed_kmh"])
    return results


def goals_of(results: dict[str, Any], scenario: Any) -> dict[str, Any]:
    """The headline comparisons on the random set: against the best global fixed damping and the
    lower bound."""
    r = results["random"]
    goals: dict[str, Any] = {}
    if FIXED_GLOBAL in r:
        # Positive: the policy is lower; negative: it is higher.
        goals["policy_vs_best_global_fixed_pct_lower"] = 100 * (1 - r[POLICY]["mean_g"] / r[FIXED_GLOBAL]["mean_g"])
    if BOUND in r:
        goals["policy_mean_over_bound_mean"] = r[POLICY]["mean_g"] / r[BOUND]["mean_g"]
        goals["policy_ratio_to_bound_mean"] = r[POLICY]["ratio_to_bound_mean"]
        goals["bound_kind"] = bounds.bound_kind(scenario)
    return goals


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
    sets = evaluation_sets(episodes, seed, grid)
    braking = cfg["action_mode"] in ("braking", "both")

    ctrl = {POLICY: policy_fn(model, norm), PASSIVE: layout.passive}
    infos = {name: {label: episode_infos(env_kwargs, c, spec, num_threads) for label, c in ctrl.items()}
             for name, spec in sets.items()}
    extra: dict[str, Any] = {}
    if cfg["action_mode"] in ("damping", "both"):
        more, extra = damping_baselines(env_kwargs, layout, sets, c_grid_size, num_threads)
        for name in sets:
            infos[name] |= more[name]
    if braking:
        for name, spec in sets.items():
            infos[name][BRAKING] = episode_infos(env_kwargs, baselines.emergency_braking(layout), spec, num_threads)
    # The lower bound per episode, from an impact speed no controller can go below: in damping
    # mode the approach does not depend on the controller (passive run); with braking, full
    # braking from the start gives the lowest impact speed.
    results = results_with_bounds(env_kwargs["scenario"], infos, BRAKING if braking else PASSIVE)
    goals = goals_of(results, env_kwargs["scenario"])
    report = {"run": str(run_dir), "model": str(model_path), "algo": cfg["algo"],
              "scenario": scenario_name(cfg["scenario"]), "action_mode": cfg["action_mode"],
              "speed_range_kmh": [lo, hi], "random_set": {"episodes": episodes, "seeds": [seed, seed + episodes - 1]},
              "grid_kmh": [float(v) for v in grid], "controllers": list(results["random"]), "results": results,
              "goals": goals, "baselines": extra, "eval_wall_time_s": None}
    if plots:
        plot_peaks(results, out / "peak_vs_speed.png", f"{report['scenario']} ({cfg['algo'].upper()}, {cfg['action_mode']})",
                   goals.get("bound_kind"))
        # One crash with the policy (its normalisation statistics applied) and with passive dampers.
        crash_env.plot_episode(crash_env.TrainCollisionEnv(**env_kwargs), model, seed=episode_seed, compare="passive",
                               path=str(out / "episode.png"), vecnormalize=norm)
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


@contextlib.contextmanager
def peak_plot(path: Path, xlabel: str, title: str) -> Iterator[Any]:
    """The axes of a peak-deceleration plot against ``xlabel``, saved to ``path`` after the block."""
    from crash_env.plotting import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    yield ax
    ax.set_xlabel(xlabel)
    ax.set_ylabel("peak deceleration (g)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_peaks(results: dict, path: Path, title: str, bound_kind: str | None = None) -> None:
    with peak_plot(path, "impact speed (km/h)", title + ": lines = speed grid, dots = random speeds") as ax:
        for k, (label, s) in enumerate(results["grid"].items()):
            colour = "k" if label == BOUND else f"C{k}"
            style = "--" if label == BOUND else "-"
            name = f"{label}, {bound_kind}" if label == BOUND and bound_kind else label
            ax.plot(s["impact_speed_kmh"], s["peaks_g"], style, color=colour, lw=1.6, label=name)
            rs = results["random"].get(label)
            if rs is not None and label != BOUND:
                ax.plot(rs["impact_speed_kmh"], rs["peaks_g"], ".", color=colour, ms=3, alpha=0.5)
