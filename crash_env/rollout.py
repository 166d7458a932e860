"""Run one episode with a policy and keep its time histories."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np


def _as_policy(policy: Any, env) -> Callable[[np.ndarray], np.ndarray]:
    if policy is None or (isinstance(policy, str) and policy == "passive"):
        a = env.unwrapped.passive_action()
        return lambda obs: a
    if hasattr(policy, "predict"):  # a Stable-Baselines3 model
        return lambda obs: policy.predict(obs, deterministic=True)[0]
    if callable(policy):
        return policy
    a = np.asarray(policy, dtype=np.float32)
    return lambda obs: a


def rollout(env, policy: Any = None, seed: int | None = None, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run one episode of a :class:`~crash_env.TrainCollisionEnv` (or a wrapper of one).

    ``policy``: ``None``/``"passive"`` (dampers held at their passive setting), a constant action,
    a callable ``obs -> action``, or a Stable-Baselines3 model (``predict``, deterministic).
    Returns ``t``, ``x``, ``v``, ``a`` (per carriage), ``deflection``, ``force``, ``damping``
    (per interface), ``brake``, ``actions``, ``rewards``, the final ``info`` and ``return``.
    """
    act = _as_policy(policy, env)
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
