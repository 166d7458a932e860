"""Train a Stable-Baselines3 agent (PPO, SAC or TD3) on crash_env's native SB3 VecEnv.

Hyperparameters come from ``training/hyperparams/<algo>.yml``, keyed by env id, then action
mode, with optional per-scenario overrides (RL-Zoo style); command-line flags override them.
Every run gets its own folder ``runs/<algo>/<env>_<n>/`` (``n`` counts up) holding

* ``config.yml``: the resolved configuration (everything needed to rebuild the env and agent);
* ``model.zip`` (final), ``best_model.zip`` (best on the fixed-speed evaluation set) and the
  ``VecNormalize`` statistics belonging to each (``vecnormalize.pkl``, ``vecnormalize_best.pkl``);
* ``checkpoints/``, ``eval/evaluations.npz``, SB3's log in ``progress.csv`` and, with
  ``--tensorboard``, TensorBoard event files (``tensorboard --logdir runs``);

and ``runs/<algo>/latest`` points at the newest run (a symlink, or a ``latest.txt`` pointer
where symlinks are unavailable).

    python training/train.py --algo ppo --action-mode damping
    python training/train.py --algo sac --scenario single-1v1 --n-timesteps 100000
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

HYPERPARAMS = Path(__file__).resolve().parent / "hyperparams"
ALGOS = ("ppo", "sac", "td3")
#: Keys of a hyperparameter entry that configure the run rather than the SB3 constructor.
RUN_KEYS = (
    "n_envs", "n_timesteps", "policy", "normalize", "early_end", "eval_speeds_kmh", "eval_freq",
    "checkpoint_freq", "noise_type", "noise_std", "scenarios", "torch_threads",
)


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------
def load_hyperparams(algo: str, env_id: str, action_mode: str, scenario: str, path: Path | None = None) -> dict:
    """The entry for ``env_id`` / ``action_mode`` of ``<algo>.yml``, with the scenario's overrides."""
    path = path or HYPERPARAMS / f"{algo}.yml"
    with open(path) as f:
        table = yaml.safe_load(f) or {}
    if env_id not in table:
        raise SystemExit(f"{path}: no entry for env id {env_id!r} (have {sorted(table)})")
    by_mode = table[env_id]
    if action_mode not in by_mode:
        raise SystemExit(f"{path}: {env_id} has no entry for action mode {action_mode!r} (have {sorted(by_mode)})")
    hp = copy.deepcopy(by_mode[action_mode])
    overrides = hp.pop("scenarios", None) or {}
    if scenario in overrides:
        hp = deep_update(hp, overrides[scenario])
    return hp


def deep_update(base: dict, new: dict) -> dict:
    out = dict(base)
    for k, v in new.items():
        out[k] = deep_update(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def parse_value(text: str) -> Any:
    return yaml.safe_load(text)


def resolve_config(args: argparse.Namespace) -> dict[str, Any]:
    hp = load_hyperparams(args.algo, common.ENV_ID, args.action_mode, args.scenario,
                          Path(args.hyperparams) if args.hyperparams else None)
    for item in args.hp or []:
        key, _, value = item.partition("=")
        if not _:
            raise SystemExit(f"--hp {item!r}: expected key=value")
        node = hp
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = parse_value(value)
    run = {k: hp.pop(k) for k in list(hp) if k in RUN_KEYS}
    for flag, key in (("n_envs", "n_envs"), ("n_timesteps", "n_timesteps"), ("eval_freq", "eval_freq")):
        if getattr(args, flag) is not None:
            run[key] = getattr(args, flag)
    cfg = {
        "algo": args.algo,
        "env_id": common.ENV_ID,
        "scenario": args.scenario,
        "action_mode": args.action_mode,
        "speed_range_kmh": list(args.speed_range),
        "env_kwargs": {},
        "seed": args.seed,
        "num_threads": args.threads,
        # One torch thread unless told: on a small shared machine more threads are much slower.
        "torch_threads": int(args.torch_threads if args.torch_threads is not None else run.get("torch_threads", 1)),
        "n_envs": int(run.get("n_envs", 16)),
        "n_timesteps": int(run.get("n_timesteps", 200_000)),
        "policy": run.get("policy", "MlpPolicy"),
        "normalize": run.get("normalize", {"norm_obs": True, "norm_reward": False}),
        "early_end": bool(run.get("early_end", True)),
        "eval_speeds_kmh": [float(v) for v in run.get("eval_speeds_kmh", np.linspace(*args.speed_range, 9))],
        "eval_freq": int(run.get("eval_freq", 20_000)),
        "checkpoint_freq": int(run.get("checkpoint_freq", 100_000)),
        "noise_type": run.get("noise_type"),
        "noise_std": run.get("noise_std", 0.1),
        "hyperparams": hp,
    }
    if isinstance(cfg["normalize"], bool):
        cfg["normalize"] = {"norm_obs": cfg["normalize"], "norm_reward": False}
    if args.max_time is not None:
        cfg["env_kwargs"]["max_time"] = args.max_time
    return cfg


def policy_kwargs_of(pk: dict | None) -> dict:
    import torch.nn as nn

    pk = dict(pk or {})
    acts = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU, "silu": nn.SiLU}
    if isinstance(pk.get("activation_fn"), str):
        pk["activation_fn"] = acts[pk["activation_fn"].lower()]
    return pk


