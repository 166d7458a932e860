"""Vector envs for training: the fixed-speed evaluation set, the training-only early end and the
training-only potential-based reward shaping."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

from crash_env.sb3 import TrainCollisionVecEnv
from crash_env.tasks import EVAL_SEED


class FixedSpeedVecEnv(TrainCollisionVecEnv):
    """A native SB3 VecEnv whose env ``i`` starts every ``reset()`` at ``speeds_kmh[i]``, seeded
    ``EVAL_SEED + i``: a deterministic evaluation set for
    ``EvalCallback``. (The plain ``set_options`` lasts for one ``reset()`` only;
    ``evaluate_policy`` resets at every evaluation.) Episodes that auto-reset inside the batch draw
    random speeds, but ``evaluate_policy`` with ``n_eval_episodes = num_envs`` counts only the
    first of each env."""

    def __init__(self, speeds_kmh: Sequence[float], num_threads: int = 1, **env_kwargs):
        self.speeds_kmh = [float(v) for v in speeds_kmh]
        super().__init__(len(self.speeds_kmh), num_threads, **env_kwargs)

    def reset(self):
        self.set_options([{"speed_kmh": v} for v in self.speeds_kmh])
        self.seed(EVAL_SEED)  # env i: EVAL_SEED + i, so the gap (braking modes) repeats too
        return super().reset()

    def __getstate__(self):
        st = super().__getstate__()
        st["speeds_kmh"] = self.speeds_kmh
        return st

    def __setstate__(self, state):
        self.__init__(state["speeds_kmh"], state["num_threads"], **state["kwargs"])


class _ContactReader(VecEnvWrapper):
    """A training-only wrapper (``enabled=False``: a pass-through, for the evaluation env's wrapper
    layers) that reads the contacts' closing rates and the running peak from raw observations."""

    def __init__(self, venv, enabled: bool):
        super().__init__(venv)
        self.enabled = enabled
        core, sc = venv.core, venv.scenario  # SB3's wrappers pass attributes through
        self.names = list(core.obs_names)
        self.scales = np.asarray(core.obs_scales, dtype=float)
        self.rate_idx = [self.names.index(f"closing_rate[{j}]") for j in sc.contact_interfaces]
        self.peak_idx = self.names.index("peak_decel")
        self.peak_scale_g = float(self.scales[self.peak_idx] / sc.g)  # g per unit of the peak entry

    def peak_g(self, obs: np.ndarray) -> np.ndarray:
        return obs[:, self.peak_idx] * self.peak_scale_g


class EarlyEndVecEnv(_ContactReader):
    """**Training only**: an episode also terminates once every contact has been opening
    (closing rate < 0) for ``open_steps`` control steps after the impact and no carriage
    decelerates at more than ``spread`` × the running peak.

    Why: crash_env terminates only when each contact is open *and* opening or settled. A contact
    absorber with no spring stays geometrically compressed after the trains part, so its
    deflection stays positive while the trains drift apart, and well-damped episodes run to the
    3 s time limit: about ten times the 0.2–0.5 s the collision lasts, all with zero reward.
    Evaluation always uses the unwrapped env, so reported peaks are those of full episodes.
    ``enabled=False`` gives a pass-through wrapper (the eval env needs the same wrapper layers
    as the training env for SB3 to sync the ``VecNormalize`` statistics)."""

    def __init__(self, venv: TrainCollisionVecEnv, open_steps: int = 5, spread: float = 0.5, enabled: bool = True):
        super().__init__(venv, enabled)
        self.open_steps, self.spread = open_steps, spread
        sc = venv.scenario
        self.v_idx = [self.names.index(f"v[{i}]") for i in range(sc.n_carriages)]
        v_scales = self.scales[self.v_idx]  # m/s per unit of the velocity entries (one scale for all)
        if not np.all(v_scales == v_scales[0]):
            raise ValueError("velocity observations with different scales")
        self.v_scale = float(v_scales[0])
        self.dt = venv.core.control_dt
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
        if not self.enabled:
            return obs, rew, dones, infos
        prev = self.prev_obs if self.prev_obs is not None else obs
        peak = self.peak_g(obs)
        accel = np.abs(obs[:, self.v_idx] - prev[:, self.v_idx]).max(axis=1) * self.v_scale / self.dt / self.g
        opening = (obs[:, self.rate_idx] < 0).all(axis=1) & (peak > 0)
        self.open_count = np.where(opening & ~dones, self.open_count + 1, 0)
        end = (~dones) & (self.open_count >= self.open_steps) & (accel <= self.spread * peak)
        for i in map(int, np.nonzero(end)[0]):
            infos[i] = self.venv.core.info(i) | {"terminal_observation": obs[i].copy(), "TimeLimit.truncated": False,
                                                 "early_end": True}
            obs[i] = self.venv.env_method("reset", indices=[i])[0]
            dones[i] = True
            self.open_count[i] = 0
        self.prev_obs = obs.copy()
        return obs, rew, dones, infos


