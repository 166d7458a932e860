"""Figures: the report's displacement / velocity / acceleration panels, and episode histories."""

from __future__ import annotations

from typing import Any

import numpy as np


def _plt():
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "ps"):
        try:
            matplotlib.use("Agg")
        except Exception:  # pragma: no cover - a backend already in use
            pass
    import matplotlib.pyplot as plt

    return plt


def carriage_labels(scenario) -> list[str]:
    """``train t carriage c`` labels, in the report's x1..xN order."""
    labels, count = [], {}
    for t in scenario.train_of:
        count[t] = count.get(t, 0) + 1
        labels.append(f"x{len(labels) + 1} (train {t + 1}, carriage {count[t]})")
    return labels


def plot_simulation(sim, path: str | None = None, title: str | None = None):
    """Draw the report's three panels for a :class:`~crash_env.Simulation`: displacement,
    velocity and acceleration against time, one labelled line per carriage."""
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8.0), sharex=True)
    labels = carriage_labels(sim.scenario)
    for q, ax, ylabel in zip(
        (sim.x, sim.v, sim.a), axes, ("displacement x (m)", "velocity v (m/s)", "acceleration a (m/s²)"), strict=True
    ):
        for i in range(q.shape[1]):
            ax.plot(sim.t, q[:, i], label=labels[i], lw=1.4)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time t (s)")
    fig.suptitle(title or f"{sim.scenario.name}: {sim.scenario.description}", fontsize=10)
    fig.tight_layout()
    if path:
        fig.savefig(path, dpi=90)
        plt.close(fig)
    return fig


def plot_episode(env, policy: Any = None, seed: int | None = None, options: dict | None = None,
                 path: str | None = None, compare: Any = None, labels: tuple[str, str] = ("policy", "passive")):
    """Run one episode (see :func:`crash_env.rollout`) and plot its time histories:
    deceleration per carriage (g), velocity, deflection as a fraction of stroke, damping.
    With ``compare`` (another policy, e.g. ``"passive"``) both runs are drawn, dashed for the
    second. Returns ``(figure, histories)``."""
    from .rollout import rollout

    plt = _plt()
    runs = [rollout(env, policy, seed=seed, options=options)]
    if compare is not None:
        runs.append(rollout(env, compare, seed=seed, options=options))
    sc = runs[0]["scenario"]
    g = sc.g
    strokes = np.asarray(sc.strokes)
    scale = np.where(np.isfinite(strokes), strokes, 1.0)
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 9.5), sharex=True)
    for r, (run, style) in enumerate(zip(runs, ("-", "--"), strict=False)):
        tag = labels[r] if len(runs) > 1 else ""
        t = run["t"]
        for i in range(run["v"].shape[1]):
            axes[0].plot(t, np.abs(run["a"][:, i]) / g, style, color=f"C{i}", label=f"{tag} carriage {i}".strip())
            axes[1].plot(t, run["v"][:, i], style, color=f"C{i}")
        for j in range(run["deflection"].shape[1]):
            axes[2].plot(t, run["deflection"][:, j] / scale[j], style, color=f"C{j}", label=f"{tag} interface {j}".strip())
            axes[3].semilogy(t, np.maximum(run["damping"][:, j], 1.0), style, color=f"C{j}")
    axes[0].set_ylabel("|deceleration| (g)")
    axes[1].set_ylabel("velocity (m/s)")
    axes[2].set_ylabel("deflection / stroke")
    axes[2].axhline(1.0, color="k", lw=0.8, ls=":")
    axes[3].set_ylabel("damping (N·s/m)")
    axes[3].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    axes[2].legend(fontsize=7, ncol=2)
    info = runs[0]["info"]
    head = f"{sc.name}: impact {info['impact_speed_kmh']:.1f} km/h, peak {info['peak_decel_g']:.2f} g"
    if len(runs) > 1:
        head += f" ({labels[0]}) vs {runs[1]['info']['peak_decel_g']:.2f} g ({labels[1]})"
    fig.suptitle(head, fontsize=10)
    fig.tight_layout()
    if path:
        fig.savefig(path, dpi=90)
        plt.close(fig)
    return fig, runs