def lr_of(value: Any):
    """A float, or ``"lin_<x>"`` for a linear schedule from x to 0 (RL-Zoo notation)."""
    if isinstance(value, str) and value.startswith("lin_"):
        start = float(value[4:])
        return lambda progress: progress * start
    return float(value)


# --------------------------------------------------------------------------------------------
# Run folders
# --------------------------------------------------------------------------------------------
def env_label(cfg: dict) -> str:
    return f"{common.ENV_SHORT}-{common.scenario_name(cfg['scenario'])}-{cfg['action_mode']}"


def new_run_dir(root: Path, algo: str, label: str) -> Path:
    base = root / algo
    base.mkdir(parents=True, exist_ok=True)
    pat = re.compile(rf"^{re.escape(label)}_(\d+)$")
    taken = [int(m.group(1)) for p in base.iterdir() if (m := pat.match(p.name))]
    n = max(taken, default=0) + 1
    while True:
        d = base / f"{label}_{n}"
        try:
            d.mkdir()
            return d
        except FileExistsError:  # a concurrent run took it
            n += 1


def point_latest(run_dir: Path) -> None:
    link = run_dir.parent / "latest"
    try:
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(run_dir.name, target_is_directory=True)
    except OSError:
        (run_dir.parent / "latest.txt").write_text(run_dir.name + "\n")


def resolve_run(path: str | os.PathLike) -> Path:
    """A run folder, following ``latest`` symlinks or ``latest.txt`` pointers."""
    p = Path(path)
    if not p.exists() and p.name == "latest" and (p.parent / "latest.txt").exists():
        p = p.parent / (p.parent / "latest.txt").read_text().strip()
    p = p.resolve()
    if not (p / "config.yml").exists():
        raise SystemExit(f"{path}: not a run folder (no config.yml)")
    return p


# --------------------------------------------------------------------------------------------
# Envs and agent
# --------------------------------------------------------------------------------------------
def make_train_env(cfg: dict, env_kwargs: dict):
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from crash_env.sb3 import TrainCollisionVecEnv

    venv = TrainCollisionVecEnv(cfg["n_envs"], cfg["num_threads"], **env_kwargs)
    if cfg["seed"] is not None:
        venv.seed(cfg["seed"])
    if cfg["early_end"]:
        venv = common.make_early_end(venv)
    venv = VecMonitor(venv, info_keywords=("peak_decel_g", "end_stop_hit"))
    norm = cfg["normalize"]
    if norm.get("norm_obs") or norm.get("norm_reward"):
        venv = VecNormalize(venv, gamma=float(cfg["hyperparams"].get("gamma", 0.99)),
                            **{k: v for k, v in norm.items() if k in ("norm_obs", "norm_reward", "clip_obs", "clip_reward")})
    return venv


