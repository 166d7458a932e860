"""The oracle: the best open-loop action schedule of one evaluation episode.

Every episode of a task's evaluation set starts from known initial conditions (its seed and,
on the speed grid, a fixed speed), and the system is deterministic given them, so the best
action *sequence* for that episode is a well-posed optimisation problem: minimise the episode's
peak deceleration (minus its return). No policy, which only sees observations, can beat its
optimum on that episode; where a policy does, the oracle has not converged.

The schedule is piecewise linear in the control steps: ``K`` knots per damping entry spread
over the *impact window* (from one step before the reference run's first contact to
``window`` × that run's contact duration later), held before and after; brake entries get a
few knots before the contact as well (their job is to lower the impact speed). Values live in
the action space ``[-1, 1]`` (CMA-ES with box bounds). Where the contact lasts much longer than
the peak takes to form (long trains, crush elements), the ``K`` knots can instead be focused on
``focus`` × the steps to the reference run's peak, with a few more over the rest of the window
(:data:`TASK_SETTINGS`).

The search, per episode (:func:`solve`):

1. **warm starts**, replayed open loop: passive, a log grid of constant dampings (with the
   brakes off and, where braking is an action, fully on; with ``split_constants`` also the
   contacts' and the couplers' dampers at every pair of them), constant brake levels, and the
   feedback law of :mod:`crash_env_train.baselines` at every stroke margin and, where braking is an
   action, the braking law (their closed-loop action sequences recorded and replayed); each both
   at full resolution and projected onto the knots;
2. **CMA-ES** (``cma``) from the best projected warm start, with IPOP restarts (the population
   doubles at each restart, from the best point so far);
3. **refinement** on a schedule with twice the knots (the current schedule embedded exactly),
   a short small-step CMA-ES run, then a batched coordinate pattern search.

Every generation's candidates are evaluated together on **one native batch**: a
``TrainCollisionVectorEnv`` with ``num_envs`` = the population size, every lane reset with the
same seed (and options), so every lane replays the same episode under its own schedule, and the
whole population is stepped in one call per control step until every lane's episode has ended.
The env runs in ``next_step`` autoreset mode: a lane's peak is read from
``infos["peak_decel_g"]`` at the step where its episode ends (lanes that ended are reset by the
core on their next step and ignored from then on).

The returned peak is the best over everything evaluated, warm starts included, so on each
episode the oracle is never worse than the replayed passive, constant-damping, full-braking or
feedback-law sequences.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace
from functools import partial
from typing import Any

import numpy as np

import crash_env
from crash_env.tasks import Task

from . import baselines
from .baselines import Layout
from .distributed import run_all


@dataclass(frozen=True)
class OracleSettings:
    """The oracle's schedule and budget. ``budget`` counts episode evaluations (env rollouts)."""

    #: Knots per damping entry over the impact window.
    knots: int = 8
    #: Brake knots before the reference contact, and over the impact window.
    brake_knots_pre: int = 4
    brake_knots_post: int = 4
    #: Impact window, in units of the reference run's contact duration.
    window: float = 1.3
    #: If set, the impact-window knots are concentrated where the peak forms: ``knots`` over
    #: ``focus`` × the steps from the window's start to the reference run's peak, then
    #: ``tail_knots`` more spread evenly to the window's end. ``None``: evenly over the window.
    focus: float | None = None
    tail_knots: int = 2
    #: The pattern search also tries the sum of every improving coordinate move (at 1, ½ and ¼
    #: of the step) besides the best single one.
    combine_moves: bool = False
    #: The warm starts also hold the contacts' dampers at one constant and the couplers' at
    #: another, every pair of the constants' log grid (where a task has both kinds), besides
    #: every damper at one constant.
    split_constants: bool = False
    #: CMA-ES evaluations per episode, over all (IPOP) runs.
    budget: int = 9600
    #: IPOP restarts after the first run (population doubled each time).
    restarts: int = 2
    #: Initial CMA-ES step size (action units).
    sigma0: float = 0.25
    #: Evaluations of the final refinement (doubled knots): half small-step CMA-ES, half pattern search.
    refine_budget: int = 4800
    #: Constant dampings of the warm starts (log grid over the range).
    n_constants: int = 21
    seed: int = 1

    def scaled(self, factor: float) -> OracleSettings:
        """The same settings with ``factor`` × the search budgets (for convergence checks)."""
        return replace(self, budget=int(round(self.budget * factor)),
                       refine_budget=int(round(self.refine_budget * factor)))


