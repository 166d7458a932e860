"""Hand-written controllers the policy is compared with: passive dampers, constant damping
(one value for every episode or one per episode: the fixed-damping baselines), the "spend the
remaining stroke at constant force" feedback law, and full emergency braking.

A controller maps a batch of observations ``(n, obs_dim)`` to actions ``(n, act_dim)``, or is
one constant action row. Everything physical (observation scales, the damping action map,
stiffnesses, masses) is read from the native core and the compiled scenario."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

import crash_env

Controller = Callable[[np.ndarray], np.ndarray]

#: The stroke margins the feedback law is tuned over (evaluation, reference data, oracle warm starts).
MARGINS = (0.6, 0.7, 0.8, 0.9, 1.0)
#: The parameters of :func:`braking_law` that the reference data records of its tuned law.
BRAKING_LAW_PARAMS = ("release_ttc", "safety", "struck_brake", "margin")


class Layout:
    """Where things sit in observations and actions, and the compiled model, for hand-written laws."""

    def __init__(self, env_kwargs: dict[str, Any]):
        probe = crash_env.TrainCollisionEnv(**env_kwargs)
        self.core, self.scenario = core, sc = probe.core, probe.scenario
        self.model = sc.compiled()
        self.names = list(core.obs_names)
        self.obs_scales = np.asarray(core.obs_scales, dtype=float)  # NaN: log-normalised
        self.action_mode = core.action_mode
        self.act_dim = core.act_dim
        self.semi = list(self.model["semi"])
        #: Column of the first brake action: after the dampers' in mode ``both``, else 0.
        self.brake_col = len(self.semi) if self.action_mode == "both" else 0
        kinds = list(self.model["kind"])
        #: The interface of the first contact between trains (``None``: none, e.g. a barrier only).
        self.contact = kinds.index("contact") if "contact" in kinds else None
        n_if = sc.n_interfaces
        self.idx_def = [self.names.index(f"deflection[{j}]") for j in range(n_if)]
        self.idx_rate = [self.names.index(f"closing_rate[{j}]") for j in range(n_if)]
        self.strokes = np.asarray(self.model["stroke"], dtype=float)
        self.stiffness = np.asarray(self.model["stiffness"], dtype=float)
        self.c_range = [(self.model["c_min"][j], self.model["c_max"][j]) for j in self.semi]
        self.passive = probe.passive_action()
        self.passive_damping = np.asarray([core.passive_damping[j] for j in self.semi], dtype=float)
        self.masses = m = np.asarray(self.model["mass"], dtype=float)
        # Reduced mass across every interface: everything behind it against everything ahead.
        self.mu = np.empty(n_if)
        for j in range(n_if):
            left, right = m[: j + 1].sum(), m[j + 1:].sum()
            self.mu[j] = left if right == 0 else left * right / (left + right)

    def c_grid(self, n: int) -> np.ndarray:
        """``n`` constant dampings (N·s/m) on a log grid spanning every semi-active damper's range."""
        return np.geomspace(min(r[0] for r in self.c_range), max(r[1] for r in self.c_range), n)

    def approach(self) -> tuple[int, int, int, float, int]:
        """What a law of the approach reads at the first contact ``j``: the observation indices of
        ``v[j]``, ``v[j+1]`` and ``gap[j]``, the striking train's brake capacity (m/s²: its brake
        forces over its mass) and that train's index."""
        j = self.contact
        train_of = np.asarray(self.model["train_of"])
        striking = train_of == train_of[j]
        a_max = float(np.sum(np.asarray(self.model["brake_max"], dtype=float)[striking]) / self.masses[striking].sum())
        return self.names.index(f"v[{j}]"), self.names.index(f"v[{j + 1}]"), self.names.index(f"gap[{j}]"), a_max, \
            int(train_of[j])

    def damping_action(self, c: np.ndarray) -> np.ndarray:
        """Normalised actions for damping values ``c [n, S]`` (the core's map, clipped to the range)."""
        c = np.asarray(c, dtype=float)
        cols = [self.core.action_of_damping(j, c[:, k]) for k, j in enumerate(self.semi)]
        return np.stack(cols, axis=1).astype(np.float32) if cols else np.zeros((c.shape[0], 0), np.float32)

    def full(self, damping_part: np.ndarray, brake: float = -1.0) -> np.ndarray:
        """Complete action rows: damping entries, then brake entries (``brake`` in [-1, 1])."""
        n = damping_part.shape[0]
        if self.action_mode == "damping":
            return damping_part
        nb = self.act_dim - self.brake_col
        b = np.full((n, nb), brake, dtype=np.float32)
        return b if self.action_mode == "braking" else np.concatenate([damping_part, b], axis=1)


def constant_damping(layout: Layout, c: float | Sequence[float], brake: float = -1.0) -> np.ndarray:
    """The constant action holding every semi-active damper at ``c`` (N·s/m)."""
    cc = np.broadcast_to(np.asarray(c, dtype=float), (len(layout.semi),)).reshape(1, -1)
    return layout.full(layout.damping_action(cc), brake)[0]


