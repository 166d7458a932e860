"""Speed against the peer simulator railway-impact-simulator on its EN 15227 C1 case.

crash_env simulates ``peer-c1-wall`` (the peer's 7-mass 80 t vehicle into a rigid wall at
36 km/h) for 0.4 s at the preset's 0.1 ms substep, through ``crash_env.simulate()`` and the raw
core (``crash_env._core.simulate``); the median of ``--repeats`` runs gives the real-time factor
(simulated time / wall time), compared with the peer's 0.4 s in 35.8 s (its own figure, measured
on the same 2-core machine; see docs/peer/README.md).

    .venv/bin/python benchmarks/bench_peer.py [--repeats 21] [--sample-dt 0.001] [--plot docs/crashworthiness]

``--side-by-side PEER_PYTHON`` measures both simulators in one run instead: PEER_PYTHON is an
interpreter with railway-impact-simulator installed (commit 9f35904; nothing of it is in this
repository), which runs each ``--peer-case`` file (default: its C1 and ice1 case files in
docs/peer/) through its own ``apply_collision_to_params`` and ``run_simulation`` once, timed in its
process (wall and CPU time, BLAS on one thread); crash_env then runs the ported cases and the
EN 15227 scenario-1 presets, median of ``--repeats``. The load average before and after is
printed, and each crash_env case is set against the peer's closest case by CPU real-time factor:

    .venv/bin/python benchmarks/bench_peer.py --side-by-side /path/to/peer/python [--peer-case FILE[:T_MAX]]

``--plot DIR`` also runs the comparisons with the peer on its C1 and ice1 cases and draws the
figures of docs/crashworthiness.md into DIR; ``--tables`` prints that page's comparison tables.
Each case is run four ways: crash_env as ported (its preset), crash_env with the peer's Rayleigh
``alpha*M`` term added as a ground dashpot, the peer as it runs (its results, docs/peer/), and
the peer with ``alpha = 0`` (its results from a local patch, docs/peer/README.md).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import time
from pathlib import Path

import crash_env
from crash_env import _core

PEER_WALL_S = 35.8  # s for 0.4 s simulated (railway-impact-simulator, commit 9f35904)
SIMULATED_S = 0.4
#: The peer's cases: crash_env's preset, the peer's results (docs/peer/) as it runs and with its
#: Rayleigh alpha*M term removed (alpha = 0, its beta*K term kept), the initial kinetic energy
#: (J), the alpha its own Rayleigh fit gives (1/s, as printed by the patched run; docs/peer/README.md),
#: the length of the alpha = 0 run (s), the figures' file prefix and title.
CASES = {
    "c1": ("peer-c1-wall", "generic_passenger__EN15227_C1.results.csv",
           "generic_passenger__EN15227_C1.alpha0.results.csv", 4.0e6, 13.4997, 0.8, "c1",
           "C1 (its \"EN15227-inspired ... (not compliance)\" case): the 80 t 7-mass vehicle into a rigid wall "
           "at 36 km/h"),
    "ice1": ("peer-ice1-wall", "ice1_80kmh.results.csv", "ice1_80kmh.alpha0.results.csv", 9.874568e6, 11.8792,
             0.4, "ice1", "ice1: the 40 t 7-mass ICE-1-style car into a rigid wall at 80 km/h"),
}
CAP = "railway-impact-simulator, commit 9f35904"
#: The energy split's rows: crash_env's term / the peer's.
ENERGY_ROWS = {
    "kinetic": "kinetic",
    "damping": "damping to the ground: the dashpot alpha*m_i (sum of alpha*m*v^2*dt) / Rayleigh alpha*M + beta*K",
    "structure": "structure: plastic (bilateral crush) / Bouc-Wen hysteresis",
    "friction": "friction: Coulomb / LuGre",
    "contact damping": "contact damping (hysteresis)",
    "elastic held": "elastic energy held: ledger / initial minus the peer's listed terms",
}
PEER_DIR = Path(__file__).resolve().parents[1] / "docs" / "peer"


#: Run in the peer's interpreter: one case file (its T_max optionally overridden) through the
#: peer's own loader and solver, timed around its solver in its own process.
PEER_DRIVER = """
import json, sys, time
from pathlib import Path
from railway_simulator.config.loader import apply_collision_to_params, load_simulation_config
from railway_simulator.core.engine import run_simulation
cfg = Path(sys.argv[1])
params = apply_collision_to_params(load_simulation_config(cfg), config_path=cfg)
if len(sys.argv) > 2:
    params["T_max"] = float(sys.argv[2])
