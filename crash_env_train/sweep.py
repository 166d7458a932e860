"""Ray Tune sweeps: one trial per (task, seed[, hyperparameter value]), SB3 or RLlib PPO, each
evaluated on its task's fixed speed grid through the native env; one aggregated table (mean ± std
of the grid mean peak per task and hyperparameter setting, over seeds) as Markdown and JSON.

Trials checkpoint as they train (``tune.report`` with a ``Checkpoint`` after every chunk of
the budget) and a sweep resumes where it stopped: ``--resume`` restores the experiment from
``--storage/--name`` (``Tuner.restore(..., resume_errored=True)``), finished trials are kept,
errored and unfinished ones continue from their last checkpoint.

    python -m crash_env_train.sweep --tasks Damping1v1-v0 --seeds 0 1 2 --trainer sb3 --timesteps 100000
    python -m crash_env_train.sweep --tasks Damping1v1-v0 Damping2v2-v0 --seeds 0 1 --grid learning_rate=1e-4,3e-4
    python -m crash_env_train.sweep ... --storage runs/sweeps --name my-sweep --resume    # after a crash
    python -m crash_env_train.sweep ... --address <head>:6379                             # on a cluster

The evaluation grid can be spread over Ray workers (``--eval-workers K``: K ``ray.remote`` tasks
each evaluating a slice of the grid); the peaks are the same as those of one local batch.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import rllib as rl
from .cli import command, parser
from .config import parse_value, plain
from .runs import write_report

METRIC = "mean_peak_g"
STATE = "trial_state.json"


# --- Policies that travel (to Ray tasks and back from checkpoints) ---
class SB3Policy:
    """Deterministic SB3 policy on raw observations: the torch policy network and, when the run
    normalised observations, a copy of ``VecNormalize``'s observation statistics. Picklable
    without the model's env, so Ray tasks can take it (a copy of the ``VecNormalize`` itself is
    not: SB3's drops attributes when it pickles, so an unpickled one cannot be pickled again)."""

    def __init__(self, model, norm=None):
        self.policy = model.policy
        self.obs_stats = None
        if norm is not None and getattr(norm, "norm_obs", False):
            rms = norm.obs_rms
            self.obs_stats = (np.asarray(rms.mean), np.asarray(rms.var), float(norm.clip_obs), float(norm.epsilon))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float32)
        if self.obs_stats is not None:
            mean, var, clip, eps = self.obs_stats
            o = np.clip((o - mean) / np.sqrt(var + eps), -clip, clip).astype(np.float32)
        a, _ = self.policy.predict(o, deterministic=True)
        return np.asarray(a, dtype=np.float32).reshape(o.shape[0], -1)


# --- Trainers: chunks of a budget, a checkpoint after each ---
class SB3Trainer:
    """SB3 through training/'s own pieces: the run config from ``crash_env_train.train``'s arguments
    (``config.resolve_config``), the env stack and model (``agent.make_train_env``,
    ``agent.make_model``); ``learn`` in chunks without resetting the step counter."""

    def __init__(self, env_id: str, env_config: dict[str, Any], seed: int, timesteps: int, hp: dict[str, Any],
                 algo: str = "ppo"):
        from . import agent, config, train

        kw = {**_task_kwargs(env_id), **env_config}
        argv = ["--algo", algo, "--scenario", str(kw.pop("scenario", config.DEFAULT_SCENARIO)),
                "--action-mode", str(kw.pop("action_mode", config.ACTION_MODES[0])), "--seed", str(seed),
                "--n-timesteps", str(timesteps), "--no-progress", "--runs", tempfile.gettempdir()]
        if "speed_range_kmh" in kw:
            lo, hi = kw.pop("speed_range_kmh")
            argv += ["--speed-range", str(lo), str(hi)]
        if "max_time" in kw:
            argv += ["--max-time", str(kw.pop("max_time"))]
        for k, v in hp.items():
            argv += ["--hp", f"{k}={v}"]
        self.cfg = config.resolve_config(train.parse_args(argv))
        self.env_kwargs = {**config.env_kwargs_of(self.cfg), **kw}
        self.env = agent.make_train_env(self.cfg, self.env_kwargs)
        self.model = agent.make_model(self.cfg, self.env)
        self.steps = 0

    def learn(self, steps: int) -> dict[str, Any]:
        self.model.learn(total_timesteps=steps, reset_num_timesteps=False, progress_bar=False)
        self.steps = int(self.model.num_timesteps)
        return {"timesteps": self.steps}

    def save(self, d: Path) -> None:
        from stable_baselines3.common.vec_env import VecNormalize

        self.model.save(str(d / "model.zip"))
        if isinstance(self.env, VecNormalize):
            self.env.save(str(d / "vecnormalize.pkl"))

    def restore(self, d: Path) -> None:
        from stable_baselines3.common.vec_env import VecNormalize

        from .runs import algo_class

        if isinstance(self.env, VecNormalize) and (d / "vecnormalize.pkl").exists():
            saved = VecNormalize.load(str(d / "vecnormalize.pkl"), self.env.venv)
            self.env.obs_rms, self.env.ret_rms = saved.obs_rms, saved.ret_rms
        self.model = algo_class(self.cfg["algo"]).load(str(d / "model.zip"), env=self.env, device="cpu")
        self.steps = int(self.model.num_timesteps)

    def policy(self):
        from stable_baselines3.common.vec_env import VecNormalize

        return SB3Policy(self.model, self.env if isinstance(self.env, VecNormalize) else None)

    def close(self) -> None:
        self.env.close()


