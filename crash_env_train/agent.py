"""What an SB3 training run is made of: the training and evaluation env stacks, the model built
from the run config, and the callbacks (evaluation on fixed speeds, checkpoints)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from .runs import algo_class
from .wrappers import EarlyEndVecEnv, FixedSpeedVecEnv, ShapingVecEnv

#: Episode-summary entries VecMonitor copies into the episode info.
MONITOR_KEYS = ("peak_decel_g", "end_stop_hit")


def _layers(cfg: dict, venv, training: bool):
    """The run's wrapper layers over a native VecEnv: the early end (if configured), VecMonitor and
    potential-based shaping (if configured; the monitor records the env's own returns). The
    evaluation env (``training=False``) gets the same layers, passing everything through, for SB3
    to sync the normalisation statistics."""
    from stable_baselines3.common.vec_env import VecMonitor

    if cfg["early_end"]:
        venv = EarlyEndVecEnv(venv, enabled=training)
    venv = VecMonitor(venv, info_keywords=MONITOR_KEYS)
    if cfg.get("shaping"):
        venv = ShapingVecEnv(venv, _gamma(cfg), **_shaping_args(cfg["shaping"]), enabled=training)
    return venv


def _gamma(cfg: dict) -> float:
    return float(cfg["hyperparams"].get("gamma", 0.99))


def make_train_env(cfg: dict, env_kwargs: dict):
    """Native VecEnv (seeded) under the run's layers (:func:`_layers`), VecNormalize (if configured)."""
    from stable_baselines3.common.vec_env import VecNormalize

    from crash_env.sb3 import TrainCollisionVecEnv

    venv = TrainCollisionVecEnv(cfg["n_envs"], cfg["num_threads"], **env_kwargs)
    if cfg["seed"] is not None:
        venv.seed(cfg["seed"])
    venv = _layers(cfg, venv, training=True)
    norm = cfg["normalize"]
    if norm.get("norm_obs") or norm.get("norm_reward"):
        venv = VecNormalize(venv, gamma=_gamma(cfg),
                            **{k: v for k, v in norm.items() if k in ("norm_obs", "norm_reward", "clip_obs", "clip_reward")})
    return venv


def make_eval_env(cfg: dict, env_kwargs: dict, train_env):
    """The fixed-speed evaluation set under the same layers as ``train_env``, with a frozen VecNormalize."""
    from stable_baselines3.common.vec_env import VecNormalize

    venv = _layers(cfg, FixedSpeedVecEnv(cfg["eval_speeds_kmh"], cfg["num_threads"], **env_kwargs), training=False)
    if isinstance(train_env, VecNormalize):
        venv = VecNormalize(venv, training=False, norm_obs=train_env.norm_obs, norm_reward=False,
                            gamma=train_env.gamma)
    return venv


def _shaping_args(spec: dict) -> dict:
    """``kappa`` and ``weight`` of a run's ``shaping`` entry (nothing else)."""
    extra = sorted(set(spec) - {"kappa", "weight"})
    if extra:
        raise ValueError(f"shaping: unknown keys {extra} (have kappa, weight)")
    try:
        return {k: float(v) for k, v in spec.items()}
    except (TypeError, ValueError):
        raise ValueError(f"shaping = {spec!r}: kappa and weight are numbers") from None


def set_action_mean(model, mean: list[float]) -> None:
    """Start a PPO (or A2C) actor at the action mean ``mean``: the action layer's bias (SB3 starts
    its weights at 0.01 × orthogonal, so the mean is about the bias in every state)."""
    import torch

    net = getattr(model.policy, "action_net", None)
    if net is None or not hasattr(net, "bias"):
        raise ValueError("action_mean_init: only for PPO (an actor with an action layer)")
    if len(mean) != net.bias.shape[0]:
        raise ValueError(f"action_mean_init: {len(mean)} values for {net.bias.shape[0]} action entries")
    with torch.no_grad():
        net.bias.copy_(torch.as_tensor(mean, dtype=net.bias.dtype))


def policy_kwargs_of(pk: dict | None) -> dict:
    """``policy_kwargs`` with ``activation_fn`` given by name."""
    import torch.nn as nn

    if pk is not None and not isinstance(pk, dict):
        raise ValueError(f"policy_kwargs = {pk!r}: must be a mapping")
    pk = dict(pk or {})
    acts = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU, "silu": nn.SiLU}
    if isinstance(pk.get("activation_fn"), str):
        name = pk["activation_fn"].lower()
        if name not in acts:
            raise ValueError(f"policy_kwargs.activation_fn = {pk['activation_fn']!r}: must be one of {', '.join(acts)}")
        pk["activation_fn"] = acts[name]
    return pk


