"""PPO with RLlib (new API stack) on crash_env's native Gymnasium vector env.

Every RLlib env runner builds its envs with ``gymnasium.make_vec(env_id, num_envs=M,
vectorization_mode="vector_entry_point", **env_config)``, which for a crash_env id is
:class:`crash_env.TrainCollisionVectorEnv` (one batch stepped in Rust, autoreset ``NEXT_STEP``).
Env runners are separate processes (on other machines with ``--address``) that have not imported
crash_env, so the id is handed to RLlib with its module prefix, ``crash_env:<id>``: Gymnasium then
imports crash_env (which registers the ids) in whichever process makes the env.

After training the deterministic policy (the mean of RLlib's Gaussian, clipped to the action
box) is evaluated on the task's fixed speed grid through the native env, beside the passive
dampers (``env.unwrapped.passive_action()``); ``--out`` gets ``result.json`` and ``result.md``.

    python -m crash_env_train.rllib --task crash_env/Damping1v1-v0 --num-env-runners 2 --iterations 20
    python -m crash_env_train.rllib --task crash_env/TrainCollision-v0 --env-config scenario=single-1v1 \\
        --env-config action_mode=damping --timesteps 200000 --address <head>:6379
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from .cli import command, parser
from .config import parse_pairs, plain
from .distributed import run_all
from .runs import write_report

#: The task trained when none is named: the single-interface damping task.
DEFAULT_TASK = "crash_env/Damping1v1-v0"

#: PPO settings that learn the single-interface task in a couple of minutes on 2 CPUs.
DEFAULT_HP: dict[str, Any] = {
    "lr": 3e-4, "gamma": 0.99, "lambda_": 0.95, "train_batch_size_per_learner": 4096, "minibatch_size": 512,
    "num_epochs": 8, "clip_param": 0.2, "vf_clip_param": 100.0, "entropy_coeff": 0.0, "fcnet_hiddens": [64, 64],
    "fcnet_activation": "tanh",
}

Policy = Callable[[np.ndarray], np.ndarray]


# --- Env ids and configs ---
def parse_env_config(items: Sequence[str] | None) -> dict[str, Any]:
    """``key=value`` pairs (values parsed by :func:`crash_env_train.config.parse_value`)."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in parse_pairs(items, "--env-config").items()}


def bare_id(env_id: str) -> str:
    """``crash_env:crash_env/X-v0`` -> ``crash_env/X-v0``; a bare task name gets the namespace."""
    env_id = env_id.split(":", 1)[1] if ":" in env_id else env_id
    return env_id if "/" in env_id else f"crash_env/{env_id}"


def worker_env_id(env_id: str) -> str:
    """The id as RLlib's env runners get it: with the ``crash_env:`` module prefix, so that
    ``gymnasium.make_vec`` imports crash_env (and so registers its ids) in any process."""
    return f"crash_env:{bare_id(env_id)}"


def registered_ids() -> list[str]:
    import gymnasium as gym

    import crash_env  # noqa: F401  (registers the ids)

    return sorted(k for k in gym.registry if k.startswith("crash_env/"))


def resolve_env(task: str | None, env_config: dict[str, Any] | None = None) -> tuple[str, dict[str, Any]]:
    """The bare env id and the env keyword arguments of a run (without a task, :data:`DEFAULT_TASK`)."""
    ids = registered_ids()
    env_id = bare_id(task or DEFAULT_TASK)
    if env_id not in ids:
        raise ValueError(f"unknown env id {task!r}: registered crash_env ids are {', '.join(ids)}")
    return env_id, dict(env_config or {})


def eval_grid(env_id: str) -> tuple[list[float], list[int]]:
    """The fixed evaluation grid of a task (speeds, km/h, and one seed per speed); for the
    configurable env the task suite's 17 speeds from 20 to 60 km/h with the same seeds."""
    from crash_env import tasks

    t = tasks.TASKS.get(bare_id(env_id))
    speeds = list(t.eval_speeds_kmh if t is not None else tasks.GRID_20_60)
    return speeds, tasks.eval_seeds(len(speeds))


