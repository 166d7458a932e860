"""Figures: the report's displacement / velocity / acceleration panels, and episode histories.

Carriages and interfaces are numbered from 0 as everywhere else in crash_env (``state()["x"][i]``
is carriage ``i``; interface ``j`` sits between carriages ``j`` and ``j + 1``; train 0 is the
striking train)."""

from __future__ import annotations

import re
from typing import Any

import numpy as np

#: The founding report the seed presets reproduce, cited by title beside its figure numbers.
REPORT_TITLE = "Mathematical Model and Simulation of a Train Accident"

#: Half-range of the zoomed acceleration panel of :func:`plot_simulation`, m/s².
ZOOM_ACCEL = 2.0


def pyplot():
    """``matplotlib.pyplot`` on a non-interactive backend (Agg unless a file backend is set).
    Matplotlib comes with the ``plot`` extra (``pip install crash_env[plot]``)."""
    try:
        import matplotlib
    except ModuleNotFoundError:
        raise ModuleNotFoundError("plots need matplotlib: pip install 'crash_env[plot]'") from None

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "ps"):
        try:
            matplotlib.use("Agg")
        except Exception:  # pragma: no cover - a backend already in use
            pass
    import matplotlib.pyplot as plt

    return plt


def carriage_labels(scenario) -> list[str]:
    """``carriage i (train t)`` labels, numbered from 0 like ``state()["x"][i]``."""
    return [f"carriage {i} (train {t})" for i, t in enumerate(scenario.train_of)]


def interface_labels(scenario) -> list[str]:
    """``interface j: <kind>`` labels: interface ``j`` joins carriages ``j`` and ``j + 1``; a
    coupler belongs to the train of carriage ``j`` (train 0 strikes); the last interface of a
    scenario with a barrier is the contact with the barrier."""
    labels = []
    train_of = list(scenario.train_of)
    for j, kind in enumerate(scenario.interface_kinds):
        if kind == "coupler":
            t = train_of[j]
            what = f"coupler, {'striking' if t == 0 else 'struck'} train" + ("" if scenario.n_trains <= 2 else f" {t}")
        elif j + 1 >= len(train_of):
            what = "contact with the barrier"
        else:
            what = "contact" if scenario.n_trains <= 2 else f"contact, trains {train_of[j]}-{train_of[j + 1]}"
        labels.append(f"interface {j}: {what}")
    return labels


def _title(scenario) -> str:
    """``name: description``, with a report figure number spelt out as the report's figure."""
    desc = scenario.description or ""
    m = re.match(r"report (Fig\. [0-9\-–]+): (.*)", desc)
    if m:
        fig = m.group(1).replace("-", "–")
        return f"{scenario.name}: {m.group(2)}\n({fig} of the founding report, “{REPORT_TITLE}”)"
    return f"{scenario.name}: {desc}" if desc else scenario.name


def _friction_decel(scenario) -> float:
    """Kinetic friction deceleration μk·g (m/s²), 0 without Coulomb friction."""
    try:
        mu_k = float(scenario.to_dict().get("resistance", {}).get("mu_k", 0.05))
    except Exception:  # pragma: no cover - a scenario without a dict form
        return 0.0
    return mu_k * scenario.g


