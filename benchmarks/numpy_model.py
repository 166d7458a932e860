"""The collision model in numpy, batched over environments: an independent implementation.

It is written from the model's equations (the README's physics section, the physics module
docs), not translated from the Rust code, and serves two purposes:

* a **cross-check** of the Rust dynamics: :func:`simulate` returns the same time series as
  :func:`crash_env.simulate` and ``tests/test_numpy_model.py`` compares them;
* the **pure-Python yardstick** of the benchmarks: :class:`NumpyVecEnv` runs the same episode
  logic (action map, substeps, observation, reward, termination, auto-reset) on arrays of shape
  ``(rows, num_envs)``, so every numpy operation covers the whole batch;
  ``tests/test_numpy_episode.py`` compares it step by step with the native vector env.

It lives beside the benchmarks, outside the installed package. What it owns is the physics (the
integrator, the interface forces, the stick-slip projection, the energy ledger) and the episode
rule (reward, impact, settling, termination). What is not an equation it reads from the core
rather than restating it: the compiled model (:meth:`crash_env.Scenario.compiled`: resistances,
adhesion-limited brake forces, lag factors, interface kinds, initial positions), the resolved env
configuration and its defaults, the observation and action layouts and scales, the log-scaled
damping map and its inverse, and the settling rate.

The model, per substep ``h`` (semi-implicit Euler):

1. damping ``c_j`` and brake application ``u_i`` follow their commands through first-order lags,
   ``c ← c + α·(c_cmd − c)`` with ``α = 1 − exp(−h/τ)``;
2. interface forces from the deflection ``δ_j`` and closing rate ``δ̇_j = v_j − v_{j+1}``
   (``v_{j+1} = 0`` for a barrier): ``F = k·δ + c·δ̇`` plus, beyond the stroke ``s``, the end
   stop ``k_stop·(δ ∓ s) + c_stop·δ̇``. Couplers are bilateral (end stops in compression and in
   tension); a contact carries nothing while its gap is open (``δ ≤ 0``) and never pulls
   (``F ≥ 0``), its end stop acts in compression only;
3. stick-slip velocity projection per carriage, with the net interface force ``f`` (from behind
   minus from ahead): friction-free velocity ``v* = v + h·f/m``. At rest (``v = 0``) the carriage
   stays at rest while ``|f| ≤ R_s`` (static capacity ``μs·m·g + A + u·F_brake``); otherwise, or
   when moving, the kinetic resistance ``R_k = μk·m·g + A + B·|v| + C·v² + u·F_brake`` acts
   against the direction of motion (of ``f`` when breaking away): ``v' = v* − dir·h·R_k/m``, but
   it never carries the carriage through zero: if ``v'`` is not in direction ``dir`` the carriage
   stops, ``v' = 0``. Davis terms are per tonne, ``F_brake = min(brake_force, adhesion·m·g)``;
4. ``δ ← δ + h·(v'_j − v'_{j+1})``, ``x ← x + h·v'``. The energy ledger charges resistance
   with the kinetic energy it takes, ``½m(v*² − v'²)``, split between brakes and friction by the
   brake's share of ``R_k``, and dampers with ``(F − F_elastic)`` times the deflection change at
   the mean of ``v`` and ``v*``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from crash_env import TrainCollisionEnv, as_scenario
from crash_env._core import SETTLED_RATE

__all__ = ["NumpyModel", "NumpyVecEnv", "simulate"]


@dataclass
class _Params:
    """The compiled scenario as arrays (column vectors for broadcasting over envs)."""

    n_car: int
    n_if: int
    n_trains: int
    h: float
    g: float
    mass: np.ndarray
    length: np.ndarray
    train_of: np.ndarray
    speed0_kmh: np.ndarray  # per train
    r_static: np.ndarray
    r_kin: np.ndarray
    davis_b: np.ndarray
    davis_c: np.ndarray
    brake_max: np.ndarray
    brake_alpha: np.ndarray
    contact: np.ndarray  # bool per interface
    barrier: np.ndarray  # bool per interface
    k: np.ndarray
    c_passive: np.ndarray
    stroke: np.ndarray
    k_stop: np.ndarray
    c_stop: np.ndarray
    c_min: np.ndarray
    c_max: np.ndarray
    c_alpha: np.ndarray
    semi: np.ndarray  # interface indices
    contacts: np.ndarray  # interface indices
    x0: np.ndarray
    gap: float


def _params(scenario: Any) -> _Params:
    """The core's compilation of ``scenario`` (:meth:`Scenario.compiled`: resistances, adhesion-
    limited brake forces, lag factors, interface kinds, initial positions), as arrays; the
    scenario's own initial speeds and gap from its fields."""
    sc = as_scenario(scenario)
    c = sc.compiled()
    d = sc.to_dict()

    def col(key):
        return np.asarray(c[key], dtype=float)[:, None]

    kind = np.asarray(c["kind"])
    return _Params(
        n_car=len(c["mass"]),
        n_if=len(kind),
        n_trains=len(d["trains"]),
        h=float(c["substep"]),
        g=float(c["g"]),
        mass=col("mass"),
        length=np.asarray(c["length"], dtype=float),
        train_of=np.asarray(c["train_of"], dtype=np.intp),
        speed0_kmh=np.array([t["speed_kmh"] for t in d["trains"]], dtype=float),
        r_static=col("r_static"),
        r_kin=col("r_kin"),
        davis_b=col("davis_b"),
        davis_c=col("davis_c"),
        brake_max=col("brake_max"),
        brake_alpha=col("brake_alpha"),
        contact=(kind == "contact")[:, None],
        barrier=np.asarray(c["is_barrier"], dtype=bool),
        k=col("stiffness"),
        c_passive=col("damping"),
        stroke=col("stroke"),
        k_stop=col("end_stop_stiffness"),
        c_stop=col("end_stop_damping"),
        c_min=col("c_min"),
        c_max=col("c_max"),
        c_alpha=col("c_alpha"),
        semi=np.asarray(c["semi"], dtype=np.intp),
        contacts=np.asarray(c["contacts"], dtype=np.intp),
        x0=np.asarray(c["x0"], dtype=float),
        gap=float(d["gap"]),
    )