def make_eval_env(cfg: dict, env_kwargs: dict, train_env):
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    venv = common.FixedSpeedVecEnv(cfg["eval_speeds_kmh"], cfg["num_threads"], **env_kwargs)
    if cfg["early_end"]:
        venv = common.make_early_end(venv, enabled=False)  # same layers as the training env
    venv = VecMonitor(venv, info_keywords=("peak_decel_g", "end_stop_hit"))
    if isinstance(train_env, VecNormalize):
        venv = VecNormalize(venv, training=False, norm_obs=train_env.norm_obs, norm_reward=False,
                            gamma=train_env.gamma)
    return venv


def make_model(cfg: dict, env):
    import torch
    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.noise import NormalActionNoise

    if cfg.get("torch_threads"):
        torch.set_num_threads(int(cfg["torch_threads"]))
    cls = {"ppo": PPO, "sac": SAC, "td3": TD3}[cfg["algo"]]
    hp = dict(cfg["hyperparams"])
    hp["policy_kwargs"] = policy_kwargs_of(hp.get("policy_kwargs"))
    for k in ("learning_rate", "clip_range"):
        if k in hp:
            hp[k] = lr_of(hp[k])
    if cfg["algo"] in ("sac", "td3") and cfg.get("noise_type") == "normal":
        n = env.action_space.shape[0]
        hp["action_noise"] = NormalActionNoise(np.zeros(n), float(cfg["noise_std"]) * np.ones(n))
    return cls(cfg["policy"], env, seed=cfg["seed"], device="cpu", verbose=0, **hp)


