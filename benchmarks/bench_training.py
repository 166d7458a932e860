"""Training throughput: SB3 PPO on the native ``VecEnv`` against ``DummyVecEnv`` of single envs.

Both runs use the same PPO hyperparameters (``crash_env_train/hyperparams/ppo.yml``, damping mode:
64 envs, 64 steps per env per rollout, batch 1024, 10 epochs, 64x64 tanh MLP, one torch
thread) and the same wrappers (``VecMonitor``, ``VecNormalize``). A timing wrapper directly
around the raw env measures the wall time spent inside ``step_async``/``step_wait`` and
``reset``; the **env share** is that time over the wall time of ``model.learn``. Steps/s is
total env-steps over the ``learn`` wall time (after a short untimed warm-up ``learn`` that
builds the networks and fills caches).

Outputs in ``--out`` (default ``benchmarks/results/``): ``bench_training.json`` and
``bench_training.md``. ``--quick`` (CI): 8 envs, 32-step rollouts, 2 epochs, 2 updates.

Usage::

    python benchmarks/bench_training.py           # about a minute or two
    python benchmarks/bench_training.py --quick   # a few seconds
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ENV_ID = "crash_env/TrainCollision-v0"


def _timed_wrapper():
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class TimedVecEnv(VecEnvWrapper):
        """Accumulates the wall time spent in the wrapped env."""

        def __init__(self, venv):
            super().__init__(venv)
            self.env_time = 0.0
            self.steps = 0

        def reset(self):
            t0 = time.perf_counter()
            obs = self.venv.reset()
            self.env_time += time.perf_counter() - t0
            return obs

        def step_async(self, actions):
            t0 = time.perf_counter()
            self.venv.step_async(actions)
            self.env_time += time.perf_counter() - t0

        def step_wait(self):
            t0 = time.perf_counter()
            out = self.venv.step_wait()
            self.env_time += time.perf_counter() - t0
            self.steps += self.num_envs
            return out

    return TimedVecEnv


def hyperparams(quick: bool) -> dict[str, Any]:
    """PPO settings: the training defaults, shrunk in quick mode."""
    import torch

    hp = dict(
        n_envs=64,
        n_steps=64,
        batch_size=1024,
        n_epochs=10,
        gamma=0.99,
        gae_lambda=0.95,
        learning_rate=3e-4,
        clip_range=0.2,
        ent_coef=0.0,
        vf_coef=0.5,
        max_grad_norm=0.5,
        policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=torch.nn.Tanh, log_std_init=-1.0),
        updates=6,
    )
    try:  # the repo's file, when present, is the reference
        import yaml

        cfg = yaml.safe_load((HERE.parent / "crash_env_train" / "hyperparams" / "ppo.yml").read_text())[ENV_ID]["damping"]
        for k in ("n_envs", "n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "learning_rate",
                  "clip_range", "ent_coef", "vf_coef", "max_grad_norm"):
            if k in cfg:
                hp[k] = type(hp[k])(cfg[k])
    except Exception:  # noqa: BLE001 - fall back to the values above
        pass
    if quick:
        hp.update(n_envs=8, n_steps=32, batch_size=128, n_epochs=2, updates=2)
    return hp


def make_env(kind: str, n: int):
    import gymnasium as gym

    import crash_env  # noqa: F401

    if kind == "native":
        from crash_env.sb3 import TrainCollisionVecEnv

        return TrainCollisionVecEnv(num_envs=n, num_threads=1)
    from stable_baselines3.common.vec_env import DummyVecEnv

    return DummyVecEnv([lambda: gym.make(ENV_ID)] * n)


def run(kind: str, hp: dict[str, Any], seed: int = 0) -> dict[str, Any]:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    torch.set_num_threads(1)
    n = hp["n_envs"]
    timed = _timed_wrapper()(make_env(kind, n))
    venv = VecNormalize(VecMonitor(timed), norm_obs=True, norm_reward=True)
    ppo_kw = {k: v for k, v in hp.items() if k not in ("n_envs", "updates")}
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **ppo_kw)
    rollout = n * hp["n_steps"]
    model.learn(rollout)  # warm-up: one update, untimed
    timed.env_time, timed.steps = 0.0, 0
    total = rollout * hp["updates"]
    t0 = time.perf_counter()
    model.learn(total, reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    venv.close()
    return {
        "kind": kind,
        "num_envs": n,
        "timesteps": timed.steps,
        "wall_s": wall,
        "steps_per_s": timed.steps / wall,
        "env_s": timed.env_time,
        "env_share": timed.env_time / wall,
        "env_steps_per_s_inside_env": timed.steps / timed.env_time if timed.env_time > 0 else None,
    }


LABELS = {"native": "native TrainCollisionVecEnv", "dummy": "SB3 DummyVecEnv of gymnasium.make envs"}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="CI mode: tiny PPO, a few seconds")
    ap.add_argument("--out", type=Path, default=HERE / "results", help="output directory (default benchmarks/results)")
    ap.add_argument("--updates", type=int, help="timed PPO updates (default 6; quick 2)")
    ap.add_argument("--repeats", type=int, default=None, help="runs per env kind, median reported (default 3; quick 1)")
    args = ap.parse_args(argv)
    hp = hyperparams(args.quick)
    if args.updates:
        hp["updates"] = args.updates
    repeats = args.repeats or (1 if args.quick else 3)
    args.out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    results: dict[str, Any] = {}
    for kind in ("native", "dummy"):
        runs = [run(kind, hp, seed=i) for i in range(repeats)]
        med = sorted(runs, key=lambda r: r["steps_per_s"])[len(runs) // 2]
        results[kind] = {**med, "runs": runs}
        print(f"{LABELS[kind]:42s} {med['steps_per_s']:9.0f} steps/s, env share {100 * med['env_share']:5.1f} % "
              f"({med['timesteps']} steps in {med['wall_s']:.2f} s; median of {repeats})", flush=True)
    speedup = results["native"]["steps_per_s"] / results["dummy"]["steps_per_s"]
    hp_out = {k: (str(v) if k == "policy_kwargs" else v) for k, v in hp.items()}
    meta = {
        "quick": args.quick,
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None,
        "wall_time_s": time.perf_counter() - t_start,
    }
    (args.out / "bench_training.json").write_text(json.dumps(
        {"meta": meta, "hyperparams": hp_out, "speedup_native_over_dummy": speedup, "results": results}, indent=1))
    lines = [
        "| env | PPO env-steps/s | env share of wall time | env-steps/s inside the env |",
        "|---|---|---|---|",
    ]
    for kind in ("native", "dummy"):
        r = results[kind]
        inside = r["env_steps_per_s_inside_env"]
        inside_s = f"{inside:.0f}" if inside else "-"
        lines.append(f"| {LABELS[kind]} | {r['steps_per_s']:.0f} | {100 * r['env_share']:.1f} % | {inside_s} |")
    md = "# crash_env PPO training throughput\n\n" + "\n".join(lines)
    md += (f"\n\nNative over DummyVecEnv: {speedup:.2f}x. PPO with {hp['n_envs']} envs, n_steps {hp['n_steps']}, "
           f"batch {hp['batch_size']}, {hp['n_epochs']} epochs, {hp['updates']} timed updates, 1 torch thread, "
           f"VecMonitor + VecNormalize; median of {repeats} run(s).\n")
    (args.out / "bench_training.md").write_text(md)
    print("\n" + md)
    print(f"wrote {args.out}/bench_training.json, .md in {meta['wall_time_s']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
