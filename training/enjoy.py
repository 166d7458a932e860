"""Run a saved policy episode by episode and print a summary of each; optionally save the
``rgb_array`` frames as a GIF.

    python training/enjoy.py --run runs/ppo/latest --episodes 5 [--speed 50] [--gif crash.gif]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
import train as train_mod  # noqa: E402


def enjoy(run: str, episodes: int = 3, seed: int = 0, speed_kmh: float | None = None, gif: str | None = None,
          which: str = "best", fps: int = 25, compare_passive: bool = True) -> list[dict]:
    model, cfg, norm, model_path = train_mod.load_run(run, which)
    env_kwargs = common.env_kwargs_of(cfg)
    env = common.crash_env.TrainCollisionEnv(**env_kwargs, render_mode="rgb_array" if gif else None)
    passive = env.passive_action()
    policy = train_mod.policy_fn(model, norm)
    print(f"{model_path} on {common.scenario_name(cfg['scenario'])} ({cfg['action_mode']})")
    frames: list[np.ndarray] = []
    every = max(1, round(1.0 / (fps * env.core.control_dt)))
    out = []
    opts = None if speed_kmh is None else {"speed_kmh": speed_kmh}
    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep, options=opts)
        done, k, ret = False, 0, 0.0
        while not done:
            if gif and k % every == 0:
                frames.append(env.render())
            obs, r, term, trunc, info = env.step(policy(obs[None])[0])
            ret += r
            done = term or trunc
            k += 1
        if gif:
            frames.append(env.render())
            frames.extend([frames[-1]] * (fps // 2))  # hold the last frame half a second
        line = (f"episode {ep}: {info['speed_kmh']:5.1f} km/h, impact {info['impact_speed_kmh']:5.1f} km/h, "
                f"peak {info['peak_decel_g']:5.2f} g, return {ret:6.2f}, end stop {'hit' if info['end_stop_hit'] else 'no'}, "
                f"stroke used {np.round(info['stroke_used'], 2).tolist()}, {info['time']:.2f} s")
        if compare_passive:
            p = common.crash_env.rollout(common.crash_env.TrainCollisionEnv(**env_kwargs), passive,
                                         seed=seed + ep, options=opts)["info"]
            line += f" (passive: {p['peak_decel_g']:.2f} g)"
        print(line, flush=True)
        out.append(info)
    if gif and frames:
        import imageio.v2 as imageio

        imageio.mimsave(gif, frames, duration=1.0 / fps, loop=0)
        print(f"wrote {gif} ({len(frames)} frames)")
    peaks = np.array([i["peak_decel_g"] for i in out])
    print(f"mean peak {peaks.mean():.2f} g, worst {peaks.max():.2f} g over {len(out)} episodes")
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", required=True, help="run folder (runs/<algo>/latest works)")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode (then +1 per episode)")
    p.add_argument("--speed", type=float, default=None, help="fix the initial speed, km/h")
    p.add_argument("--gif", default=None, help="save the frames as this GIF")
    p.add_argument("--fps", type=int, default=25)
    p.add_argument("--which", choices=("best", "final"), default="best")
    p.add_argument("--no-compare", action="store_true", help="skip the passive-damper comparison")
    a = p.parse_args(argv)
    enjoy(a.run, a.episodes, a.seed, a.speed, a.gif, a.which, a.fps, not a.no_compare)


if __name__ == "__main__":
    main()
