"""Crashworthiness report of a scenario: decelerations per carriage, crush and energy per element.

``report(scenario_or_sim)`` runs a scenario (or takes a :class:`~crash_env.Simulation`) and
returns a :class:`CrashReport`; ``python -m crash_env.crashworthiness PRESET`` prints it as
Markdown. The definitions (also in ``docs/crashworthiness.md``):

* **Impact window** ``[t0, t1]``. A sampled interface force is the force of the last substep
  before its sample, so it acts over the preceding interval. ``t0`` is the sample just before the
  first sample at which any contact force (between trains, or at the barrier) is positive: the
  start of the interval in which the first contact began. ``t1`` is the last sample at which any
  contact force is positive: after it every contact force is zero until the end of the run (the
  impact has ended "for good" within the run). If a contact force is still positive at the last
  sample the impact has not ended; ``t1`` is then the end of the run and ``impact_ended`` is False.
* **Mean deceleration** of carriage ``i``: its speed change over the impact window divided by the
  window, ``(v_i(t0) - v_i(t1)) / (t1 - t0)``, positive when the carriage slows in the direction
  of travel (+x); a struck carriage pushed forward has a negative one. The 5 g criterion (EN 15227
  judges the mean longitudinal deceleration in the survival spaces against 5 g in its scenarios 1
  and 2, 7.5 g in scenario 3) compares its magnitude with ``limit_g`` (by default the limit of the
  scenario, ``SCENARIO_LIMITS_G``): pass iff ``|mean| <= limit_g * g``.
* **Peak deceleration**: the largest ``|a|`` over the run, where ``a`` is the simulator's mean
  acceleration over each sample interval (``Δv / sample_dt``); it therefore depends on
  ``sample_dt`` (the default is the scenario's substep, the finest there is).
* **Energy absorbed** by interface ``j``: ``∫ F_j dδ_j`` over the run, summed with the scheme's own
  rule, ``Σ_k F_k (δ_k - δ_{k-2}) / 2`` (the force of a substep times the deflection rate at the
  substep's mid velocities, as the ledger charges it); with ``sample_dt`` equal to the substep it
  matches the energy ledger. With a coarser ``sample_dt`` the trapezoid rule is used instead (an
  approximation). It counts everything the interface took: crush, springs, end stops, dampers.
* **Plastic part** of a crush element: the work done on the crush element itself (its own force,
  recomputed from the sampled deflection and permanent crush as the core computes it, with the
  rule above) minus the elastic energy it still holds at the end, which is how the ledger defines
  ``plastic``; summed over the elements it matches the ledger's ``plastic`` when ``sample_dt`` is
  the substep. With a coarser ``sample_dt``: ``∫ F_curve(δ) dp`` over the permanent crush ``p``
  (trapezoid rule). The rest, ``absorbed - plastic``, is elastic energy still held and end-stop,
  spring or damper work.
* **Crush used**: the final permanent crush and the largest deflection of each crush element,
  against its interface's stroke (its maximum crush, beyond which the end stop acts; unlimited if
  the interface has no stroke), and the margin left, stroke minus largest deflection (negative:
  the end stop engaged, listed as end-stop contact).
* **Vehicles and survival space.** A scenario groups a train's lumped masses into vehicles
  (carbodies; without ``vehicles`` every mass is one). A vehicle's survival-space velocity is the
  centre-of-mass velocity of its masses, those its scenario marks as ``crush_zone`` left out;
  its **survival-space deceleration** is the mean deceleration of that velocity over the impact
  window, and its peak the largest ``|Δv/Δt|`` of it over a sample interval. The limit is judged
  per vehicle of the assessed trains: the scenario passes iff every assessed vehicle does. The
  links inside a vehicle are its structure (kind ``structure``); one whose deflection leaves the
  structure's elastic range (``±`` its range) is flagged.
* **Absorbers** (the paths of an interface's absorber stack): per path the stroke used (its draft
  gear's plus its crush stages' deflection, largest over the run) against its usable stroke
  (``Scenario.absorber_strokes``: past it the path is a solid block), the margin left, whether it
  was used up or sheared off, its peak force, and its energy per stage: the work on its draft gear
  and on its crush stages (``tube``: its tube, or its stages in series together; trapezoid rule
  over the samples) and the path's total work as the core sums it; per crush stage
  (``AbsorberResult.stages``, a table of its own for paths of several stages in series) its stroke,
  largest deflection, margin and work.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from . import _core
from .scenarios import as_scenario
from .simulate import Simulation, simulate

#: EN 15227's limit on the mean longitudinal deceleration in the survival spaces, g, for its
#: scenarios 1 and 2: the report's limit for a scenario not in ``SCENARIO_LIMITS_G``.
LIMIT_G = 5.0
#: The limit that applies to each EN 15227 preset, g: 5 g in scenarios 1 and 2, 7.5 g in
#: scenario 3 (see docs/crashworthiness.md for the sources and assumptions).
SCENARIO_LIMITS_G = {
    "en15227-s1-units-36": 5.0,
    "en15227-s1-semiactive-36": 5.0,
    "en15227-s2-wagon-36": 5.0,
    "en15227-s3-obstacle-110": 7.5,
}
#: Fewest sample intervals an impact window must span when sampled more coarsely than the
#: substep: coarser sampling cannot resolve the impact (it may even fall between two samples).
MIN_WINDOW_SAMPLES = 10
#: The report's working arrays at their peak, in simulations' worth of memory: the series, and
#: the temporaries of the window, peaks and energy integrals (each at most one series' worth).
REPORT_COPIES = 2
#: Longest run of the automatic duration, s (doubled from 1 s until the impact has ended).
MAX_AUTO_DURATION = 16.0


def cfc_filter(x: Any, dt: float, cfc: float = 60.0) -> np.ndarray:
    """Channel-frequency-class low-pass filter of SAE J211-1 / ISO 6487 (its Appendix C
    algorithm): a 2-pole Butterworth filter run forwards and then backwards (4 poles, no phase
    shift), corner ``2.0775 * cfc`` Hz prewarped, so the gain is 1 at 0 Hz and 1/sqrt(2) (−3 dB) at
    ``1.6667 * cfc`` Hz (CFC 60: 100 Hz). Filters each column of ``x`` sampled every ``dt`` s;
    each pass starts from rest at its first value (a constant passes unchanged).

    Raises:
        ValueError: ``cfc`` not a finite number > 0, or ``dt`` too coarse for it (the prewarped
            corner must lie below the Nyquist frequency: ``dt < 1 / (4.155 * cfc)``).
    """
    cfc = float(cfc)
    if not (math.isfinite(cfc) and cfc > 0.0):
        raise ValueError(f"cfc: {cfc!r}: must be a finite number > 0 (Hz, e.g. 60)")
    half = math.pi * cfc * 2.0775 * float(dt)
    if not 0.0 < half < 0.5 * math.pi:
        raise ValueError(f"cfc: {cfc:g} needs a sample interval below {1.0 / (4.155 * cfc):.4g} s; "
                         f"got {dt!r} s")
    wa = math.tan(half)
    den = 1.0 + math.sqrt(2.0) * wa + wa * wa
    a0 = wa * wa / den
    a1, a2 = 2.0 * a0, a0
    b1 = -2.0 * (wa * wa - 1.0) / den
    b2 = (-1.0 + math.sqrt(2.0) * wa - wa * wa) / den

    def one_pass(u: np.ndarray) -> np.ndarray:
        y = np.empty_like(u)
        x1 = x2 = y1 = y2 = u[0]
        for k in range(len(u)):
            yk = a0 * u[k] + a1 * x1 + a2 * x2 + b1 * y1 + b2 * y2
            x2, x1, y2, y1 = x1, u[k], y1, yk
            y[k] = yk
        return y

    arr = np.asarray(x, dtype=float)
    if arr.shape[0] == 0:
        return arr.copy()
    return one_pass(one_pass(arr)[::-1])[::-1].copy()


@dataclass
class CarriageResult:
    """One carriage (index as in the simulator: rear of the striking train first)."""

    index: int
    train: int
    mass: float
    #: Velocity at the start and at the end of the impact window, m/s.
    v_start: float
    v_end: float
    #: Largest |a| over the run, g, and when, s.
    peak_decel_g: float
    peak_time: float
    #: ``(v_start - v_end) / (t1 - t0) / g`` (signed: positive = slowing down), g.
    mean_decel_g: float
    #: Judged against the limit (False for partners such as wagons and obstacles).
    assessed: bool
    #: ``|mean_decel_g| <= limit_g`` (None when not assessed).
    passes: bool | None


@dataclass
class VehicleResult:
    """One vehicle (carbody): its masses and the deceleration of its survival space."""

    index: int
    train: int
    #: Carriage (lumped-mass) indices of the vehicle, and those of its survival space.
    masses: list[int]
    survival: list[int]
    #: Mass of the survival space, kg.
    mass: float
    #: Survival-space (centre-of-mass) velocity at the start and the end of the window, m/s.
    v_start: float
    v_end: float
    peak_decel_g: float
    peak_time: float
    mean_decel_g: float
    assessed: bool
    passes: bool | None


@dataclass
class ElementResult:
    """One interface (between carriages ``interface`` and ``interface + 1``, or at the barrier)."""

    interface: int
    kind: str  # "coupler", "contact" or "barrier"
    crush: bool
    #: Stroke (the crush element's maximum crush), m; ``inf`` if unlimited.
    stroke: float
    final_crush: float
    max_deflection: float
    #: Largest deflection beyond the stroke (the end stop engaged).
    end_stop: bool
    peak_force: float
    #: ``∫ F dδ`` over the run, J, and its plastic part (crush elements; 0 otherwise), J.
    absorbed: float
    plastic: float
    #: A structure link's elastic range, m (``inf`` for other interfaces), and whether its
    #: deflection left ``±`` that range during the run.
    elastic_range: float = math.inf
    beyond_elastic: bool = False


@dataclass
class StageResult:
    """One crush stage of an absorber path (its ``tube``, or one of its ``stages`` in series)."""

    #: Its name ("" for a tube) and stroke, m (``inf``: unlimited).
    name: str
    stroke: float
    #: Largest deflection (its crush plus its share of the path's elastic part), m, and the work
    #: on it (trapezoid rule over the samples), J.
    used: float
    work: float


@dataclass
class AbsorberResult:
    """One absorber path of an interface's stack (``Interface.absorbers``)."""

    interface: int
    #: Its index among the scenario's absorber paths (interface order), and its name.
    index: int
    name: str
    #: Engagement gap and usable stroke from engagement, m (``inf``: unlimited).
    gap: float
    stroke: float
    #: Largest stroke used (draft gear plus crush stages' deflection), m, and whether it passed the
    #: stroke (the path then a solid block).
    used: float
    used_up: bool
    peak_force: float
    #: Time it sheared off, s (None: it did not).
    sheared_at: float | None
    #: Work on its draft gear and on its crush stages together (its tube or its stages; trapezoid
    #: rule over the samples), and the path's total work as the core sums it, J.
    draft_gear: float
    tube: float
    work: float
    #: Its crush stages one by one (one for a tube), in the order the path lists them.
    stages: list[StageResult] = field(default_factory=list)