class RLlibTrainer:
    """RLlib PPO (:func:`crash_env_train.rllib.build_config`) sampling in the trial's own process on
    the native vector env (``num_env_runners=0``: a trial is one CPU)."""

    def __init__(self, env_id: str, env_config: dict[str, Any], seed: int, timesteps: int, hp: dict[str, Any],
                 num_envs: int = 16):
        hp = dict(hp)
        num_envs = int(hp.pop("num_envs_per_runner", num_envs))
        self.algo = rl.build_config(env_id, env_config, num_env_runners=0, num_envs_per_runner=num_envs,
                                    seed=seed, hp=hp).build_algo()
        self.steps = 0

    def learn(self, steps: int) -> dict[str, Any]:
        last = rl.train(self.algo, timesteps=self.steps + steps, log=None)[-1]  # steps >= 1: one iteration at least
        self.steps = last["env_steps"]
        return {"timesteps": self.steps, "episode_return_mean": last["episode_return_mean"]}

    def save(self, d: Path) -> None:
        self.algo.save_to_path(str((d / "algo").resolve()))

    def restore(self, d: Path) -> None:
        self.algo.restore_from_path(str((d / "algo").resolve()))

    def policy(self):
        return rl.ModulePolicy(self.algo.get_module())

    def close(self) -> None:
        self.algo.stop()


def _task_kwargs(env_id: str) -> dict[str, Any]:
    from crash_env import tasks

    t = tasks.TASKS.get(rl.bare_id(env_id))
    return dict(t.kwargs) if t is not None else {}


# --- The trial ---
def trial(config: dict[str, Any]) -> None:
    """One Tune trial: train ``config["timesteps"]`` steps in ``config["chunks"]`` chunks, a
    checkpoint (model + progress) after each, then evaluate and report the grid mean peak.
    ``config["fail_once"]`` (a flag file; tests) makes the trial raise once, after its first
    checkpoint, if the file exists (the file is removed first)."""
    import torch
    from ray import tune

    torch.set_num_threads(1)
    env_id, env_config = config["env_id"], dict(config.get("env_config") or {})
    hp = dict(config.get("hp") or {})
    total, chunks = int(config["timesteps"]), max(1, int(config.get("chunks", 4)))
    cls = SB3Trainer if config["trainer"] == "sb3" else RLlibTrainer
    trainer = cls(env_id, env_config, int(config["seed"]), total, hp)
    state = {"chunk": 0, "restored_from_chunk": -1, "timesteps": 0}
    ckpt = tune.get_checkpoint()
    if ckpt is not None:
        with ckpt.as_directory() as d:
            trainer.restore(Path(d))
            saved = json.loads((Path(d) / STATE).read_text())
        state.update(saved, restored_from_chunk=saved["chunk"])
        trainer.steps = int(saved["timesteps"])
    t0 = time.time()
    try:
        while state["chunk"] < chunks:
            k = state["chunk"]
            step_target = round(total * (k + 1) / chunks)
            info = trainer.learn(max(step_target - trainer.steps, 1))
            state.update(chunk=k + 1, timesteps=info["timesteps"])
            metrics = {"chunk": k + 1, "timesteps": info["timesteps"], "done": False,
                       "restored_from_chunk": state["restored_from_chunk"]}
            if state["chunk"] == chunks:
                ev = rl.evaluate(trainer.policy(), env_id, env_config, int(config.get("eval_workers", 0)))
                metrics.update(ev, done=True, wall_s=time.time() - t0)
            with tempfile.TemporaryDirectory() as tmp:
                trainer.save(Path(tmp))
                (Path(tmp) / STATE).write_text(json.dumps(state))
                tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(tmp))
            flag = config.get("fail_once")
            if flag and os.path.exists(flag) and state["chunk"] < chunks:
                os.remove(flag)
                raise RuntimeError(f"trial lost on purpose after chunk {state['chunk']} (flag {flag})")
    finally:
        trainer.close()


