"""Run one episode with a policy and keep its time histories."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np

from .episodes import run_episodes


def sb3_policy(model: Any, vecnormalize: Any = None) -> Callable[[np.ndarray], np.ndarray]:
    """Deterministic ``obs -> action`` of a Stable-Baselines3 model on **raw** observations
    (one, or a batch): normalised with ``vecnormalize``'s observation statistics (a
    ``VecNormalize``, SB3's ``normalize_obs``) before ``model.predict``. Without
    ``vecnormalize``, the model's own training wrapper (``model.get_vec_normalize_env()``) if it
    has one, else raw observations."""
    norm = vecnormalize if vecnormalize is not None else model.get_vec_normalize_env()

    def act(obs: np.ndarray) -> np.ndarray:
        o = norm.normalize_obs(obs) if norm is not None else obs
        return model.predict(o, deterministic=True)[0]

    return act


def check_spaces(model: Any, env) -> None:
    """A ``ValueError`` naming both sides when a model's observation or action space is not the
    env's (a policy trained on another scenario, action mode or observation set)."""
    pairs = [(getattr(model, "observation_space", None), env.observation_space),
             (getattr(model, "action_space", None), env.action_space)]
    if any(m is not None and getattr(m, "shape", None) != e.shape for m, e in pairs):
        (mo, eo), (ma, ea) = pairs
        raise ValueError(f"the policy's spaces (observation {mo}, action {ma}) differ from the env's "
                         f"(observation {eo}, action {ea}): it was trained on another env configuration")


def _load_vecnormalize(vecnormalize: Any, env) -> Any:
    """A ``VecNormalize`` object as is; a path to saved statistics loaded over ``env``."""
    if vecnormalize is None or hasattr(vecnormalize, "normalize_obs"):
        return vecnormalize
    if isinstance(vecnormalize, (str, os.PathLike)):
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

        norm = VecNormalize.load(str(vecnormalize), DummyVecEnv([lambda: env]))
        norm.training, norm.norm_reward = False, False
        return norm
    raise ValueError(f"vecnormalize = {vecnormalize!r}: must be a VecNormalize or the path of its saved statistics")


def _as_policy(policy: Any, env, vecnormalize: Any = None) -> Any:
    if policy is None or (isinstance(policy, str) and policy == "passive"):
        return env.unwrapped.passive_action()
    if isinstance(policy, (str, os.PathLike)):
        raise ValueError(f"policy = {str(policy)!r}: a path; load a training run's policy with "
                         "crash_env_train.load_policy(path) and pass that (or 'passive')")
    if hasattr(policy, "predict"):  # a Stable-Baselines3 model
        check_spaces(policy, env)
        return sb3_policy(policy, _load_vecnormalize(vecnormalize, env))
    if vecnormalize is not None:
        raise ValueError("vecnormalize is only for Stable-Baselines3 models")
    if callable(policy):
        check_spaces(policy, env)  # a loaded run's policy carries its model's spaces
        return policy
    return np.asarray(policy, dtype=np.float32)


def rollout(env, policy: Any = None, seed: int | None = None, options: dict[str, Any] | None = None,
            vecnormalize: Any = None) -> dict[str, Any]:
    """Run one episode of the configuration of a :class:`~crash_env.TrainCollisionEnv` (or of a
    wrapper's ``env.unwrapped``) on :func:`crash_env.run_episodes`; ``env`` itself is not stepped.

    ``policy``: ``None``/``"passive"`` (dampers held at their passive setting), a constant action,
    a callable ``obs -> action`` (it is given a batch of one observation, ``(1, obs_dim)``), or a
    Stable-Baselines3 model (``predict``, deterministic). A training run's policy, with its
    normalisation statistics, is ``crash_env_train.load_policy("runs/ppo/latest")``.

    A bare SB3 model trained under ``VecNormalize`` must see observations normalised with its
    statistics: pass them as ``vecnormalize`` (a ``VecNormalize`` or the path of its ``.pkl``).
    Without it the model's training env's ``VecNormalize`` is used if it still has one
    (``model.get_vec_normalize_env()``, a model trained in this process), else raw observations,
    which is only right for a model trained without normalisation.

    ``seed`` and ``options`` (``speed_kmh``, ``gap_m``) are those of ``env.reset``: the episode is
    the one ``env.reset(seed=seed, options=options)`` starts. Returns ``t``, ``x``, ``v``, ``a``
    (per carriage), ``deflection``, ``force``, ``damping`` (per interface), ``brake`` (before the
    first step and after every step), ``actions``, ``rewards``, the final ``info``, ``return`` and
    the ``scenario``.
    """
    core_env = env.unwrapped
    act = _as_policy(policy, env, vecnormalize)
    if seed is None:
        seed = int(np.random.SeedSequence().generate_state(1)[0])
    ep = run_episodes(core_env._kwargs, act, seeds=[seed], options=options, record=True)
    s = ep.states[0]
    out: dict[str, Any] = {"t": s["time"], **{k: s[k] for k in ("x", "v", "a", "deflection", "force", "damping", "brake")}}
    out["actions"] = ep.actions[0]
    out["rewards"] = ep.rewards[0]
    out["info"] = ep.infos[0]
    out["return"] = float(np.sum(ep.rewards[0]))
    out["scenario"] = core_env.scenario
    return out