#: Tasks whose best schedules need finer control where the peak forms than the default even
#: spread of knots gives (with it, trained policies beat the oracle by up to 25 % on an episode,
#: doubling the budget moved its mean by more than 1 %, or the focused search found a mean 19 %
#: lower, as on ``BothRealistic-v0``): knots focused on the peak's
#: formation, and combined pattern-search moves; on ``DampingRealistic-v0`` (9 dampers) also twice
#: the budgets, since there a search at 2x the default budget still found a mean more than 1 %
#: lower than three restarts at the default one; ``DampingEN15227-v0`` (7 dampers over a 0.8 s
#: impact) takes ``DampingRealistic-v0``'s settings, and warm starts with the contact's damper and
#: the couplers' at different constants (its best constant schedule has the couplers stiff and
#: the contact soft, which every-damper-alike warm starts miss). Other tasks use ``OracleSettings()``.
TASK_SETTINGS: dict[str, OracleSettings] = {
    "crash_env/Both2v2-v0": OracleSettings(focus=3.0, combine_moves=True),
    "crash_env/DampingRealistic-v0": OracleSettings(focus=3.0, combine_moves=True, budget=19200, refine_budget=9600),
    "crash_env/BothRealistic-v0": OracleSettings(focus=3.0, combine_moves=True),
    "crash_env/DampingEN15227-v0": OracleSettings(focus=3.0, combine_moves=True, split_constants=True, budget=19200,
                                                   refine_budget=9600),
}


def settings_for(task_id: str) -> OracleSettings:
    """The oracle settings of task ``task_id`` (:data:`TASK_SETTINGS`, else the defaults)."""
    return TASK_SETTINGS.get(task_id, OracleSettings())


# --- One episode, replayed on a native batch ---
class Episode:
    """One evaluation episode of a task: ``seed`` and, if not ``None``, a fixed ``speed_kmh``.

    :meth:`peaks` replays a batch of open-loop schedules on one native vector env whose every lane
    is reset with this episode's seed and options."""

    def __init__(self, task: Task, seed: int, speed_kmh: float | None, layout: Layout | None = None):
        self.task = task
        self.kwargs = dict(task.kwargs)
        self.seed = int(seed)
        self.speed_kmh = speed_kmh
        self.options = {"speed_kmh": float(speed_kmh)} if speed_kmh is not None else None
        self.layout = layout or Layout(self.kwargs)
        self._envs: dict[int, crash_env.TrainCollisionVectorEnv] = {}
        #: ``num_envs`` of the batch of every :meth:`peaks` call, in order.
        self.batch_sizes: list[int] = []
        self.evaluations = 0
        probe = self.env(1)
        self.max_steps = int(probe.core.max_steps)
        self.act_dim = int(probe.core.act_dim)
        self.contact = self.layout.contact

    def env(self, n: int) -> crash_env.TrainCollisionVectorEnv:
        """The native batch of ``n`` lanes of the task, kept for the next call of that size."""
        if n not in self._envs:
            self._envs[n] = crash_env.episodes.make_batch(self.kwargs, n)
        return self._envs[n]

    def run(self, policy: Any, n: int, **kw: Any) -> crash_env.Episodes:
        """``n`` lanes of this episode under ``policy`` (see :func:`crash_env.run_episodes`)."""
        return crash_env.run_episodes(self.env(n), policy, seeds=[self.seed] * n, speeds_kmh=self.speed_kmh, **kw)

    def peaks(self, schedules: np.ndarray) -> np.ndarray:
        """Peak deceleration (g) of the episode under each schedule ``[P, T, act_dim]`` (row ``t`` is
        the action of control step ``t``; the last row is held), all ``P`` stepped as one batch."""
        schedules = np.asarray(schedules, dtype=np.float32)
        n = schedules.shape[0]
        peak = self.run(schedules, n, summaries=False).peaks
        self.batch_sizes.append(n)
        self.evaluations += n
        return peak

    def rollout(self, controller: baselines.Controller | np.ndarray) -> dict[str, Any]:
        """Run ``controller`` on the episode (one lane): closed loop if it is a callable, else one
        constant action row or an action sequence ``[T, act_dim]`` (its last row held). Its action
        sequence, peak, the first step with the contact closed, the episode's length in steps and
        its final info, and the step at which the peak was reached."""
        policy = controller if callable(controller) else np.atleast_2d(np.asarray(controller, dtype=np.float32))[None]
        ep = self.run(policy, 1, record=True)
        contact_step = None
        if self.contact is not None:
            closed = np.flatnonzero(ep.states[0]["deflection"][1:, self.contact] > 0)
            contact_step = int(closed[0]) if len(closed) else None
        return {"actions": ep.actions[0], "peak": float(ep.peaks[0]), "contact_step": contact_step,
                "peak_step": int(ep.peak_steps[0]), "steps": int(ep.steps[0]), "info": ep.infos[0]}