def per_env_constant(layout: Layout, c_per_env: Sequence[float]) -> Controller:
    """Env ``i`` of the batch holds every semi-active damper at ``c_per_env[i]``."""
    rows = np.stack([constant_damping(layout, c) for c in c_per_env])
    return lambda obs: rows


def emergency_braking(layout: Layout) -> np.ndarray:
    """Brakes fully on from the start, dampers at their passive setting (braking modes only)."""
    if layout.action_mode == "damping":
        raise ValueError("emergency braking needs a braking action mode")
    if layout.action_mode == "both":
        return constant_damping(layout, layout.passive_damping, brake=1.0)
    return np.ones(layout.act_dim, dtype=np.float32)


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
    def_scale = layout.obs_scales[idx_d]  # m per unit of the deflection entries
    rate_scale = layout.obs_scales[idx_r]  # m/s per unit of the closing-rate entries
    passive_c = layout.passive_damping
    hi = np.array([r[1] for r in layout.c_range])

    def act(obs: np.ndarray) -> np.ndarray:
        delta = np.maximum(obs[:, idx_d].astype(float) * def_scale, 0.0)  # an open gap is no stroke
        v = obs[:, idx_r].astype(float) * rate_scale
        rem = np.maximum(margin * (s - delta), 1e-3)
        force = mu * v**2 / (2 * rem)
        c = np.where(v > 0.05, (force - k * delta) / np.maximum(v, 0.05), passive_c)
        c = np.where(np.isfinite(s), c, passive_c)
        c = np.where(rem <= 1e-3, hi, c)
        return layout.full(layout.damping_action(c), brake)

    return act


def braking_law(layout: Layout, release_ttc: float | None = 0.0, safety: float = 0.9, struck_brake: float = -1.0,
                margin: float | None = None) -> Controller:
    """"Stop short if you can, else brake and release before the contact", on the striking train's
    closing speed ``v`` and open gap ``g`` at the contact: the deceleration that stops it within
    the gap is ``a_req = v²/(2g)``. While that is within ``safety`` × the train's brake capacity
    (its brake forces, adhesion-limited, over its mass), command the brake level that delivers it,
    ``u = a_req/(safety·a_max)`` (closed loop: the train stops at about the contact with the
    least deceleration); otherwise brake fully until the time to contact ``g/v`` falls below
    ``release_ttc`` (s), then release, so that the brakes (build-up lag) no longer add to the
    striking train's deceleration in the impact (``0``: release at the contact; ``None``: hold
    them through the impact). The other trains' brakes are held at
    ``struck_brake``; in ``both`` modes the dampers follow :func:`feedback_law` at ``margin``
    (passive if ``None``)."""
    if layout.action_mode == "damping":
        raise ValueError("the braking law needs a braking action mode")
    if layout.contact is None:
        raise ValueError("the braking law needs a contact between trains")
    *iv, ig, a_max, own = layout.approach()
    v_scale, g_scale = layout.obs_scales[iv], layout.obs_scales[ig]
    damper = feedback_law(layout, margin) if margin is not None and layout.action_mode == "both" else None
    n_semi = layout.brake_col

    def act(obs: np.ndarray) -> np.ndarray:
        v = np.maximum(obs[:, iv[0]] * v_scale[0] - obs[:, iv[1]] * v_scale[1], 0.0)
        g = np.maximum(obs[:, ig] * g_scale, 0.0)
        a_req = v**2 / (2 * np.maximum(g, 1e-3))
        ttc = np.where(v > 1e-3, g / np.maximum(v, 1e-3), np.inf)
        if release_ttc is None:  # brakes held through the impact
            u = np.where(a_req <= safety * a_max, a_req / (safety * a_max), 1.0)
            u = np.where(g <= 0.0, 1.0, u)
        else:
            u = np.where(a_req <= safety * a_max, a_req / (safety * a_max), np.where(ttc > release_ttc, 1.0, 0.0))
            u = np.where(g <= 0.0, 0.0, u)  # in contact: released
        out = layout.full(damper(obs)[:, :n_semi] if damper is not None else
                          np.repeat(layout.damping_action(layout.passive_damping[None]), len(obs), axis=0),
                          struck_brake)
        out[:, n_semi + own] = 2 * np.clip(u, 0.0, 1.0) - 1
        return out

    return act


def tuned_braking_law(layout: Layout, entry: dict[str, Any]) -> Controller:
    """:func:`braking_law` with the parameters (:data:`BRAKING_LAW_PARAMS`) of a reference entry."""
    return braking_law(layout, **{k: entry[k] for k in BRAKING_LAW_PARAMS})


def tune_margin(mean_peak: Callable[[float], float]) -> tuple[float, dict[float, float]]:
    """The stroke margin of :data:`MARGINS` with the lowest ``mean_peak(margin)`` (the first of
    equals), and every margin's score."""
    scores = {m: float(mean_peak(m)) for m in MARGINS}
    return min(scores, key=scores.get), scores