@dataclass
class CrashReport:
    scenario: str
    duration: float
    sample_dt: float
    g: float
    limit_g: float
    #: Impact window, s, and whether every contact force was back at zero by the end of the run.
    t0: float
    t1: float
    impact_ended: bool
    carriages: list[CarriageResult] = field(default_factory=list)
    elements: list[ElementResult] = field(default_factory=list)
    vehicles: list[VehicleResult] = field(default_factory=list)
    #: Ledger at the end of the run, J: initial, kinetic, spring, damper, friction, brake, plastic.
    energy: dict[str, float] = field(default_factory=dict)
    #: The channel frequency class the peaks were filtered with (None: unfiltered).
    cfc: float | None = None
    absorbers: list[AbsorberResult] = field(default_factory=list)

    @property
    def absorbers_used_up(self) -> list[int]:
        """The absorber paths whose stroke was used up (past their ``stroke``)."""
        return [a.index for a in self.absorbers if a.used_up]

    @property
    def passes(self) -> bool:
        """The mean-deceleration criterion over the survival space of every assessed vehicle."""
        return all(v.passes for v in self.vehicles if v.assessed)

    @property
    def worst_mean_decel_g(self) -> float:
        """The largest |survival-space deceleration| of an assessed vehicle, g."""
        assessed = [abs(v.mean_decel_g) for v in self.vehicles if v.assessed]
        return max(assessed) if assessed else 0.0

    @property
    def end_stop_contact(self) -> list[int]:
        """The interfaces whose deflection went past their stroke (their end stop engaged)."""
        return [el.interface for el in self.elements if el.end_stop]

    def energy_check(self) -> float:
        """``(Σ absorbed + friction + brake + kinetic − initial) / initial`` (0 when it adds up)."""
        e = self.energy
        total = sum(el.absorbed for el in self.elements) + e["friction"] + e["brake"] + e["kinetic"]
        return (total - e["initial"]) / e["initial"] if e["initial"] > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["passes"] = self.passes
        d["end_stop_contact"] = self.end_stop_contact
        d["absorbers_used_up"] = self.absorbers_used_up
        return d

    def to_markdown(self) -> str:
        def mj(x: float) -> str:
            return f"{x * 1e-6:.4f}" if abs(x) >= 5e-11 else "0.0000"

        lines = [
            f"**{self.scenario}** — impact from {self.t0 * 1e3:.1f} ms to {self.t1 * 1e3:.1f} ms"
            + ("" if self.impact_ended else " (not ended by the end of the run)")
            + f"; {self.duration:g} s simulated, sampled every {self.sample_dt * 1e3:g} ms"
            + ("; peaks unfiltered" if self.cfc is None else f"; peaks filtered at CFC {self.cfc:g}"),
            "",
            "| vehicle | train | masses (survival space) | mass (t) | v at t0 → t1 (m/s) | peak decel. (g) "
            f"| at (ms) | survival-space decel. (g) | ≤ {self.limit_g:g} g |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for v in self.vehicles:
            verdict = ("pass" if v.passes else "**FAIL**") if v.assessed else "not assessed"
            span = f"{v.masses[0]}–{v.masses[-1]}" if len(v.masses) > 1 else f"{v.masses[0]}"
            if v.survival != v.masses:
                span += " (" + ", ".join(str(i) for i in v.survival) + ")"
            lines.append(
                f"| {v.index} | {v.train} | {span} | {v.mass / 1e3:.2f} | {v.v_start:.3f} → {v.v_end:.3f} "
                f"| {v.peak_decel_g:.2f} | {v.peak_time * 1e3:.1f} | {v.mean_decel_g:.2f} | {verdict} |"
            )
        lines += [
            "",
            "| mass | train | vehicle | mass (t) | v at t0 → t1 (m/s) | peak decel. (g) | at (ms) "
            "| mean decel. (g) |",
            "|---|---|---|---|---|---|---|---|",
        ]
        vehicle_of = {i: v.index for v in self.vehicles for i in v.masses}
        for c in self.carriages:
            lines.append(
                f"| {c.index} | {c.train} | {vehicle_of.get(c.index, '')} | {c.mass / 1e3:.2f} "
                f"| {c.v_start:.3f} → {c.v_end:.3f} | {c.peak_decel_g:.2f} | {c.peak_time * 1e3:.1f} "
                f"| {c.mean_decel_g:.2f} |"
            )
        lines += [
            "",
            "| interface | kind | peak force (MN) | final crush (m) | largest deflection (m) | stroke (m) "
            "| margin (m) | absorbed (MJ) | plastic (MJ) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for el in self.elements:
            stroke = "unlimited" if math.isinf(el.stroke) else f"{el.stroke:.3f}"
            margin = "—" if math.isinf(el.stroke) else f"{el.stroke - el.max_deflection:.4f}"
            crush = f"{el.final_crush:.4f}" if el.crush else "—"
            plastic = mj(el.plastic) if el.crush else "—"
            stop = " (end stop)" if el.end_stop else ""
            stop += " (beyond elastic range)" if el.beyond_elastic else ""
            lines.append(
                f"| {el.interface} | {el.kind}{' (crush)' if el.crush else ''} | {el.peak_force / 1e6:.3f} "
                f"| {crush} | {el.max_deflection:.4f}{stop} | {stroke} | {margin} | {mj(el.absorbed)} | {plastic} |"
            )
        if self.absorbers:
            lines += [
                "",
                "| interface | absorber | engages at (m) | stroke (m) | used (m) | margin (m) | peak force (MN) "
                "| sheared off at (ms) | draft gear (MJ) | tube (MJ) | total (MJ) |",
                "|---|---|---|---|---|---|---|---|---|---|---|",
            ]
            for a in self.absorbers:
                stroke = "unlimited" if math.isinf(a.stroke) else f"{a.stroke:.3f}"
                margin = "—" if math.isinf(a.stroke) else f"{a.stroke - a.used:.3f}"
                used = f"{a.used:.3f}" + (" (used up)" if a.used_up else "")
                sheared = "—" if a.sheared_at is None else f"{a.sheared_at * 1e3:.1f}"
                lines.append(
                    f"| {a.interface} | {a.index}: {a.name or '(unnamed)'} | {a.gap:.3f} | {stroke} | {used} "
                    f"| {margin} | {a.peak_force / 1e6:.3f} | {sheared} | {mj(a.draft_gear)} | {mj(a.tube)} "
                    f"| {mj(a.work)} |"
                )
        series = [a for a in self.absorbers if len(a.stages) > 1]
        if series:
            lines += [
                "",
                "| interface | absorber | stage in series | stroke (m) | used (m) | margin (m) | energy (MJ) |",
                "|---|---|---|---|---|---|---|",
            ]
            for a in series:
                for k, st in enumerate(a.stages):
                    stroke = "unlimited" if math.isinf(st.stroke) else f"{st.stroke:.3f}"
                    margin = "—" if math.isinf(st.stroke) else f"{st.stroke - st.used:.3f}"
                    lines.append(f"| {a.interface} | {a.index}: {a.name or '(unnamed)'} | {k}: {st.name or '(unnamed)'} "
                                 f"| {stroke} | {st.used:.3f} | {margin} | {mj(st.work)} |")
        e = self.energy
        absorbed = sum(el.absorbed for el in self.elements)
        lines += [
            "",
            f"Energy at {self.duration:g} s: initial {mj(e['initial'])} MJ = absorbed by the elements "
            f"{mj(absorbed)} (plastic {mj(sum(el.plastic for el in self.elements))}"
            + (f", absorber paths' work {mj(sum(a.work for a in self.absorbers))}" if self.absorbers else "")
            + "; ledger "
            f"plastic {mj(e['plastic'])}, damper {mj(e['damper'])}, spring {mj(e['spring'])}) "
            f"+ friction {mj(e['friction'])} + brakes {mj(e['brake'])} + kinetic "
            f"{mj(e['kinetic'])} MJ (sum off by {self.energy_check():.1e} of initial).",
            "",
            f"Verdict: worst survival-space deceleration of an assessed vehicle {self.worst_mean_decel_g:.2f} g"
            f" against {self.limit_g:g} g — "
            + (f"**pass** (≤ {self.limit_g:g} g)" if self.passes else f"**FAIL** (> {self.limit_g:g} g)"),
            "",
            ("End-stop contact: none (every stroke has margin left)." if not self.end_stop_contact else
             "End-stop contact: **yes**, at interface " + ", ".join(str(j) for j in self.end_stop_contact)
             + " (a stroke used up; the end stop's stiffness and damper then carry the force)."),
        ]
        if self.absorbers:
            lines += ["", "Absorbers used up: none (every absorber has stroke left)." if not self.absorbers_used_up
                      else "Absorbers used up: **yes**, absorber " + ", ".join(map(str, self.absorbers_used_up))
                      + " (past its stroke)."]
        return "\n".join(lines)


def _vehicles(d: dict) -> list[tuple[int, list[int], list[int], dict | None]]:
    """(train, carriage indices, survival-space indices, structure dict) per vehicle, in chain
    order, from a scenario's dict: its ``vehicles``, else every carriage one vehicle."""
    out = []
    i = 0
    for ti, t in enumerate(d["trains"]):
        groups = t.get("vehicles") or [{"masses": 1} for _ in t["carriages"]]
        for g in groups:
            idx = list(range(i, i + int(g["masses"])))
            zone = {idx[k] for k in g.get("crush_zone") or []}
            out.append((ti, idx, [j for j in idx if j not in zone], g.get("structure")))
            i += int(g["masses"])
    return out


def _interfaces(sc) -> list[tuple[str, dict | None, float]]:
    """(kind, crush dict or None, elastic range) per interface, from the scenario's own
    description; kind is "structure" inside a vehicle, else "coupler", "contact" or "barrier"."""
    d = sc.to_dict()
    train_of = sc.train_of
    structure = {}
    for _, idx, _, st in _vehicles(d):
        for j in idx[:-1]:
            structure[j] = st or {}
    out: list[tuple[str, dict | None, float]] = []
    for j in range(sc.n_interfaces):
        if sc.has_barrier and j == sc.n_interfaces - 1:
            out.append(("barrier", (d.get("barrier") or {}).get("crush"), math.inf))
        elif j in structure:
            st = structure[j]
            cr = st.get("crush")
            rng = float(st.get("stroke", math.inf))
            if cr and cr.get("tension_force") is not None:
                rng = min(rng, float(cr["tension_force"]) / float(cr["unloading_stiffness"]))
            out.append(("structure", cr, rng))
        elif train_of[j] == train_of[j + 1]:
            out.append(("coupler", (d["trains"][train_of[j]].get("coupler") or {}).get("crush"), math.inf))
        else:
            out.append(("contact", (d.get("contact") or {}).get("crush"), math.inf))
    return out


def _absorber_specs(sc) -> list[tuple[int, dict]]:
    """(interface, absorber dict) of every absorber path, in the core's order (interface order,
    then each interface's list)."""
    d = sc.to_dict()
    specs = {}
    for _, idx, _, st in _vehicles(d):
        for j in idx[:-1]:
            specs[j] = st or {}
    train_of = sc.train_of
    out = []
    for j in range(sc.n_interfaces):
        if sc.has_barrier and j == sc.n_interfaces - 1:
            spec = d.get("barrier") or {}
        elif j in specs:
            spec = specs[j]
        elif train_of[j] == train_of[j + 1]:
            spec = d["trains"][train_of[j]].get("coupler") or {}
        else:
            spec = d.get("contact") or {}
        out += [(j, a) for a in spec.get("absorbers") or []]
    return out


def _trapezoid(f: np.ndarray, x: np.ndarray) -> float:
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(x))) if len(f) > 1 else 0.0


