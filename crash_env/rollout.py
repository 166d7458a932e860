"""Run one episode with a policy and keep its time histories."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np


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
        from stable_baselines3.common.vec_env import DummyVecEnv

        from crash_env_train.runs import load_vecnormalize

        return load_vecnormalize(vecnormalize, DummyVecEnv([lambda: env]))
    raise ValueError(f"vecnormalize = {vecnormalize!r}: must be a VecNormalize or the path of its saved statistics")


def _as_policy(policy: Any, env, vecnormalize: Any = None, which: str = "best") -> Callable[[np.ndarray], np.ndarray]:
    if policy is None or (isinstance(policy, str) and policy == "passive"):
        a = env.unwrapped.passive_action()
        return lambda obs: a
    if isinstance(policy, (str, os.PathLike)):  # a run folder, or a model file inside one
        from crash_env_train.runs import is_run_or_model, load_run

        if not is_run_or_model(policy):
            raise ValueError(f"policy = {policy!r}: not 'passive', a run folder (with config.yml) or a model file in one")
        model, _, norm, _ = load_run(policy, which)
        check_spaces(model, env)
        return sb3_policy(model, _load_vecnormalize(vecnormalize, env) if vecnormalize is not None else norm)
    if hasattr(policy, "predict"):  # a Stable-Baselines3 model
        check_spaces(policy, env)
        return sb3_policy(policy, _load_vecnormalize(vecnormalize, env))
    if vecnormalize is not None:
        raise ValueError("vecnormalize is only for Stable-Baselines3 models and run folders")
    if callable(policy):
        check_spaces(policy, env)  # a loaded run's policy carries its model's spaces
        return policy
    a = np.asarray(policy, dtype=np.float32)
    return lambda obs: a


def rollout(env, policy: Any = None, seed: int | None = None, options: dict[str, Any] | None = None,
            vecnormalize: Any = None, which: str = "best") -> dict[str, Any]:
    """Run one episode of a :class:`~crash_env.TrainCollisionEnv` (or a wrapper of one).

    ``policy``: ``None``/``"passive"`` (dampers held at their passive setting), a constant action,
    a callable ``obs -> action``, a Stable-Baselines3 model (``predict``, deterministic), or a
    training run folder (``"runs/ppo/latest"``; its ``which`` = ``"best"`` or ``"final"`` model)
    or a model file inside one, loaded with the normalisation statistics saved beside it.

    A model trained under ``VecNormalize`` must see observations normalised with its statistics:
    pass them as ``vecnormalize`` (a ``VecNormalize`` or the path of its ``.pkl``). A run folder
    brings its own and is refused (``ValueError``) if its run normalised observations and they are
    missing. A bare model does not record whether it was trained normalised: without
    ``vecnormalize`` it uses its training env's ``VecNormalize`` if it still has one
    (``model.get_vec_normalize_env()``, a model trained in this process), else raw observations,
    which is only right for a model trained without normalisation.

    Returns ``t``, ``x``, ``v``, ``a`` (per carriage), ``deflection``, ``force``, ``damping``
    (per interface), ``brake``, ``actions``, ``rewards``, the final ``info`` and ``return``.
    """
    act = _as_policy(policy, env, vecnormalize, which)
    obs, info = env.reset(seed=seed, options=options)
    core_env = env.unwrapped
    rec: dict[str, list] = {k: [] for k in ("t", "x", "v", "a", "deflection", "force", "damping", "brake")}
    actions, rewards = [], []

    def record():
        s = core_env.state()
        rec["t"].append(s["time"])
        for k in ("x", "v", "a", "deflection", "force", "damping", "brake"):
            rec[k].append(s[k])

    record()
    done = False
    while not done:
        a = np.asarray(act(obs), dtype=np.float32)
        obs, r, term, trunc, info = env.step(a)
        actions.append(a)
        rewards.append(r)
        record()
        done = term or trunc
    out: dict[str, Any] = {k: np.asarray(v) for k, v in rec.items()}
    out["actions"] = np.asarray(actions)
    out["rewards"] = np.asarray(rewards)
    out["info"] = info
    out["return"] = float(np.sum(rewards))
    out["scenario"] = core_env.scenario
    return out
