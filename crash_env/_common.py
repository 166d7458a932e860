"""What the single env and both vector envs share: argument handling and the native core."""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
from gymnasium import spaces

from . import _core
from .scenarios import as_scenario

ACTION_MODES = ("damping", "braking", "both")
RESET_OPTIONS = ("speed_kmh", "gap_m")
#: Observation bounds: finite, and far beyond anything the normalised entries reach (order one;
#: a deflection at an end stop is about 1.1-1.6, a 30 g peak is 3).
OBS_BOUND = 100.0


def make_core(
    scenario: Any = "default-2v2",
    action_mode: str = "damping",
    speed_range_kmh: tuple[float, float] = (20.0, 60.0),
    gap_range_m: tuple[float, float] | None = None,
    control_dt: float = 0.01,
    max_time: float | None = None,
    reward_runout: float = 0.0,
    reward_jerk: float = 0.0,
    num_envs: int = 1,
    num_threads: int = 1,
    autoreset: bool = False,
) -> _core.BatchEnv:
    """Validate the env arguments and build the native batch."""
    if not isinstance(action_mode, str) or action_mode not in ACTION_MODES:
        raise ValueError(f'action_mode = {action_mode!r}: must be one of "damping", "braking", "both"')
    speed = _pair("speed_range_kmh", speed_range_kmh, "km/h")
    gap = None if gap_range_m is None else _pair("gap_range_m", gap_range_m, "m")
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs = {num_envs!r}: must be an integer >= 1")
    if isinstance(num_threads, bool) or not isinstance(num_threads, (int, np.integer)) or num_threads < 0:
        raise ValueError(f"num_threads = {num_threads!r}: must be an integer >= 0 (0: one per core)")
    return _core.BatchEnv(
        as_scenario(scenario),
        action_mode=action_mode,
        speed_range_kmh=speed,
        gap_range_m=gap,
        control_dt=_number("control_dt", control_dt, "a finite number > 0 (s), a whole multiple of the substep"),
        max_time=None if max_time is None else _number("max_time", max_time, "a finite number >= control_dt (s)"),
        reward_runout=_number("reward_runout", reward_runout, "a finite number >= 0"),
        reward_jerk=_number("reward_jerk", reward_jerk, "a finite number >= 0"),
        num_envs=int(num_envs),
        num_threads=int(num_threads),
        autoreset=autoreset,
    )


def _number(name: str, value: Any, allowed: str) -> float:
    """``value`` as a float, or ValueError naming ``name`` and the allowed range (the range
    itself is checked by the core, which words its error the same way)."""
    if isinstance(value, (bool, np.bool_)) or isinstance(value, (str, bytes)):
        raise ValueError(f"{name} = {value!r}: must be {allowed}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r}: must be {allowed}") from None


def _pair(name: str, r: Any, unit: str) -> tuple[float, float]:
    allowed = f"a (low, high) pair of finite numbers with 0 <= low <= high ({unit})"
    if isinstance(r, (str, bytes)) or np.ndim(r) != 1 or len(r) != 2:
        raise ValueError(f"{name} = {r!r}: must be {allowed}")
    lo, hi = (_number(name, x, allowed) for x in r)
    return lo, hi


def spaces_of(core: _core.BatchEnv) -> tuple[spaces.Box, spaces.Box]:
    """(single action space, single observation space)."""
    act = spaces.Box(-1.0, 1.0, shape=(core.act_dim,), dtype=np.float32)
    obs = spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(core.obs_dim,), dtype=np.float32)
    return act, obs


def parse_reset_options(options: dict[str, Any] | None, extra: tuple[str, ...] = ()) -> dict[str, Any]:
    """Check reset options; returns keyword arguments for the core's reset."""
    if options is not None and not isinstance(options, dict):
        raise ValueError(f"options = {options!r}: must be a dict with keys {list(RESET_OPTIONS + extra)}")
    options = dict(options or {})
    unknown = set(options) - set(RESET_OPTIONS) - set(extra)
    if unknown:
        raise ValueError(f"options: unknown keys {sorted(unknown, key=str)}; allowed: {list(RESET_OPTIONS + extra)}")
    out = {}
    for k, unit in zip(RESET_OPTIONS, ("km/h", "m"), strict=True):
        v = options.get(k)
        if v is not None:
            x = _number(f'options["{k}"]', v, f"a finite number >= 0 ({unit})")
            if not (np.isfinite(x) and x >= 0.0):
                raise ValueError(f'options["{k}"] = {v!r}: must be a finite number >= 0 ({unit})')
            out[k] = x
    return out