class NumpyModel:
    """``num_envs`` independent copies of a scenario's state, arrays ``(rows, num_envs)``.

    Attributes: ``x``, ``v``, ``u`` (brake application) per carriage; ``delta``, ``force``,
    ``force_el``, ``c``, ``c_cmd`` per interface; ``u_cmd`` per train; the ledger ``e_damper``,
    ``e_friction``, ``e_brake``, ``e_initial`` per env; ``end_stop_now`` per env.
    """

    def __init__(self, scenario: Any, num_envs: int = 1):
        self.p = p = _params(scenario)
        self.num_envs = n = int(num_envs)
        self.x = np.zeros((p.n_car, n))
        self.v = np.zeros((p.n_car, n))
        self.u = np.zeros((p.n_car, n))
        self.u_cmd = np.zeros((p.n_trains, n))
        self.delta = np.zeros((p.n_if, n))
        self.force = np.zeros((p.n_if, n))
        self.force_el = np.zeros((p.n_if, n))
        self.c = np.zeros((p.n_if, n))
        self.c_cmd = np.zeros((p.n_if, n))
        self.e_damper = np.zeros(n)
        self.e_friction = np.zeros(n)
        self.e_brake = np.zeros(n)
        self.e_initial = np.zeros(n)
        self.end_stop_now = np.zeros(n, dtype=bool)
        self._m_inv = 1.0 / p.mass
        # Right-hand neighbour of every interface (the barrier reads a row of zeros).
        self._right = np.where(p.barrier, p.n_car, np.arange(p.n_if) + 1)
        self._v_ext = np.zeros((p.n_car + 1, n))
        self.reset(np.ones(n, dtype=bool), p.speed0_kmh[None, :].repeat(n, 0), np.full(n, p.gap))

    # --- state -----------------------------------------------------------------------------
    def reset(self, mask: np.ndarray, speeds_kmh: np.ndarray, gap: np.ndarray) -> None:
        """Put the envs in ``mask`` at rest-length deflections with train speeds ``speeds_kmh``
        (``[num_envs, n_trains]`` or ``[k, n_trains]`` for the k masked envs, km/h) and contact
        gap ``gap`` (m), passive damping, brakes released, ledger cleared."""
        p = self.p
        idx = np.nonzero(mask)[0]
        if len(idx) == 0:
            return
        speeds = np.asarray(speeds_kmh, dtype=float)
        gap = np.asarray(gap, dtype=float)
        if speeds.shape[0] == self.num_envs:
            speeds = speeds[idx]
        if gap.shape[0] == self.num_envs:
            gap = gap[idx]
        # Every contact ahead of a carriage shifts it by the gap.
        n_contacts_behind = np.concatenate([[0], np.cumsum(p.contact[:, 0])])[: p.n_car]
        self.x[:, idx] = p.x0[:, None] + n_contacts_behind[:, None] * gap[None, :]
        self.v[:, idx] = speeds[:, p.train_of].T / 3.6
        self.u[:, idx] = 0.0
        self.u_cmd[:, idx] = 0.0
        self.delta[:, idx] = np.where(p.contact, -gap[None, :], 0.0)
        self.force[:, idx] = 0.0
        self.force_el[:, idx] = 0.0
        self.c[:, idx] = p.c_passive
        self.c_cmd[:, idx] = p.c_passive
        self.e_damper[idx] = 0.0
        self.e_friction[idx] = 0.0
        self.e_brake[idx] = 0.0
        self.end_stop_now[idx] = False
        self.e_initial[idx] = (self.kinetic() + self.spring())[idx]

    def set_damping(self, semi_cmd: np.ndarray) -> None:
        """Damping commands ``[n_semi, num_envs]`` (N·s/m), clipped to each range."""
        p = self.p
        j = p.semi
        self.c_cmd[j] = np.clip(semi_cmd, p.c_min[j], p.c_max[j])

    def set_brake(self, cmd: np.ndarray) -> None:
        """Brake commands ``[n_trains, num_envs]`` in [0, 1] (clipped)."""
        self.u_cmd[:] = np.clip(cmd, 0.0, 1.0)

    def kinetic(self) -> np.ndarray:
        """Kinetic energy per env, J."""
        return (0.5 * self.p.mass * self.v**2).sum(axis=0)

    def spring(self) -> np.ndarray:
        """Elastic energy per env, J."""
        p, d = self.p, self.delta
        over = np.maximum(np.where(p.contact, d, np.abs(d)) - p.stroke, 0.0)
        e = 0.5 * p.k * d * d + 0.5 * p.k_stop * over * over
        return np.where(p.contact & (d <= 0.0), 0.0, e).sum(axis=0)

    def ledger(self) -> dict[str, np.ndarray]:
        """The energy ledger per env, J."""
        out = {
            "kinetic": self.kinetic(),
            "spring": self.spring(),
            "damper": self.e_damper.copy(),
            "friction": self.e_friction.copy(),
            "brake": self.e_brake.copy(),
            "initial": self.e_initial.copy(),
        }
        out["balance_error"] = (
            out["kinetic"] + out["spring"] + out["damper"] + out["friction"] + out["brake"] - out["initial"]
        )
        return out

    # --- dynamics --------------------------------------------------------------------------
    def substep(self) -> None:
        """Advance every env by one substep ``h`` (see the module docs)."""
        p = self.p
        h = p.h
        # 1. Lags.
        self.c += p.c_alpha * (self.c_cmd - self.c)
        self.u += p.brake_alpha * (self.u_cmd[p.train_of] - self.u)

        # 2. Interface forces from the old velocities.
        v_ext = self._v_ext
        v_ext[:-1] = self.v
        rate = self.v[: p.n_if] - v_ext[self._right]
        d = self.delta
        kd = p.k * d
        f = kd + self.c * rate
        over_c = d > p.stroke
        over_t = ~p.contact & (d < -p.stroke)
        stop = over_c | over_t
        with np.errstate(invalid="ignore"):  # inf stroke: 0 * inf in rows without an end stop
            e = np.where(over_c, p.k_stop * (d - p.stroke), p.k_stop * (d + p.stroke))
        fel = np.where(stop, kd + e, kd)
        f = np.where(stop, f + (e + p.c_stop * rate), f)
        closed = ~p.contact | (d > 0.0)
        f = np.where(closed & ~(p.contact & (f < 0.0)), f, 0.0)
        fel = np.where(closed, fel, 0.0)
        self.force, self.force_el = f, fel
        self.end_stop_now = stop.any(axis=0)

        # 3. Velocities: net force, then the stick-slip projection.
        fn = np.zeros_like(self.v)
        fn[1:] += f[: p.n_car - 1]  # interface i - 1 pushes carriage i from behind
        fn[: p.n_if] -= f  # interface i holds it back from ahead
        v = self.v
        fb = self.u * p.brake_max
        r_kin = p.r_kin + p.davis_b * np.abs(v) + p.davis_c * v * v + fb
        r_static = p.r_static + fb
        vs = v + h * fn * self._m_inv
        at_rest = v == 0.0
        # The applied force alone brings a moving carriage to or through rest (a rebound).
        crossed = ~at_rest & (vs * v <= 0.0)
        # np.sign(0) is 0 where Rust's signum(0.0) is 1; only the direction's sign matters below.
        direction = np.where(at_rest, np.sign(fn), np.where(crossed, np.where(vs >= 0.0, 1.0, -1.0), np.sign(v)))
        vk = vs - direction * h * r_kin * self._m_inv
        vk = np.where(vk * direction > 0.0, vk, 0.0)
        stuck = (at_rest & (np.abs(fn) <= r_static)) | (crossed & (np.abs(vs) <= h * r_static * self._m_inv))
        vn = np.where(stuck, 0.0, vk)
        # Resistance takes ½m(v*² − v'²); dampers are charged at the mean of v and v*.
        work = 0.5 * p.mass * (vs * vs - vn * vn)
        v_mid = 0.5 * (v + vs)
        with np.errstate(invalid="ignore", divide="ignore"):
            share = np.where(r_kin > 0.0, fb / r_kin, 0.0)
        self.e_brake += (share * work).sum(axis=0)
        self.e_friction += ((1.0 - share) * work).sum(axis=0)
        self.v = vn

        # 4. Deflections and positions with the new velocities; damper work.
        v_ext[:-1] = vn
        self.delta = d + h * (vn[: p.n_if] - v_ext[self._right])
        v_ext[:-1] = v_mid
        self.e_damper += ((f - fel) * (h * (v_mid[: p.n_if] - v_ext[self._right]))).sum(axis=0)
        self.x += h * vn

    def advance(self, n: int) -> None:
        """``n`` substeps."""
        for _ in range(n):
            self.substep()