def _assessed_trains(sc) -> set[int]:
    """The striking train and every train made of the same carriages (an identical unit)."""
    d = sc.to_dict()

    def key(t: dict) -> list[tuple[float, float]]:
        return [(c["mass"], c.get("length", 25.0)) for c in t["carriages"]]

    first = key(d["trains"][0])
    return {i for i, t in enumerate(d["trains"]) if key(t) == first}


def _positive(field: str, x: Any, allowed: str) -> float:
    """``x`` as a float if it is a finite real number > 0 (not a bool or text), else the core's
    ``EnvConfigError`` naming ``field``."""
    ok = isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))
    try:
        v = float(x) if ok else math.nan
    except OverflowError:
        v = math.inf
    if not (math.isfinite(v) and v > 0.0):
        raise _core.invalid("config", field, repr(x)[:60], allowed)
    return v


def _assessed(sc, assess_trains: Any) -> set[int]:
    """The trains judged: the default (see :func:`_assessed_trains`), or the given train indices,
    each an integer in ``[0, n_trains)``, at least one."""
    if assess_trains is None:
        return _assessed_trains(sc)
    n = sc.n_trains
    allowed = f"must be None or a non-empty list of train indices, integers >= 0 and < {n}"
    bad = _core.invalid("config", "assess_trains", repr(assess_trains)[:60], allowed)
    if isinstance(assess_trains, (str, bytes, dict)) or not hasattr(assess_trains, "__iter__"):
        raise bad
    out = set()
    for i in list(assess_trains):
        if not isinstance(i, (int, np.integer)) or isinstance(i, (bool, np.bool_)) or not 0 <= i < n:
            raise bad
        out.add(int(i))
    if not out:
        raise bad
    return out


