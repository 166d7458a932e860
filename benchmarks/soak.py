"""Soak test of the native Gymnasium vector env: many env-steps with random actions.

Drives ``crash_env.TrainCollisionVectorEnv`` (same-step auto-reset) with uniform random actions
in ``[-1, 1]`` and reports, at intervals and at the end:

* resident memory (``VmRSS`` from ``/proc/self/status``), which should stay flat;
* the number of non-finite values seen in observations, rewards and final observations (zero);
* the number of episodes that ended (``terminated | truncated``) and the number of auto-resets
  seen independently in the returned observations (an env that auto-reset reports its new
  episode's first observation, whose ``time`` and ``peak_decel`` entries are exactly 0). The two
  counts, and the count of ``infos["_final_obs"]`` entries, must be equal.

Usage::

    python benchmarks/soak.py                      # 1e7 env-steps at 4096 envs
    python benchmarks/soak.py --steps 2e6 --num-envs 1024 --num-threads 2
    python benchmarks/soak.py --short              # a few seconds (what tests/test_soak.py runs)
    python benchmarks/soak.py --json soak.json     # also write the figures as JSON

Exits non-zero when a NaN was seen or the counts disagree.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

import crash_env


def rss_mib() -> float:
    """Resident set size of this process, MiB (Linux ``/proc``; NaN elsewhere)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def soak(
    steps: float = 1e7,
    num_envs: int = 4096,
    num_threads: int = 0,
    action_mode: str = "both",
    scenario: str = "default-2v2",
    seed: int = 0,
    report_every: int = 10,
    verbose: bool = True,
) -> dict[str, Any]:
    """Run the soak; returns the figures (see the module docstring)."""
    env = crash_env.TrainCollisionVectorEnv(
        autoreset_mode="same_step", num_envs=num_envs, num_threads=num_threads, scenario=scenario, action_mode=action_mode
    )
    rng = np.random.default_rng(seed)
    n_calls = max(1, int(round(float(steps) / num_envs)))
    obs, _ = env.reset(seed=seed)
    nonfinite = int(np.count_nonzero(~np.isfinite(obs)))
    episodes = autoresets = final_obs_flags = 0
    terminated_total = truncated_total = 0
    # Baseline after the first few steps, once every buffer (and numpy's caches) exist.
    warmup = min(20, max(1, n_calls // 10))
    rss_samples: list[tuple[int, float]] = []
    t0 = time.perf_counter()
    interval = max(1, n_calls // report_every)
    for k in range(n_calls):
        actions = rng.uniform(-1.0, 1.0, size=(num_envs, env.single_action_space.shape[0])).astype(np.float32)
        obs, rew, term, trunc, infos = env.step(actions)
        done = term | trunc
        n_done = int(np.count_nonzero(done))
        episodes += n_done
        terminated_total += int(np.count_nonzero(term))
        truncated_total += int(np.count_nonzero(trunc))
        # An env that auto-reset shows its new episode's first observation: time and peak are 0.
        fresh = (obs[:, -1] == 0.0) & (obs[:, -2] == 0.0)
        autoresets += int(np.count_nonzero(fresh))
        nonfinite += int(np.count_nonzero(~np.isfinite(obs))) + int(np.count_nonzero(~np.isfinite(rew)))
        if n_done:
            mask = infos["_final_obs"]
            final_obs_flags += int(np.count_nonzero(mask))
            finals = np.stack([infos["final_obs"][i] for i in np.nonzero(mask)[0]])
            nonfinite += int(np.count_nonzero(~np.isfinite(finals)))
        if k + 1 == warmup or (k + 1) % interval == 0 or k + 1 == n_calls:
            rss_samples.append(((k + 1) * num_envs, rss_mib()))
            if verbose:
                el = time.perf_counter() - t0
                print(
                    f"{(k + 1) * num_envs:>12,d} env-steps  {el:7.1f} s  RSS {rss_samples[-1][1]:8.1f} MiB  "
                    f"episodes {episodes:>9,d}  auto-resets {autoresets:>9,d}  non-finite {nonfinite}",
                    flush=True,
                )
    elapsed = time.perf_counter() - t0
    base = next(r for s, r in rss_samples if s >= warmup * num_envs)
    final = rss_samples[-1][1]
    peak = max(r for _, r in rss_samples)
    out = {
        "env_steps": n_calls * num_envs,
        "num_envs": num_envs,
        "num_threads": env.num_threads,
        "action_mode": action_mode,
        "scenario": scenario,
        "seconds": elapsed,
        "env_steps_per_s": n_calls * num_envs / elapsed,
        "nonfinite": nonfinite,
        "episodes": episodes,
        "terminated": terminated_total,
        "truncated": truncated_total,
        "autoresets": autoresets,
        "final_obs_flags": final_obs_flags,
        "rss_mib_after_warmup": base,
        "rss_mib_final": final,
        "rss_mib_peak": peak,
        "rss_growth_mib": final - base,
        "rss_samples": rss_samples,
    }
    out["ok"] = nonfinite == 0 and episodes == autoresets == final_obs_flags
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=float, default=1e7, help="env-steps in total (default 1e7)")
    p.add_argument("--num-envs", type=int, default=4096)
    p.add_argument("--num-threads", type=int, default=0, help="worker threads (0: one per core)")
    p.add_argument("--action-mode", default="both", choices=["damping", "braking", "both"])
    p.add_argument("--scenario", default="default-2v2")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--short", action="store_true", help="a few seconds: 1e6 env-steps at 512 envs")
    p.add_argument("--json", help="write the figures to this JSON file")
    a = p.parse_args(argv)
    if a.short:
        a.steps, a.num_envs = 1e6, 512
    r = soak(a.steps, a.num_envs, a.num_threads, a.action_mode, a.scenario, a.seed)
    print(
        f"\n{r['env_steps']:,d} env-steps in {r['seconds']:.1f} s ({r['env_steps_per_s']:,.0f}/s, "
        f"{r['num_envs']} envs, {r['num_threads']} threads)\n"
        f"RSS after warm-up {r['rss_mib_after_warmup']:.1f} MiB, final {r['rss_mib_final']:.1f} MiB, "
        f"peak {r['rss_mib_peak']:.1f} MiB (growth {r['rss_growth_mib']:+.1f} MiB)\n"
        f"non-finite values: {r['nonfinite']}\n"
        f"episodes ended (terminated|truncated): {r['episodes']:,d} "
        f"({r['terminated']:,d} terminated, {r['truncated']:,d} truncated); "
        f"auto-resets seen: {r['autoresets']:,d}; final_obs entries: {r['final_obs_flags']:,d}\n"
        f"{'OK' if r['ok'] else 'FAILED'}"
    )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(r, f, indent=2)
    return 0 if r["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
