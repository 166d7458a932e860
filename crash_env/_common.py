"""What the single env and both vector envs share: the native core built from the env keyword
arguments, the spaces, output buffers, keyword checking, pickling and rendering. Every value is
validated by the core; the faces only speak Gymnasium's or SB3's protocol."""

from __future__ import annotations

import difflib
import sys
from typing import Any

import numpy as np
from gymnasium import spaces

from . import _core

#: The env keyword arguments, as the core names them, all passed to it; ``None`` means the
#: core's default.
ENV_KWARGS: tuple[str, ...] = tuple(_core.ENV_KEYS)
RENDER_MODES = ["rgb_array"]
#: Snapshots' worth of memory pickling an env takes at its peak: the snapshot, and pickle's
#: stream, which copies it and grows by half when full (so up to 1.5 more).
PICKLE_COPIES = 3


def check_kwargs(cls: type, kwargs: dict[str, Any], allowed: tuple[str, ...]) -> None:
    """A ``TypeError`` naming the class, each unknown keyword and the closest valid one."""
    unknown = [k for k in kwargs if k not in allowed]
    if unknown:
        k = unknown[0]
        close = difflib.get_close_matches(k, allowed, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else f"; valid keywords: {', '.join(allowed)}"
        raise TypeError(f"{cls.__name__}() got an unexpected keyword argument {k!r}{hint}")


def check_render_mode(render_mode: str | None) -> None:
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise _core.invalid("config", "render_mode", repr(render_mode), "must be None or 'rgb_array'")


class NativeFace:
    """The part of every face over the native batch: ``self.core``, the scenario, spaces,
    output buffers, pickling and rendering. A face calls :meth:`_build` from its ``__init__``."""

    #: What a face's pickle must record beyond the env keyword arguments (set by ``_build``).
    _kwargs: dict[str, Any]
    _face_kwargs: dict[str, Any]

    def _build(self, env_kwargs: dict[str, Any], *, num_envs: int | None = None, num_threads: int | None = None,
               autoreset: str, single: bool = False, render_mode: str | None = None, **face_kwargs: Any) -> None:
        check_render_mode(render_mode)
        self._kwargs = dict(env_kwargs)
        self._face_kwargs = dict(face_kwargs, render_mode=render_mode)
        if not single:
            self._face_kwargs.update(num_envs=num_envs, num_threads=num_threads)
        self.core = _core.BatchEnv(**env_kwargs, num_envs=num_envs, num_threads=num_threads,
                                   autoreset=autoreset, single=single)
        self.scenario = self.core.scenario
        self.render_mode = render_mode
        self.obs_names: list[str] = list(self.core.obs_names)
        self.action_names: list[str] = list(self.core.action_names)
        n, d = self.core.num_envs, self.core.obs_dim
        self._obs = np.zeros((n, d), dtype=np.float32)
        self._final = np.zeros((n, d), dtype=np.float32)
        self._rew = np.zeros(n, dtype=np.float32)
        self._term = np.zeros(n, dtype=bool)
        self._trunc = np.zeros(n, dtype=bool)
        self._renderer = None

    def _spaces(self) -> tuple[spaces.Box, spaces.Box]:
        """(single action space, single observation space)."""
        act = spaces.Box(-1.0, 1.0, shape=(self.core.act_dim,), dtype=np.float32)
        obs = spaces.Box(-_core.OBS_BOUND, _core.OBS_BOUND, shape=(self.core.obs_dim,), dtype=np.float32)
        return act, obs

    def _step_core(self, actions: Any) -> None:
        """One native step with ``actions`` (checked and copied by the core) into the buffers."""
        self.core.step(actions, self._obs, self._rew, self._term, self._trunc, self._final)

    def passive_action(self) -> np.ndarray:
        """The action that holds every damper at its passive (seed) setting, brakes released."""
        a = -np.ones(self.core.act_dim, dtype=np.float32)
        if self.core.action_mode in ("damping", "both"):
            passive = self.core.passive_damping
            for k, j in enumerate(self.scenario.semi_active_interfaces):
                a[k] = self.core.action_of_damping(j, passive[j])
        return a

    def _frame(self, index: int = 0) -> np.ndarray:
        """An ``rgb_array`` frame of env ``index``."""
        from .render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.scenario, self.core.max_time)
        return self._renderer.frame(self.core.state(index), self.core.info(index))

    # Pickling (SubprocVecEnv, checkpoints, deepcopy) rebuilds the face from its arguments and
    # restores the native state exactly; a thread count of 0 is resolved again where it loads.
    def __getstate__(self):
        # pickle copies the snapshot into its stream, growing it by half each time: admit that
        # too, under the same memory limit as the snapshot itself.
        size = self.core.snapshot_size()
        _core.check_memory("state", f"{size} bytes", size * PICKLE_COPIES, "pickling the env's state")
        return {"kwargs": self._kwargs, "face": self._face_kwargs, "core_state": self.core.snapshot()}

    def __setstate__(self, state):
        self.__init__(**state["kwargs"], **state["face"])
        self.core.restore(state["core_state"])