def _absorbed(force: np.ndarray, delta: np.ndarray, scheme_rule: bool) -> np.ndarray:
    """``∫ F dδ`` per column of ``(n, m)`` series (see the module docstring for the two rules)."""
    if len(force) < 2:
        return np.zeros(force.shape[1])
    d = np.diff(delta, axis=0)
    if scheme_rule:
        prev = np.vstack([np.zeros((1, d.shape[1])), d[:-1]])
        return np.sum(force[1:] * 0.5 * (d + prev), axis=0)
    return np.sum(0.5 * (force[1:] + force[:-1]) * d, axis=0)


def _plastic(cr: dict, delta: np.ndarray, crush: np.ndarray, scheme_rule: bool) -> float:
    """Plastic work of one crush element, J (see the module docstring)."""
    curve = np.asarray(cr["curve"], dtype=float)
    k_u = float(cr["unloading_stiffness"])
    if len(delta) < 2:
        return 0.0
    if not scheme_rule:
        fc = np.interp(delta, curve[:, 0], curve[:, 1])
        return float(np.sum(0.5 * (fc[1:] + fc[:-1]) * np.diff(crush)))
    # The element's force in substep k from the state at its start (deflection and crush of
    # sample k - 1), as the core computes it; its work at the mid velocities, minus what it holds.
    f_t = cr.get("tension_force")

    def force(d: np.ndarray, p: np.ndarray) -> np.ndarray:
        # The core's crush force (compression only, or bilateral with a tension force).
        trial = k_u * (d - p)
        if f_t is None:
            fc = np.interp(d, curve[:, 0], curve[:, 1])
            return np.where(trial > fc, fc, np.maximum(trial, 0.0))
        fc = np.interp(d - np.minimum(p, 0.0), curve[:, 0], curve[:, 1])
        return np.where(trial > fc, fc, np.maximum(trial, -float(f_t)))

    f = force(delta[:-1], crush[:-1])
    dd = np.diff(delta)
    prev = np.concatenate([[0.0], dd[:-1]])
    work = float(np.sum(f * 0.5 * (dd + prev)))
    held = float(force(delta[-1:], crush[-1:])[0])
    return work - 0.5 * held * held / k_u


