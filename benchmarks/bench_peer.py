"""Speed against the peer simulator railway-impact-simulator on its EN 15227 C1 case.

crash_env simulates ``peer-c1-wall`` (the peer's 7-mass 80 t vehicle into a rigid wall at
36 km/h) for 0.4 s at the preset's 0.1 ms substep, through ``crash_env.simulate()`` and the raw
core (``crash_env._core.simulate``); the median of ``--repeats`` runs gives the real-time factor
(simulated time / wall time), compared with the peer's 0.4 s in 35.8 s (its own figure, measured
on the same 2-core machine; see docs/peer/README.md).

    .venv/bin/python benchmarks/bench_peer.py [--repeats 21] [--sample-dt 0.001] [--plot docs/crashworthiness]

``--plot DIR`` also runs the comparisons with the peer's own results on its C1 and ice1 cases
(docs/peer/) and draws the figures of docs/crashworthiness.md into DIR.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import crash_env
from crash_env import _core

PEER_WALL_S = 35.8  # s for 0.4 s simulated (railway-impact-simulator, commit 9f35904)
SIMULATED_S = 0.4
#: The peer's cases: crash_env's preset, the peer's results file (docs/peer/), the initial
#: kinetic energy (J), the figures' file prefix and title.
CASES = {
    "c1": ("peer-c1-wall", "generic_passenger__EN15227_C1.results.csv", 4.0e6, "c1",
           "EN 15227 C1: the 80 t 7-mass vehicle into a rigid wall at 36 km/h"),
    "ice1": ("peer-ice1-wall", "ice1_80kmh.results.csv", 9.874568e6, "ice1",
             "ice1: the 40 t 7-mass ICE-1-style car into a rigid wall at 80 km/h"),
}


def timed(fn, repeats: int) -> list[float]:
    fn()  # warm-up
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=21)
    p.add_argument("--sample-dt", type=float, default=0.001, help="s (the peer's CSV: 1 ms)")
    p.add_argument("--plot", metavar="DIR", help="also compare with the peer's results; figures into DIR")
    args = p.parse_args(argv)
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
        ts = timed(fn, args.repeats)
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



def compare(case: str = "c1", plot_dir: str | None = None) -> dict:
    """A peer case in crash_env (its preset) against the peer's own results over 0.4 s: the
    figures of docs/crashworthiness.md and the quantities of its tables."""
    from pathlib import Path

    import numpy as np

    preset, csv, e0, prefix, title = CASES[case]
    peer_csv = Path(__file__).resolve().parents[1] / "docs" / "peer" / csv
    p = np.genfromtxt(peer_csv, delimiter=",", names=True)
    sim = crash_env.simulate(preset, duration=SIMULATED_S, sample_dt=1e-4)
    e = sim.energy
    ours = {
        "t": sim.t, "force": sim.force[:, -1] / 1e6, "pen": np.maximum(sim.deflection[:, -1], 0.0) * 1e3,
        "v": sim.v[:, -1], "kinetic": e["kinetic"], "plastic": e["plastic"], "friction": e["friction"],
        "stored": e["spring"] + e["damper"],
    }
    theirs = {
        "t": p["Time_ms"] / 1e3, "force": p["Impact_Force_MN"], "pen": p["Penetration_mm"],
        "v": -p["Velocity_m_s"], "kinetic": p["E_kin_J"], "rayleigh": p["E_diss_rayleigh_J"],
        "bw": p["E_diss_bw_J"], "friction": p["E_diss_friction_J"], "contact": p["E_diss_contact_damp_J"],
    }
    theirs["rest"] = e0 - (theirs["kinetic"] + theirs["rayleigh"] + theirs["bw"] + theirs["friction"]
                            + theirs["contact"])

    def summary(s: dict) -> dict:
        k = int(np.argmax(s["force"]))
        kp = int(np.argmax(s["pen"]))
        return {"peak_force_MN": float(s["force"][k]), "t_peak_ms": float(s["t"][k] * 1e3),
                "max_pen_mm": float(s["pen"][kp]), "t_max_pen_ms": float(s["t"][kp] * 1e3),
                "pen_end_mm": float(s["pen"][-1]), "v_end": float(s["v"][-1]),
                "energy_end_MJ": {q: float(s[q][-1]) / 1e6 for q in s if q not in ("t", "force", "pen", "v")}}

    out = {"crash_env": summary(ours), "peer": summary(theirs)}
    if plot_dir:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        cap = "railway-impact-simulator, commit 9f35904, its own results"
        Path(plot_dir).mkdir(parents=True, exist_ok=True)
        fig, axs = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
        for ax, q, label in zip(axs, ("force", "pen", "v"),
                                ("wall force (MN)", "penetration = front-mass travel past the wall (mm)",
                                 "front-mass velocity towards the wall (m/s)"), strict=True):
            ax.plot(ours["t"] * 1e3, ours[q], label=f"crash_env {preset}")
            ax.plot(theirs["t"] * 1e3, theirs[q], "--", label=cap)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axs[0].legend(loc="lower right", fontsize=8)
        axs[-1].set_xlabel("time (ms)")
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(Path(plot_dir) / f"{prefix}_wall_force_penetration_velocity.png", dpi=110)
        plt.close(fig)

        fig, axs = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
        ax = axs[0]
        for q, lab in (("kinetic", "kinetic"), ("plastic", "plastic (crush)"), ("friction", "friction"),
                       ("stored", "elastic + end-stop")):
            ax.plot(ours["t"] * 1e3, np.asarray(ours[q]) / 1e6, label=lab)
        ax.set_title(f"crash_env {preset}")
        ax = axs[1]
        for q, lab in (("kinetic", "kinetic"), ("rayleigh", "Rayleigh damping"), ("bw", "Bouc–Wen hysteresis"),
                       ("friction", "friction (LuGre)"), ("contact", "contact damping"),
                       ("rest", f"remainder ({e0 / 1e6:.3g} MJ − listed)")):
            ax.plot(theirs["t"] * 1e3, theirs[q] / 1e6, label=lab)
        ax.set_title(cap, fontsize=9)
        for ax in axs:
            ax.set_xlabel("time (ms)")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        axs[0].set_ylabel("energy (MJ)")
        fig.tight_layout()
        fig.savefig(Path(plot_dir) / f"{prefix}_energies.png", dpi=110)
        plt.close(fig)
    return out


if __name__ == "__main__":
    main()
