"""What every command-line entry point of the package shares: bad input as one line on stderr
and exit code 2, a missing optional dependency as one line naming the extra that brings it,
Ctrl-C as exit code 130.

Only the commands exit the process: the library functions they call raise ``ValueError`` (or
``OSError`` for files), and :func:`command` turns that into the one line."""

from __future__ import annotations

import argparse
import functools
import os
import sys
from collections.abc import Callable, Sequence

#: The extra of ``pip install 'crash_env[EXTRA]'`` that brings each optional module a command uses.
EXTRA_OF = {
    "stable_baselines3": "train", "torch": "train", "tqdm": "train", "rich": "train", "cma": "train",
    "yaml": "train", "PIL": "train", "tensorboard": "train", "ray": "ray", "matplotlib": "plot",
}


def prog(module: str) -> str:
    """The name a command was run by, for its usage line: the console script's name
    (``crash-env-train``) when run as one, else ``python -m <module>``."""
    name = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    return name if name.startswith("crash-env-") else f"python -m {module}"


def parser(module: str, doc: str, raw: bool = False, epilog: bool = False) -> argparse.ArgumentParser:
    """A command's argument parser: usage under :func:`prog`, the first paragraph of its module's
    docstring ``doc`` as the description (``raw``: as written) and, with ``epilog``, the rest after
    the options."""
    kw = {"epilog": doc.split("\n\n", 1)[1]} if epilog else {}
    formatter = argparse.RawDescriptionHelpFormatter if raw or epilog else argparse.HelpFormatter
    return argparse.ArgumentParser(prog=prog(module), description=doc.split("\n\n")[0], formatter_class=formatter, **kw)


def missing_extra(e: ModuleNotFoundError) -> str | None:
    """The one-line message for an optional module that is not installed, else ``None``."""
    root = (e.name or "").partition(".")[0]
    extra = EXTRA_OF.get(root)
    if extra is None:
        return None
    return f"needs {root!r}, which comes with the {extra!r} extra: pip install 'crash_env[{extra}]'"


def fail(module: str, message: str) -> None:
    """Print ``<prog>: <message>`` (one line) and exit with code 2."""
    print(f"{prog(module)}: {' '.join(str(message).split())}", file=sys.stderr)
    sys.exit(2)


def command(module: str) -> Callable[[Callable[[Sequence[str] | None], int | None]], Callable[..., int]]:
    """Decorate an entry point ``main(argv=None)``: it returns 0 (or its own code) when it
    succeeds and exits the process with code 2 and one line when the input is bad (a
    ``ValueError``, ``TypeError`` or ``OSError`` from the library) or an extra is missing."""

    def wrap(fn: Callable[[Sequence[str] | None], int | None]) -> Callable[..., int]:
        @functools.wraps(fn)
        def main(argv: Sequence[str] | None = None) -> int:
            try:
                return int(fn(argv) or 0)
            except ModuleNotFoundError as e:
                msg = missing_extra(e)
                if msg is None:
                    raise
                fail(module, msg)
            except (ValueError, TypeError, OSError) as e:
                fail(module, f"error: {e}")
            except KeyboardInterrupt:
                print(f"{prog(module)}: interrupted", file=sys.stderr)
                sys.exit(130)
            return 0  # pragma: no cover - fail() exits

        return main

    return wrap
