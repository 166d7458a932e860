"""Command line: ``python -m crash_env simulate PRESET_OR_FILE --duration 20 --plot out.png --csv out.csv``."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    from . import presets, simulate

    p = argparse.ArgumentParser(prog="python -m crash_env", description="crash_env: train-collision model and environment")
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("simulate", help="simulate a preset or scenario file; print a summary, optionally plot / write CSV")
    s.add_argument("scenario", help=f"preset ({', '.join(presets())}) or a .toml/.json/.yaml scenario file")
    s.add_argument("--duration", type=float, default=20.0, help="simulated time, s (default 20)")
    s.add_argument("--sample-dt", type=float, default=0.01, help="sampling interval, s (default 0.01)")
    s.add_argument("--damping", type=float, default=None, help="hold every semi-active damper at this value, N*s/m")
    s.add_argument("--brake", type=float, default=None, help="hold every train's brake command at this value, 0-1")
    s.add_argument("--plot", metavar="FILE", help="draw displacement / velocity / acceleration panels to FILE (png, pdf, svg)")
    s.add_argument("--csv", metavar="FILE", help="write the time series to FILE")
    s.add_argument("--title", help="figure title")
    sub.add_parser("presets", help="list the built-in presets")
    args = p.parse_args(argv)

    if args.cmd == "presets":
        from . import Scenario

        for name in presets():
            print(f"{name:24s} {Scenario.preset(name).description}")
        return 0
    controls = {}
    if args.damping is not None:
        controls["damping"] = args.damping
    if args.brake is not None:
        controls["brake"] = args.brake
    try:
        sim = simulate(args.scenario, duration=args.duration, controls=controls, sample_dt=args.sample_dt)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(sim.summary())
    if args.csv:
        sim.to_csv(args.csv)
        print(f"wrote {args.csv}")
    if args.plot:
        sim.plot(args.plot, title=args.title)
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
