"""Evaluate a trained policy against honest baselines and the physical lower bound.

    python training/evaluate.py --run runs/ppo/latest [--episodes 100] [--seed 10000]

The policy runs on ``--episodes`` seeded random initial speeds (env seeds ``seed .. seed+N-1``,
drawn from the run's speed range; training never uses these seeds' sequence) and on a fixed
speed grid, beside

* ``passive``: the seed's passive dampers (200 kN·s/m) held constant, brakes released;
* ``best fixed (per speed)``: every semi-active damper held at one constant value, the best of a
  log grid over the whole range chosen separately for every episode (an oracle that knows the
  speed);
* ``best fixed (global)``: the single constant damping that minimises the mean over the
  random-speed set (chosen on that set: optimistic for the baseline);
* ``feedback law``: "spend the remaining stroke at constant force" (see
  :func:`common.feedback_law`), its stroke margin tuned on the random-speed set;
* ``emergency braking``: brakes fully on from the start, dampers passive (only where braking is
  an action);
* ``lower bound``: the ideal constant-force bound (see :func:`common.lower_bound_g`); exact for
  a single interface (``single-1v1``), a loose centre-of-mass bound for multi-carriage trains.

Writes ``report.json``, ``report.md`` and the plots ``peak_vs_speed.png`` and ``episode.png``
into the run folder (or ``--out``) and prints the table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
import train as train_mod  # noqa: E402

#: Default log grid of constant damping values searched for the fixed-damping baselines.
C_GRID_SIZE = 41
MARGINS = (0.6, 0.7, 0.8, 0.9, 1.0)

POLICY, PASSIVE, FIXED_SPEED, FIXED_GLOBAL, FEEDBACK, BRAKING, BOUND = (
    "policy", "passive", "best fixed (per speed)", "best fixed (global)", "feedback law", "emergency braking",
    "lower bound")


def fixed_damping_search(env_kwargs: dict, layout: common.Layout, c_grid: np.ndarray, sets: dict[str, dict],
                         num_threads: int = 1) -> dict[str, np.ndarray]:
    """Peaks ``[len(c_grid), n]`` of every constant damping on every evaluation set (``sets``:
    name -> ``{"speeds_kmh": ...}`` or ``{"seeds": ...}``)."""
    out = {}
    for name, spec in sets.items():
        rows = []
        for c in c_grid:
            rows.append(common.peaks(common.run_episodes(env_kwargs, common.constant_damping(layout, c),
                                                         num_threads=num_threads, **spec)))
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


def evaluate(run: str | Path, episodes: int = 100, seed: int = 10_000, grid: np.ndarray | None = None,
             which: str = "best", out: Path | None = None, c_grid_size: int = C_GRID_SIZE, plots: bool = True,
             num_threads: int = 1, episode_seed: int = 1, quiet: bool = False) -> dict[str, Any]:
    t0 = time.time()
    model, cfg, norm, model_path = train_mod.load_run(run, which)
    run_dir = train_mod.resolve_run(run)
    out = Path(out) if out else run_dir
    out.mkdir(parents=True, exist_ok=True)
    env_kwargs = common.env_kwargs_of(cfg)
    layout = common.Layout(env_kwargs)
    lo, hi = cfg["speed_range_kmh"]
    grid = np.asarray(grid if grid is not None else np.arange(lo, hi + 1e-9, 2.5), dtype=float)
    sets = {"random": {"seeds": list(range(seed, seed + episodes))}, "grid": {"speeds_kmh": list(grid)}}
    damping = cfg["action_mode"] in ("damping", "both")
    braking = cfg["action_mode"] in ("braking", "both")

    infos: dict[str, dict[str, list[dict]]] = {name: {} for name in sets}
    policy = train_mod.policy_fn(model, norm)

    def run_all(label: str, controller) -> None:
        for name, spec in sets.items():
            infos[name][label] = common.run_episodes(env_kwargs, controller, num_threads=num_threads, **spec)

    run_all(POLICY, policy)
    run_all(PASSIVE, layout.passive)
    extra: dict[str, Any] = {}
    c_grid = None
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
            per = common.run_episodes(
                env_kwargs, _per_env_constant(layout, best_c), num_threads=num_threads, **sets[name])
            assert np.allclose(common.peaks(per), best), "constant-damping episodes must be deterministic"
            infos[name][FIXED_SPEED] = per
        run_all(FIXED_GLOBAL, common.constant_damping(layout, c_glob))
        # Feedback law: stroke margin tuned on the random set.
        scores = {}
        for m in MARGINS:
            scores[m] = float(np.mean(common.peaks(common.run_episodes(
                env_kwargs, common.feedback_law(layout, m), num_threads=num_threads, **sets["random"]))))
        m_best = min(scores, key=scores.get)
        extra["feedback_margin"] = m_best
        extra["feedback_margin_scores"] = scores
        run_all(FEEDBACK, common.feedback_law(layout, m_best))
    if braking:
        brake_full = common.constant_damping(layout, [layout.core.passive_damping[j] for j in layout.semi], brake=1.0) \
            if damping else np.ones(layout.act_dim, dtype=np.float32)
        run_all(BRAKING, brake_full)

    # Lower bound per episode, from an impact speed no controller can go below: in damping mode
    # the approach does not depend on the controller (passive run); with braking, full braking
    # from the start gives the lowest impact speed. (Per controller, "ratio to bound" uses the
    # bound at that controller's own impact speed.)
    ref_label = BRAKING if braking else PASSIVE
    results: dict[str, Any] = {}
    for name in sets:
        b = common.lower_bounds_g(env_kwargs["scenario"], [i["impact_speed_kmh"] for i in infos[name][ref_label]])
        res = {}
        for label, inf in infos[name].items():
            own = common.lower_bounds_g(env_kwargs["scenario"], [i["impact_speed_kmh"] for i in inf])
            s = common.summarise(inf, own)
            s["peaks_g"] = [float(x) for x in common.peaks(inf)]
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
        goals["policy_vs_best_global_fixed_pct_lower"] = 100 * (1 - r[POLICY]["mean_g"] / r[FIXED_GLOBAL]["mean_g"])
    if BOUND in r:
        goals["policy_mean_over_bound_mean"] = r[POLICY]["mean_g"] / r[BOUND]["mean_g"]
        goals["policy_ratio_to_bound_mean"] = r[POLICY]["ratio_to_bound_mean"]
        goals["bound_kind"] = "exact (single interface)" if _single_interface(env_kwargs) else "loose (centre of mass)"
    report = {
        "run": str(run_dir),
        "model": str(model_path),
        "algo": cfg["algo"],
        "scenario": common.scenario_name(cfg["scenario"]),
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
        plot_crash(env_kwargs, policy, out / "episode.png", episode_seed)
        report["plots"] = [str(out / "peak_vs_speed.png"), str(out / "episode.png")]
    report["eval_wall_time_s"] = time.time() - t0
    (out / "report.json").write_text(json.dumps(report, indent=1))
    md = markdown(report)
    (out / "report.md").write_text(md)
    if not quiet:
        print(md)
    return report


def _single_interface(env_kwargs: dict) -> bool:
    sc = common.crash_env.as_scenario(env_kwargs["scenario"])
    return sc.n_interfaces == 1


def _per_env_constant(layout: common.Layout, c_per_env: np.ndarray):
    rows = np.stack([common.constant_damping(layout, c) for c in c_per_env])
    return lambda obs: rows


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
        lines.append(f"- policy mean peak is **{go['policy_vs_best_global_fixed_pct_lower']:.1f} % lower** than the best "
                     f"global fixed damping ({report['baselines']['best_global_damping_N_s_per_m']:.3g} N·s/m)")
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


def plot_crash(env_kwargs: dict, policy, path: Path, seed: int = 1) -> None:
    env = common.crash_env.TrainCollisionEnv(**env_kwargs)
    common.crash_env.plot_episode(env, lambda o: policy(o[None])[0], seed=seed, compare="passive", path=str(path))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", required=True, help="run folder (runs/<algo>/latest works)")
    p.add_argument("--episodes", type=int, default=100, help="random-speed episodes")
    p.add_argument("--seed", type=int, default=10_000, help="first env seed of the random-speed set")
    p.add_argument("--grid", type=float, nargs="*", default=None, help="speed grid, km/h (default every 2.5 km/h)")
    p.add_argument("--which", choices=("best", "final"), default="best", help="best-on-eval model or the final one")
    p.add_argument("--c-grid-size", type=int, default=C_GRID_SIZE, help="points of the fixed-damping log grid")
    p.add_argument("--threads", type=int, default=1, help="native threads per batch")
    p.add_argument("--out", default=None, help="output folder (default: the run folder)")
    p.add_argument("--no-plots", action="store_true")
    a = p.parse_args(argv)
    evaluate(a.run, a.episodes, a.seed, None if a.grid is None else np.asarray(a.grid), a.which,
             Path(a.out) if a.out else None, a.c_grid_size, not a.no_plots, a.threads)


if __name__ == "__main__":
    main()
