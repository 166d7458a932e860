"""Run a saved policy episode by episode and print a summary of each; optionally save the
episodes as an annotated GIF (time, speeds, deceleration, legend; real-time playback).

    python -m crash_env_train.enjoy --run runs/ppo/latest --episodes 5 [--speed 50] [--gif crash.gif]
"""

from __future__ import annotations

import argparse

import numpy as np

import crash_env

from .cli import command, parser
from .config import env_kwargs_of, env_label
from .runs import load_run, policy_fn

#: How long the last frame of every episode is held in a GIF, ms.
HOLD_MS = 500


def enjoy(run: str, episodes: int = 3, seed: int = 0, speed_kmh: float | None = None, gif: str | None = None,
          which: str = "best", fps: int = 25, compare_passive: bool = True) -> list[dict]:
    """Play ``episodes`` of a run's policy (with its normalisation statistics); returns the final
    info of each. With ``gif``, one frame every ``round(1 / (fps·control_dt))`` control steps,
    each shown for that much simulated time (rounded to the GIF's 10 ms), the last one of every
    episode held ``HOLD_MS`` longer."""
    for name, v in (("episodes", episodes), ("fps", fps)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} = {v!r}: must be a whole number >= 1")
    if gif:
        from .animation import check_gif_path

        check_gif_path(gif)
    model, cfg, norm, model_path = load_run(run, which)
    env_kwargs = env_kwargs_of(cfg)
    env = crash_env.TrainCollisionEnv(**env_kwargs, render_mode="rgb_array" if gif else None)
    passive = env.passive_action()
    policy = policy_fn(model, norm)
    name = env_label(cfg)  # the task's name for a task run, else the scenario and action mode
    print(f"{model_path} on {name}")
    frames: list[np.ndarray] = []
    durations: list[int] = []
    every = max(1, round(1.0 / (fps * env.core.control_dt)))
    frame_ms = max(10, int(round(every * env.core.control_dt * 100)) * 10)
    annotate = None
    out = []
    opts = None if speed_kmh is None else {"speed_kmh": speed_kmh}

    def grab(info: dict, label: str) -> None:
        nonlocal annotate
        img = env.render()
        if annotate is None:
            from .animation import FrameAnnotator

            annotate = FrameAnnotator(env.scenario, img.shape)
        frames.append(annotate(img, env.state(), info, label))
        durations.append(frame_ms)

    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep, options=opts)
        label = f"{name}, episode {ep}: {info['speed_kmh']:.1f} km/h, {cfg['algo'].upper()} policy"
        done, k, ret = False, 0, 0.0
        while not done:
            if gif and k % every == 0:
                grab(info, label)
            obs, r, term, trunc, info = env.step(policy(obs[None])[0])
            ret += r
            done = term or trunc
            k += 1
        if gif:
            grab(info, label)
            durations[-1] += HOLD_MS  # hold the last frame
        line = (f"episode {ep}: {info['speed_kmh']:5.1f} km/h, impact {info['impact_speed_kmh']:5.1f} km/h, "
                f"peak {info['peak_decel_g']:5.2f} g, return {ret:6.2f}, end stop {'hit' if info['end_stop_hit'] else 'no'}, "
                f"stroke used {np.round(info['stroke_used'], 2).tolist()}, {info['time']:.2f} s")
        if compare_passive:
            p = crash_env.rollout(crash_env.TrainCollisionEnv(**env_kwargs), passive, seed=seed + ep, options=opts)["info"]
            line += f" (passive: {p['peak_decel_g']:.2f} g)"
        print(line, flush=True)
        out.append(info)
    if annotate is not None:
        annotate.close()
    if gif and frames:
        from .animation import write_gif

        w = write_gif(gif, frames, durations)
        print(f"wrote {gif} ({w['frames']} frames, {frame_ms} ms each, last of each episode held "
              f"{HOLD_MS} ms; {w['total_ms'] / 1000:.2f} s)")
    peaks = np.array([i["peak_decel_g"] for i in out])
    print(f"mean peak {peaks.mean():.2f} g, worst {peaks.max():.2f} g over {len(out)} episodes")
    return out


def parse_args(argv=None) -> argparse.Namespace:
    p = parser("crash_env_train.enjoy", __doc__)
    p.add_argument("--run", required=True, help="run folder (runs/<algo>/latest works) or a model file in one")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode (then +1 per episode)")
    p.add_argument("--speed", type=float, default=None, help="fix the initial speed, km/h")
    p.add_argument("--gif", default=None, help="save the episodes as this GIF")
    p.add_argument("--fps", type=int, default=25, help="GIF frames per simulated second")
    p.add_argument("--which", choices=("best", "final"), default="best")
    p.add_argument("--no-compare", action="store_true", help="skip the passive-damper comparison")
    a = p.parse_args(argv)
    for flag, value in (("--episodes", a.episodes), ("--fps", a.fps)):
        if value < 1:  # one line, exit status 2 as argparse's own errors
            p.exit(2, f"{p.prog}: error: {flag} {value}: must be at least 1\n")
    return a


@command("crash_env_train.enjoy")
def main(argv=None) -> None:
    a = parse_args(argv)
    enjoy(a.run, a.episodes, a.seed, a.speed, a.gif, a.which, a.fps, not a.no_compare)


if __name__ == "__main__":
    raise SystemExit(main())
