"""The batched episode runner: every evaluation, search and replay of crash_env and its training
package steps its episodes through :func:`run_episodes`.

All episodes of one call are lanes of one native :class:`~crash_env.TrainCollisionVectorEnv`,
stepped together; a lane's episode does not depend on the other lanes, so any split of a set of
episodes over calls (or processes) gives the same results.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

#: What :func:`run_episodes` accepts as a policy: a callable on the batch's observations
#: ``(n, obs_dim) -> (n, act_dim)``, one constant action ``(act_dim,)``, one constant action per
#: episode ``(n, act_dim)``, or open-loop schedules ``(n, T, act_dim)`` (row ``t`` is the action of
#: control step ``t``, the last row held).
Policy = Callable[[np.ndarray], Any] | np.ndarray | Sequence[float]

#: The per-step state a recorded episode keeps (``TrainCollisionEnv.state()``'s entries).
STATE_KEYS = ("time", "x", "v", "a", "deflection", "force", "damping", "brake")


@dataclass
class Episodes:
    """What :func:`run_episodes` returns, episode ``i`` of every field being lane ``i``."""

    #: Peak deceleration of each episode, g.
    peaks: np.ndarray
    #: Length of each episode in control steps.
    steps: np.ndarray
    #: The control step (0-based) at which each episode's running peak first reached its final
    #: value.
    peak_steps: np.ndarray
    #: Each episode's final summary (``TrainCollisionEnv.info()`` after its last step), or
    #: ``None`` when the call was made with ``summaries=False``.
    infos: list[dict[str, Any]] | None
    #: With ``record=True``: each episode's actions, ``(steps, act_dim)``.
    actions: list[np.ndarray] | None = None
    #: With ``record=True``: each episode's rewards, ``(steps,)``.
    rewards: list[np.ndarray] | None = None
    #: With ``record=True``: each episode's state before its first step and after every step,
    #: ``{key: (steps + 1, ...)}`` for the keys of :data:`STATE_KEYS`.
    states: list[dict[str, np.ndarray]] | None = None


def make_batch(env: str | Mapping[str, Any], num_envs: int, num_threads: int | None = 1,
               **env_kwargs: Any):
    """The native vector env of ``num_envs`` lanes of ``env``: a registered crash_env id (a task,
    whose fixed arguments apply, or ``crash_env/TrainCollision-v0``) or a mapping of env keyword
    arguments; ``env_kwargs`` are added to it."""
    from .vector import TrainCollisionVectorEnv

    if isinstance(env, str):
        from .tasks import TASKS

        if env in TASKS:
            from .tasks import check_overrides

            check_overrides(TASKS[env], env_kwargs)
            kwargs = {**TASKS[env].kwargs, **env_kwargs}
        elif env.split("/")[-1] == "TrainCollision-v0":
            kwargs = dict(env_kwargs)
        else:
            raise ValueError(f"env = {env!r}: not a crash_env id (a task of crash_env.TASKS or "
                             "'crash_env/TrainCollision-v0') nor a mapping of env keyword arguments")
    elif isinstance(env, Mapping):
        kwargs = {**env, **env_kwargs}
    else:
        raise ValueError(f"env = {type(env).__name__}: must be a crash_env id or a mapping of env keyword arguments")
    return TrainCollisionVectorEnv(num_envs=num_envs, num_threads=num_threads, autoreset_mode="next_step", **kwargs)


def run_episodes(
    env: Any,
    policy: Policy,
    seeds: Sequence[int],
    speeds_kmh: Sequence[float | None] | float | None = None,
    *,
    options: Mapping[str, Any] | None = None,
    num_threads: int | None = 1,
    summaries: bool = True,
    record: bool = False,
    **env_kwargs: Any,
) -> Episodes:
    """Run one episode per entry of ``seeds``, all stepped as one native batch.

    ``env``: a crash_env id, a mapping of env keyword arguments (see :func:`make_batch`), or a
    ``TrainCollisionVectorEnv`` with one lane per episode (:func:`make_batch`'s, reused between
    calls by searches that evaluate many batches of one size).

    Episode ``i`` is reset with seed ``seeds[i]``, exactly as ``TrainCollisionEnv.reset(seed=...)``
    with that seed, and, if ``speeds_kmh`` gives it one (a number for every episode, or one entry
    per episode, ``None`` for a drawn speed), at that fixed initial speed; everything else the
    env draws (the gap in braking modes) still comes from the seed. ``options``: reset options
    of every episode (``speed_kmh``, ``gap_m``: as ``reset(options=...)`` takes them; a speed of
    ``speeds_kmh`` overrides theirs). ``policy``: see
    :data:`Policy`; a callable sees every lane's observation each step, also of lanes whose
    episode has ended (their actions are ignored).

    ``summaries``: fetch each episode's final summary (``infos``); searches that only need the
    peaks turn it off. ``record``: keep each episode's actions and per-step state.
    """
    seeds = [int(s) for s in seeds]
    n = len(seeds)
    if n == 0:
        raise ValueError("seeds: need at least one episode")
    if speeds_kmh is None or np.isscalar(speeds_kmh):
        speeds: list[float | None] = [None if speeds_kmh is None else float(speeds_kmh)] * n
    else:
        speeds = [None if v is None else float(v) for v in speeds_kmh]
        if len(speeds) != n:
            raise ValueError(f"speeds_kmh: {len(speeds)} entries for {n} seeds; give one per episode")
    if isinstance(env, str | Mapping):
        venv = make_batch(env, n, num_threads, **env_kwargs)
    else:
        venv = env
        if env_kwargs:
            raise ValueError("env_kwargs are for an env id or mapping, not for a vector env given as it is")
        if venv.num_envs != n:
            raise ValueError(f"env has {venv.num_envs} lanes for {n} episodes")
    act = _actions_of(policy, n, int(venv.core.act_dim))
    disabled = venv.metadata.get("autoreset_mode") is AutoresetMode.DISABLED

    common = dict(options or {})
    if "reset_mask" in common:
        raise ValueError("options: reset_mask is not an option of run_episodes (every lane is one episode)")
    obs, _ = venv.reset(seed=seeds, options=common or None)
    for v in dict.fromkeys(s for s in speeds if s is not None):
        mask = np.array([s == v for s in speeds])
        obs, _ = venv.reset(seed=seeds, options={**common, "speed_kmh": v, "reset_mask": mask})

    peaks = np.full(n, np.nan)
    steps = np.zeros(n, dtype=np.int64)
    peak_steps = np.zeros(n, dtype=np.int64)
    best = np.full(n, -np.inf)
    infos: list[dict[str, Any] | None] | None = [None] * n if summaries else None
    running = np.ones(n, dtype=bool)
    acts: list[np.ndarray] = []
    rews: list[np.ndarray] = []
    states: list[list[dict[str, Any]]] = [[venv.core.state(i)] for i in range(n)] if record else []
    t = 0
    while running.any():
        a = act(obs, t)
        obs, rew, term, trunc, step_infos = venv.step(a)
        running_peak = step_infos["peak_decel_g"]
        rise = running & (running_peak > best)
        best[rise] = running_peak[rise]
        peak_steps[rise] = t
        if record:
            acts.append(np.array(a, dtype=np.float32))
            rews.append(np.array(rew))
            for i in np.flatnonzero(running):
                states[i].append(venv.core.state(int(i)))
        ended = (term | trunc) & running
        if ended.any():
            idx = np.flatnonzero(ended)
            peaks[idx] = running_peak[idx]
            steps[idx] = t + 1
            if infos is not None:
                for i in idx:
                    infos[i] = venv.info(int(i), final_episode=True)
            running &= ~ended
            if running.any() and disabled:
                # Without autoreset an ended lane is not stepped again until it is reset.
                venv.reset(seed=[0] * n, options={"reset_mask": ended})
        t += 1
    out = Episodes(peaks=peaks, steps=steps, peak_steps=peak_steps, infos=infos)  # type: ignore[arg-type]
    if record:
        seq = np.stack(acts) if acts else np.zeros((0, n, int(venv.core.act_dim)), np.float32)
        out.actions = [seq[: steps[i], i] for i in range(n)]
        rew_seq = np.stack(rews) if rews else np.zeros((0, n))
        out.rewards = [rew_seq[: steps[i], i] for i in range(n)]
        out.states = [{k: np.asarray([s[k] for s in states[i]]) for k in STATE_KEYS} for i in range(n)]
    return out


def _actions_of(policy: Policy, n: int, act_dim: int) -> Callable[[np.ndarray, int], np.ndarray]:
    """``(obs, step) -> actions (n, act_dim)`` of a policy as :data:`Policy` describes it."""
    if callable(policy):
        def closed(obs: np.ndarray, _t: int) -> np.ndarray:
            a = np.asarray(policy(obs), dtype=np.float32)
            if a.size != n * act_dim:
                raise ValueError(f"policy: gave actions of shape {a.shape} for {n} observations of shape "
                                 f"{obs.shape[1:]}; the env takes ({n}, {act_dim}) (is the policy for another task?)")
            return a.reshape(n, act_dim)

        return closed
    a = np.asarray(policy, dtype=np.float32)
    if a.ndim == 3:
        if a.shape[0] != n or a.shape[2] != act_dim or a.shape[1] == 0:
            raise ValueError(f"policy: schedules of shape {a.shape}; need ({n}, T >= 1, {act_dim})")
        last = a.shape[1] - 1
        return lambda _obs, t: a[:, min(t, last)]
    try:
        const = np.ascontiguousarray(np.broadcast_to(a, (n, act_dim)))
    except ValueError:
        raise ValueError(f"policy: an action of shape {a.shape}; need ({act_dim},), ({n}, {act_dim}), "
                         f"schedules ({n}, T, {act_dim}) or a callable") from None
    return lambda _obs, _t: const