def report(
    scenario_or_sim: Any,
    duration: float | None = None,
    sample_dt: float | None = None,
    limit_g: float | None = None,
    assess_trains: Any = None,
    cfc: float | None = None,
) -> CrashReport:
    """The crashworthiness report of a scenario (see the module docstring for every definition).

    Args:
        scenario_or_sim: a preset name, scenario file, dict or :class:`Scenario` (simulated here),
            or a :class:`Simulation` (used as it is; ``duration`` and ``sample_dt`` are then ignored).
        duration: simulated time, s. ``None``: 1 s, doubled (up to 16 s) until every contact force
            is back at zero by the end of the run.
        sample_dt: sampling interval, s; ``None``: the scenario's substep (energies then match the
            ledger; see the docstring). A coarser one must resolve the impact: its window must
            span at least ``MIN_WINDOW_SAMPLES`` samples, else ``EnvConfigError`` (an impact
            between two samples would otherwise pass with 0 g).
        limit_g: the mean-deceleration limit, g, a finite number > 0; ``None``: the limit that
            applies to the scenario (``SCENARIO_LIMITS_G`` by its name: 5 g in EN 15227's scenarios
            1 and 2, 7.5 g in scenario 3), else ``LIMIT_G`` (5 g).
        assess_trains: trains whose carriages are judged (at least one; integers in
            ``[0, n_trains)``); ``None``: the striking train and every identical unit (wagons and
            obstacles are listed but not judged).
        cfc: ``None`` (default): peaks of the unfiltered accelerations; a channel frequency class
            (60 for EN 15227's accelerations): peaks after :func:`cfc_filter` of that class. Means
            are unchanged by it.

    Bad arguments raise ``EnvConfigError`` (a ``ValueError``) naming the field and its range.
    The run is admitted under the memory limit with room for the report's own arrays
    (``REPORT_COPIES`` simulations' worth), before it starts.
    """
    if limit_g is not None:
        limit_g = _positive("limit_g", limit_g, "must be a finite number > 0 (g)")
    if isinstance(scenario_or_sim, Simulation):
        sim = scenario_or_sim
    else:
        sc = as_scenario(scenario_or_sim)
        dt = sc.substep if sample_dt is None else _positive(
            "sample_dt", sample_dt, "must be a finite number > 0 (s), a whole multiple of the substep")
        _assessed(sc, assess_trains)  # refused before anything is simulated
        dur = 1.0 if duration is None else duration
        while True:
            # The previous run is let go first, so that the memory admitted is the peak.
            sim = None
            need = REPORT_COPIES * _core.simulation_bytes(sc, dur, dt)
            _core.check_memory("duration", f"{float(dur):g}", need, "the crashworthiness report")
            sim = simulate(sc, duration=dur, sample_dt=dt)
            if duration is not None or not np.any(sim.force[-1, sc.contact_interfaces] > 0.0) \
                    or dur >= MAX_AUTO_DURATION:
                break
            dur *= 2.0
    sc = sim.scenario
    if limit_g is None:
        limit_g = SCENARIO_LIMITS_G.get(sc.name, LIMIT_G)
    g = sc.g
    t, v, force, delta = sim.t, sim.v, sim.force, sim.deflection
    dt = float(t[1] - t[0]) if len(t) > 1 else sc.substep
    scheme_rule = math.isclose(dt, sc.substep, rel_tol=1e-9)

    # Impact window.
    contacts = sc.contact_interfaces
    touching = np.any(force[:, contacts] > 0.0, axis=1) if contacts else np.zeros(len(t), bool)
    on = np.nonzero(touching)[0]
    if len(on) == 0:
        k0 = k1 = 0
        ended = True
    else:
        k0, k1 = max(int(on[0]) - 1, 0), int(on[-1])
        ended = not touching[-1]
    t0, t1 = float(t[k0]), float(t[k1])
    window = t1 - t0
    if not scheme_rule and (len(on) == 0 or k1 - k0 < MIN_WINDOW_SAMPLES):
        # Only the substep sees every contact: sampled more coarsely, an impact may fall between
        # samples (no contact force at any sample) or be smeared over a few.
        got = "no contact force at any sample" if len(on) == 0 else f"an impact window of {k1 - k0} samples"
        raise _core.invalid(
            "config", "sample_dt", f"{dt:g}",
            f"must resolve the impact: at least {MIN_WINDOW_SAMPLES} samples over the impact window, or the "
            f"scenario's substep {sc.substep:g} s (the default), which sees every contact",
            f"sample_dt = {dt:g} cannot resolve the impact ({got}): use at most a tenth of the impact's "
            f"duration, or the substep {sc.substep:g} s (the default), which sees every contact")

    assessed = _assessed(sc, assess_trains)
    acc = sim.a if cfc is None else cfc_filter(sim.a, dt, cfc)
    peak = np.max(np.abs(acc), axis=0)
    peak_k = np.argmax(np.abs(acc), axis=0)
    carriages = []
    for i, (m, tr) in enumerate(zip(sc.masses, sc.train_of, strict=True)):
        mean = float((v[k0, i] - v[k1, i]) / window / g) if window > 0 else 0.0
        judged = tr in assessed
        carriages.append(CarriageResult(
            index=i, train=tr, mass=m, v_start=float(v[k0, i]), v_end=float(v[k1, i]),
            peak_decel_g=float(peak[i] / g), peak_time=float(t[peak_k[i]]), mean_decel_g=float(mean),
            assessed=judged, passes=bool(abs(mean) <= limit_g) if judged else None,
        ))

    absorbed = _absorbed(force, delta, scheme_rule)
    crush = sim.crush if sim.crush.shape == force.shape else np.zeros_like(force)
    elements = []
    for j, (kind, cr, rng) in enumerate(_interfaces(sc)):
        stroke = float(sc.strokes[j])
        plastic = 0.0
        if cr is not None:
            plastic = _plastic(cr, delta[:, j], crush[:, j], scheme_rule)
        dmax = float(np.max(delta[:, j]))
        elements.append(ElementResult(
            interface=j, kind=kind, crush=cr is not None, stroke=stroke,
            final_crush=float(crush[-1, j]), max_deflection=dmax, end_stop=dmax > stroke,
            peak_force=float(np.max(force[:, j])), absorbed=float(absorbed[j]), plastic=plastic,
            elastic_range=rng, beyond_elastic=bool(np.max(np.abs(delta[:, j])) > rng),
        ))

    vehicles = []
    masses = np.asarray(sc.masses, dtype=float)
    for n, (tr, idx, surv, _) in enumerate(_vehicles(sc.to_dict())):
        w = masses[surv]
        v_cm = v[:, surv] @ w / w.sum()
        a_cm = acc[:, surv] @ w / w.sum()
        k_pk = int(np.argmax(np.abs(a_cm)))
        mean = float((v_cm[k0] - v_cm[k1]) / window / g) if window > 0 else 0.0
        judged = tr in assessed
        vehicles.append(VehicleResult(
            index=n, train=tr, masses=idx, survival=surv, mass=float(w.sum()),
            v_start=float(v_cm[k0]), v_end=float(v_cm[k1]), peak_decel_g=float(abs(a_cm[k_pk]) / g),
            peak_time=float(t[k_pk]), mean_decel_g=mean, assessed=judged,
            passes=bool(abs(mean) <= limit_g) if judged else None,
        ))

    absorbers = []
    ab = sim.absorbers
    strokes = sc.absorber_strokes
    stage_specs = sc.absorber_stages
    first_stage = np.cumsum([0] + [len(s) for s in stage_specs])
    for q, (j, a) in enumerate(_absorber_specs(sc)):
        dg, tube = ab["draft_gear"][:, q], ab["tube"][:, q]
        f = ab["force"][:, q]
        broken = np.nonzero(ab["broken"][:, q] > 0.0)[0]
        used = float(np.max(dg + tube))
        stroke = float(strokes[q])
        absorbers.append(AbsorberResult(
            interface=j, index=q, name=str(a.get("name", "")), gap=float(a.get("gap", 0.0)), stroke=stroke,
            used=used, used_up=used > stroke, peak_force=float(np.max(np.abs(f))),
            sheared_at=float(t[broken[0]]) if len(broken) else None,
            draft_gear=_trapezoid(f, dg), tube=_trapezoid(f, tube), work=float(ab["work"][-1, q]),
            stages=[StageResult(name=name, stroke=float(s), used=float(np.max(x)), work=_trapezoid(f, x))
                    for (name, s), x in zip(stage_specs[q], ab["stages"][:, first_stage[q]:first_stage[q + 1]].T,
                                            strict=True)],
        ))

    e = sim.energy
    energy = {k: float(np.asarray(e[k])[-1]) for k in ("kinetic", "spring", "damper", "friction", "brake")}
    energy["plastic"] = float(np.asarray(e.get("plastic", np.zeros(1)))[-1])
    energy["initial"] = float(e["initial"])
    return CrashReport(
        scenario=sc.name or "(unnamed)", duration=float(t[-1]), sample_dt=dt, g=g, limit_g=limit_g,
        t0=t0, t1=t1, impact_ended=bool(ended), carriages=carriages, elements=elements, vehicles=vehicles,
        energy=energy, cfc=None if cfc is None else float(cfc), absorbers=absorbers,
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m crash_env.crashworthiness",
        description="Crashworthiness report of a scenario (Markdown): decelerations, crush, energies, 5 g.",
    )
    p.add_argument("scenario", help="preset name or scenario file")
    p.add_argument("--duration", type=float, default=None, help="s (default: until the impact has ended)")
    p.add_argument("--sample-dt", type=float, default=None, help="s (default: the scenario's substep)")
    p.add_argument("--limit-g", type=float, default=None,
                   help="mean-deceleration limit, g (default: the scenario's, else 5)")
    p.add_argument("--cfc", type=float, default=None,
                   help="filter the peaks with this SAE J211 channel frequency class (e.g. 60)")
    args = p.parse_args(argv)
    try:
        r = report(args.scenario, duration=args.duration, sample_dt=args.sample_dt, limit_g=args.limit_g,
                   cfc=args.cfc)
    except ValueError as e:
        p.error(str(e))
    print(r.to_markdown())
    return 0


if __name__ == "__main__":
    sys.exit(main())