# --- Evaluation on the native vector env ---
def grid_peaks(policy: Policy | np.ndarray, env_id: str, env_config: dict[str, Any], speeds_kmh: Sequence[float],
               seeds: Sequence[int]) -> np.ndarray:
    """Peak deceleration (g) of one episode per ``(speed, seed)``, all stepped as one native batch
    (:func:`crash_env.run_episodes`): env ``i`` is reset with seed ``seeds[i]`` at speed
    ``speeds_kmh[i]``. ``policy`` maps observations ``(n, obs_dim)`` to actions, or is one
    constant action. An env's episodes do not depend on the other envs of the batch, so any
    split of the grid gives the same peaks."""
    import crash_env

    if len(speeds_kmh) == 0:
        return np.zeros(0)
    return crash_env.run_episodes(bare_id(env_id), policy, seeds=seeds, speeds_kmh=speeds_kmh, summaries=False,
                                  **env_config).peaks


def _eval_slice(policy, env_id, env_config, part):
    import torch

    torch.set_num_threads(1)
    return grid_peaks(policy, env_id, env_config, *part)


def distributed_grid_peaks(policy, env_id: str, env_config: dict[str, Any], speeds_kmh: Sequence[float],
                           seeds: Sequence[int], workers: int, num_cpus: float = 0) -> np.ndarray:
    """:func:`grid_peaks` spread over ``workers`` Ray tasks
    (:func:`crash_env_train.distributed.run_all` on the running Ray instance, else a new local
    one), each evaluating a contiguous slice of the grid; the same peaks as one local batch.
    ``num_cpus`` per task is 0 by default, so that tasks started from inside a Tune trial never
    wait for CPUs the trials hold (a slice is milliseconds of native stepping)."""
    n = len(speeds_kmh)
    cuts = np.linspace(0, n, max(1, min(int(workers), n)) + 1).round().astype(int)
    parts = [(list(speeds_kmh[a:b]), list(seeds[a:b])) for a, b in zip(cuts[:-1], cuts[1:], strict=True) if b > a]
    return np.concatenate(run_all(partial(_eval_slice, policy, env_id, dict(env_config)), parts, "local",
                                  num_cpus=num_cpus))


def passive_action(env_id: str, env_config: dict[str, Any]) -> np.ndarray:
    """The passive-dampers action of one env of the task."""
    import gymnasium as gym

    env = gym.make(worker_env_id(env_id), **env_config)
    try:
        return env.unwrapped.passive_action()
    finally:
        env.close()


class ModulePolicy:
    """The deterministic policy of an RLlib RLModule as a batched ``obs -> action`` function:
    the Gaussian's mean, clipped to the action box [-1, 1] (what RLlib's module-to-env
    connector sends to the env with ``explore=False``). Picklable (Ray tasks get a copy).

    The forward pass runs on a float64 copy of the module: float32 matrix products round
    differently with the batch size, which would make an episode's actions (and so its peak)
    depend, in the last bits, on which other episodes share its batch; in float64 the actions,
    rounded to float32, do not."""

    def __init__(self, module):
        import copy

        self.module = copy.deepcopy(module).double().eval()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        import torch

        with torch.no_grad():
            out = self.module.forward_inference({"obs": torch.as_tensor(np.asarray(obs, dtype=np.float64))})
            dist = self.module.get_inference_action_dist_cls().from_logits(out["action_dist_inputs"])
            a = dist.to_deterministic().sample().numpy()
        return np.clip(a, -1.0, 1.0).astype(np.float32)


def evaluate(policy: Policy, env_id: str, env_config: dict[str, Any], workers: int = 0) -> dict[str, Any]:
    """The policy and the passive dampers on the task's fixed speed grid (the policy's episodes
    over ``workers`` Ray tasks where more than one, :func:`distributed_grid_peaks`)."""
    speeds, seeds = eval_grid(env_id)
    pol = (distributed_grid_peaks(policy, env_id, env_config, speeds, seeds, workers) if workers > 1
           else grid_peaks(policy, env_id, env_config, speeds, seeds))
    pas = grid_peaks(passive_action(env_id, env_config), env_id, env_config, speeds, seeds)
    return {"speeds_kmh": speeds, "seeds": seeds, "policy_peaks_g": pol.tolist(), "passive_peaks_g": pas.tolist(),
            "policy_mean_peak_g": float(pol.mean()), "passive_mean_peak_g": float(pas.mean()),
            "reduction_vs_passive_pct": float(100.0 * (1.0 - pol.mean() / pas.mean()))}


