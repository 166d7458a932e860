"""The physical lower bound on the peak deceleration of a two-train collision."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

import crash_env


def lower_bound_g(scenario: Any, impact_speed_kmh: float) -> float | None:
    """Ideal lower bound on the peak deceleration (g) of a two-train collision at closing speed
    ``impact_speed_kmh``, or ``None`` where none is derived (a barrier, more than two trains, an
    unlimited stroke).

    Exact for a **single interface** (one carriage per train, e.g. ``single-1v1``): masses m1, m2
    meet through an absorber of stroke ``s``; the relative motion (reduced mass μ = m1·m2/(m1+m2))
    must be stopped within ``s``, and the smallest peak force that does so is constant,
    ``F = μ·Δv²/(2·s)``. Each carriage feels F/m plus its resistance, so the peak is at least
    ``max(F/m1 + μk·g, F/m2 − μk·g)`` (Coulomb friction μk; 0 for Davis resistance, which only
    lowers the bound). For several carriages per train the same argument holds for the two trains'
    centres of mass (every carriage's deceleration bounds its train's mean): the stroke is the
    contact's plus each coupler's, weighted by the mass fraction it moves the centre of mass
    (behind it in the striking train, ahead of it in the struck train) — a valid but loose bound,
    since couplers cannot all spend their stroke at that force.

    Assumptions: continuous time (peak of the instantaneous deceleration; the env reports peaks
    of 10 ms means, which a controller could push a few % below this by loading the contact hard
    in the control step where impact happens), couplers unloaded at impact (true in damping
    mode, where the trains coast), forces well above friction; end-stop compliance is credited
    (each stop may be overrun by ``F/k_stop``).

    Strokes, end-stop stiffnesses, masses, μk and g come from the compiled scenario
    (``Scenario.compiled()``)."""
    sc = crash_env.as_scenario(scenario)
    cm = sc.compiled()
    if cm["has_barrier"] or sc.n_trains != 2:
        return None
    m = np.asarray(cm["mass"], dtype=float)
    train_of = np.asarray(cm["train_of"])
    strokes = np.asarray(cm["stroke"], dtype=float)
    k_stop = np.asarray(cm["end_stop_stiffness"], dtype=float)
    M1, M2 = m[train_of == 0].sum(), m[train_of == 1].sum()
    mu = M1 * M2 / (M1 + M2)
    fric = float(cm["mu_k"]) * float(cm["g"])
    dv = impact_speed_kmh / 3.6
    if dv <= 0:
        return 0.0
    # Stroke of the centre-of-mass approach, and end-stop compliance (m per N of force): the
    # contact in full, each coupler by the mass fraction of its train it moves.
    stroke = compliance = 0.0
    for j, kind in enumerate(cm["kind"]):
        if not np.isfinite(strokes[j]):
            return None
        if kind == "contact":
            frac = 1.0
        elif train_of[j] == 0:  # striking train: the carriages behind interface j
            frac = m[: j + 1].sum() / M1
        else:  # struck train: the carriages ahead of it
            frac = m[j + 1:].sum() / M2
        stroke += frac * strokes[j]
        compliance += frac / k_stop[j]
    # F·(1/M1 + 1/M2)·(stroke + F·compliance) = Δv²/2, solved for the contact force F.
    a, b, cc = compliance / mu, stroke / mu, -0.5 * dv**2
    force = (-b + np.sqrt(b * b - 4 * a * cc)) / (2 * a) if a > 0 else -cc / b
    peak = max(force / M1 + fric, force / M2 - fric)
    return float(peak / cm["g"])


def lower_bounds_g(scenario: Any, impact_speeds_kmh: Sequence[float]) -> np.ndarray | None:
    b = [lower_bound_g(scenario, v) for v in impact_speeds_kmh]
    return None if any(x is None for x in b) else np.asarray(b, dtype=float)


def bound_kind(scenario: Any) -> str:
    """How tight :func:`lower_bound_g` is for ``scenario``: exact for a single interface."""
    return "exact (single interface)" if crash_env.as_scenario(scenario).n_interfaces == 1 else "loose (centre of mass)"
