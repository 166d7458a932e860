"""RLlib and Ray Tune benchmarks on crash_env.

1. **Env-runner sampling throughput**: env steps per second of one RLlib ``SingleAgentEnvRunner``
   (``sample(num_timesteps=...)`` with the PPO module in the loop, exploring) on the native
   vector env (``gym_env_vectorize_mode="vector_entry_point"``: one ``TrainCollisionVectorEnv``)
   beside RLlib's default Gymnasium vectorisation of the single env (``"sync"``: a
   ``SyncVectorEnv`` of ``TrainCollisionEnv``), same config, same ``num_envs_per_env_runner``.
2. **Tune sweep wall time**: a sweep of small SB3 trials (``crash_env_train.sweep``) run with
   ``max_concurrent_trials`` 1 and 2 on a local Ray instance of 2 CPUs.

Medians of ``--repeats`` runs.

    python benchmarks/bench_rllib.py [--envs 64 256] [--repeats 5] [--sweep-trials 4] [--sweep-timesteps 8192]
        [--skip-sampling | --skip-sweep] [--quick] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from crash_env_train import rllib as rl  # noqa: E402
from crash_env_train import sweep  # noqa: E402

MODES = ("vector_entry_point", "sync")


def sampling(env_id: str, env_config: dict, num_envs: int, mode: str, steps_per_env: int, repeats: int) -> dict:
    """Env steps/s of one env runner (in this process) sampling ``num_envs x steps_per_env`` steps."""
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

    cfg = rl.build_config(env_id, env_config, num_env_runners=0, num_envs_per_runner=num_envs, seed=0,
                          vectorize_mode=mode)
    runner = SingleAgentEnvRunner(config=cfg)
    env_cls = type(runner.env.unwrapped).__name__
    n = num_envs * steps_per_env
    # Time spent inside the (DictInfoToList-wrapped) vector env's step, by shadowing the method.
    env_time = [0.0]
    step = runner.env.step

    def timed_step(actions):
        t = time.perf_counter()
        out = step(actions)
        env_time[0] += time.perf_counter() - t
        return out

    runner.env.step = timed_step
    try:
        runner.sample(num_timesteps=n, explore=True)  # warm-up (first reset, torch)
        rates, shares = [], []
        for _ in range(repeats):
            env_time[0] = 0.0
            t0 = time.perf_counter()
            eps = runner.sample(num_timesteps=n, explore=True)
            dt = time.perf_counter() - t0
            rates.append(sum(len(e) for e in eps) / dt)
            shares.append(env_time[0] / dt)
    finally:
        runner.stop()
    return {"mode": mode, "env_class": env_cls, "num_envs": num_envs, "timesteps": n,
            "steps_per_s": rates, "median_steps_per_s": statistics.median(rates),
            "env_step_share": shares, "median_env_step_share": statistics.median(shares)}


def sweep_wall(env_id: str, trials: int, concurrent: int, timesteps: int, repeats: int) -> dict:
    walls = []
    for r in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            args = sweep.parse_args(["--tasks", env_id, "--seeds", *map(str, range(trials)), "--trainer", "sb3",
                                     "--timesteps", str(timesteps), "--chunks", "1", "--storage", tmp,
                                     "--name", f"bench{r}", "--max-concurrent", str(concurrent), "--verbose", "0"])
            t0 = time.perf_counter()
            out = sweep.run(args)
            walls.append(time.perf_counter() - t0)
            assert not any(row["error"] for row in out["trials"])
    return {"trials": trials, "max_concurrent_trials": concurrent, "timesteps_per_trial": timesteps,
            "wall_s": walls, "median_wall_s": statistics.median(walls)}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default=None)
    p.add_argument("--envs", nargs="+", type=int, default=[64, 256])
    p.add_argument("--steps-per-env", type=int, default=100)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--sweep-trials", type=int, default=4)
    p.add_argument("--sweep-timesteps", type=int, default=8192)
    p.add_argument("--sweep-repeats", type=int, default=3)
    p.add_argument("--skip-sweep", action="store_true")
    p.add_argument("--skip-sampling", action="store_true")
    p.add_argument("--quick", action="store_true", help="smoke mode (tests): tiny sizes, one repeat")
    p.add_argument("--out", default=None, help="write the results as JSON")
    a = p.parse_args(argv)
    if a.quick:
        a.envs, a.steps_per_env, a.repeats = [8], 5, 1
        a.sweep_trials, a.sweep_timesteps, a.sweep_repeats = 1, 512, 1

    import ray
    import torch

    torch.set_num_threads(1)
    env_id, env_config = rl.resolve_env(a.task)
    res: dict = {"date": time.strftime("%Y-%m-%d"), "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, "
                 f"{platform.python_implementation()} {platform.python_version()}", "ray": ray.__version__,
                 "env_id": env_id, "sampling": [], "sweep": []}
    print(f"RLlib {ray.__version__} on {env_id}, {res['machine']}", flush=True)
    for n in [] if a.skip_sampling else a.envs:
        for mode in MODES:
            r = sampling(env_id, env_config, n, mode, a.steps_per_env, a.repeats)
            res["sampling"].append(r)
            print(f"  sample  {mode:>18s} ({r['env_class']}) x {n:4d} envs: {r['median_steps_per_s']:9.0f} env steps/s, "
                  f"{100 * r['median_env_step_share']:4.1f} % of it in env.step",
                  flush=True)
    if not a.skip_sweep:
        started = not ray.is_initialized()  # a caller's running instance is used and left running
        rl.init_ray(num_cpus=2, log_to_driver=False)
        try:
            for c in (1, 2):
                r = sweep_wall(env_id, a.sweep_trials, c, a.sweep_timesteps, a.sweep_repeats)
                res["sweep"].append(r)
                print(f"  sweep   {a.sweep_trials} trials x {a.sweep_timesteps} steps, max_concurrent_trials {c}: "
                      f"{r['median_wall_s']:.1f} s", flush=True)
        finally:
            if started:
                ray.shutdown()
    if a.out:
        Path(a.out).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