# --- Piecewise-linear schedules ---
def _basis(knots: np.ndarray, T: int) -> np.ndarray:
    """``[T, K]``: row ``t`` holds the interpolation weights of the knots at step ``t`` (held outside)."""
    eye = np.eye(len(knots))
    t = np.arange(T, dtype=float)
    return np.stack([np.interp(t, knots, eye[k]) for k in range(len(knots))], axis=1)


class Schedule:
    """Knot steps per action entry; maps knot values ``x [P, dim]`` to action schedules ``[P, T, A]``."""

    def __init__(self, knots: list[np.ndarray], T: int):
        self.knots = [np.asarray(k, dtype=float) for k in knots]
        self.T = T
        self.bases = [_basis(k, T) for k in self.knots]
        self.sizes = [len(k) for k in self.knots]
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)]).astype(int)
        self.dim = int(self.offsets[-1])

    def split(self, x: np.ndarray) -> list[np.ndarray]:
        x = np.atleast_2d(x)
        return [x[:, self.offsets[a]:self.offsets[a + 1]] for a in range(len(self.knots))]

    def actions(self, x: np.ndarray) -> np.ndarray:
        parts = self.split(np.clip(np.atleast_2d(x), -1.0, 1.0))
        return np.stack([p @ b.T for p, b in zip(parts, self.bases, strict=True)], axis=2).astype(np.float32)

    def project(self, seq: np.ndarray) -> np.ndarray:
        """Least-squares knot values of an action sequence ``[T', A]`` (last row held), fitted over
        each entry's knot span."""
        seq = np.asarray(seq, dtype=float)
        full = np.concatenate([seq, np.repeat(seq[-1:], max(self.T - len(seq), 0), axis=0)])[: self.T]
        out = []
        for a, (k, b) in enumerate(zip(self.knots, self.bases, strict=True)):
            rows = slice(int(math.floor(k[0])), int(math.ceil(k[-1])) + 1)
            sol, *_ = np.linalg.lstsq(b[rows], full[rows, a], rcond=None)
            out.append(sol)
        return np.clip(np.concatenate(out), -1.0, 1.0)

    def doubled(self) -> Schedule:
        """The same spans with a knot added between every two: every schedule of ``self`` is exactly
        one of the result's (:meth:`embed`)."""
        return Schedule([np.sort(np.concatenate([k, (k[:-1] + k[1:]) / 2])) for k in self.knots], self.T)

    def embed(self, x: np.ndarray, finer: Schedule) -> np.ndarray:
        parts = self.split(x)
        return np.concatenate([np.interp(fk, k, p[0]) for k, fk, p in zip(self.knots, finer.knots, parts, strict=True)])


def episode_schedule(ep: Episode, settings: OracleSettings, ref: dict[str, Any] | None = None) -> Schedule:
    """Knots for this episode, placed from a reference rollout ``ref`` (its first contact and length;
    default: the run whose contact comes latest, passive in damping mode, where the approach does
    not depend on the dampers, else full braking)."""
    if ref is None:
        L = ep.layout
        ref = ep.rollout(L.passive if L.action_mode == "damping" else baselines.emergency_braking(L))
    T = ep.max_steps
    c0 = ref["contact_step"] if ref["contact_step"] is not None else 0
    start = max(c0 - 1, 0)
    span = max(int(math.ceil(settings.window * (ref["steps"] - start))), settings.knots)
    last = min(start + span, T - 1)
    damp = np.linspace(start, last, settings.knots)
    if settings.focus is not None:
        end = start + max(settings.focus * (ref["peak_step"] - start), settings.knots - 1)
        if end < last - settings.tail_knots:
            damp = np.concatenate([np.linspace(start, end, settings.knots),
                                   np.linspace(end, last, settings.tail_knots + 1)[1:]])
    pre = np.linspace(0, start, settings.brake_knots_pre, endpoint=False) if start > 0 else np.zeros(0)
    post = np.linspace(start, last, settings.brake_knots_post) if settings.focus is None else damp
    brake = np.concatenate([pre, post])
    mode = ep.layout.action_mode
    n_semi = len(ep.layout.semi) if mode in ("damping", "both") else 0
    knots = [damp] * n_semi + [brake] * (ep.act_dim - n_semi)
    return Schedule(knots, T)