class ShapingVecEnv(_ContactReader):
    """**Training only**: potential-based reward shaping, ``r' = r + γ·Φ(s') − Φ(s)`` (Ng, Harada
    and Russell, 1999), which keeps every optimal policy of the discounted task, with

        ``Φ(s) = −weight · max(P, κ · v_c)``

    ``P`` the running peak (g), ``v_c`` the contacts' largest closing speed (km/h, ≥ 0) and ``κ``
    (``kappa``, g per km/h) the peak an impact at that speed is expected to cost. Without shaping,
    braking is paid for at once (it raises ``P`` by the brake's deceleration) and pays off only at
    the impact, hundreds of steps later; under ``Φ`` the closing speed a braking step removes is
    credited in that step, and through the contact ``Φ`` follows the peak as it builds.
    ``Φ = 0`` at a terminal state (the episode ends; a time limit keeps ``Φ`` of the last
    observation, which SB3 bootstraps from), so the undiscounted shaped return is
    ``−peak − Φ(s₀)``: the peak plus a constant of the initial state. ``enabled=False`` passes the
    rewards through (for the evaluation env's wrapper layers)."""

    def __init__(self, venv, gamma: float, kappa: float = 0.33, weight: float = 1.0, enabled: bool = True):
        super().__init__(venv, enabled)
        if not (np.isfinite(kappa) and kappa >= 0 and np.isfinite(weight) and weight >= 0):
            raise ValueError(f"shaping: kappa = {kappa!r}, weight = {weight!r}: must be finite numbers >= 0")
        if not 0 < gamma <= 1:
            raise ValueError(f"shaping: gamma = {gamma!r}: must be in (0, 1]")
        self.gamma, self.kappa, self.weight = float(gamma), float(kappa), float(weight)
        self.rate_scale_kmh = self.scales[self.rate_idx] * 3.6  # km/h per unit of each closing-rate entry
        self.phi: np.ndarray | None = None

    def potential(self, obs: np.ndarray) -> np.ndarray:
        """``Φ`` of a batch of raw observations."""
        obs = np.atleast_2d(obs)
        peak = self.peak_g(obs)
        vc = np.clip(obs[:, self.rate_idx] * self.rate_scale_kmh, 0, None).max(axis=1)
        return -self.weight * np.maximum(peak, self.kappa * vc)

    def reset(self):
        obs = self.venv.reset()
        self.phi = self.potential(obs)
        return obs

    def step_wait(self):
        obs, rew, dones, infos = self.venv.step_wait()
        if not self.enabled:
            return obs, rew, dones, infos
        phi_next = self.potential(obs)
        phi_end = phi_next.copy()  # Φ of the state the step reached
        for i in np.nonzero(dones)[0]:
            truncated = infos[i].get("TimeLimit.truncated", False)
            phi_end[i] = self.potential(infos[i]["terminal_observation"])[0] if truncated else 0.0
        prev = self.phi if self.phi is not None else phi_next
        rew = (rew + self.gamma * phi_end - prev).astype(np.float32)
        self.phi = phi_next  # a done lane's obs is its next episode's first
        return obs, rew, dones, infos
