"""Train a Stable-Baselines3 agent (PPO, SAC or TD3) on crash_env's native SB3 VecEnv.

Hyperparameters come from ``hyperparams/<algo>.yml`` (shipped with the package), keyed by env id,
then action mode, with optional per-scenario overrides (RL-Zoo style); command-line flags
override them. Every run gets its own folder ``runs/<algo>/<env>_<n>/`` (under ``--runs``,
default ``./runs`` in the current directory) holding

* ``config.yml``: the resolved configuration (everything needed to rebuild the env and agent);
* ``model.zip`` (final), ``best_model.zip`` (best on the fixed-speed evaluation set) and the
  ``VecNormalize`` statistics belonging to each (``vecnormalize.pkl``, ``vecnormalize_best.pkl``);
* ``checkpoints/``, ``eval/evaluations.npz``, SB3's log in ``progress.csv`` and, with
  ``--tensorboard``, TensorBoard event files (``tensorboard --logdir runs``);

and ``runs/<algo>/latest`` points at the newest run (a symlink, or a ``latest.txt`` pointer
where symlinks are unavailable).

    python -m crash_env_train.train --algo ppo --action-mode damping
    python -m crash_env_train.train --algo sac --scenario single-1v1 --n-timesteps 100000
    python -m crash_env_train.train --algo ppo --task Braking2v2-v0 --seed 1
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

import crash_env

from . import config, runs
from .cli import command, parser


def parse_args(argv=None) -> argparse.Namespace:
    p = parser("crash_env_train.train", __doc__, raw=True)
    p.add_argument("--algo", choices=config.ALGOS, default="ppo")
    p.add_argument("--task", default=None,
                   help="a task of the suite (e.g. Damping2v2-v0): fixes the scenario, action mode, speed range and "
                        "time limit; hyperparameters come from its entry")
    p.add_argument("--scenario", default=None,
                   help=f"crash_env preset (e.g. default-2v2, single-1v1) or a scenario file (default: "
                        f"{config.DEFAULT_SCENARIO}; not with --task)")
    p.add_argument("--action-mode", choices=config.ACTION_MODES, default=None,
                   help=f"default: {config.ACTION_MODES[0]}; not with --task")
    p.add_argument("--speed-range", nargs=2, type=float, default=None, metavar=("LO", "HI"),
                   help="initial speed range of the striking train, km/h (env default if omitted)")
    p.add_argument("--max-time", type=float, default=None, help="env time limit, s (env default if omitted)")
    p.add_argument("--n-envs", type=int, default=None, help="parallel envs (hyperparams file if omitted)")
    p.add_argument("--threads", type=int, default=1, help="native worker threads stepping the envs (0: one per core)")
    p.add_argument("--torch-threads", type=int, default=None, help="torch intra-op threads")
    p.add_argument("--n-timesteps", type=int, default=None, help="total env steps (hyperparams file if omitted)")
    p.add_argument("--eval-freq", type=int, default=None, help="env steps between evaluations")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hyperparams", default=None, help="hyperparameter file (default: the packaged hyperparams/<algo>.yml)")
    p.add_argument("--hp", action="append", metavar="KEY=VALUE",
                   help="override one hyperparameter (YAML value; dotted keys reach into dicts), repeatable")
    p.add_argument("--runs", default="runs", help="root of the run folders (default ./runs)")
    p.add_argument("--tensorboard", action="store_true", help="write TensorBoard logs into the run folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (print evaluations instead)")
    return p.parse_args(argv)


def train(args: argparse.Namespace) -> Path:
    """Train as ``args`` say; returns the run folder. Everything that can refuse the run (the
    config, the envs, the model) is built before the run folder is made, so a run that never
    starts leaves nothing behind."""
    import yaml
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    from . import agent

    cfg = config.resolve_config(args)
    env_kwargs = config.env_kwargs_of(cfg)
    train_env = agent.make_train_env(cfg, env_kwargs)
    eval_env = agent.make_eval_env(cfg, env_kwargs, train_env)
    model = agent.make_model(cfg, train_env)
    cloned = None
    if cfg.get("init_from"):
        from .pretrain import clone_into

        t_bc = time.time()
        cloned = clone_into(model, train_env, cfg["init_from"], seed=cfg["seed"] or 0, task_id=cfg.get("task"))
        cloned["wall_time_s"] = time.time() - t_bc
        print(f"cloned {cloned['teacher']} into the actor and critic: {cloned['env_steps']} env steps, action MSE "
              f"{cloned['action_mse']:.4f}, {cloned['wall_time_s']:.0f} s", flush=True)
    runs_root = Path(args.runs)
    if runs_root.exists() and not runs_root.is_dir():
        raise ValueError(f"--runs {args.runs}: exists and is not a folder")
    run_dir = runs.new_run_dir(runs_root, cfg["algo"], config.env_label(cfg))
    cfg["run_dir"] = str(run_dir)
    with open(run_dir / "config.yml", "w") as f:
        yaml.safe_dump(cfg, f, sort_keys=False)
    # The scenario in full, whatever named it (preset, file or dict), for reproducibility.
    (run_dir / "scenario.json").write_text(json.dumps(crash_env.as_scenario(env_kwargs["scenario"]).to_dict(), indent=1))
    # progress.csv (and TensorBoard event files with --tensorboard) in the run folder.
    model.set_logger(configure(str(run_dir), ["csv"] + (["tensorboard"] if args.tensorboard else [])))
    progress = not args.no_progress and _has_progress_deps()
    print(f"training {cfg['algo'].upper()} on {config.env_label(cfg)} for {cfg['n_timesteps']} steps "
          f"({cfg['n_envs']} envs) -> {run_dir}", flush=True)
    callbacks = agent.build_callbacks(cfg, train_env, eval_env, run_dir, progress)
    t0 = time.time()
    try:
        model.learn(total_timesteps=cfg["n_timesteps"], callback=callbacks, progress_bar=False)
    except Exception as e:
        # A hyperparameter that SB3 only trips over once learning starts (n_epochs = 0 leaves a
        # variable unset, a wrong type fails in arithmetic, ...): the run never got anywhere, so
        # nothing of it is kept (an interrupted run keeps its checkpoints).
        shutil.rmtree(run_dir, ignore_errors=True)
        raise ValueError(f"{cfg['algo']} stopped while learning ({type(e).__name__}: {e}); "
                         f"check the hyperparameters {sorted(cfg['hyperparams'])}") from None
    wall = time.time() - t0
    model.save(str(run_dir / "model.zip"))
    if isinstance(train_env, VecNormalize):
        train_env.save(str(run_dir / "vecnormalize.pkl"))
    ev = callbacks.callbacks[0]
    summary = {"wall_time_s": wall, "steps_per_s": cfg["n_timesteps"] / wall,
               "best_eval_mean_peak_g": float(-ev.best_mean_reward) if np.isfinite(ev.best_mean_reward) else None,
               "evaluations": len(ev.evaluations_results)}
    if cloned is not None:
        summary["init_from"] = cloned
    (run_dir / "train_summary.json").write_text(json.dumps(summary, indent=1))
    runs.point_latest(run_dir)
    best = summary["best_eval_mean_peak_g"]
    best = (f"best eval mean peak {best:.3f} g" if best is not None
            else "no evaluation ran, so no best model: evaluate and enjoy use the final model.zip")
    print(f"done in {wall:.0f} s ({summary['steps_per_s']:.0f} steps/s); {best}; run folder {run_dir}", flush=True)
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


@command("crash_env_train.train")
def main(argv=None) -> None:
    train(parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