# --- RLlib ---
def init_ray(address: str | None = None, num_cpus: int | None = None, **kwargs):
    """Connect to the cluster at ``address`` (``ray://host:10001`` or ``host:6379``), or start a
    new local Ray instance with ``num_cpus`` (default: every core of the machine): ``address=
    "local"``, so that a cluster already running on the machine (or a stale
    ``/tmp/ray/ray_current_cluster`` left by one) is not joined. Reuses a running connection."""
    import ray

    if ray.is_initialized():
        return ray
    if address:
        ray.init(address=address, **kwargs)
    else:
        ray.init(address="local", num_cpus=num_cpus or os.cpu_count() or 1, include_dashboard=False, **kwargs)
    return ray


def build_config(env_id: str, env_config: dict[str, Any] | None = None, num_env_runners: int = 1,
                 num_envs_per_runner: int = 16, seed: int = 0, hp: dict[str, Any] | None = None,
                 vectorize_mode: str = "vector_entry_point"):
    """The PPO config (new API stack, torch) on the native vector env of ``env_id``."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    p = {**DEFAULT_HP, **(hp or {})}
    cfg = (
        PPOConfig()
        .api_stack(enable_rl_module_and_learner=True, enable_env_runner_and_connector_v2=True)
        .framework("torch")
        .environment(worker_env_id(env_id), env_config=dict(env_config or {}))
        .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=num_envs_per_runner,
                     gym_env_vectorize_mode=vectorize_mode, num_cpus_per_env_runner=1)
        .learners(num_learners=0)
        .training(lr=p["lr"], gamma=p["gamma"], lambda_=p["lambda_"],
                  train_batch_size_per_learner=p["train_batch_size_per_learner"],
                  minibatch_size=p["minibatch_size"], num_epochs=p["num_epochs"], clip_param=p["clip_param"],
                  vf_clip_param=p["vf_clip_param"], entropy_coeff=p["entropy_coeff"])
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=list(p["fcnet_hiddens"]),
                                                   fcnet_activation=p["fcnet_activation"], vf_share_layers=False))
        .debugging(seed=seed)
        .reporting(metrics_num_episodes_for_smoothing=100)
    )
    return cfg


def iteration_summary(result: dict[str, Any]) -> dict[str, Any]:
    """The few numbers of one ``algo.train()`` result that are printed and kept."""
    er = result.get("env_runners", {})
    ret = er.get("episode_return_mean")
    return {
        "iteration": int(result.get("training_iteration", 0)),
        "env_steps": int(result.get("num_env_steps_sampled_lifetime", er.get("num_env_steps_sampled_lifetime", 0))),
        "episode_return_mean": None if ret is None or not np.isfinite(ret) else float(ret),
        "episodes": int(er.get("num_episodes_lifetime", 0)),
    }


def train(algo, iterations: int | None = None, timesteps: int | None = None,
          log: Callable[[str], None] | None = print) -> list[dict[str, Any]]:
    """``algo.train()`` for ``iterations`` iterations or until ``timesteps`` env steps."""
    if iterations is None and timesteps is None:
        iterations = 20
    history = []
    t0 = time.time()
    while True:
        s = iteration_summary(algo.train())
        s["wall_s"] = time.time() - t0
        history.append(s)
        if log is not None:
            r = s["episode_return_mean"]
            ret = "     n/a" if r is None else f"{r:8.3f}"
            log(f"iter {s['iteration']:3d}  env steps {s['env_steps']:8d}  mean return {ret}  {s['wall_s']:6.1f} s")
        if iterations is not None and len(history) >= iterations:
            break
        if timesteps is not None and s["env_steps"] >= timesteps:
            break
    return history


def runner_env_types(algo) -> list[dict[str, Any]]:
    """What env every env runner (remote ones, else the local one) built: the unwrapped class,
    its number of envs and its autoreset mode."""

    def probe(runner):
        u = runner.env.unwrapped
        mode = u.metadata.get("autoreset_mode")
        return {"class": f"{type(u).__module__}.{type(u).__qualname__}", "num_envs": int(u.num_envs),
                "autoreset_mode": getattr(mode, "name", str(mode)), "pid": os.getpid()}

    group = algo.env_runner_group
    if group.num_remote_env_runners() > 0:
        return group.foreach_env_runner(probe, local_env_runner=False)
    return [probe(group.local_env_runner)]


def markdown(result: dict[str, Any]) -> str:
    ev = result["evaluation"]
    lines = [
        f"# RLlib PPO on `{result['env_id']}`",
        "",
        f"env config `{json.dumps(result['env_config'])}`, {result['num_env_runners']} env runner(s) x "
        f"{result['num_envs_per_runner']} envs ({result['env_runner_envs'][0]['class']}, autoreset "
        f"{result['env_runner_envs'][0]['autoreset_mode']}), seed {result['seed']}, "
        f"{result['history'][-1]['env_steps']} env steps in {result['train_wall_s']:.0f} s.",
        "",
        f"Fixed grid of {len(ev['speeds_kmh'])} speeds ({min(ev['speeds_kmh']):g}-{max(ev['speeds_kmh']):g} km/h):",
        "",
        "| controller | mean peak (g) | worst (g) |",
        "|---|---:|---:|",
        f"| policy | {ev['policy_mean_peak_g']:.2f} | {max(ev['policy_peaks_g']):.2f} |",
        f"| passive | {ev['passive_mean_peak_g']:.2f} | {max(ev['passive_peaks_g']):.2f} |",
        "",
        f"The policy's mean peak is {abs(ev['reduction_vs_passive_pct']):.1f} % "
        f"{'below' if ev['reduction_vs_passive_pct'] >= 0 else 'above'} the passive dampers'.",
        "",
    ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> dict[str, Any]:
    import torch

    env_id, env_config = resolve_env(args.task, parse_env_config(args.env_config))
    torch.set_num_threads(args.torch_threads)
    init_ray(args.address, args.num_cpus)
    hp = dict(parse_env_config(args.hp))
    cfg = build_config(env_id, env_config, args.num_env_runners, args.num_envs_per_runner, args.seed, hp)
    algo = cfg.build_algo()
    try:
        envs = runner_env_types(algo)
        print(f"PPO on {env_id}{' ' + json.dumps(env_config) if env_config else ''}: {args.num_env_runners} env runner(s), env "
              f"{envs[0]['class']} x {envs[0]['num_envs']} (autoreset {envs[0]['autoreset_mode']})", flush=True)
        t0 = time.time()
        history = train(algo, args.iterations, args.timesteps)
        wall = time.time() - t0
        ev = evaluate(ModulePolicy(algo.get_module()), env_id, env_config)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        if args.save:
            algo.save_to_path(str((out / "checkpoint").resolve()))
    finally:
        algo.stop()
    result = {
        "env_id": env_id, "env_config": plain(env_config),
        "num_env_runners": args.num_env_runners, "num_envs_per_runner": args.num_envs_per_runner,
        "seed": args.seed, "hyperparameters": {**DEFAULT_HP, **hp}, "env_runner_envs": envs,
        "train_wall_s": wall, "history": history, "evaluation": ev,
    }
    write_report(out, "result", result, markdown(result), quiet=True)
    pct = ev["reduction_vs_passive_pct"]
    print(f"grid mean peak: policy {ev['policy_mean_peak_g']:.2f} g, passive {ev['passive_mean_peak_g']:.2f} g "
          f"({abs(pct):.1f} % {'below' if pct >= 0 else 'above'}); wrote {out / 'result.json'} and result.md", flush=True)
    return result


def parse_args(argv=None) -> argparse.Namespace:
    p = parser("crash_env_train.rllib", __doc__, epilog=True)
    p.add_argument("--task", default=None,
                   help=f"any registered crash_env id (default {DEFAULT_TASK})")
    p.add_argument("--env-config", action="append", metavar="KEY=VALUE",
                   help="extra env keyword argument (YAML value), repeatable")
    p.add_argument("--num-env-runners", type=int, default=1, help="remote env runners (0: sample in the driver)")
    p.add_argument("--num-envs-per-runner", type=int, default=16)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--iterations", type=int, default=None, help="training iterations (default 20)")
    g.add_argument("--timesteps", type=int, default=None, help="train until this many env steps")
    p.add_argument("--address", default=None, help="existing Ray cluster (ray://host:10001 or host:6379)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray instance (default: all)")
    p.add_argument("--torch-threads", type=int, default=1, help="torch threads of the learner (driver)")
    p.add_argument("--hp", action="append", metavar="KEY=VALUE", help="override a PPO setting, e.g. lr=1e-3")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/rllib", help="folder of result.json / result.md")
    p.add_argument("--save", action="store_true", help="also save the algorithm checkpoint into OUT/checkpoint")
    args = p.parse_args(argv)
    try:
        resolve_env(args.task, parse_env_config(args.env_config))
        parse_env_config(args.hp)
    except ValueError as e:
        p.error(str(e))
    return args


@command("crash_env_train.rllib")
def main(argv=None) -> None:
    run(parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
