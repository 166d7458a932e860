"""Split a callgrind profile of ``examples/profile_step`` into the parts of a batch step.

Every instruction the profile counted is attributed to the innermost frame of this crate's source
(``src/physics.rs``, ``src/env.rs``, ``src/batch.rs``) in its inline chain, read with
``addr2line -i``; the function that holds that line names the part. The binary needs line tables
(``CARGO_PROFILE_RELEASE_DEBUG=line-tables-only``, which leaves the code unchanged) and the
profile per-instruction counts (``--dump-instr=yes``); see docs/benchmarks.md.

Usage::

    python benchmarks/callgrind_split.py callgrind.out target/release/examples/profile_step \\
        --env-steps 81920
"""

from __future__ import annotations

import argparse
import collections
import re
import subprocess
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "src"

#: Comments that open the sections of `Chunk::substep_impl`, and what each section is.
SUBSTEP_SECTIONS = (
    ("// 1. Lags", "P lags (damping, brakes)"),
    ("// 2. Interface forces", "P row set-up of the passes"),
    ("// Crush elements, in parallel", "P crush elements"),
    ("// 3. Velocity update", "P row set-up of the passes"),
    ("// 4. Deflections and positions", "P deflections and damper work"),
    ("// 4. for the barrier", "P deflections and damper work"),
    ("// Work on the crush", "P crush work"),
    ("for (x, &v) in x.iter_mut()", "P positions"),
)
ACTIONS = {"apply_actions", "damping", "exponent", "damping_clamped_into_memo", "exp_clamped_in_place"}
OBSERVATION = {"write_obs_lanes", "put_column", "action", "actions_into", "action_of_ln", "write_obs",
               "write_obs_memo", "actions_into_memo", "any_at_end", "ln_clamped", "fit"}
RESETS = {"reset_lane", "copy_lane", "info", "kinetic", "spring", "elastic_energy", "ledger", "crush_stored"}


def read_profile(path: str) -> tuple[collections.Counter, dict]:
    """Instruction counts per (object, address) and the function each address is in."""
    names: dict[str, str] = {}

    def name(s: str) -> str | None:
        m = re.match(r"\((\d+)\)(?: (.*))?", s)
        if m.group(2):
            names[m.group(1)] = m.group(2)
        return names.get(m.group(1))

    cost: collections.Counter = collections.Counter()
    fn_of: dict = {}
    fn = ob = None
    addr = 0
    in_call = False
    for line in open(path):
        line = line.rstrip("\n")
        if line.startswith("ob="):
            ob = name(line[3:])
        elif line.startswith("fn="):
            fn = name(line[3:])
        elif line.startswith(("fl=", "fi=", "fe=")):
            name(line[3:])
        elif line.startswith(("cfn=", "cfi=", "cfl=", "cob=")):
            name(line[4:])
        elif line.startswith("calls="):
            in_call = True
        elif line and line[0] in "0123456789+-*":
            p = line.split()
            a = p[0]
            if a.startswith("0x"):
                addr = int(a, 16)
            elif a.startswith("+"):
                addr += int(a[1:])
            elif a.startswith("-"):
                addr -= int(a[1:])
            if in_call:  # the cost of a call line is the callee's, counted there
                in_call = False
                continue
            key = (ob, addr)
            cost[key] += int(p[2])
            fn_of[key] = fn or "?"
    return cost, fn_of


def inline_frames(binary: str, addrs: list[int]) -> dict[int, list[str]]:
    """`file:line` of every inline frame of each address, innermost first."""
    out = subprocess.run(
        ["addr2line", "-a", "-i", "-f", "-C", "-e", binary, *map(hex, addrs)],
        capture_output=True, text=True, check=True,
    ).stdout.splitlines()
    frames: dict[int, list[str]] = {}
    cur = 0
    i = 0
    while i < len(out):
        if out[i].startswith("0x"):
            cur = int(out[i], 16)
            frames[cur] = []
            i += 1
        else:
            frames[cur].append(out[i + 1])
            i += 2
    return frames