# --- The search ---
class _Best:
    def __init__(self):
        self.peak, self.source, self.actions = math.inf, None, None

    def offer(self, peaks: np.ndarray, actions: np.ndarray, source: str) -> None:
        k = int(np.nanargmin(peaks))
        if peaks[k] < self.peak:
            self.peak, self.source, self.actions = float(peaks[k]), source, np.asarray(actions[k]).copy()

    def evaluate(self, ep: Episode, sched: Schedule, X: np.ndarray, source: str) -> np.ndarray:
        """The peaks of the knot values ``X [P, dim]`` on the episode (one batch), offered."""
        acts = sched.actions(X)
        f = ep.peaks(acts)
        self.offer(f, acts, source)
        return f


def _warm_sequences(ep: Episode, settings: OracleSettings) -> dict[str, np.ndarray]:
    """Open-loop warm-start sequences ``name -> [T', A]``: passive, constants, feedback law."""
    L = ep.layout
    mode = L.action_mode
    seqs: dict[str, np.ndarray] = {"passive": np.asarray(L.passive, dtype=np.float32)[None]}
    brakes = [-1.0] if mode == "damping" else [-1.0, 1.0]
    if mode in ("damping", "both"):
        for c in L.c_grid(settings.n_constants):
            for b in brakes:
                seqs[f"constant {c:.3g} N·s/m, brake {b:+g}"] = baselines.constant_damping(L, c, brake=b)[None]
        at_contact = np.isin(L.semi, L.model["contacts"])
        if settings.split_constants and at_contact.any() and not at_contact.all():
            for cc in L.c_grid(settings.n_constants):
                for ck in L.c_grid(settings.n_constants):
                    for b in brakes:
                        seqs[f"contacts {cc:.3g}, couplers {ck:.3g} N·s/m, brake {b:+g}"] = baselines.constant_damping(
                            L, np.where(at_contact, cc, ck), brake=b)[None]
        for m in baselines.MARGINS:
            for b in brakes:
                seqs[f"feedback law {m:g}, brake {b:+g}"] = ep.rollout(baselines.feedback_law(L, m, brake=b))["actions"]
    if mode == "braking":
        for b in np.linspace(-1, 1, 9):
            seqs[f"brake {b:+.2f}"] = np.full((1, ep.act_dim), b, dtype=np.float32)
    if mode == "both":
        seqs["full braking"] = baselines.emergency_braking(L)[None]
    if mode in ("braking", "both") and ep.contact is not None:
        for m in (baselines.MARGINS if mode == "both" else (None,)):
            name = "braking law" + ("" if m is None else f", feedback law {m:g}")
            seqs[name] = ep.rollout(baselines.braking_law(L, None, 1.0, -1.0, margin=m))["actions"]
    return seqs


def _pad(seqs: list[np.ndarray], T: int) -> np.ndarray:
    return np.stack([np.concatenate([s, np.repeat(s[-1:], T - len(s), axis=0)])[:T] for s in seqs])


def _cma(ep: Episode, sched: Schedule, x0: np.ndarray, sigma: float, popsize: int, budget: int, seed: int,
         best: _Best, source: str, history: list) -> np.ndarray:
    """One CMA-ES run within ``budget`` evaluations; returns its best point (knot values)."""
    import cma

    x0 = np.clip(x0, -0.98, 0.98)
    opts = {"bounds": [-1.0, 1.0], "popsize": popsize, "seed": seed, "verbose": -9, "maxfevals": budget,
            "tolfun": 1e-7, "tolx": 1e-6}
    es = cma.CMAEvolutionStrategy(x0, sigma, opts)
    xbest, fbest = x0, math.inf
    while not es.stop():
        X = np.asarray(es.ask())
        f = best.evaluate(ep, sched, X, source)
        es.tell(list(X), list(f))
        k = int(np.argmin(f))
        if f[k] < fbest:
            xbest, fbest = X[k].copy(), float(f[k])
        history.append((ep.evaluations, best.peak))
    return xbest


