"""The native Stable-Baselines3 ``VecEnv`` over the same Rust core as the Gymnasium envs.

Importing this module needs ``stable-baselines3`` (the ``train`` extra).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from . import _core
from ._common import ENV_KWARGS, RENDER_MODES, NativeFace, Recycler, check_kwargs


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
        self.obs_names = vec.obs_names
        self.action_names = vec.action_names

    def info(self, final_episode: bool = False) -> dict[str, Any]:
        """Episode summary (the current episode, or the one that just ended)."""
        return self._vec.core.info(self.index, final_episode=final_episode)

    def state(self) -> dict[str, Any]:
        """Physical state of this env."""
        return self._vec.core.state(self.index)

    def passive_action(self) -> np.ndarray:
        """The action that holds every damper at its passive setting, brakes released."""
        return self._vec.passive_action()

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> np.ndarray:
        """Reset just this env; returns its first observation."""
        seeds = None if seed is None else [seed if i == self.index else 0 for i in range(self._vec.num_envs)]
        mask = np.arange(self._vec.num_envs) == self.index
        # A non-dict `options` goes to the core as it is, which refuses it by name.
        opts = {**options, "reset_mask": mask} if isinstance(options, dict) else options
        with self._vec.core:  # one call to other threads (see BatchEnv.__enter__)
            self._vec.core.reset(self._vec._obs, seed=seeds, options={"reset_mask": mask} if opts is None else opts,
                                 allow_mask=True)
            return self._vec._obs[self.index].copy()


class TrainCollisionVecEnv(NativeFace, VecEnv):
    """``num_envs`` crash_env environments as one SB3 ``VecEnv``, stepped natively in Rust.

    Same-step reset: when an env's episode ends, the observation returned for it is the new
    episode's first, and its ``info`` holds ``terminal_observation``, ``TimeLimit.truncated``
    and the ended episode's summary (``peak_decel_g``, ``impact_speed_kmh``, ``stroke_used``,
    ``end_stop_hit``, ``energy`` ...). Infos of envs still running are empty dicts. Works under
    ``VecMonitor`` and ``VecNormalize``.

    ``seed(s)`` seeds env ``i`` with ``s + i`` at the next ``reset()``, matching a single
    ``TrainCollisionEnv`` reset with seed ``s + i``; ``seed([s0, s1, ...])`` gives env ``i`` seed
    ``s_i``. ``set_options({"speed_kmh": ...})`` fixes the next reset's speed or gap.

    Args:
        num_envs: number of environments.
        num_threads: threads, the calling one included (0: one per core; default 1); a step
            smaller than 4096 carriage-lanes (envs × carriages) runs on the calling thread alone.
        render_mode: ``None`` or ``"rgb_array"`` (renders env 0).
        **env_kwargs: the single env's arguments (``scenario``, ``action_mode``, ...).
    """

    def __init__(self, num_envs: int = 1, num_threads: int | None = None, render_mode: str | None = None,
                 **env_kwargs: Any):
        check_kwargs(type(self), env_kwargs, ENV_KWARGS + ("num_envs", "num_threads", "render_mode"))
        self._build(env_kwargs, num_envs=num_envs, num_threads=num_threads, autoreset="same_step",
                    render_mode=render_mode)
        act, obs = self._spaces()
        n = self.core.num_envs
        self._actions: Any = _NO_ACTIONS
        self._recycler = Recycler()
        self.observation_space = obs
        self.action_space = act
        self.num_envs = n
        self.views = [EnvView(self, i) for i in range(n)]
        super().__init__(n, obs, act)
        # VecEnv.__init__ derives metadata from render_mode; rgb_array is what we draw.
        self.metadata = {"render_modes": RENDER_MODES if render_mode else []}

    @property
    def num_threads(self) -> int:
        return self.core.num_threads

    def seed(self, seed: int | Sequence[int] | None = None) -> Sequence[int | None]:
        """Seed env ``i`` with ``seed + i`` at the next ``reset()`` (a random base when None), or,
        given a list of one seed per env, env ``i`` with ``seed[i]``. Checked now."""
        if seed is None:
            return super().seed(None)
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = seed
        # The core checks them (an integer each, in range) without touching any env.
        self.core.reset(np.empty_like(self._obs), seed=seeds, options={"reset_mask": np.zeros(self.num_envs, bool)},
                        allow_mask=True)
        self._seeds = [int(s) for s in seeds]
        return list(self._seeds)

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """Options for the next ``reset()`` (one dict for all envs or one per env), checked now."""
        per_env = options if isinstance(options, list) else [options] * self.num_envs
        if len(per_env) != self.num_envs:
            raise _core.invalid("config", "options", f"a list of {len(per_env)}",
                                f"one dict for every env, or a list of one per env ({self.num_envs})")
        none = {"reset_mask": np.zeros(self.num_envs, bool)}
        for o in per_env:
            if o is not None and not isinstance(o, dict):
                raise _core.invalid("config", "options", repr(o), "must be a dict with keys ['speed_kmh', 'gap_m']")
            self.core.reset(np.empty_like(self._obs), options={**(o or {}), **none}, allow_mask=True)
        super().set_options(options)

    def reset(self):
        with self.core:  # one call to other threads (see BatchEnv.__enter__)
            return self._reset()

    def _reset(self):
        seeds, opts = self._seeds, self._options
        uniform = all(s is None for s in seeds) or all(s is not None for s in seeds)
        if not any(opts) and uniform:
            self.core.reset(self._obs, seed=None if seeds[0] is None else seeds)
        else:
            # Per-env options: one masked reset each (the seeds and options were checked when set).
            for i, (s, o) in enumerate(zip(seeds, opts, strict=True)):
                mask = np.arange(self.num_envs) == i
                self.core.reset(self._obs, seed=None if s is None else _full(seeds),
                                options={**(o or {}), "reset_mask": mask}, allow_mask=True)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._obs.copy()

    def step(self, actions: np.ndarray) -> VecEnvStepReturn:
        # step_async and step_wait as one call to other threads (see BatchEnv.__enter__).
        with self.core:
            return super().step(actions)

    def step_async(self, actions: np.ndarray) -> None:
        with self.core:
            self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        with self.core:
            return self._step_wait()

    def _step_wait(self) -> VecEnvStepReturn:
        if self._actions is _NO_ACTIONS:
            raise RuntimeError("step_wait() called without step_async()")
        a = self._actions
        if np.ndim(a) == 1 and self.core.act_dim == 1 and np.shape(a)[0] == self.num_envs:
            a = np.reshape(a, (-1, 1))
        self._actions = _NO_ACTIONS
        self._step_core(a)
        dones = self._term | self._trunc
        # One fresh dict per env, as SB3 expects.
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
        """SB3's indices (None: all, an int, or an iterable of ints), each checked in range."""
        allowed = f"None, an env index or an iterable of env indices in [0, {self.num_envs})"
        try:
            idx = list(self._get_indices(indices))
        except TypeError:
            idx = None
        if idx is None or not all(isinstance(i, (int, np.integer)) and 0 <= i < self.num_envs for i in idx):
            raise _core.invalid("config", "indices", repr(indices)[:60], f"must be {allowed}")
        return [int(i) for i in idx]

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
        return [self._frame(i) for i in range(self.num_envs)]

    def render(self, mode: str | None = None) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self._frame()


#: What ``step_wait`` finds when ``step_async`` has not been called (``None`` is an action the
#: core refuses by name).
_NO_ACTIONS = object()


def _full(seeds: list[int | None]) -> list[int]:
    """One seed per env, 0 where none is set (only envs with a seed are reset with one)."""
    return [0 if s is None else s for s in seeds]
