"""The plain simulator: open-loop runs of a scenario, returned as numpy time series."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _core
from .scenarios import as_scenario


@dataclass
class Simulation:
    """Time series of one simulation.

    ``t`` has shape ``(n,)``; ``x``, ``v``, ``a`` and ``brake`` ``(n, carriages)``; ``force``,
    ``deflection`` and ``damping`` ``(n, interfaces)``. ``a`` is the mean acceleration over the
    preceding sample interval (``Δv/Δt``). ``energy`` holds the ledger: ``kinetic``, ``spring``,
    ``damper``, ``friction``, ``brake``, ``plastic`` (crush elements) and ``balance_error``
    series (J) and ``initial`` (J).
    """

    scenario: _core.Scenario
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    force: np.ndarray
    deflection: np.ndarray
    damping: np.ndarray
    brake: np.ndarray
    #: Permanent crush of each interface's crush element, m ``(n, interfaces)`` (0 without one).
    crush: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    #: Absorber paths in interface order (``Interface.absorbers``), each ``(n, absorbers)``:
    #: ``force`` (N), ``draft_gear`` deflection (m), ``tube`` deflection (its crush stages', m), ``broken``
    #: (1 once sheared off) and ``work`` done on it so far (J); and ``stages`` ``(n, stages)``,
    #: each crush stage's deflection (m), the paths' in order (``Scenario.absorber_stages``).
    absorbers: dict[str, np.ndarray] = field(default_factory=dict)
    energy: dict[str, Any] = field(default_factory=dict)

    @property
    def g(self) -> float:
        return self.scenario.g

    def rest_time(self) -> float | None:
        """First time after which every carriage stays exactly at rest, s (None if never)."""
        moving = np.any(self.v != 0.0, axis=1)
        if moving[-1]:
            return None
        idx = np.nonzero(moving)[0]
        return 0.0 if len(idx) == 0 else float(self.t[idx[-1] + 1])

    def peak_decel(self) -> np.ndarray:
        """Peak |a| per carriage, m/s²."""
        return np.max(np.abs(self.a), axis=0)

    def relative_balance_error(self) -> float:
        """Largest |balance error| over the run as a fraction of the initial energy."""
        e0 = self.energy["initial"]
        return float(np.max(np.abs(self.energy["balance_error"])) / e0) if e0 > 0 else 0.0

    def summary(self) -> str:
        """A short text summary: peak deceleration per carriage, rest time, energy balance."""
        lines = [f"scenario {self.scenario.name or '(unnamed)'}: {len(self.t) - 1} samples to t = {self.t[-1]:.3f} s"]
        for i, p in enumerate(self.peak_decel()):
            lines.append(f"  carriage {i}: peak deceleration {p:8.3f} m/s^2 = {p / self.g:6.3f} g")
        rt = self.rest_time()
        lines.append("  rest: " + (f"all carriages at rest from t = {rt:.2f} s" if rt is not None else "not at rest by the end"))
        e = self.energy
        lines.append(
            f"  energy: initial {e['initial'] / 1e6:.4f} MJ; dissipated by dampers {e['damper'][-1] / 1e6:.4f}, "
            f"friction {e['friction'][-1] / 1e6:.4f}, brakes {e['brake'][-1] / 1e6:.4f} MJ; "
            f"balance error {self.relative_balance_error():.2e} of initial"
        )
        return "\n".join(lines)

    def to_csv(self, path: str) -> None:
        """Write the series as CSV (one column per carriage / interface quantity)."""
        n_car, n_if = self.x.shape[1], self.force.shape[1]
        cols = [self.t[:, None], self.x, self.v, self.a, self.force, self.deflection]
        names = ["t"]
        for q in ("x", "v", "a"):
            names += [f"{q}{i}" for i in range(n_car)]
        for q in ("force", "deflection"):
            names += [f"{q}{j}" for j in range(n_if)]
        # The plastic term only where crush elements dissipated something.
        plastic = ("plastic",) if np.any(np.asarray(self.energy.get("plastic", 0.0)) != 0.0) else ()
        for k in ("kinetic", "spring", "damper", "friction", "brake", *plastic, "balance_error"):
            cols.append(np.asarray(self.energy[k])[:, None])
            names.append(f"energy_{k}")
        np.savetxt(path, np.hstack(cols), delimiter=",", header=",".join(names), comments="")

    def plot(self, path: str | None = None, title: str | None = None):
        """The report's three panels; see :func:`crash_env.plot_simulation`."""
        from .plotting import plot_simulation

        return plot_simulation(self, path=path, title=title)


def _schedule(values: Any, cols: int, name: str) -> np.ndarray | None:
    if values is None:
        return None
    allowed = f"a number or an array of shape (steps, {cols}) or ({cols},)"
    try:
        a = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as e:
        raise _core.invalid("action", f"controls[{name!r}]", repr(values)[:60], allowed,
                            f"controls[{name!r}] must be {allowed}: {e}") from None
    if a.ndim == 0:
        a = np.full((1, cols), float(a))
    elif a.ndim == 1:
        a = a.reshape(1, -1) if a.shape[0] == cols else a.reshape(-1, 1)
    if a.ndim != 2 or a.shape[1] != cols:
        raise _core.invalid("action", f"controls[{name!r}]", str(np.shape(values)), allowed,
                            f"controls[{name!r}] must have shape (steps, {cols}) or ({cols},); got {np.shape(values)}")
    return np.ascontiguousarray(a)


def simulate(
    scenario: Any,
    duration: float = 20.0,
    controls: dict[str, Any] | None = None,
    sample_dt: float = 0.01,
) -> Simulation:
    """Simulate a scenario open-loop and return its time series.

    Args:
        scenario: preset name, scenario file, dict or :class:`Scenario`.
        duration: simulated time, s.
        controls: optional open-loop commands: ``{"damping": ..., "brake": ...}``. ``damping`` in
            N·s/m, one column per semi-active interface; ``brake`` in [0, 1], one column per train.
            A scalar or one row holds for the whole run; row ``k`` of a 2-D array applies from
            sample ``k`` on (the last row is held). Values are clipped to their ranges.
        sample_dt: sampling interval, s (a whole multiple of the scenario's substep).
    """
    sc = as_scenario(scenario)
    if controls is not None and not isinstance(controls, dict):
        raise _core.invalid("action", "controls", repr(controls)[:60], "a dict with keys 'damping', 'brake'")
    controls = dict(controls or {})
    unknown = set(controls) - {"damping", "brake"}
    if unknown:
        keys = sorted(map(repr, unknown))
        raise _core.invalid("action", "controls", ", ".join(keys), "keys 'damping', 'brake'",
                            f"controls: unknown keys [{', '.join(keys)}]; allowed: 'damping', 'brake'")
    damping = _schedule(controls.get("damping"), len(sc.semi_active_interfaces), "damping")
    brake = _schedule(controls.get("brake"), sc.n_trains, "brake")
    d = _core.simulate(sc, duration, sample_dt, damping, brake)
    return Simulation(scenario=sc, **d)