def plot_simulation(sim, path: str | None = None, title: str | None = None):
    """Draw the report's three panels for a :class:`~crash_env.Simulation` (displacement,
    velocity and acceleration against time, one labelled line per carriage) and a fourth: the
    acceleration zoomed to ±2 m/s², where the kinetic-friction plateau −μk·g (dotted) shows."""
    plt = pyplot()
    fig, axes = plt.subplots(4, 1, figsize=(8.0, 9.6), sharex=True, layout="constrained",
                             gridspec_kw={"height_ratios": [1, 1, 1, 0.8]})
    labels = carriage_labels(sim.scenario)
    n = sim.x.shape[1]
    styles = ["-", "--", "-.", ":"]
    for q, ax, ylabel in zip(
        (sim.x, sim.v, sim.a, sim.a), axes,
        ("displacement x (m)", "velocity v (m/s)", "acceleration a (m/s²)", f"a, zoom ±{ZOOM_ACCEL:g} (m/s²)"),
        strict=True,
    ):
        for i in range(n):
            ax.plot(sim.t, q[:, i], styles[(i // 10) % 4], color=f"C{i % 10}", label=labels[i], lw=1.4)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    zoom = axes[3]
    zoom.set_ylim(-ZOOM_ACCEL, ZOOM_ACCEL)
    fric = _friction_decel(sim.scenario)
    if fric > 0:
        zoom.axhline(-fric, color="k", lw=0.9, ls=":", label=f"−μk·g = −{fric:.2f} m/s²")
        zoom.legend(handles=zoom.get_lines()[-1:], loc="lower right", fontsize=8)
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside lower center", ncol=min(n, 4), fontsize=8)
    axes[-1].set_xlabel("time t (s)")
    fig.suptitle(title or _title(sim.scenario), fontsize=10)
    if path:
        fig.savefig(path, dpi=90)
        plt.close(fig)
    return fig


def plot_episode(env, policy: Any = None, seed: int | None = None, options: dict | None = None,
                 path: str | None = None, compare: Any = None, labels: tuple[str, str] = ("policy", "passive"),
                 vecnormalize: Any = None, compare_vecnormalize: Any = None):
    """Run one episode (see :func:`crash_env.rollout`) and plot its time histories:
    deceleration per carriage (g), velocity, deflection as a fraction of stroke, damping.
    With ``compare`` (another policy, e.g. ``"passive"``) both runs are drawn, dashed for the
    second. ``policy``/``compare`` take what :func:`crash_env.rollout` takes;
    ``vecnormalize``/``compare_vecnormalize`` are their models' normalisation statistics.
    Returns ``(figure, histories)``."""
    from .rollout import rollout

    plt = pyplot()
    from matplotlib.lines import Line2D

    # A model trained under VecNormalize needs its statistics: see rollout.
    runs = [rollout(env, policy, seed=seed, options=options, vecnormalize=vecnormalize)]
    if compare is not None:
        runs.append(rollout(env, compare, seed=seed, options=options, vecnormalize=compare_vecnormalize))
    sc = runs[0]["scenario"]
    g = sc.g
    strokes = np.asarray(sc.strokes)
    scale = np.where(np.isfinite(strokes), strokes, 1.0)
    cars, ifaces = carriage_labels(sc), interface_labels(sc)
    fig, axes = plt.subplots(4, 1, figsize=(10.0, 9.5), sharex=True, layout="constrained")
    for r, (run, style) in enumerate(zip(runs, ("-", "--"), strict=False)):
        t = run["t"]
        for i in range(run["v"].shape[1]):
            label = cars[i] if r == 0 else None
            axes[0].plot(t, np.abs(run["a"][:, i]) / g, style, color=f"C{i % 10}", label=label)
            axes[1].plot(t, run["v"][:, i], style, color=f"C{i % 10}", label=label)
        for j in range(run["deflection"].shape[1]):
            label = ifaces[j] if r == 0 else None
            axes[2].plot(t, run["deflection"][:, j] / scale[j], style, color=f"C{j % 10}", label=label)
            axes[3].semilogy(t, np.maximum(run["damping"][:, j], 1.0), style, color=f"C{j % 10}", label=label)
    axes[0].set_ylabel("|deceleration| (g)")
    axes[1].set_ylabel("velocity (m/s)")
    axes[2].set_ylabel("deflection / stroke\n(negative: open gap\nbefore impact)")
    axes[2].axhline(1.0, color="k", lw=0.8, ls=":")
    axes[2].axhline(0.0, color="k", lw=0.6, ls="-", alpha=0.4)
    note = ("+: compressed; −: the open gap before impact at a contact, extension at a coupler; "
            "dotted: full stroke (end stop beyond)")
    unlimited = [j for j in range(len(strokes)) if not np.isfinite(strokes[j])]
    if unlimited:
        note += f"; interface(s) {', '.join(map(str, unlimited))} have no stroke limit: deflection in m"
    axes[2].set_title(note, fontsize=8, loc="left")
    axes[3].set_ylabel("damping (N·s/m)")
    axes[3].set_title("per interface, colours as in the deflection panel", fontsize=8, loc="left")
    axes[3].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    style_handles = []
    if len(runs) > 1:
        style_handles = [Line2D([], [], color="0.3", ls=s, label=lab) for s, lab in zip(("-", "--"), labels, strict=True)]
    for ax in (axes[0], axes[2]):
        handles, names = ax.get_legend_handles_labels()
        ax.legend(handles + style_handles, names + [h.get_label() for h in style_handles],
                  loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)
    info = runs[0]["info"]
    head = f"{sc.name}: impact {info['impact_speed_kmh']:.1f} km/h, peak {info['peak_decel_g']:.2f} g"
    if len(runs) > 1:
        head += f" ({labels[0]}, solid) vs {runs[1]['info']['peak_decel_g']:.2f} g ({labels[1]}, dashed)"
    fig.suptitle(head, fontsize=10)
    if path:
        fig.savefig(path, dpi=90)
        plt.close(fig)
    return fig, runs