def function_spans(path: Path) -> list[tuple[int, str]]:
    """(first line, name) of every `fn` in a source file."""
    spans = []
    for i, t in enumerate(path.read_text().splitlines(), 1):
        m = re.match(r"\s*(?:pub(?:\(crate\))? )?(?:unsafe )?fn (\w+)", t)
        if m:
            spans.append((i, m.group(1)))
    return spans


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("profile")
    ap.add_argument("binary")
    ap.add_argument("--env-steps", type=int, required=True, help="env-steps the profile covers")
    ap.add_argument("--src", type=Path, default=SRC, help="the source the binary was built from")
    args = ap.parse_args()
    spans = {f: function_spans(args.src / f) for f in ("physics.rs", "env.rs", "batch.rs")}
    marks = []
    for i, t in enumerate((args.src / "physics.rs").read_text().splitlines(), 1):
        marks += [(i, label) for key, label in SUBSTEP_SECTIONS if key in t]

    def fn_at(file: str, line: int) -> str:
        return max(((i, n) for i, n in spans[file] if i <= line), default=(0, "?"))[1]

    def section(line: int) -> str:
        return max(((i, lab) for i, lab in marks if i <= line), default=(0, "P substep set-up"))[1]

    cost, fn_of = read_profile(args.profile)
    mine = [a for (ob, a) in cost if ob and args.binary.split("/")[-1] in ob]
    frames = inline_frames(args.binary, mine)
    parts: collections.Counter = collections.Counter()
    for (ob, a), c in cost.items():
        f = fn_of[(ob, a)]
        if a not in frames or not (ob and args.binary.split("/")[-1] in ob):
            parts["E actions: libm exp" if "exp" in f else "E observation: libm log" if "log" in f
                  else "E other libc (memcpy, memset)"] += c
            continue
        at = [(m.group(1) + ".rs", int(m.group(2)))
              for loc in frames[a] if (m := re.search(r"/src/(physics|env|batch)\.rs:(\d+)", loc))]
        if not at:
            parts["P advance dispatch, loops" if "advance" in f else "other: " + f] += c
            continue
        file, line = at[0]
        fn = fn_at(file, line)
        if file == "physics.rs":
            if any(fn_at(g, n) in RESETS for g, n in at) and "advance" not in f:
                label = "E resets and ledgers of ended episodes"
            elif fn in ("project", "project_scaled"):
                label = "P velocity: stick-slip projection"
            elif fn in ("velocity_row", "velocity_row_for", "velocity_lanes"):
                label = "P velocity: forces in, resistance work, v_mid (and the fused 4.)"
            elif fn == "forces_row":
                label = "P interface forces (contact, end-stop selects)"
            elif fn == "crush_force":
                label = "P crush elements"
            elif fn == "substep_impl":
                label = section(line)
            else:
                label = "P advance dispatch, loops"
        elif file == "env.rs":
            chain = {fn_at(g, n) for g, n in at if g == "env.rs"}
            label = ("E actions" if chain & ACTIONS else "E observation (columns, clamp, scatter)"
                     if chain & OBSERVATION else "E resets and ledgers of ended episodes" if chain & RESETS
                     else "E accelerations, impact, reward, termination, episode ends")
        else:
            label = "B batch: set_actions, checks, chunk loop"
        parts[label] += c
    total = sum(cost.values())
    n = args.env_steps
    for k, c in sorted(parts.items()):
        print(f"{k:66s} {c / n:8.1f} Ir/env-step {100 * c / total:5.1f} %")
    for prefix, what in (("P", "physics"), ("E", "episode logic"), ("B", "batch")):
        c = sum(v for k, v in parts.items() if k.startswith(prefix))
        print(f"{what:66s} {c / n:8.1f} Ir/env-step {100 * c / total:5.1f} %")
    print(f"{'total':66s} {total / n:8.1f} Ir/env-step")


if __name__ == "__main__":
    main()