def build_callbacks(cfg: dict, train_env, eval_env, run_dir: Path, progress: bool):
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
    eval_cb = EvalCallback(
        eval_env,
        callback_on_new_best=SaveVecNormalizeOnBest(),
        callback_after_eval=EvalLog(),
        n_eval_episodes=len(cfg["eval_speeds_kmh"]),
        eval_freq=max(cfg["eval_freq"] // n, 1),
        log_path=str(run_dir / "eval"),
        best_model_save_path=str(run_dir),
        deterministic=True,
        verbose=0,
        warn=False,
    )
    ckpt = CheckpointCallback(max(cfg["checkpoint_freq"] // n, 1), str(run_dir / "checkpoints"),
                              name_prefix="model", save_vecnormalize=True)
    cbs = [eval_cb, ckpt]
    if progress:
        cbs.append(ProgressBarCallback())
    return CallbackList(cbs)


def load_run(run_dir: str | os.PathLike, which: str = "best"):
    """(model, config, VecNormalize-or-None) of a run folder. ``which``: ``best`` (the model that
    scored best on the fixed-speed evaluation set, with its normalisation statistics; falls back
    to the final one) or ``final``."""
    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.vec_env import VecNormalize

    run = resolve_run(run_dir)
    cfg = yaml.safe_load((run / "config.yml").read_text())
    cls = {"ppo": PPO, "sac": SAC, "td3": TD3}[cfg["algo"]]
    model_path, norm_path = run / "model.zip", run / "vecnormalize.pkl"
    if which == "best" and (run / "best_model.zip").exists():
        model_path = run / "best_model.zip"
        if (run / "vecnormalize_best.pkl").exists():
            norm_path = run / "vecnormalize_best.pkl"
    model = cls.load(str(model_path), device="cpu")
    norm = None
    if norm_path.exists():
        from crash_env.sb3 import TrainCollisionVecEnv

        dummy = TrainCollisionVecEnv(1, 1, **common.env_kwargs_of(cfg))
        norm = VecNormalize.load(str(norm_path), dummy)
        norm.training = False
        norm.norm_reward = False
    return model, cfg, norm, model_path


def policy_fn(model, norm):
    """Batched deterministic policy ``obs [n, d] -> actions [n, a]`` on raw observations."""

    def act(obs: np.ndarray) -> np.ndarray:
        o = norm.normalize_obs(obs) if norm is not None else obs
        a, _ = model.predict(o, deterministic=True)
        return np.asarray(a, dtype=np.float32).reshape(obs.shape[0], -1)

    return act


# --------------------------------------------------------------------------------------------
# Main
# --------------------------------------------------------------------------------------------
def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", choices=ALGOS, default="ppo")
    p.add_argument("--scenario", default="default-2v2",
                   help="crash_env preset (e.g. default-2v2, single-1v1) or a scenario file")
    p.add_argument("--action-mode", choices=("damping", "braking", "both"), default="damping")
    p.add_argument("--speed-range", nargs=2, type=float, default=(20.0, 60.0), metavar=("LO", "HI"),
                   help="initial speed range of the striking train, km/h")
    p.add_argument("--max-time", type=float, default=None, help="env time limit, s (env default if omitted)")
    p.add_argument("--n-envs", type=int, default=None, help="parallel envs (hyperparams file if omitted)")
    p.add_argument("--threads", type=int, default=1, help="native worker threads stepping the envs (0: one per core)")
    p.add_argument("--torch-threads", type=int, default=None, help="torch intra-op threads")
    p.add_argument("--n-timesteps", type=int, default=None, help="total env steps (hyperparams file if omitted)")
    p.add_argument("--eval-freq", type=int, default=None, help="env steps between evaluations")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hyperparams", default=None, help="hyperparameter file (default training/hyperparams/<algo>.yml)")
    p.add_argument("--hp", action="append", metavar="KEY=VALUE",
                   help="override one hyperparameter (YAML value; dotted keys reach into dicts), repeatable")
    p.add_argument("--runs", default=str(common.ROOT / "runs"), help="root of the run folders")
    p.add_argument("--tensorboard", action="store_true", help="write TensorBoard logs into the run folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (print evaluations instead)")
    return p.parse_args(argv)


def train(args: argparse.Namespace) -> Path:
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    cfg = resolve_config(args)
    run_dir = new_run_dir(Path(args.runs), cfg["algo"], env_label(cfg))
    cfg["run_dir"] = str(run_dir)
    env_kwargs = common.env_kwargs_of(cfg)
    with open(run_dir / "config.yml", "w") as f:
        yaml.safe_dump(cfg, f, sort_keys=False)
    # The scenario in full, whatever named it (preset, file or dict), for reproducibility.
    (run_dir / "scenario.json").write_text(json.dumps(common.crash_env.as_scenario(env_kwargs["scenario"]).to_dict(), indent=1))

    train_env = make_train_env(cfg, env_kwargs)
    eval_env = make_eval_env(cfg, env_kwargs, train_env)
    model = make_model(cfg, train_env)
    # progress.csv (and TensorBoard event files with --tensorboard) in the run folder.
    model.set_logger(configure(str(run_dir), ["csv"] + (["tensorboard"] if args.tensorboard else [])))
    progress = not args.no_progress and _has_progress_deps()
    print(f"training {cfg['algo'].upper()} on {env_label(cfg)} for {cfg['n_timesteps']} steps "
          f"({cfg['n_envs']} envs) -> {run_dir}", flush=True)
    callbacks = build_callbacks(cfg, train_env, eval_env, run_dir, progress)
    t0 = time.time()
    model.learn(total_timesteps=cfg["n_timesteps"], callback=callbacks, progress_bar=False)
    wall = time.time() - t0
    model.save(str(run_dir / "model.zip"))
    if isinstance(train_env, VecNormalize):
        train_env.save(str(run_dir / "vecnormalize.pkl"))
    ev = callbacks.callbacks[0]
    summary = {
        "wall_time_s": wall,
        "steps_per_s": cfg["n_timesteps"] / wall,
        "best_eval_mean_peak_g": float(-ev.best_mean_reward) if np.isfinite(ev.best_mean_reward) else None,
        "evaluations": len(ev.evaluations_results),
    }
    (run_dir / "train_summary.json").write_text(json.dumps(summary, indent=1))
    point_latest(run_dir)
    print(f"done in {wall:.0f} s ({summary['steps_per_s']:.0f} steps/s); best eval mean peak "
          f"{summary['best_eval_mean_peak_g']} g; run folder {run_dir}", flush=True)
    train_env.close()
    eval_env.close()
    return run_dir


def _has_progress_deps() -> bool:
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return sys.stderr.isatty() or os.environ.get("CRASH_ENV_PROGRESS") == "1"


def main(argv=None) -> None:
    train(parse_args(argv))


if __name__ == "__main__":
    main()
