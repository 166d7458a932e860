"""What the single env and both vector envs share: argument handling and the native core."""

from __future__ import annotations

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
    if action_mode not in ACTION_MODES:
        raise ValueError(f'action_mode = {action_mode!r}: must be one of "damping", "braking", "both"')
    for name, r in (("speed_range_kmh", speed_range_kmh), ("gap_range_m", gap_range_m)):
        if r is not None and (np.ndim(r) != 1 or len(r) != 2):
            raise ValueError(f"{name} = {r!r}: must be a (low, high) pair")
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs = {num_envs!r}: must be an integer >= 1")
    if isinstance(num_threads, bool) or not isinstance(num_threads, (int, np.integer)) or num_threads < 0:
        raise ValueError(f"num_threads = {num_threads!r}: must be an integer >= 0 (0: one per core)")
    return _core.BatchEnv(
        as_scenario(scenario),
        action_mode=action_mode,
        speed_range_kmh=tuple(float(x) for x in speed_range_kmh),
        gap_range_m=None if gap_range_m is None else tuple(float(x) for x in gap_range_m),
        control_dt=float(control_dt),
        max_time=None if max_time is None else float(max_time),
        reward_runout=float(reward_runout),
        reward_jerk=float(reward_jerk),
        num_envs=int(num_envs),
        num_threads=int(num_threads),
        autoreset=autoreset,
    )


def spaces_of(core: _core.BatchEnv) -> tuple[spaces.Box, spaces.Box]:
    """(single action space, single observation space)."""
    act = spaces.Box(-1.0, 1.0, shape=(core.act_dim,), dtype=np.float32)
    obs = spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(core.obs_dim,), dtype=np.float32)
    return act, obs


def parse_reset_options(options: dict[str, Any] | None, extra: tuple[str, ...] = ()) -> dict[str, Any]:
    """Check reset options; returns keyword arguments for the core's reset."""
    options = dict(options or {})
    unknown = set(options) - set(RESET_OPTIONS) - set(extra)
    if unknown:
        raise ValueError(f"options: unknown keys {sorted(unknown)}; allowed: {list(RESET_OPTIONS + extra)}")
    out = {}
    for k in RESET_OPTIONS:
        v = options.get(k)
        if v is not None:
            try:
                out[k] = float(v)
            except (TypeError, ValueError):
                raise ValueError(f'options["{k}"] = {v!r}: must be a finite number >= 0') from None
    return out


def check_actions(actions: Any, shape: tuple[int, ...]) -> np.ndarray:
    """Actions as a C-contiguous float32 array of exactly ``shape``; ValueError otherwise."""
    try:
        a = np.asarray(actions, dtype=np.float32)
    except (TypeError, ValueError) as e:
        raise ValueError(f"action must be a numeric array of shape {shape}: {e}") from None
    if a.shape != shape:
        raise ValueError(f"action has shape {a.shape}, expected {shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("action contains NaN or inf; every entry must be finite (values outside [-1, 1] are clipped)")
    return np.ascontiguousarray(a)


def seeds_list(seed: Any, num_envs: int) -> list[int]:
    """None -> [], int -> [seed] (env i gets seed + i), sequence -> one per env."""
    if seed is None:
        return []
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        if seed < 0:
            raise ValueError(f"seed = {seed}: must be a non-negative integer")
        return [int(seed)]
    seeds = list(seed)
    if len(seeds) != num_envs or any(s is None for s in seeds):
        raise ValueError(f"seed: give one integer, or one integer per env ({num_envs}); got {seed!r}")
    if any(int(s) < 0 for s in seeds):
        raise ValueError("seed: seeds must be non-negative integers")
    return [int(s) for s in seeds]