def _pattern(ep: Episode, sched: Schedule, x: np.ndarray, fx: float, budget: int, best: _Best,
             history: list, h: float = 0.05, combine: bool = False) -> np.ndarray:
    """Batched coordinate pattern search: all ``x ± h·e_i`` in one batch; move to the best, else
    halve ``h``. With ``combine``, the sum of every improving coordinate move (scaled by 1, ½, ¼)
    is tried too, in a second small batch."""
    used = 0
    d = sched.dim
    extra = 3 if combine else 0
    while used + 2 * d + extra <= budget and h > 1e-3:
        X = np.repeat(x[None], 2 * d, axis=0)
        X[np.arange(d), np.arange(d)] += h
        X[d + np.arange(d), np.arange(d)] -= h
        X = np.clip(X, -1.0, 1.0)
        f = best.evaluate(ep, sched, X, "pattern search")
        used += 2 * d
        if combine:
            up, down = fx - f[:d], fx - f[d:]
            step = np.where((up >= down) & (up > 0), h, np.where(down > 0, -h, 0.0))
            if np.count_nonzero(step) > 1:
                C = np.clip(x[None] + np.outer([1.0, 0.5, 0.25], step), -1.0, 1.0)
                fc = best.evaluate(ep, sched, C, "pattern search")
                used += len(C)
                X, f = np.concatenate([X, C]), np.concatenate([f, fc])
        k = int(np.argmin(f))
        if f[k] < fx:
            x, fx = X[k].copy(), float(f[k])
        else:
            h /= 2
        history.append((ep.evaluations, best.peak))
    return x


def _refine(ep: Episode, sched: Any, x: np.ndarray, fx: float | None, budget: int, seed: int, best: _Best,
            source: str, history: list, combine: bool) -> None:
    """Half of ``budget`` for a small-step CMA-ES from ``x`` on ``sched`` (if that buys three
    generations), the rest for a pattern search from the better of its result and ``x`` (``fx``:
    the peak at ``x``, evaluated here if ``None``)."""
    half = budget // 2
    lam = 4 + int(3 * math.log(sched.dim))
    if fx is None:
        fx = float(ep.peaks(sched.actions(x))[0])
    if half >= 3 * lam:
        xc = _cma(ep, sched, x, 0.05, lam, half, seed, best, source, history)
        fc = float(ep.peaks(sched.actions(xc))[0])
        if fc < fx:
            x, fx = xc, fc
    _pattern(ep, sched, x, fx, budget - half, best, history, combine=combine)


def solve(ep: Episode, settings: OracleSettings = OracleSettings()) -> dict[str, Any]:
    """The oracle on one episode: its best peak (g), where it came from, the evaluations used."""
    t0 = time.perf_counter()
    best = _Best()
    history: list[tuple[int, float]] = []
    sched = episode_schedule(ep, settings)
    T = sched.T
    # 1. Warm starts, at full resolution and projected onto the knots.
    warm = _warm_sequences(ep, settings)
    names = list(warm)
    raw = _pad([warm[k] for k in names], T)
    f_raw = ep.peaks(raw)
    best.offer(f_raw, raw, "warm start (full resolution)")
    warm_peaks = {k: float(v) for k, v in zip(names, f_raw, strict=True)}
    Xp = np.stack([sched.project(warm[k]) for k in names])
    f_proj = best.evaluate(ep, sched, Xp, "warm start (projected)")
    history.append((ep.evaluations, best.peak))
    order = np.argsort(f_proj)
    x = Xp[order[0]]
    # 2. CMA-ES with IPOP restarts from the best point so far.
    lam0 = 4 + int(3 * math.log(sched.dim))
    runs = settings.restarts + 1
    weights = np.array([2.0**r for r in range(runs)])
    shares = np.floor(settings.budget * weights / weights.sum()).astype(int)
    fx = float(f_proj[order[0]])
    for r in range(runs):
        if shares[r] < lam0 * 2**r * 3:
            continue
        xr = _cma(ep, sched, x, settings.sigma0, lam0 * 2**r, int(shares[r]), settings.seed + r, best,
                  f"CMA-ES run {r + 1}", history)
        fr = float(ep.peaks(sched.actions(xr))[0])
        if fr < fx:
            x, fx = xr, fr
    # 3. Refinement on doubled knots: small-step CMA-ES, then pattern search.
    if settings.refine_budget > 0:
        fine = sched.doubled()
        _refine(ep, fine, sched.embed(x, fine), None, settings.refine_budget, settings.seed + 100, best,
                "refinement CMA-ES", history, settings.combine_moves)
    return {"peak_g": best.peak, "source": best.source, "evaluations": ep.evaluations, "knots_per_entry": sched.sizes,
            "warm_start_peaks_g": warm_peaks, "history": history, "actions": best.actions,
            "wall_time_s": time.perf_counter() - t0}


