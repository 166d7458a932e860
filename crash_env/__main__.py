"""Command line: ``crash-env simulate PRESET_OR_FILE --duration 20 --plot out.png --csv out.csv``.

The console script ``crash-env`` and ``python -m crash_env`` are the same program. Bad input
(an option out of its range, an unknown preset, a scenario file that does not validate, a plot
format matplotlib cannot write) ends with a one-line ``<prog>: error: ...`` on stderr and exit
status 2, before anything is simulated; no traceback.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from typing import Any


class UsageError(Exception):
    """A command-line value the program refuses; printed as ``<prog>: error: <message>``."""


def _prog() -> str:
    """The name the program was invoked by: ``crash-env`` for the console script."""
    name = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    if name in ("", "-c", "__main__.py", "-m"):
        return "python -m crash_env"
    return name


def _parser(prog: str) -> argparse.ArgumentParser:
    from . import __version__, presets

    p = argparse.ArgumentParser(prog=prog, description="crash_env: train-collision model and environment")
    p.add_argument("--version", action="version", version=f"crash_env {__version__}")
    sub = p.add_subparsers(dest="cmd", title="commands", metavar="COMMAND")
    s = sub.add_parser(
        "simulate",
        help="simulate a preset or scenario file; print a summary, optionally plot / write CSV",
        description="Simulate a preset or scenario file open-loop; print a summary, optionally plot / write CSV.",
    )
    s.add_argument("scenario", help=f"preset ({', '.join(presets())}) or a .toml/.json/.yaml scenario file")
    s.add_argument("--duration", type=float, default=20.0, help="simulated time, s (default 20)")
    s.add_argument("--sample-dt", type=float, default=0.01, help="sampling interval, s (default 0.01)")
    s.add_argument(
        "--damping",
        type=float,
        default=None,
        metavar="N*s/m",
        help="hold every semi-active damper at this value, N*s/m (within each one's [c_min, c_max]; "
        "only for scenarios with semi-active interfaces)",
    )
    s.add_argument("--brake", type=float, default=None, metavar="0-1", help="hold every train's brake command at this value, in [0, 1]")
    s.add_argument("--plot", metavar="FILE", help="draw displacement / velocity / acceleration panels to FILE (png, pdf, svg, ...)")
    s.add_argument("--csv", metavar="FILE", help="write the time series to FILE")
    s.add_argument("--title", help="figure title")
    sub.add_parser("presets", help="list the built-in presets", description="List the built-in presets.")
    return p


def _check_output(option: str, path: str) -> None:
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise UsageError(f"argument {option}: {path!r}: directory {parent!r} does not exist")


def _check_plot_format(path: str) -> None:
    try:
        from matplotlib.figure import Figure
    except ModuleNotFoundError:
        raise UsageError("argument --plot: plots need matplotlib: pip install 'crash_env[plot]'") from None

    supported = Figure().canvas.get_supported_filetypes()
    ext = os.path.splitext(path)[1].lstrip(".").lower()
    if not ext:
        raise UsageError(f"argument --plot: {path!r} has no extension; supported formats: {', '.join(sorted(supported))}")
    if ext not in supported:
        raise UsageError(
            f"argument --plot: unsupported format {ext!r} ({path!r}); supported formats: {', '.join(sorted(supported))}"
        )


def _controls(args: argparse.Namespace, sc: Any) -> dict[str, float]:
    """The open-loop controls, each checked against the scenario: a clear error, never a clip."""
    controls: dict[str, float] = {}
    name = sc.name or args.scenario
    if args.damping is not None:
        semi = list(sc.semi_active_interfaces)
        if not semi:
            raise UsageError(
                f"argument --damping: scenario {name} has no semi-active interface, so there is no damping "
                "to command (its dampers are passive)"
            )
        compiled = sc.compiled()
        lo = max(compiled["c_min"][j] for j in semi)
        hi = min(compiled["c_max"][j] for j in semi)
        if lo > hi:
            raise UsageError(
                f"argument --damping: the semi-active interfaces of scenario {name} share no damping value "
                f"(largest c_min {lo:g} > smallest c_max {hi:g} N*s/m)"
            )
        c = args.damping
        if not (math.isfinite(c) and lo <= c <= hi):
            raise UsageError(
                f"argument --damping: {c:g} N*s/m is outside [{lo:g}, {hi:g}] N*s/m, the range that every "
                f"semi-active interface of scenario {name} accepts"
            )
        controls["damping"] = c
    if args.brake is not None:
        b = args.brake
        if not (math.isfinite(b) and 0.0 <= b <= 1.0):
            raise UsageError(f"argument --brake: {b:g} is outside [0, 1] (0: released, 1: full brake)")
        controls["brake"] = b
    return controls


def _simulate(args: argparse.Namespace) -> int:
    from . import as_scenario, simulate

    sc = as_scenario(args.scenario)
    controls = _controls(args, sc)
    if args.plot:
        _check_output("--plot", args.plot)
        _check_plot_format(args.plot)
    if args.csv:
        _check_output("--csv", args.csv)
    sim = simulate(sc, duration=args.duration, controls=controls, sample_dt=args.sample_dt)
    print(sim.summary())
    if args.csv:
        sim.to_csv(args.csv)
        print(f"wrote {args.csv}")
    if args.plot:
        sim.plot(args.plot, title=args.title)
        print(f"wrote {args.plot}")
    return 0


def _presets() -> int:
    from . import Scenario, presets

    width = max(map(len, presets()))
    for name in presets():
        print(f"{name:{width}s}  {Scenario.preset(name).description}")
    return 0


def main(argv: list[str] | None = None) -> int:
    prog = _prog()
    p = _parser(prog)
    args = p.parse_args(argv)
    if args.cmd is None:
        p.print_help(sys.stderr)
        return 2
    try:
        return _presets() if args.cmd == "presets" else _simulate(args)
    except (UsageError, ValueError) as e:
        # The library's ValidationError subclasses (ValueError) name the field, value and range.
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
