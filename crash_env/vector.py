"""The native Gymnasium ``VectorEnv``: every env stepped in one call into Rust."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ._common import Recycler, check_actions, make_core, parse_reset_options, seeds_list, spaces_of


class TrainCollisionVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`~crash_env.TrainCollisionEnv` stepped natively.

    Returned by ``gymnasium.make_vec("crash_env/TrainCollision-v0", num_envs=N)``. The batch is
    stepped in one call into Rust on struct-of-arrays state with the GIL released, on
    ``num_threads`` threads (0: one per core), the calling thread among them; a step smaller than
    4096 carriage-lanes (envs × carriages) runs on the calling thread alone, as waking a parked
    worker costs more than it saves. Finished envs reset inside the same step
    (``autoreset_mode = SAME_STEP``): the returned observation is the new episode's first, and
    ``infos["final_obs"]`` / ``infos["final_info"]`` hold the ended episode's last observation
    and summary (with ``infos["_final_obs"]`` as the mask). ``reset(seed=s)`` seeds env ``i``
    with ``s + i``, so env ``i`` reproduces ``TrainCollisionEnv`` reset with seed ``s + i``.

    ``infos`` also carries, for every env, the running ``peak_decel_g`` of its current episode.
    Reset options: ``speed_kmh``, ``gap_m`` (applied to every env reset) and ``reset_mask``
    (a boolean array: reset only those envs).

    Keyword arguments are the single env's (see its docstring), plus ``num_envs``,
    ``num_threads`` and ``max_episode_steps`` (a step limit on top of ``max_time``).
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        num_envs: int = 1,
        num_threads: int = 1,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        **env_kwargs: Any,
    ):
        if render_mode is not None and render_mode != "rgb_array":
            raise ValueError(f"render_mode = {render_mode!r}: must be None or 'rgb_array'")
        probe = make_core(**env_kwargs, num_envs=1)
        if max_episode_steps is not None:
            if int(max_episode_steps) < 1:
                raise ValueError(f"max_episode_steps = {max_episode_steps!r}: must be an integer >= 1")
            limit = int(max_episode_steps) * probe.control_dt
            if limit < probe.max_time:
                env_kwargs = {**env_kwargs, "max_time": limit}
        self._kwargs = dict(env_kwargs, num_envs=num_envs, num_threads=num_threads)
        self.core = make_core(**env_kwargs, num_envs=num_envs, num_threads=num_threads, autoreset=True)
        self.num_envs = self.core.num_envs
        self.num_threads = self.core.num_threads
        self.scenario = self.core.scenario
        self.render_mode = render_mode
        self.single_action_space, self.single_observation_space = spaces_of(self.core)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        n, d = self.num_envs, self.core.obs_dim
        self._obs = np.zeros((n, d), dtype=np.float32)
        self._final = np.zeros((n, d), dtype=np.float32)
        self._rew = np.zeros(n, dtype=np.float32)
        self._term = np.zeros(n, dtype=bool)
        self._trunc = np.zeros(n, dtype=bool)
        self._recycler = Recycler()
        self._info_slots, self._info_rows = _info_slots(self.core.info_layout())
        self._renderer = None

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options = {options!r}: must be a dict with keys ['speed_kmh', 'gap_m', 'reset_mask']")
        opts = dict(options or {})
        mask = opts.pop("reset_mask", None)
        kw = parse_reset_options(opts)
        seeds = seeds_list(seed, self.num_envs)
        only = None
        if mask is not None:
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != (self.num_envs,):
                raise ValueError(f"options['reset_mask'] must have shape ({self.num_envs},), got {mask.shape}")
            only = [int(i) for i in np.nonzero(mask)[0]]
        self.core.reset(self._obs, seeds=seeds, only=only, **kw)
        return self._obs.copy(), {"peak_decel_g": self.core.peak_decel_g()}

    def step(self, actions):
        a = check_actions(actions, (self.num_envs, self.core.act_dim))
        self.core.step(a, self._obs, self._rew, self._term, self._trunc, self._final)
        rec, n = self._recycler, self.num_envs
        infos: dict[str, Any] = {"peak_decel_g": self.core.peak_decel_g(out=rec.take("peak", (n,), np.float64))}
        done = np.logical_or(self._term, self._trunc)
        if done.any():
            idx = np.flatnonzero(done)
            # One gather, then a row view of it per ended env (the views share no memory with
            # the env's buffers).
            rows = np.empty(len(idx), dtype=object)
            for j, row in enumerate(self._final[idx]):
                rows[j] = row
            # Every `_key` mask equals `done`: rows of one block, filled in one go.
            masks = rec.take("masks", (2 + len(self._info_slots), n), np.dtype(bool))
            masks[...] = done
            infos["final_obs"] = rec.scatter("final_obs", n, idx, rows, blank=None)
            infos["_final_obs"] = masks[0]
            infos["final_info"] = self._final_info(idx, masks[2:])
            infos["_final_info"] = masks[1]
        return (
            rec.copy("obs", self._obs),
            rec.copy("reward", self._rew, np.float64),
            rec.copy("terminated", self._term),
            rec.copy("truncated", self._trunc),
            infos,
        )

    def _final_info(self, idx: np.ndarray, masks: np.ndarray) -> dict[str, Any]:
        """The ended episodes' summaries, batched the Gymnasium way: a full-length array per entry,
        set where an episode ended and zero elsewhere, each followed by its ``_key`` mask (rows of
        ``masks``). The core writes the ended envs' rows straight into three recycled blocks (one
        per kind of entry); the arrays handed out are rows of those blocks."""
        rec, n, n_if = self._recycler, self.num_envs, self.scenario.n_interfaces
        rows = self._info_rows
        blocks = {
            "float": rec.blanked("final_info float", (rows["float"], n), np.float64, idx, axis=1),
            "flag": rec.blanked("final_info flag", (rows["flag"], n), np.bool_, idx, axis=1),
            "per_interface": rec.blanked(
                "final_info per_interface", (rows["per_interface"], n, n_if), np.float64, idx, axis=1
            ),
        }
        self.core.infos_into(idx.tolist(), blocks["float"], blocks["flag"], blocks["per_interface"], final_episode=True)
        out: dict[str, Any] = {}
        for (parent, key, kind, row), mask in zip(self._info_slots, masks, strict=True):
            d = out if parent is None else out.setdefault(parent, {})
            if kind is None:  # the mask of a nested dict, after its entries
                out["_" + key] = mask
                continue
            d[key] = blocks[kind][row]
            d["_" + key] = mask
        return out

    def info(self, i: int, final_episode: bool = False) -> dict[str, Any]:
        """Full episode summary of env ``i`` (its current episode, or the one that just ended)."""
        return self.core.info(int(i), final_episode=final_episode)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from .render import render_env

        return render_env(self)

    def __getstate__(self):
        return {"kwargs": self._kwargs, "render_mode": self.render_mode, "core_state": self.core.snapshot()}

    def __setstate__(self, state):
        self.__init__(**state["kwargs"], render_mode=state["render_mode"])
        self.core.restore(state["core_state"])


def _info_slots(layout: list[tuple[str, str]]) -> tuple[list[tuple[str | None, str, str | None, int]], dict[str, int]]:
    """Where each entry of the batched ``final_info`` comes from, in dict order, one slot per
    ``_key`` mask: (parent dict or None, key, kind of block or None for a nested dict, row in its
    block). A nested dict's own mask follows its last entry. Also the rows of each kind's block."""
    rows = {"float": 0, "flag": 0, "per_interface": 0}
    slots: list[tuple[str | None, str, str | None, int]] = []
    for i, (name, kind) in enumerate(layout):
        parent, _, key = name.rpartition(".")
        slots.append((parent or None, key, kind, rows[kind]))
        rows[kind] += 1
        nxt = layout[i + 1][0].rpartition(".")[0] if i + 1 < len(layout) else ""
        if parent and nxt != parent:
            slots.append((None, parent, None, -1))
    return slots, rows