def lr_of(value: Any, key: str = "learning_rate"):
    """A float, or ``"lin_<x>"`` for a linear schedule from x to 0 (RL-Zoo notation)."""
    try:
        if isinstance(value, str) and value.startswith("lin_"):
            start = float(value[4:])
            return lambda progress: progress * start
        if isinstance(value, bool):
            raise TypeError
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{key} = {value!r}: must be a number or 'lin_<number>'") from None


def make_model(cfg: dict, env):
    """The SB3 model of a run config on ``env`` (CPU, ``torch_threads`` torch threads)."""
    import torch
    from stable_baselines3.common.noise import NormalActionNoise

    if cfg.get("torch_threads"):
        torch.set_num_threads(int(cfg["torch_threads"]))
    hp = dict(cfg["hyperparams"])
    hp["policy_kwargs"] = policy_kwargs_of(hp.get("policy_kwargs"))
    if hp["policy_kwargs"].get("features_extractor_class") is not None:
        from .features import resolve

        hp["policy_kwargs"] = resolve(hp["policy_kwargs"], cfg.get("task"))
    for k in ("learning_rate", "clip_range"):
        if k in hp:
            hp[k] = lr_of(hp[k], k)
    if cfg["algo"] in ("sac", "td3") and cfg.get("noise_type") == "normal":
        n = env.action_space.shape[0]
        hp["action_noise"] = NormalActionNoise(np.zeros(n), float(cfg["noise_std"]) * np.ones(n))
    try:
        model = algo_class(cfg["algo"])(cfg["policy"], env, seed=cfg["seed"], device="cpu", verbose=0, **hp)
    except (TypeError, ValueError, AssertionError, KeyError, AttributeError) as e:
        # SB3 checks hyperparameters with asserts and its constructors' signatures.
        raise ValueError(f"{cfg['algo']} hyperparameters {sorted(hp)}: {type(e).__name__}: {e}") from None
    if cfg.get("action_mean_init") is not None:
        set_action_mean(model, cfg["action_mean_init"])
    return model


def build_callbacks(cfg: dict, train_env, eval_env, run_dir: Path, progress: bool):
    """EvalCallback on the fixed speeds (best model saved with its own ``vecnormalize_best.pkl``),
    CheckpointCallback (models with their statistics), and a progress bar or evaluation log."""
    from stable_baselines3.common.callbacks import (
        BaseCallback,
        CallbackList,
        CheckpointCallback,
        EvalCallback,
        ProgressBarCallback,
    )
    from stable_baselines3.common.vec_env import VecNormalize

    class SaveVecNormalizeOnBest(BaseCallback):
        def _on_step(self) -> bool:
            if isinstance(train_env, VecNormalize):
                train_env.save(str(run_dir / "vecnormalize_best.pkl"))
            return True

    class EvalLog(BaseCallback):
        """Print each evaluation: mean and worst peak deceleration on the fixed speeds."""

        def __init__(self):
            super().__init__()
            self.t0 = time.time()

        def _on_step(self) -> bool:
            ev = self.parent
            if ev is not None and len(ev.evaluations_results):
                r = -np.asarray(ev.evaluations_results[-1])
                self.logger.record("eval/mean_peak_g", float(r.mean()))
                if not progress:
                    print(f"  [{self.num_timesteps:>8d} steps, {time.time() - self.t0:6.0f} s] eval mean peak "
                          f"{r.mean():.2f} g, worst {r.max():.2f} g (best {-ev.best_mean_reward:.2f} g)", flush=True)
            return True

    n = cfg["n_envs"]
    eval_cb = EvalCallback(eval_env, callback_on_new_best=SaveVecNormalizeOnBest(), callback_after_eval=EvalLog(),
                           n_eval_episodes=len(cfg["eval_speeds_kmh"]), eval_freq=max(cfg["eval_freq"] // n, 1),
                           log_path=str(run_dir / "eval"), best_model_save_path=str(run_dir), deterministic=True,
                           verbose=0, warn=False)
    ckpt = CheckpointCallback(max(cfg["checkpoint_freq"] // n, 1), str(run_dir / "checkpoints"),
                              name_prefix="model", save_vecnormalize=True)
    return CallbackList([eval_cb, ckpt] + ([ProgressBarCallback()] if progress else []))
