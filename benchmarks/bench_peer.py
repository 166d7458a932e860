"""Speed against the peer simulator railway-impact-simulator on its EN 15227 C1 case.

crash_env simulates ``peer-c1-wall`` (the peer's 7-mass 80 t vehicle into a rigid wall at
36 km/h) for 0.4 s at the preset's 0.1 ms substep, through ``crash_env.simulate()`` and the raw
core (``crash_env._core.simulate``); the median of ``--repeats`` runs gives the real-time factor
(simulated time / wall time), compared with the peer's 0.4 s in 35.8 s (its own figure, measured
on the same 2-core machine; see docs/peer/README.md).

    .venv/bin/python benchmarks/bench_peer.py [--repeats 21] [--sample-dt 0.001] [--plot docs/crashworthiness]

``--plot DIR`` also runs the comparisons with the peer on its C1 and ice1 cases and draws the
figures of docs/crashworthiness.md into DIR; ``--tables`` prints that page's comparison tables.
Each case is run four ways: crash_env as ported (its preset), crash_env with the peer's Rayleigh
``alpha*M`` term added as a ground dashpot, the peer as it runs (its results, docs/peer/), and
the peer with ``alpha = 0`` (its results from a local patch, docs/peer/README.md).
"""

from __future__ import annotations

import argparse
import platform
import statistics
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
    p.add_argument("--tables", action="store_true",
                   help="print the comparison tables of docs/crashworthiness.md and stop")
    args = p.parse_args(argv)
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