def _refcount(entry: list[Any]) -> int:
    return sys.getrefcount(entry[0])


class Recycler:
    """Output arrays for each step that look fresh to the caller but reuse memory when they can.

    A vector env hands back new arrays every step (observations, rewards, the batched infos),
    about 1.1 MB at 4096 envs. Allocating them anew costs more than filling them. glibc gives
    freed blocks back to the kernel, so the next step would fault the pages in again. So each
    slot keeps the arrays it has handed out.
    An array whose only remaining reference is the recycler's own is taken back and overwritten.
    That covers every other holder: a variable, a dict, a list, a view (which holds its base), a
    memoryview. An array anyone still holds is never touched; it is dropped from the slot and a
    new one is made. Nothing is ever read back from an array handed out: the caller may have
    written into it, so a reused array is overwritten in full (``copy``) or blanked in full
    (``blanked``, ``scatter``) before it is handed out again.
    """

    def __init__(self, depth: int = 3):
        self._depth = depth
        # Per slot: [array] entries (a list, so that its reference count is the array's).
        self._slots: dict[str, list[list[Any]]] = {}
        # What an unreferenced pooled array counts, measured rather than assumed (the count of
        # a borrowed reference differs between Python versions).
        self._free = _refcount([np.empty(0)])

    def _entry(self, slot: str, shape: tuple[int, ...], dtype: Any) -> list[Any]:
        pool = self._slots.setdefault(slot, [])
        for entry in pool:
            if _refcount(entry) == self._free and entry[0].shape == shape and entry[0].dtype == dtype:
                return entry
        entry = [np.empty(shape, dtype=dtype)]
        if len(pool) >= self._depth:
            pool.pop(0)  # held by the caller, which now owns it alone
        pool.append(entry)
        return entry

    def take(self, slot: str, shape: tuple[int, ...], dtype: Any) -> np.ndarray:
        """An array of ``shape`` and ``dtype`` that nobody else references, contents undefined."""
        return self._entry(slot, shape, np.dtype(dtype))[0]

    def copy(self, slot: str, src: np.ndarray, dtype: Any = None) -> np.ndarray:
        """A copy of ``src`` (cast to ``dtype`` if given) in a recycled array."""
        out = self.take(slot, src.shape, src.dtype if dtype is None else dtype)
        np.copyto(out, src, casting="unsafe")
        return out

    def blanked(self, slot: str, shape: tuple[int, ...], dtype: Any, blank: Any = 0) -> np.ndarray:
        """An array that nobody else references, ``blank`` everywhere. Blanked in full, never
        just where it was filled before: whoever held it may have written anywhere."""
        out = self._entry(slot, shape, np.dtype(dtype))[0]
        out.fill(blank)
        return out

    def scatter(self, slot: str, rows: int, idx: np.ndarray, values: np.ndarray, blank: Any = 0) -> np.ndarray:
        """``rows`` rows of ``blank`` but rows ``idx``, which hold ``values`` (one row each)."""
        out = self.blanked(slot, (rows, *values.shape[1:]), values.dtype, blank)
        out[idx] = values
        return out
