"""What train.py, evaluate.py and enjoy.py share: scenarios, env construction, batched
evaluation on the native core, the baseline controllers and the physical lower bound."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # run as `python training/x.py` from a checkout
    sys.path.insert(0, str(ROOT))

import crash_env  # noqa: E402
from crash_env.sb3 import TrainCollisionVecEnv  # noqa: E402

ENV_ID = crash_env.ENV_ID
#: Short env id used in run-folder names.
ENV_SHORT = ENV_ID.split("/")[-1]


# --------------------------------------------------------------------------------------------
# Scenarios
# --------------------------------------------------------------------------------------------
def scenario_name(name: Any) -> str:
    if isinstance(name, str):
        return Path(name).stem if os.path.splitext(name)[1] else name
    return crash_env.as_scenario(name).name


def env_kwargs_of(cfg: dict[str, Any]) -> dict[str, Any]:
    """Env keyword arguments from a resolved run config (``scenario`` resolved to a dict if needed)."""
    kw: dict[str, Any] = {
        "scenario": cfg["scenario"],
        "action_mode": cfg["action_mode"],
        "speed_range_kmh": tuple(cfg["speed_range_kmh"]),
    }
    for k, v in (cfg.get("env_kwargs") or {}).items():
        kw[k] = tuple(v) if isinstance(v, list) else v
    return kw


# --------------------------------------------------------------------------------------------
# Vector envs
# --------------------------------------------------------------------------------------------
class FixedSpeedVecEnv(TrainCollisionVecEnv):
    """A native SB3 VecEnv whose env ``i`` starts every ``reset()`` at ``speeds_kmh[i]`` (and
    ``gap_m``, if given), seeded ``GRID_SEED + i``: a deterministic evaluation set for
    ``EvalCallback``. (The plain
    ``set_options`` lasts for one ``reset()`` only; ``evaluate_policy`` resets at every
    evaluation.) Episodes that auto-reset inside the batch draw random speeds, but
    ``evaluate_policy`` with ``n_eval_episodes = num_envs`` counts only the first of each env."""

    def __init__(self, speeds_kmh: Sequence[float], num_threads: int = 1, gap_m: float | None = None, **env_kwargs):
        self.speeds_kmh = [float(v) for v in speeds_kmh]
        self.gap_m = gap_m
        super().__init__(len(self.speeds_kmh), num_threads, **env_kwargs)

    def reset(self):
        opts = [{"speed_kmh": v} | ({} if self.gap_m is None else {"gap_m": self.gap_m}) for v in self.speeds_kmh]
        self.set_options(opts)
        self.seed(GRID_SEED)  # env i: GRID_SEED + i, so the gap (braking modes) repeats too
        return super().reset()

    def __getstate__(self):
        st = super().__getstate__()
        st["speeds_kmh"], st["gap_m"] = self.speeds_kmh, self.gap_m
        return st

    def __setstate__(self, state):
        self.__init__(state["speeds_kmh"], state["num_threads"], state["gap_m"], **state["kwargs"])


# --------------------------------------------------------------------------------------------
# Batched evaluation
# --------------------------------------------------------------------------------------------
Controller = Callable[[np.ndarray], np.ndarray]
#: Base seed of the fixed-speed evaluation envs (only what is not fixed, e.g. the gap, is drawn).
GRID_SEED = 1_000_000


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
    obs = _reset_with(venv, seeds)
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


def _reset_with(venv: TrainCollisionVecEnv, seeds: Sequence[int] | None) -> np.ndarray:
    if seeds is None:
        return venv.reset()
    # One seed per env (VecEnv.seed(int) would give seed + i).
    venv._seeds = [int(s) for s in seeds]
    return venv.reset()


def peaks(infos: Sequence[dict[str, Any]]) -> np.ndarray:
    return np.array([i["peak_decel_g"] for i in infos])


def summarise(infos: Sequence[dict[str, Any]], bounds: np.ndarray | None = None) -> dict[str, Any]:
    p = peaks(infos)
    out: dict[str, Any] = {
        "mean_g": float(np.mean(p)),
        "median_g": float(np.median(p)),
        "worst_g": float(np.max(p)),
        "end_stop_hits": int(sum(bool(i["end_stop_hit"]) for i in infos)),
        "episodes": len(p),
    }
    if bounds is not None and np.all(np.isfinite(bounds)):
        r = p / bounds
        out["ratio_to_bound_mean"] = float(np.mean(r))
        out["ratio_to_bound_worst"] = float(np.max(r))
        out["mean_over_mean_bound"] = float(np.mean(p) / np.mean(bounds))
    return out


# --------------------------------------------------------------------------------------------
# Baseline controllers
# --------------------------------------------------------------------------------------------
class Layout:
    """Where things sit in observations and actions, and the masses, for hand-written laws."""

    def __init__(self, env_kwargs: dict[str, Any]):
        probe = crash_env.TrainCollisionEnv(**env_kwargs)
        core, sc = probe.core, probe.scenario
        self.core = core
        self.scenario = sc
        self.names = list(core.obs_names)
        self.action_mode = core.action_mode
        self.act_dim = core.act_dim
        self.semi = list(sc.semi_active_interfaces)
        self.v_scale = max(core.speed_range_kmh[1] / 3.6, 1 / 3.6)
        strokes = np.asarray(sc.strokes, dtype=float)
        self.strokes = strokes
        self.stroke_scale = np.where(np.isfinite(strokes), strokes, 1.0)
        self.idx_def = [self.names.index(f"deflection[{j}]") for j in range(sc.n_interfaces)]
        self.idx_rate = [self.names.index(f"closing_rate[{j}]") for j in range(sc.n_interfaces)]
        self.c_range = [core.damping_range[j] for j in self.semi]
        self.passive = probe.passive_action()
        m = np.asarray(sc.masses, dtype=float)
        self.masses = m
        # Reduced mass across every interface: everything behind it against everything ahead.
        n_if = sc.n_interfaces
        self.mu = np.empty(n_if)
        for j in range(n_if):
            left, right = m[: j + 1].sum(), m[j + 1:].sum()
            self.mu[j] = left if right == 0 else left * right / (left + right)
        d = sc.to_dict()
        self.stiffness = np.zeros(n_if)
        train_of = list(sc.train_of)
        for j, kind in enumerate(sc.interface_kinds):
            if kind == "contact":
                self.stiffness[j] = d["contact"]["stiffness"]
            elif kind == "coupler":
                self.stiffness[j] = d["trains"][train_of[j]]["coupler"]["stiffness"]

    def damping_action(self, c: np.ndarray) -> np.ndarray:
        """Normalised actions for damping values ``c [n, S]`` (log map, clipped to the range)."""
        lo = np.array([r[0] for r in self.c_range])
        hi = np.array([r[1] for r in self.c_range])
        c = np.clip(c, lo, hi)
        return (2 * (np.log(c) - np.log(lo)) / (np.log(hi) - np.log(lo)) - 1).astype(np.float32)

    def full(self, damping_part: np.ndarray, brake: float = -1.0) -> np.ndarray:
        """Complete action rows: damping entries, then brake entries (``brake`` in [-1, 1])."""
        n = damping_part.shape[0]
        if self.action_mode == "damping":
            return damping_part
        nb = self.act_dim - (len(self.semi) if self.action_mode == "both" else 0)
        b = np.full((n, nb), brake, dtype=np.float32)
        return b if self.action_mode == "braking" else np.concatenate([damping_part, b], axis=1)


def constant_damping(layout: Layout, c: float | Sequence[float], brake: float = -1.0) -> np.ndarray:
    """The constant action holding every semi-active damper at ``c`` (N·s/m)."""
    cc = np.broadcast_to(np.asarray(c, dtype=float), (len(layout.semi),)).reshape(1, -1)
    return layout.full(layout.damping_action(cc), brake)[0]


def feedback_law(layout: Layout, margin: float = 0.9, brake: float = -1.0) -> Controller:
    """"Spend the remaining stroke at constant force": for every semi-active interface with a
    stroke, while it closes at ``v`` with ``r = margin·(s − δ)`` stroke left, aim at the constant
    force that stops the relative motion of the masses on either side (reduced mass ``μ``) in
    exactly ``r``: ``F = μ·v²/(2r)``; command ``c = (F − k·δ)/v`` clipped to the range (the
    spring ``k·δ`` helps). Opening or idle interfaces get the passive setting. Brakes: ``brake``."""
    semi = layout.semi
    mu = layout.mu[semi]
    s = layout.strokes[semi]
    k = layout.stiffness[semi]
    idx_d = [layout.idx_def[j] for j in semi]
    idx_r = [layout.idx_rate[j] for j in semi]
    scale = layout.stroke_scale[semi]
    passive_c = np.array([layout.core.passive_damping[j] for j in semi])
    hi = np.array([r[1] for r in layout.c_range])

    def act(obs: np.ndarray) -> np.ndarray:
        delta = np.maximum(obs[:, idx_d].astype(float) * scale, 0.0)  # an open gap is no stroke
        v = obs[:, idx_r].astype(float) * layout.v_scale
        rem = np.maximum(margin * (s - delta), 1e-3)
        force = mu * v**2 / (2 * rem)
        c = np.where(v > 0.05, (force - k * delta) / np.maximum(v, 0.05), passive_c)
        c = np.where(np.isfinite(s), c, passive_c)
        c = np.where(rem <= 1e-3, hi, c)
        return layout.full(layout.damping_action(c), brake)

    return act


# --------------------------------------------------------------------------------------------
# Physical lower bound
# --------------------------------------------------------------------------------------------
def lower_bound_g(scenario: Any, impact_speed_kmh: float) -> float | None:
    """Ideal lower bound on the peak deceleration (g) of a two-train collision at closing speed
    ``impact_speed_kmh``, or ``None`` where none is derived (a barrier, more than two trains).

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
    (each stop may be overrun by ``F/k_stop``)."""
    sc = crash_env.as_scenario(scenario)
    if sc.has_barrier or sc.n_trains != 2:
        return None
    d = sc.to_dict()
    m = np.asarray(sc.masses, dtype=float)
    train_of = np.asarray(sc.train_of)
    m1, m2 = m[train_of == 0], m[train_of == 1]
    M1, M2 = m1.sum(), m2.sum()
    mu = M1 * M2 / (M1 + M2)
    g = sc.g
    res = d.get("resistance", {})
    fric = float(res.get("mu_k", 0.0)) * g
    dv = impact_speed_kmh / 3.6
    if dv <= 0:
        return 0.0
    # Stroke of the centre-of-mass approach, and end-stop compliance (m per N of force).
    c = d["contact"]
    if c.get("stroke") is None:
        return None
    stroke = float(c["stroke"])
    compliance = 1.0 / float(c["end_stop_stiffness"])
    for t, mt, Mt in ((0, m1, M1), (1, m2, M2)):
        if len(mt) < 2:
            continue
        cp = d["trains"][t]["coupler"]
        if cp.get("stroke") is None:
            return None
        for k in range(len(mt) - 1):  # coupler between carriage k and k+1 of this train
            frac = mt[: k + 1].sum() / Mt if t == 0 else mt[k + 1:].sum() / Mt
            stroke += frac * float(cp["stroke"])
            compliance += frac / float(cp["end_stop_stiffness"])
    # F·(1/M1 + 1/M2)·(stroke + F·compliance) = Δv²/2, solved for the contact force F.
    a, b, cc = compliance / mu, stroke / mu, -0.5 * dv**2
    force = (-b + np.sqrt(b * b - 4 * a * cc)) / (2 * a) if a > 0 else -cc / b
    peak = max(force / M1 + fric, force / M2 - fric)
    return float(peak / g)


def lower_bounds_g(scenario: Any, impact_speeds_kmh: Sequence[float]) -> np.ndarray | None:
    b = [lower_bound_g(scenario, v) for v in impact_speeds_kmh]
    return None if any(x is None for x in b) else np.asarray(b, dtype=float)


# --------------------------------------------------------------------------------------------
# Training-only wrapper: end an episode once the collision is over
# --------------------------------------------------------------------------------------------
def make_early_end(venv: TrainCollisionVecEnv, open_steps: int = 5, spread: float = 0.5, enabled: bool = True):
    """Wrap a native VecEnv so that, **for training only**, an episode also terminates once
    every contact has been opening (closing rate < 0) for ``open_steps`` control steps after the
    impact and no carriage decelerates at more than ``spread`` × the running peak.

    Why: crash_env terminates only when each contact is open *and* opening or settled. A contact
    absorber with no spring stays geometrically compressed after the trains part, so its
    deflection stays positive while the trains drift apart, and well-damped episodes run to the
    3 s time limit: about ten times the 0.2–0.5 s the collision lasts, all with zero reward.
    Evaluation always uses the unwrapped env, so reported peaks are those of full episodes.
    ``enabled=False`` gives a pass-through wrapper (the eval env needs the same wrapper layers
    as the training env for SB3 to sync the ``VecNormalize`` statistics)."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class EarlyEndVecEnv(VecEnvWrapper):
        def __init__(self, venv):
            super().__init__(venv)
            core = venv.core
            names = list(core.obs_names)
            sc = venv.scenario
            self.contact_rate = [names.index(f"closing_rate[{j}]") for j in sc.contact_interfaces]
            self.contact_def = [names.index(f"deflection[{j}]") for j in sc.contact_interfaces]
            self.v_idx = [names.index(f"v[{i}]") for i in range(sc.n_carriages)]
            self.peak_idx = names.index("peak_decel")
            self.v_scale = max(core.speed_range_kmh[1] / 3.6, 1 / 3.6)
            self.dt = core.control_dt
            self.g = sc.g
            self.open_count = np.zeros(venv.num_envs, dtype=int)
            self.prev_obs: np.ndarray | None = None

        def reset(self):
            obs = self.venv.reset()
            self.open_count[:] = 0
            self.prev_obs = obs.copy()
            return obs

        def step_wait(self):
            obs, rew, dones, infos = self.venv.step_wait()
            if not enabled:
                return obs, rew, dones, infos
            prev = self.prev_obs if self.prev_obs is not None else obs
            peak = obs[:, self.peak_idx] * 10.0  # g
            accel = np.abs(obs[:, self.v_idx] - prev[:, self.v_idx]).max(axis=1) * self.v_scale / self.dt / self.g
            opening = (obs[:, self.contact_rate] < 0).all(axis=1) & (peak > 0)
            self.open_count = np.where(opening & ~dones, self.open_count + 1, 0)
            end = (~dones) & (self.open_count >= open_steps) & (accel <= spread * peak)
            for i in np.nonzero(end)[0]:
                i = int(i)
                info = self.venv.core.info(i)
                info["terminal_observation"] = obs[i].copy()
                info["TimeLimit.truncated"] = False
                info["early_end"] = True
                infos[i] = info
                obs[i] = self.venv.env_method("reset", indices=[i])[0]
                dones[i] = True
                self.open_count[i] = 0
            self.prev_obs = obs.copy()
            return obs, rew, dones, infos

    return EarlyEndVecEnv(venv)