def check_actions(actions: Any, shape: tuple[int, ...]) -> np.ndarray:
    """Actions as a C-contiguous float32 array of exactly ``shape``; ValueError otherwise.

    NaN/inf are rejected; finite values outside [-1, 1] are clipped (the core clips again), so a
    float64 action too large for float32 is clipped rather than turned into inf.
    """
    if type(actions) is np.ndarray and actions.dtype == np.float32 and actions.shape == shape:
        # Fast path: the core checks every entry for NaN/inf before it touches any state.
        return actions if actions.flags.c_contiguous else np.ascontiguousarray(actions)
    try:
        a = np.asarray(actions)
        if a.dtype.kind in "USVcmM":  # strings, bytes, records, complex, dates
            raise TypeError(f"dtype {a.dtype} is not a real number type")
        if a.dtype != np.float32:
            a = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"action must be a numeric array of shape {shape}: {e}") from None
    if a.shape != shape:
        raise ValueError(f"action has shape {a.shape}, expected {shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("action contains NaN or inf; every entry must be finite (values outside [-1, 1] are clipped)")
    if a.dtype != np.float32:
        a = np.clip(a, -1.0, 1.0).astype(np.float32)
    return np.ascontiguousarray(a)


def check_seed(seed: Any, name: str = "seed") -> int:
    """One seed: an integer in [0, 2**64)."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < 2**64:
        raise ValueError(f"{name} = {seed!r}: must be an integer in [0, 2**64)")
    return int(seed)


def seeds_list(seed: Any, num_envs: int) -> list[int]:
    """None -> [], int -> [seed] (env i gets seed + i), sequence -> one per env."""
    if seed is None:
        return []
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
        return [check_seed(seed)]
    allowed = f"must be an integer in [0, 2**64), or a list of one such integer per env ({num_envs})"
    if isinstance(seed, (str, bytes, bool, np.bool_)) or not hasattr(seed, "__len__") or len(seed) != num_envs:
        raise ValueError(f"seed = {seed!r}: {allowed}")
    return [check_seed(s, f"seed[{i}]") for i, s in enumerate(seed)]


def _refcount(entry: list[Any]) -> int:
    return sys.getrefcount(entry[0])


class Recycler:
    """Output arrays for each step that look fresh to the caller but reuse memory when they can.

    A vector env hands back new arrays every step (observations, rewards, the batched infos),
    about 1.1 MB at 4096 envs. Allocating them anew costs more than filling them. glibc gives
    freed blocks back to the kernel, so the next step faults the pages in again: about 8 µs
    per 32 kB here, and 0.4 ms of a 2 ms step. So each slot keeps the arrays it has handed out.
    An array whose only remaining reference is the recycler's own is taken back and overwritten.
    That covers every other holder: a variable, a dict, a list, a view (which holds its base), a
    memoryview. An array anyone still holds is never touched; it is dropped from the slot and a
    new one is made.
    """

    def __init__(self, depth: int = 3):
        self._depth = depth
        # Per slot: [array, indices set since its last `blanked` (None: anything may be set)].
        self._slots: dict[str, list[list[Any]]] = {}
        # What an unreferenced pooled array counts, measured rather than assumed (the count of
        # a borrowed reference differs between Python versions).
        self._free = _refcount([np.empty(0), None])

    def _entry(self, slot: str, shape: tuple[int, ...], dtype: Any) -> list[Any]:
        pool = self._slots.setdefault(slot, [])
        for entry in pool:
            if _refcount(entry) == self._free and entry[0].shape == shape and entry[0].dtype == dtype:
                return entry
        entry = [np.empty(shape, dtype=dtype), None]
        if len(pool) >= self._depth:
            pool.pop(0)  # held by the caller, which now owns it alone
        pool.append(entry)
        return entry

    def take(self, slot: str, shape: tuple[int, ...], dtype: Any) -> np.ndarray:
        """An array of ``shape`` and ``dtype`` that nobody else references, contents undefined."""
        entry = self._entry(slot, shape, np.dtype(dtype))
        entry[1] = None
        return entry[0]

    def copy(self, slot: str, src: np.ndarray, dtype: Any = None) -> np.ndarray:
        """A copy of ``src`` (cast to ``dtype`` if given) in a recycled array."""
        out = self.take(slot, src.shape, src.dtype if dtype is None else dtype)
        np.copyto(out, src, casting="unsafe")
        return out

    def blanked(self, slot: str, shape: tuple[int, ...], dtype: Any, idx: np.ndarray, axis: int = 0,
                blank: Any = 0) -> np.ndarray:
        """An array that nobody else references, ``blank`` everywhere but, along ``axis``, at
        indices ``idx``, which the caller is about to fill. They are remembered, so a reused array
        only has those blanked again, not all of it."""
        entry = self._entry(slot, shape, np.dtype(dtype))
        out, dirty = entry
        if dirty is None:
            out.fill(blank)
        else:
            out[(slice(None),) * axis + (dirty,)] = blank
        entry[1] = idx
        return out

    def scatter(self, slot: str, rows: int, idx: np.ndarray, values: np.ndarray, blank: Any = 0) -> np.ndarray:
        """``rows`` rows of ``blank`` but rows ``idx``, which hold ``values`` (one row each)."""
        out = self.blanked(slot, (rows, *values.shape[1:]), values.dtype, idx, 0, blank)
        out[idx] = values
        return out
