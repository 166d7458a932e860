"""The native Gymnasium ``VectorEnv``: every env stepped in one call into Rust."""

from __future__ import annotations

import operator
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _core
from ._common import ENV_KWARGS, RENDER_MODES, NativeFace, Recycler, check_kwargs


class TrainCollisionVectorEnv(NativeFace, VectorEnv):
    """``num_envs`` copies of :class:`~crash_env.TrainCollisionEnv` stepped natively.

    Returned by ``gymnasium.make_vec("crash_env/TrainCollision-v0", num_envs=N)``. The batch is
    stepped in one call into Rust on struct-of-arrays state with the GIL released, on
    ``num_threads`` threads (0: one per core), the calling thread among them; a step smaller than
    4096 carriage-lanes (envs × carriages) runs on the calling thread alone, as waking a parked
    worker costs more than it saves. ``reset(seed=s)`` seeds env ``i`` with ``s + i``, so env
    ``i`` reproduces ``TrainCollisionEnv`` reset with seed ``s + i``.

    ``autoreset_mode`` (declared in ``metadata["autoreset_mode"]``) says when an env whose
    episode ended is reset, as Gymnasium defines the modes:

    * ``NEXT_STEP`` (the default, as in Gymnasium): the ending step returns the episode's last
      observation with ``terminated``/``truncated`` set; the next step ignores that env's
      action, resets it and returns the new episode's first observation, reward 0 and both
      flags false. What RLlib, CleanRL-style loops and Gymnasium's vector wrappers expect.
    * ``SAME_STEP``: the ending step returns the new episode's first observation;
      ``infos["final_obs"]`` / ``infos["final_info"]`` hold the ended episode's last observation
      and summary (``infos["_final_obs"]``, ``infos["_final_info"]`` the masks).
    * ``DISABLED``: no reset; reset ended envs with ``reset(options={"reset_mask": mask})``
      before stepping them again.

    ``infos`` carries, for every env, the running ``peak_decel_g`` of its current episode; in
    ``NEXT_STEP`` and ``DISABLED`` modes the step where episodes end also carries their summary
    (``impact_speed_kmh``, ``stroke_used``, ``end_stop_hit``, ``energy``, ...) set for the
    ended envs. Every entry has its ``_key`` mask, as in Gymnasium's own vector envs. Reset
    options: ``speed_kmh``, ``gap_m`` (applied to every env reset) and ``reset_mask`` (a boolean
    array of shape ``(num_envs,)``).

    Keyword arguments are the single env's (see its docstring), plus ``num_envs``,
    ``num_threads``, ``autoreset_mode`` and ``max_episode_steps`` (a step limit on top of
    ``max_time``).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": RENDER_MODES, "render_fps": 100}

    def __init__(
        self,
        num_envs: int = 1,
        num_threads: int | None = None,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        **env_kwargs: Any,
    ):
        check_kwargs(type(self), env_kwargs,
                     ENV_KWARGS + ("num_envs", "num_threads", "max_episode_steps", "render_mode", "autoreset_mode"))
        mode = _autoreset_mode(autoreset_mode)
        kwargs = dict(env_kwargs)
        if max_episode_steps is not None:
            steps = _core.BatchEnv(**env_kwargs)
            limit = _step_limit(max_episode_steps) * steps.control_dt
            if limit < steps.max_time:
                kwargs["max_time"] = limit
        self._build(kwargs, num_envs=num_envs, num_threads=num_threads, autoreset=_CORE_MODE[mode],
                    render_mode=render_mode, autoreset_mode=_CORE_MODE[mode])
        self._mode = mode
        self._face_kwargs["max_episode_steps"] = None  # already folded into max_time
        self.num_envs = self.core.num_envs
        self.num_threads = self.core.num_threads
        self.single_action_space, self.single_observation_space = self._spaces()
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.core.control_dt), "autoreset_mode": mode}
        self._recycler = Recycler()
        self._info_slots, self._info_rows = _info_slots(self.core.info_layout())
        self._info_plan = _info_plan(self._info_slots, self._info_rows)

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        """Reset every env (or those of ``options["reset_mask"]``); returns ``(obs, infos)``.

        ``seed``: one integer (env ``i`` gets ``seed + i``) or one per env. ``options``:
        ``speed_kmh``, ``gap_m`` (applied to every env reset) and ``reset_mask``.
        """
        with self.core:  # one call to other threads: they get StateError (see BatchEnv.__enter__)
            self.core.reset(self._obs, seed=seed, options=options, allow_mask=True)
            return self._obs.copy(), {"peak_decel_g": self.core.peak_decel_g(),
                                      "_peak_decel_g": np.ones(self.num_envs, dtype=bool)}

    def step(self, actions):
        """Step every env; what happens to envs whose episode ends depends on ``autoreset_mode``."""
        # The native step and every copy out of the shared buffers are one call to other threads.
        with self.core:
            return self._step(actions)

    def _step(self, actions):
        self._step_core(actions)
        rec, n = self._recycler, self.num_envs
        done = np.logical_or(self._term, self._trunc)
        any_done = bool(done.any())
        idx = np.flatnonzero(done) if any_done else None
        # Every `_key` mask of this step: row 0 all set (running peaks), the others `done`.
        n_masks = 3 + len(self._info_slots)
        masks = rec.take("masks", (n_masks, n), np.dtype(bool))
        masks[0] = True
        infos: dict[str, Any] = {
            "peak_decel_g": self.core.peak_decel_g(out=rec.take("peak", (n,), np.float64)),
            "_peak_decel_g": masks[0],
        }
        if any_done:
            masks[1:] = done
            summary = self._final_info(idx, masks[3:])
            if self._mode is AutoresetMode.SAME_STEP:
                # One gather, then a row view of it per ended env (the views share no memory with
                # the env's buffers).
                rows = np.fromiter(self._final[idx], dtype=object, count=len(idx))
                infos["final_obs"] = rec.scatter("final_obs", n, idx, rows, blank=None)
                infos["_final_obs"] = masks[1]
                infos["final_info"] = summary
                infos["_final_info"] = masks[2]
            else:
                # The ended episodes' summaries, beside the running peaks (which, for an env
                # that has just ended, are its episode's peak).
                for k, v in summary.items():
                    if k not in infos:
                        infos[k] = v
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
            "float": rec.blanked("final_info float", (rows["float"], n), np.float64),
            "flag": rec.blanked("final_info flag", (rows["flag"], n), np.bool_),
            "per_interface": rec.blanked("final_info per_interface", (rows["per_interface"], n, n_if), np.float64),
        }
        self.core.infos_into(idx.tolist(), blocks["float"], blocks["flag"], blocks["per_interface"], final_episode=True)
        # Every value a row view, in one pool (see `_info_plan`): the blocks' rows, then the masks.
        pool = [*blocks["float"], *blocks["flag"], *blocks["per_interface"], *masks]
        nested, (keys, get) = self._info_plan
        for n_keys, n_get in nested:
            pool.append(dict(zip(n_keys, n_get(pool), strict=True)))
        return dict(zip(keys, get(pool), strict=True))

    def info(self, i: int, final_episode: bool = False) -> dict[str, Any]:
        """Full episode summary of env ``i`` (its current episode, or the one that just ended)."""
        return self.core.info(i, final_episode=final_episode)

    def render(self):
        """An ``rgb_array`` frame of env 0 (``render_mode="rgb_array"``), else ``None``."""
        if self.render_mode != "rgb_array":
            return None
        return self._frame()


#: The core's name of each mode.
_CORE_MODE = {AutoresetMode.NEXT_STEP: "next_step", AutoresetMode.SAME_STEP: "same_step",
              AutoresetMode.DISABLED: "disabled"}


def _autoreset_mode(mode: Any) -> AutoresetMode:
    if isinstance(mode, AutoresetMode):
        return mode
    for m, name in _CORE_MODE.items():
        if isinstance(mode, str) and mode in (name, m.name, m.value):
            return m
    allowed = "must be a gymnasium.vector.AutoresetMode or one of 'next_step', 'same_step', 'disabled'"
    raise _core.invalid("config", "autoreset_mode", repr(mode), allowed)


def _step_limit(max_episode_steps: Any) -> int:
    ok = isinstance(max_episode_steps, (int, np.integer)) and not isinstance(max_episode_steps, (bool, np.bool_))
    if not ok or not 1 <= max_episode_steps <= 2**31:
        raise _core.invalid("config", "max_episode_steps", repr(max_episode_steps)[:60],
                            "must be an integer >= 1 and <= 2**31")
    return int(max_episode_steps)


def _info_plan(slots: list[tuple[str | None, str, str | None, int]], rows: dict[str, int]) -> tuple[Any, Any]:
    """How ``_final_info`` assembles its dict from a pool of values, worked out once: the pool
    holds the float, flag and per-interface blocks' rows, then one mask per slot, then the nested
    dicts as they are built. Returns, per nested dict in order, its keys and a getter of its values
    from the pool, and the same for the top level: the keys in the order the slots give them
    (a nested dict where its first entry comes, its mask after its last)."""
    base = {"float": 0, "flag": rows["float"], "per_interface": rows["float"] + rows["flag"]}
    n_rows = sum(rows.values())
    top: list[tuple[str, int]] = []
    nested: dict[str, list[tuple[str, int]]] = {}
    for k, (parent, key, kind, row) in enumerate(slots):
        mask = n_rows + k
        if kind is None:  # the mask of a nested dict, after its entries
            top.append(("_" + key, mask))
            continue
        entries = top
        if parent is not None:
            if parent not in nested:
                nested[parent] = []
                top.append((parent, -1 - list(nested).index(parent)))
            entries = nested[parent]
        entries.append((key, base[kind] + row))
        entries.append(("_" + key, mask))
    first_dict = n_rows + len(slots)

    def getter(entries: list[tuple[str, int]]) -> Any:
        at = [i if i >= 0 else first_dict - 1 - i for _, i in entries]
        get = operator.itemgetter(*at)
        return get if len(at) > 1 else (lambda pool: (get(pool),))

    plan_nested = [([k for k, _ in e], getter(e)) for e in nested.values()]
    return plan_nested, ([k for k, _ in top], getter(top))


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