t0, c0 = time.perf_counter(), time.process_time()
run_simulation(params)
print(json.dumps({"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                  "simulated_s": float(params["T_max"]), "n_masses": int(params["n_masses"])}))
"""
#: crash_env's side of the side-by-side run: preset, simulated time (s), the peer case (file stem)
#: it is set against. The scenario-1 presets (two 180 t units, 12 masses) have no counterpart
#: among the peer's cases, which all run one train into a rigid wall; its closest is its EN 15227
#: C1 case (36 km/h), or its 14-car trainset's C1 case when that file is given.
SIDE_BY_SIDE = [
    ("peer-c1-wall", 0.4, "generic_passenger__EN15227_C1"),
    ("peer-ice1-wall", 0.4, "ice1_80kmh"),
    ("en15227-s1-units-36", 1.0, "generic_passenger__EN15227_C1"),
    ("en15227-s1-semiactive-36", 1.0, "generic_passenger__EN15227_C1"),
    ("en15227-s1-units-36", 1.0, "ice1_trainset_14car__EN15227_C1"),
    ("en15227-s1-semiactive-36", 1.0, "ice1_trainset_14car__EN15227_C1"),
]


def side_by_side(peer_python: str, peer_cases: list[str], repeats: int, sample_dt: float) -> list[dict]:
    """The peer's cases and crash_env's, measured in one run (see the module docstring)."""
    load0 = os.getloadavg()
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    peer = {}
    for spec in peer_cases:
        path, _, t_max = spec.partition(":")
        out = subprocess.run([peer_python, "-c", PEER_DRIVER, path, *([t_max] if t_max else [])], env=env,
                             capture_output=True, text=True, check=True).stdout
        r = json.loads(out.strip().splitlines()[-1])
        peer[Path(path).stem] = r
        print(f"peer {Path(path).stem}: {r}", flush=True)
    rows = [{"case": f"{name} (railway-impact-simulator)", "masses": r["n_masses"], "simulated_s": r["simulated_s"],
             "wall_s": r["wall_s"], "cpu_s": r["cpu_s"], "rtf": r["simulated_s"] / r["cpu_s"], "vs": None}
            for name, r in peer.items()]
    for preset, duration, against in SIDE_BY_SIDE:
        if against not in peer:
            continue
        sc = crash_env.Scenario.preset(preset)
        wall, cpu = map(statistics.median, timed(lambda sc=sc, d=duration: crash_env.simulate(
            sc, duration=d, sample_dt=sample_dt), repeats))
        rtf = duration / cpu
        rows.append({"case": preset, "masses": sc.n_carriages, "simulated_s": duration, "wall_s": wall, "cpu_s": cpu,
                     "rtf": rtf, "vs": against, "ratio": rtf / (peer[against]["simulated_s"] / peer[against]["cpu_s"])})
    load1 = os.getloadavg()
    print(f"# {time.strftime('%Y-%m-%d')}, {platform.machine()}, {os.cpu_count()} CPUs, Python "
          f"{platform.python_version()}; load average (1 min) {load0[0]:.1f} before, {load1[0]:.1f} after; "
          f"crash_env median of {repeats}, sampled every {sample_dt * 1e3:g} ms; the peer once per case")
    print("| case | masses | simulated (s) | CPU time | wall time | real-time factor (CPU) | × the peer's, against |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        fmt = (lambda t: f"{t:.1f} s") if r["cpu_s"] > 1 else (lambda t: f"{t * 1e3:.2f} ms")
        vs = "—" if r["vs"] is None else f"{r['ratio']:,.0f} × {r['vs']}"
        print(f"| {r['case']} | {r['masses']} | {r['simulated_s']:g} | {fmt(r['cpu_s'])} | {fmt(r['wall_s'])} "
              f"| {r['rtf']:.4g} | {vs} |")
    return rows


def timed(fn, repeats: int) -> tuple[list[float], list[float]]:
    """Wall and CPU times of ``repeats`` calls after a warm-up, s."""
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return wall, cpu


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=21)
    p.add_argument("--sample-dt", type=float, default=0.001, help="s (the peer's CSV: 1 ms)")
    p.add_argument("--plot", metavar="DIR", help="also compare with the peer's results; figures into DIR")
    p.add_argument("--tables", action="store_true",
                   help="print the comparison tables of docs/crashworthiness.md and stop")
    p.add_argument("--side-by-side", metavar="PEER_PYTHON",
                   help="measure the peer (an interpreter with it installed) and crash_env in one run and stop")
    p.add_argument("--peer-case", action="append", metavar="FILE[:T_MAX]",
                   help="a peer case file for --side-by-side, its T_max optionally overridden (s); "
                        "default: docs/peer's C1 and ice1 case files")
    args = p.parse_args(argv)
    if args.side_by_side:
        cases = args.peer_case or [str(PEER_DIR / "generic_passenger__EN15227_C1.yml"), str(PEER_DIR / "ice1_80kmh.yml")]
        return side_by_side(args.side_by_side, cases, args.repeats, args.sample_dt)
    if args.tables:
        for case in CASES:
            print(f"### {case}\n\n{table(case)}\n")
        return []
    if args.plot:
        import json

        print(json.dumps({case: compare(case, args.plot) for case in CASES}, indent=1))
    sc = crash_env.Scenario.preset("peer-c1-wall")
    assert sc.substep == 1e-4
    paths = {
        "crash_env.simulate()": lambda: crash_env.simulate(sc, duration=SIMULATED_S, sample_dt=args.sample_dt),
        "crash_env._core.simulate": lambda: _core.simulate(sc, SIMULATED_S, args.sample_dt, None, None),
    }
    peer_rtf = SIMULATED_S / PEER_WALL_S
    rows = [{"path": "railway-impact-simulator (its README)", "wall_s": PEER_WALL_S, "rtf": peer_rtf, "ratio": 1.0}]
    for name, fn in paths.items():
        ts, _ = timed(fn, args.repeats)
        med = statistics.median(ts)
        rows.append({"path": name, "wall_s": med, "min_s": min(ts), "max_s": max(ts),
                     "rtf": SIMULATED_S / med, "ratio": (SIMULATED_S / med) / peer_rtf})
    print(f"# {time.strftime('%Y-%m-%d')}, {platform.machine()}, Python {platform.python_version()}, "
          f"peer-c1-wall, {SIMULATED_S} s simulated at {sc.substep * 1e3:g} ms substeps "
          f"({round(SIMULATED_S / sc.substep)} substeps), sampled every {args.sample_dt * 1e3:g} ms, "
          f"median of {args.repeats}")
    print("| path | wall time for 0.4 s | real-time factor | × the peer's |")
    print("|---|---|---|---|")
    for r in rows:
        spread = f" ({r['min_s'] * 1e3:.2f}–{r['max_s'] * 1e3:.2f} ms)" if "min_s" in r else ""
        wall = f"{r['wall_s']:.1f} s" if r["wall_s"] > 1 else f"{r['wall_s'] * 1e3:.3f} ms{spread}"
        print(f"| {r['path']} | {wall} | {r['rtf']:.4g} | {r['ratio']:.3g} |")
    return rows



def with_ground_dashpot(preset: str, alpha: float) -> dict:
    """The preset with the peer's Rayleigh ``alpha*M`` term added: a dashpot ``alpha*m_i`` from
    every mass to the ground, as the Davis linear term (N*s/m per tonne: ``alpha * 1000``)."""
    d = crash_env.Scenario.preset(preset).to_dict()
    d["name"] = f"{preset} + ground dashpot"
    d.setdefault("resistance", {})["davis_b"] = alpha * 1000.0
    return d


def runs(case: str) -> dict[str, dict]:
    """The four runs of a peer case, as series of the same quantities: crash_env as ported and
    with the ground dashpot, the peer as it runs (its results) and with alpha = 0."""
    import numpy as np

    preset, csv, csv0, e0, alpha, t_long, _, _ = CASES[case]

    def ours(sc, with_alpha: float) -> dict:
        sim = crash_env.simulate(sc, duration=t_long, sample_dt=1e-4)
        e = sim.energy
        masses = np.asarray(sim.scenario.masses)
        # The dashpot's work, sum of alpha*m*v^2*dt (it is charged to the ledger's friction).
        dash = np.concatenate([[0.0], np.cumsum(with_alpha * (sim.v[1:] ** 2 @ masses) * 1e-4)])
        return {
            "t": sim.t, "force": sim.force[:, -1] / 1e6, "pen": np.maximum(sim.deflection[:, -1], 0.0) * 1e3,
            "v": sim.v[:, -1],
            "energy": {"kinetic": e["kinetic"], "damping": dash, "structure": e["plastic"],
                       "friction": e["friction"] - dash, "contact damping": e["damper"],
                       "elastic held": e["spring"]},
        }

    def theirs(path: Path) -> dict:
        p = np.genfromtxt(path, delimiter=",", names=True)
        energy = {"kinetic": p["E_kin_J"], "damping": p["E_diss_rayleigh_J"], "structure": p["E_diss_bw_J"],
                  "friction": p["E_diss_friction_J"], "contact damping": p["E_diss_contact_damp_J"]}
        energy["elastic held"] = e0 - sum(energy.values())
        return {"t": p["Time_ms"] / 1e3, "force": p["Impact_Force_MN"], "pen": p["Penetration_mm"],
                "v": -p["Velocity_m_s"], "energy": energy}

    return {
        f"crash_env {preset} + ground dashpot": ours(with_ground_dashpot(preset, alpha), alpha),
        f"{CAP} (its results)": theirs(PEER_DIR / csv),
        f"crash_env {preset} (as ported)": ours(preset, 0.0),
        f"{CAP}, alpha = 0": theirs(PEER_DIR / csv0),
    }


def summary(s: dict, at: float = SIMULATED_S) -> dict:
    """Peak wall force, largest penetration, when the contact ended, and the energies at ``at``."""
    import numpy as np

    k = int(np.argmax(s["force"]))
    kp = int(np.argmax(s["pen"]))
    ka = int(np.argmin(np.abs(s["t"] - at)))
    on = np.nonzero(s["force"] > 0)[0]
    ended = bool(len(on) and on[-1] < len(s["t"]) - 1)
    return {"peak_force_MN": float(s["force"][k]), "t_peak_ms": float(s["t"][k] * 1e3),
            "max_pen_mm": float(s["pen"][kp]), "t_max_pen_ms": float(s["t"][kp] * 1e3),
            "contact_over_ms": float(s["t"][on[-1]] * 1e3) if ended else None,
            "end_ms": float(s["t"][-1] * 1e3), "v_at_ms": float(s["v"][ka]), "at_ms": float(s["t"][ka] * 1e3),
            "energy_MJ": {q: float(x[ka]) / 1e6 for q, x in s["energy"].items()}}


def table(case: str, series: dict | None = None) -> str:
    """The Markdown table of docs/crashworthiness.md for a case: the four runs side by side."""
    series = series or runs(case)
    sums = {name: summary(s) for name, s in series.items()}
    names = list(series)
    head = ["", *(n.replace(CAP, "peer") for n in names)]
    rows = [
        ["peak wall force (MN), at (ms)"] + [f"{x['peak_force_MN']:.3f} at {x['t_peak_ms']:.1f}" for x in sums.values()],
        ["max penetration (mm), at (ms)"] + [f"{x['max_pen_mm']:.1f} at {x['t_max_pen_ms']:.0f}"
                                             + ("" if x["contact_over_ms"] is not None else " (contact on at the end)")
                                             for x in sums.values()],
        ["run length; contact over (ms)"] + [f"{x['end_ms']:.0f}; "
                                             + (f"{x['contact_over_ms']:.0f}" if x["contact_over_ms"] is not None else "—")
                                             for x in sums.values()],
        [f"front velocity at {SIMULATED_S * 1e3:.0f} ms (m/s, + towards the wall)"]
        + [f"{x['v_at_ms']:+.2f}" for x in sums.values()],
    ]
    for q, label in ENERGY_ROWS.items():
        rows.append([f"{label} at {SIMULATED_S * 1e3:.0f} ms (MJ)"]
                    + [f"{x['energy_MJ'][q]:.3f}" for x in sums.values()])
    out = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def compare(case: str = "c1", plot_dir: str | None = None) -> dict:
    """A peer case: the four runs' summaries (:func:`summary`), and with ``plot_dir`` the figures
    of docs/crashworthiness.md drawn into it."""
    series = runs(case)
    out = {name: summary(s) for name, s in series.items()}
    if plot_dir:
        plot(case, series, plot_dir)
    return out


def plot(case: str, series: dict, plot_dir: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    prefix, title = CASES[case][6], CASES[case][7]
    Path(plot_dir).mkdir(parents=True, exist_ok=True)
    styles = ["-", "--", "-", "--"]
    colours = ["C0", "C1", "C2", "C3"]
    fig, axs = plt.subplots(3, 1, figsize=(8, 9.5), sharex=True)
    for ax, q, label in zip(axs, ("force", "pen", "v"),
                            ("wall force (MN)", "penetration (mm)", "front velocity (m/s, + to the wall)"),
                            strict=True):
        for (name, s), ls, c in zip(series.items(), styles, colours, strict=True):
            ax.plot(s["t"] * 1e3, s[q], ls, color=c, label=name, lw=1.2)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axs[0].legend(loc="best", fontsize=7)
    axs[-1].set_xlabel("time (ms)")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(Path(plot_dir) / f"{prefix}_wall_force_penetration_velocity.png", dpi=110)
    plt.close(fig)

    fig, axs = plt.subplots(2, 2, figsize=(11, 8), sharex=True, sharey=True)
    for ax, (name, s) in zip(axs.flat, series.items(), strict=True):
        for q, x in s["energy"].items():
            ax.plot(s["t"] * 1e3, x / 1e6, label=q)
        ax.set_title(name, fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axs[-1]:
        ax.set_xlabel("time (ms)")
    for ax in axs[:, 0]:
        ax.set_ylabel("energy (MJ)")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(Path(plot_dir) / f"{prefix}_energies.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