# --- The sweep ---
def parse_grid(items: Sequence[str] | None) -> dict[str, list[Any]]:
    """``key=v1,v2`` -> ``{key: [v1, v2]}`` (values parsed as YAML)."""
    out: dict[str, list[Any]] = {}
    for item in items or ():
        key, sep, values = item.partition("=")
        if not sep or not key or not values:
            raise ValueError(f"--grid {item!r}: expected key=v1,v2,...")
        out[key.strip()] = [parse_value(v) for v in values.split(",")]
    return out


def param_space(args: argparse.Namespace) -> dict[str, Any]:
    from ray import tune

    env_config = rl.parse_env_config(args.env_config)
    ids = [rl.resolve_env(t, env_config)[0] for t in args.tasks]  # a named task takes env_config as it is
    def grid(values: list[Any]) -> Any:
        return tune.grid_search(list(values)) if len(values) > 1 else values[0]

    return {"env_id": grid(ids), "env_config": plain(env_config), "seed": grid(args.seeds),
            "hp": {k: tune.grid_search(v) for k, v in parse_grid(args.grid).items()}, "trainer": args.trainer,
            "timesteps": args.timesteps, "chunks": args.chunks, "eval_workers": args.eval_workers,
            "fail_once": os.path.abspath(args.fail_once) if args.fail_once else None}


