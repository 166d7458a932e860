"""The native Stable-Baselines3 ``VecEnv`` over the same Rust core as the Gymnasium envs.

Importing this module needs ``stable-baselines3`` (the ``train`` extra).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from ._common import Recycler, check_actions, check_seed, make_core, parse_reset_options, seeds_list, spaces_of


class EnvView:
    """One env of the batch seen on its own: what ``get_attr``/``set_attr``/``env_method`` reach."""

    def __init__(self, vec: TrainCollisionVecEnv, index: int):
        self._vec = vec
        self.index = index
        self.render_mode = vec.render_mode
        self.observation_space = vec.observation_space
        self.action_space = vec.action_space
        self.scenario = vec.scenario
        self.action_mode = vec.core.action_mode
        self.obs_names = list(vec.core.obs_names)
        self.action_names = list(vec.core.action_names)

    def info(self, final_episode: bool = False) -> dict[str, Any]:
        """Episode summary (the current episode, or the one that just ended)."""
        return self._vec.core.info(self.index, final_episode=final_episode)

    def state(self) -> dict[str, Any]:
        """Physical state of this env."""
        return self._vec.core.state(self.index)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> np.ndarray:
        """Reset just this env; returns its first observation."""
        kw = parse_reset_options(options)
        self._vec.core.reset(self._vec._obs, seeds=[] if seed is None else [int(seed)], only=[self.index], **kw)
        return self._vec._obs[self.index].copy()


class TrainCollisionVecEnv(VecEnv):
    """``num_envs`` crash_env environments as one SB3 ``VecEnv``, stepped natively in Rust.

    Same-step reset: when an env's episode ends, the observation returned for it is the new
    episode's first, and its ``info`` holds ``terminal_observation``, ``TimeLimit.truncated``
    and the ended episode's summary (``peak_decel_g``, ``impact_speed_kmh``, ``stroke_used``,
    ``end_stop_hit``, ``energy`` ...). Infos of envs still running are empty dicts. Works under
    ``VecMonitor`` and ``VecNormalize``.

    ``seed(s)`` seeds env ``i`` with ``s + i`` at the next ``reset()``, matching a single
    ``TrainCollisionEnv`` reset with seed ``s + i``. ``set_options({"speed_kmh": ...})`` fixes the
    next reset's speed or gap.

    Args:
        num_envs: number of environments.
        num_threads: threads, the calling one included (0: one per core); a step smaller than
            4096 carriage-lanes (envs × carriages) runs on the calling thread alone.
        render_mode: ``None`` or ``"rgb_array"`` (renders env 0).
        **env_kwargs: the single env's arguments (``scenario``, ``action_mode``, ...).
    """

    def __init__(self, num_envs: int = 1, num_threads: int = 1, render_mode: str | None = None, **env_kwargs: Any):
        if render_mode is not None and render_mode != "rgb_array":
            raise ValueError(f"render_mode = {render_mode!r}: must be None or 'rgb_array'")
        self._kwargs = dict(env_kwargs)
        self.core = make_core(**env_kwargs, num_envs=num_envs, num_threads=num_threads, autoreset=True)
        self.scenario = self.core.scenario
        self.render_mode = render_mode
        act, obs = spaces_of(self.core)
        n, d = self.core.num_envs, self.core.obs_dim
        self._obs = np.zeros((n, d), dtype=np.float32)
        self._final = np.zeros((n, d), dtype=np.float32)
        self._rew = np.zeros(n, dtype=np.float32)
        self._term = np.zeros(n, dtype=bool)
        self._trunc = np.zeros(n, dtype=bool)
        self._actions: np.ndarray | None = None
        self._recycler = Recycler()
        self._renderer = None
        self.observation_space = obs
        self.action_space = act
        self.num_envs = n
        self.views = [EnvView(self, i) for i in range(n)]
        super().__init__(n, obs, act)
        # VecEnv.__init__ derives metadata from render_mode; rgb_array is what we draw.
        self.metadata = {"render_modes": ["rgb_array"] if render_mode else []}

    @property
    def num_threads(self) -> int:
        return self.core.num_threads

    def seed(self, seed: int | Sequence[int] | None = None) -> Sequence[int | None]:
        """Seed env ``i`` with ``seed + i`` at the next ``reset()`` (a random base when None), or,
        given a list of one seed per env, env ``i`` with ``seed[i]``."""
        if seed is not None and not isinstance(seed, (int, np.integer)):
            seeds = seeds_list(seed, self.num_envs)
            self._seeds = list(seeds)
            return seeds
        if seed is not None:
            base = check_seed(seed)
            if base + self.num_envs > 2**64:
                raise ValueError(f"seed = {seed}: seed + num_envs must stay below 2**64")
        return super().seed(seed)

    def reset(self):
        # Check every env's seed and options before any env is touched.
        seeds = [None if s is None else check_seed(s, f"seed of env {i}") for i, s in enumerate(self._seeds)]
        kws = [parse_reset_options(o) for o in self._options]
        if all(s is None for s in seeds) and not any(kws):
            self.core.reset(self._obs)
        elif not any(kws) and all(s is not None for s in seeds):
            self.core.reset(self._obs, seeds=seeds)
        else:
            for i, (s, kw) in enumerate(zip(seeds, kws, strict=True)):
                self.core.reset(self._obs, seeds=[] if s is None else [s], only=[i], **kw)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        a = self._actions
        if np.ndim(a) == 1 and self.core.act_dim == 1 and np.shape(a)[0] == self.num_envs:
            a = np.reshape(a, (-1, 1))
        a = check_actions(a, (self.num_envs, self.core.act_dim))
        self._actions = None
        self.core.step(a, self._obs, self._rew, self._term, self._trunc, self._final)
        dones = self._term | self._trunc
        # One fresh dict per env, as SB3 expects (about 0.2 ms at 4096 envs, ~10 % of a step).
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            info = self.core.info(int(i), final_episode=True)
            info["terminal_observation"] = self._final[i].copy()
            info["TimeLimit.truncated"] = bool(self._trunc[i] and not self._term[i])
            infos[i] = info
        # Fresh-looking arrays in recycled memory (see Recycler): no page faults each step.
        return self._recycler.copy("obs", self._obs), self._recycler.copy("reward", self._rew), dones, infos

    def close(self) -> None:
        pass

    def _indices(self, indices: VecEnvIndices) -> Iterable[int]:
        return self._get_indices(indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.views[i], attr_name) for i in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for i in self._indices(indices):
            setattr(self.views[i], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        return [getattr(self.views[i], method_name)(*method_args, **method_kwargs) for i in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None for _ in range(self.num_envs)]
        from .render import render_env

        return [render_env(self, i) for i in range(self.num_envs)]

    def render(self, mode: str | None = None) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        from .render import render_env

        return render_env(self)

    def __getstate__(self):
        return {"kwargs": self._kwargs, "num_envs": self.num_envs, "num_threads": self.core.num_threads,
                "render_mode": self.render_mode, "core_state": self.core.snapshot()}

    def __setstate__(self, state):
        self.__init__(state["num_envs"], state["num_threads"], state["render_mode"], **state["kwargs"])
        self.core.restore(state["core_state"])