class Residual:
    """A schedule of changes to a fixed full-resolution sequence ``base [T, A]``: the knot values
    ``x`` are added to it (clipped to the action space), so ``x = 0`` is the base exactly."""

    def __init__(self, base: np.ndarray, sched: Schedule):
        self.base = np.asarray(base, dtype=np.float32)
        self.sched = sched
        self.dim = sched.dim

    def actions(self, x: np.ndarray) -> np.ndarray:
        return np.clip(self.base[None] + self.sched.actions(x), -1.0, 1.0).astype(np.float32)


def improve(ep: Episode, sequences: dict[str, np.ndarray], settings: OracleSettings = OracleSettings(),
            budget: int | None = None) -> dict[str, Any]:
    """Search around given action sequences of this episode (e.g. a trained policy's, replayed
    open loop): the best of them at full resolution, then a small-step CMA-ES and a pattern search
    over changes to it on the doubled knot schedule (:class:`Residual`), within ``budget``
    evaluations (default the refinement's). Never above the best given sequence."""
    t0 = time.perf_counter()
    best = _Best()
    history: list[tuple[int, float]] = []
    names = list(sequences)
    raw = _pad([np.asarray(sequences[k], dtype=np.float32) for k in names], ep.max_steps)
    f = ep.peaks(raw)
    k = int(np.nanargmin(f))
    best.offer(f[k:k + 1], raw[k:k + 1], f"warm start: {names[k]}")
    res = Residual(raw[k], episode_schedule(ep, settings).doubled())
    budget = settings.refine_budget if budget is None else int(budget)
    _refine(ep, res, np.zeros(res.dim), float(f[k]), budget, settings.seed + 200, best,
            "CMA-ES around the warm start", history, settings.combine_moves)
    return {"peak_g": best.peak, "source": best.source, "evaluations": ep.evaluations, "actions": best.actions,
            "wall_time_s": time.perf_counter() - t0}


def oracle_peaks(task: Task, settings: OracleSettings = OracleSettings(), episodes: list[int] | None = None,
                 layout: Layout | None = None, progress: bool = False, address: str | None = None
                 ) -> list[dict[str, Any]]:
    """:func:`solve` on every evaluation episode of ``task`` (or the indices ``episodes`` of its
    evaluation set); one result per episode, without the best action sequences. With a Ray
    ``address`` (``local`` for a new local instance) every episode is a Ray task: the same
    results, bit for bit."""
    es = task.eval_set()
    idx = list(range(len(es)) if episodes is None else episodes)
    # Locally every episode shares one layout; a Ray task builds its own.
    shared = (layout or Layout(task.kwargs)) if address is None else None
    return run_all(partial(_solve_one, task, settings, layout=shared, progress=progress), [(i, *es[i]) for i in idx],
                   address)


def _solve_one(task: Task, settings: OracleSettings, episode: tuple[int, int, float | None],
               layout: Layout | None = None, progress: bool = False) -> dict[str, Any]:
    """The oracle of evaluation episode ``(index, seed, speed)``, without its action sequences."""
    i, seed, speed = episode
    res = solve(Episode(task, seed, speed, layout), settings)
    del res["actions"], res["history"]
    res["seed"], res["speed_kmh"] = seed, speed
    if progress:
        print(f"  {task.name} episode {i} (seed {seed}, speed {speed}): {res['peak_g']:.4f} g "
              f"[{res['source']}, {res['evaluations']} evals, {res['wall_time_s']:.1f} s]", flush=True)
    return res


def settings_dict(settings: OracleSettings) -> dict[str, Any]:
    return asdict(settings)