def simulate(
    scenario: Any,
    duration: float,
    damping: Any = None,
    brake: Any = None,
    sample_dt: float = 0.01,
) -> dict[str, Any]:
    """Open-loop run of one scenario, the numpy twin of :func:`crash_env.simulate`.

    ``damping`` (N·s/m, one column per semi-active interface) and ``brake`` (0–1, one column per
    train): a scalar, one row, or rows applied from sample ``k`` on (the last held). Returns a
    dict with ``t``, ``x``, ``v``, ``a``, ``force``, ``deflection``, ``damping``, ``brake`` (rows =
    samples) and ``energy`` (the ledger series).
    """
    m = NumpyModel(scenario, 1)
    p = m.p
    n_sub = int(round(sample_dt / p.h))
    steps = max(int(round(duration / sample_dt)), 1)

    def schedule(values, cols):
        if values is None:
            return None
        a = np.asarray(values, dtype=float)
        return np.broadcast_to(a, (1, cols)) if a.ndim < 2 else a

    dmp, brk = schedule(damping, len(p.semi)), schedule(brake, p.n_trains)
    rec: dict[str, list] = {k: [] for k in ("x", "v", "force", "deflection", "damping", "brake")}
    energy: dict[str, list] = {k: [] for k in ("kinetic", "spring", "damper", "friction", "brake", "balance_error")}

    def record():
        rec["x"].append(m.x[:, 0].copy())
        rec["v"].append(m.v[:, 0].copy())
        rec["force"].append(m.force[:, 0].copy())
        rec["deflection"].append(m.delta[:, 0].copy())
        rec["damping"].append(m.c[:, 0].copy())
        rec["brake"].append(m.u[:, 0].copy())
        for k, val in m.ledger().items():
            if k in energy:
                energy[k].append(float(val[0]))

    record()
    for k in range(steps):
        if dmp is not None:
            m.set_damping(dmp[min(k, len(dmp) - 1)][:, None])
        if brk is not None:
            m.set_brake(brk[min(k, len(brk) - 1)][:, None])
        m.advance(n_sub)
        record()
    out: dict[str, Any] = {k: np.array(v) for k, v in rec.items()}
    out["t"] = np.arange(steps + 1) * sample_dt
    a = np.zeros_like(out["v"])
    a[1:] = np.diff(out["v"], axis=0) / sample_dt
    a[0] = a[1]
    out["a"] = a
    out["energy"] = {k: np.array(v) for k, v in energy.items()}
    out["energy"]["initial"] = float(m.e_initial[0])
    return out