def aggregate(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean ± std (over seeds) of the grid mean peak per task and hyperparameter setting."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["env_id"], json.dumps(r["hp"], sort_keys=True)), []).append(r)
    out = []
    for (env_id, hp), rs in sorted(groups.items()):
        done = [r for r in rs if r.get(METRIC) is not None]
        v = np.array([r[METRIC] for r in done], dtype=float)
        out.append({
            "env_id": env_id, "hp": json.loads(hp), "trials": len(rs), "completed": len(done),
            "seeds": sorted(r["seed"] for r in done),
            "mean_peak_g_mean": float(v.mean()) if len(v) else None,
            "mean_peak_g_std": float(v.std(ddof=1)) if len(v) > 1 else (0.0 if len(v) else None),
            "per_seed": {str(r["seed"]): r[METRIC] for r in done},
            "passive_mean_peak_g": next((r["passive_mean_peak_g"] for r in done), None),
        })
    return out


def markdown(table: list[dict[str, Any]], trainer: str, timesteps: int) -> str:
    lines = [f"# Sweep: {trainer} PPO, {timesteps} env steps per trial", "",
             "Grid mean peak deceleration (g) on each task's fixed speed grid, mean ± std over seeds.", "",
             "| task | hyperparameters | seeds | mean peak (g) | passive (g) |", "|---|---|---|---:|---:|"]
    for r in table:
        hp = ", ".join(f"{k}={v}" for k, v in r["hp"].items()) or "-"
        m = "n/a" if r["mean_peak_g_mean"] is None else f"{r['mean_peak_g_mean']:.2f} ± {r['mean_peak_g_std']:.2f}"
        pas = "" if r["passive_mean_peak_g"] is None else f"{r['passive_mean_peak_g']:.2f}"
        seeds = f"{r['completed']}/{r['trials']} ({', '.join(map(str, r['seeds']))})"
        lines.append(f"| `{r['env_id']}` | {hp} | {seeds} | {m} | {pas} |")
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> dict[str, Any]:
    from ray import tune

    storage = Path(args.storage).resolve()
    exp_dir = storage / args.name
    rl.init_ray(args.address, args.num_cpus)
    trainable = tune.with_resources(trial, {"cpu": 1})
    if args.resume:
        if not tune.Tuner.can_restore(str(exp_dir)):
            raise ValueError(f"{exp_dir}: no sweep to resume")
        tuner = tune.Tuner.restore(str(exp_dir), trainable, resume_errored=True)
    else:
        if exp_dir.exists() and args.overwrite:
            shutil.rmtree(exp_dir)
        elif exp_dir.exists():
            raise ValueError(f"{exp_dir} exists: --resume it, --overwrite it, or pick another --name")
        tuner = tune.Tuner(
            trainable,
            param_space=param_space(args),
            tune_config=tune.TuneConfig(max_concurrent_trials=args.max_concurrent or None, reuse_actors=False),
            run_config=tune.RunConfig(name=args.name, storage_path=str(storage), verbose=args.verbose,
                                      failure_config=tune.FailureConfig(max_failures=args.max_failures),
                                      checkpoint_config=tune.CheckpointConfig(num_to_keep=2)),
        )
    t0 = time.time()
    grid = tuner.fit()
    wall = time.time() - t0
    rows = []
    for res in grid:
        c, m = res.config, res.metrics or {}
        done = bool(m.get("done"))
        rows.append({
            "env_id": c["env_id"], "seed": c["seed"], "hp": dict(c.get("hp") or {}),
            METRIC: m.get("policy_mean_peak_g") if done else None,
            "timesteps": m.get("timesteps"), "restored_from_chunk": m.get("restored_from_chunk"),
            "error": None if res.error is None else repr(res.error)[:300], "path": res.path,
            "passive_mean_peak_g": m.get("passive_mean_peak_g") if done else None,
        })
    table = aggregate(rows)
    first = grid[0].config if len(grid) else {"trainer": args.trainer, "timesteps": args.timesteps}
    out = {"trainer": first["trainer"], "timesteps": first["timesteps"], "wall_s": wall,
           "experiment": str(exp_dir), "trials": rows, "table": table}
    write_report(exp_dir, "sweep", out, markdown(table, out["trainer"], out["timesteps"]))
    errors = [r for r in rows if r["error"]]
    print(f"{len(rows)} trials ({len(errors)} errored) in {wall:.0f} s; wrote {exp_dir / 'sweep.md'} and sweep.json",
          flush=True)
    if errors:
        print(f"resume with: python -m crash_env_train.sweep --storage {storage} --name {args.name} --resume", flush=True)
    return out


def parse_args(argv=None) -> argparse.Namespace:
    p = parser("crash_env_train.sweep", __doc__, epilog=True)
    p.add_argument("--tasks", nargs="+", default=[rl.DEFAULT_TASK], help="crash_env ids (or task names)")
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--grid", action="append", metavar="KEY=V1,V2",
                   help="a hyperparameter grid (SB3 hyperparameter names, or RLlib's: lr, num_epochs, ...), repeatable")
    p.add_argument("--env-config", action="append", metavar="KEY=VALUE", help="extra env keyword argument")
    p.add_argument("--trainer", choices=("sb3", "rllib"), default="sb3")
    p.add_argument("--timesteps", type=int, default=100_000, help="env steps per trial")
    p.add_argument("--chunks", type=int, default=4, help="checkpoints per trial")
    p.add_argument("--eval-workers", type=int, default=0, help="spread each evaluation over this many Ray tasks")
    p.add_argument("--max-concurrent", type=int, default=0, help="trials at once (0: as many as CPUs allow)")
    p.add_argument("--max-failures", type=int, default=0, help="automatic retries of a failed trial")
    p.add_argument("--address", default=None, help="existing Ray cluster (ray://host:10001 or host:6379)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray instance (default: all)")
    p.add_argument("--storage", default="runs/sweeps", help="Tune storage folder")
    p.add_argument("--name", default="sweep", help="experiment name (folder under --storage)")
    p.add_argument("--resume", action="store_true", help="restore the sweep --storage/--name and finish it")
    p.add_argument("--overwrite", action="store_true", help="replace an existing experiment folder")
    p.add_argument("--fail-once", default=None, metavar="FLAG",
                   help="(testing) a trial raises once after its first checkpoint while this file exists")
    p.add_argument("--verbose", type=int, default=1, help="Tune verbosity (0-3)")
    args = p.parse_args(argv)
    try:
        for t in args.tasks:
            rl.resolve_env(t, rl.parse_env_config(args.env_config))
        parse_grid(args.grid)
    except ValueError as e:
        p.error(str(e))
    return args


@command("crash_env_train.sweep")
def main(argv=None) -> int:
    out = run(parse_args(argv))
    return 1 if any(r["error"] for r in out["trials"]) else 0


if __name__ == "__main__":
    raise SystemExit(main())