def _group(name: str) -> tuple[str, int | None]:
    """``"closing_rate[3]"`` -> ``("closing_rate", 3)``; ``"time"`` -> ``("time", None)``."""
    head, _, tail = name.partition("[")
    return head, int(tail.rstrip("]")) if tail else None


class NumpyVecEnv:
    """The environment's episode logic over a :class:`NumpyModel` batch (benchmark yardstick).

    Same spaces, action map, observation layout, reward (``−Δ(peak deceleration)/g``, the jerk
    and run-out terms), termination and truncation rules and same-step auto-reset as the native
    vector envs. What is configuration rather than equations comes from a native env built with
    the same arguments (``self.core``): the resolved config (ranges, control step, time limit,
    reward weights, defaults per action mode), the observation and action layouts
    (``obs_names``, ``action_names``), the observation scales, the log-scaled damping map and its
    inverse, and the settling rate. Its random draws come from numpy, so episodes are not the
    native ones, unless ``draw`` supplies them: ``draw(idx)`` returns the striking train's
    speeds (km/h) and the gaps (m) for the envs ``idx`` being reset
    (``tests/test_numpy_episode.py`` reads the native env's). ``step`` takes actions
    ``[num_envs, act_dim]`` in [−1, 1] and returns ``(obs, reward, terminated, truncated)``;
    ``final_obs`` then holds the last observation of every env (meaningful where an episode
    ended). ``env_kwargs`` are :class:`crash_env.TrainCollisionEnv`'s (``speed_range_kmh``,
    ``gap_range_m``, ``control_dt``, ``max_time``, ``reward_runout``, ``reward_jerk``).
    """

    def __init__(
        self,
        num_envs: int,
        scenario: Any = "default-2v2",
        action_mode: str = "damping",
        *,
        seed: int | None = None,
        draw: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
        **env_kwargs: Any,
    ):
        self.core = core = TrainCollisionEnv(scenario=scenario, action_mode=action_mode, **env_kwargs).core
        self.model = m = NumpyModel(core.scenario, num_envs)
        p = m.p
        cfg = core.config
        if cfg["observe_accel"]:
            raise ValueError("observe_accel: the numpy twin writes the default observation only")
        self.num_envs = n = int(num_envs)
        self.speed_range = cfg["speed_range_kmh"]
        self.gap_range = cfg["gap_range_m"]
        self.dt = cfg["control_dt"]
        self.w_jerk = cfg["reward_jerk"]
        self.w_runout = cfg["reward_runout"]
        self.settled_rate = SETTLED_RATE
        self.n_sub = int(round(self.dt / p.h))
        self.max_steps = core.max_steps
        self.act_dim = core.act_dim
        self.obs_dim = core.obs_dim
        # Actions: which columns command which interface's damping, which train's brake.
        acts = [_group(a) for a in core.action_names]
        self._act_damping = [(k, j) for k, (g, j) in enumerate(acts) if g == "damping"]
        self._act_brake = np.array([k for k, (g, _) in enumerate(acts) if g == "brake"], dtype=np.intp)
        # Observations: the entries are gathered from rows of physical quantities (below, in
        # `_obs`) in the core's order and divided by its scales; the damping entries (scale NaN)
        # are the core's inverse of the damping map.
        offsets, at = {}, 0
        for g, rows in (
            ("v", p.n_car),
            ("deflection", p.n_if),
            ("closing_rate", p.n_if),
            ("damping", p.n_if),
            ("brake", p.n_trains),
            ("gap", p.n_if),
            ("peak_decel", 1),
            ("time", 1),
        ):
            offsets[g], at = at, at + rows
        names = [_group(nm) for nm in core.obs_names]
        self._obs_rows = np.array([offsets[g] + (i or 0) for g, i in names], dtype=np.intp)
        scales = np.asarray(core.obs_scales, dtype=float)[:, None]
        self._obs_scale = np.where(np.isnan(scales), 1.0, scales)
        self._raw = np.zeros((at, n))
        self._damping_rows = offsets["damping"] + p.semi
        self.rng = np.random.default_rng(seed)
        self.draw = draw if draw is not None else self._draw
        self._train_count = np.bincount(p.train_of, minlength=p.n_trains)[:, None]
        self.steps = np.zeros(n, dtype=np.int64)
        self.peak = np.zeros(n)
        self.impacted = np.zeros(n, dtype=bool)
        self.impact_speed = np.zeros(n)
        self.com_impact = np.zeros(n)
        self.runout = np.zeros(n)
        self.accel = np.zeros((p.n_car, n))
        self.max_def = np.zeros((p.n_if, n))
        self.final_obs = np.zeros((n, self.obs_dim), dtype=np.float32)

    def reset(self, mask: np.ndarray | None = None) -> np.ndarray:
        m, p = self.model, self.model.p
        mask = np.ones(self.num_envs, dtype=bool) if mask is None else mask
        idx = np.flatnonzero(mask)
        speed, gap = self.draw(idx)
        speeds = np.broadcast_to(p.speed0_kmh, (len(idx), p.n_trains)).copy()
        speeds[:, 0] = speed
        m.reset(mask, speeds, np.asarray(gap, dtype=float))
        self.steps[mask] = 0
        self.peak[mask] = 0.0
        self.impacted[mask] = False
        self.impact_speed[mask] = 0.0
        self.com_impact[mask] = 0.0
        self.runout[mask] = 0.0
        self.accel[:, mask] = 0.0
        self.max_def[:, mask] = 0.0
        return self._obs()

    def _draw(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Striking-train speeds (km/h) and contact gaps (m) for the envs ``idx``: uniform over the
        configured ranges, from numpy's generator."""
        k = len(idx)
        lo, hi = self.speed_range
        glo, ghi = self.gap_range
        return lo + (hi - lo) * self.rng.random(k), glo + (ghi - glo) * self.rng.random(k)

    def _com(self) -> np.ndarray:
        p = self.model.p
        return (p.mass * self.model.x).sum(axis=0) / p.mass.sum()

    def _rate(self, v: np.ndarray) -> np.ndarray:
        """Closing rate of every interface for velocities ``v`` (the barrier stands still)."""
        m = self.model
        return v[: m.p.n_if] - np.vstack([v, np.zeros((1, self.num_envs))])[m._right]

    def _obs(self) -> np.ndarray:
        m, p = self.model, self.model.p
        o, raw = 0, self._raw
        for rows in (m.v, m.delta, self._rate(m.v)):
            raw[o : o + len(rows)] = rows
            o += len(rows)
        for j, row in zip(p.semi, self._damping_rows, strict=True):
            raw[row] = self.core.action_of_damping(int(j), m.c[j])
        o += p.n_if
        brake = np.zeros((p.n_trains, self.num_envs))
        np.add.at(brake, p.train_of, m.u)
        raw[o : o + p.n_trains] = brake / self._train_count
        o += p.n_trains
        raw[o : o + p.n_if] = np.maximum(-m.delta, 0.0)
        raw[o + p.n_if] = self.peak
        raw[o + p.n_if + 1] = self.steps * self.dt
        return (raw[self._obs_rows] / self._obs_scale).T.astype(np.float32)

    def step(self, actions: np.ndarray):
        m, p = self.model, self.model.p
        a = np.asarray(actions, dtype=float).T  # [act_dim, num_envs]
        for k, j in self._act_damping:
            # The core's map clips the action to [-1, 1]; the command is clipped to the range.
            m.c_cmd[j] = np.clip(self.core.damping_of_action(j, a[k]), p.c_min[j, 0], p.c_max[j, 0])
        if len(self._act_brake):
            m.set_brake(0.5 * (np.clip(a[self._act_brake], -1.0, 1.0) + 1.0))
        v_start = m.v.copy()
        stop_seen = np.zeros(self.num_envs, dtype=bool)
        for _ in range(self.n_sub):
            m.substep()
            stop_seen |= m.end_stop_now
        acc = (m.v - v_start) / self.dt
        jerk = np.abs(acc - self.accel).max(axis=0)
        self.accel = acc
        a_max = np.abs(acc).max(axis=0)
        p_prev = self.peak
        peak = np.maximum(p_prev, a_max)
        self.peak = peak
        self.steps += 1
        # Impact detection (the closing speed at the start of the step), stroke use, closing rates.
        rate = self._rate(m.v)
        d = m.delta
        cont = p.contacts
        com = self._com()
        hit = (d[cont] > 0.0).any(axis=0) & ~self.impacted
        if hit.any():
            j = cont[np.argmax(d[cont] > 0.0, axis=0)]
            cols = np.arange(self.num_envs)
            self.impact_speed = np.where(hit, self._rate(v_start)[j, cols], self.impact_speed)
            self.com_impact = np.where(hit, com, self.com_impact)
            self.impacted |= hit
        self.max_def = np.maximum(self.max_def, np.where(p.contact, d, np.abs(d)))
        # Settled: every interface closing slower than the settling rate, or, for a contact,
        # separating (opening and transmitting nothing: the gap open, or an absorber without a
        # spring left compressed while the trains drift apart).
        slow = np.abs(rate) < self.settled_rate
        separating = (rate <= 0.0) & ((d <= 0.0) | (m.force <= 0.0))
        settled = np.where(p.contact, separating | slow, slow).all(axis=0)
        spread_ok = a_max <= 0.5 * peak
        runout = np.where(self.impacted, com - self.com_impact, self.runout)
        reward = -(peak - p_prev) / p.g - self.w_runout * (runout - self.runout) - self.w_jerk * jerk / p.g
        self.runout = runout
        all_rest = (m.v == 0.0).all(axis=0)
        terminated = all_rest | (self.impacted & settled & spread_ok)
        truncated = ~terminated & (self.steps >= self.max_steps)
        done = terminated | truncated
        m.kinetic()  # the ledger the native env keeps per step
        m.spring()
        if done.any():
            self.final_obs = self._obs()
            obs = self.reset(done)
        else:
            obs = self._obs()
        return obs, reward.astype(np.float32), terminated, truncated
