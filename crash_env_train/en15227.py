"""The crashworthiness task judged as EN 15227 judges a collision: for a controller on
``crash_env/DampingEN15227-v0`` at the standard's 36 km/h (or other speeds), the peak
deceleration the task scores and the **mean deceleration** of every vehicle's survival space over
the impact (:mod:`crash_env.crashworthiness`: its centre of mass's speed change over the impact
window divided by the window), against the 5 g criterion.

    python -m crash_env_train.en15227 [--run RUN] [--speeds 36]

Each controller runs closed loop in the task's env (seeded like the evaluation set); its damping
commands are then replayed open loop by :func:`crash_env.simulate` from the same initial state
(the env's gap and speed), sampled at the control step, and the crashworthiness report is taken
of that simulation. The replay reproduces the episode: its peak equals the env's (checked). The
controllers: passive, the best global fixed damping and the feedback law (as in the task's
reference data), the oracle of that episode (:func:`crash_env_train.oracle.solve`; improved around the
policy's actions where the policy is below it) and, with ``--run``, a trained policy. Writes ``en15227.md`` and ``en15227.json`` into the run folder (or ``--out``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

import crash_env
from crash_env.crashworthiness import LIMIT_G, report
from crash_env.tasks import EVAL_SEED, Task, task

from . import baselines, oracle, reference
from .baselines import Layout
from .cli import command, parser
from .runs import write_report

TASK = "DampingEN15227-v0"


def rollout(t: Task, controller: Any, speed_kmh: float, seed: int = EVAL_SEED) -> tuple[np.ndarray, dict]:
    """The action sequence and final info of ``controller`` on one episode of ``t``
    (:meth:`crash_env_train.oracle.Episode.rollout`)."""
    r = oracle.Episode(t, seed, speed_kmh).rollout(controller)
    return r["actions"], r["info"]


def judge(t: Task, acts: np.ndarray, info: dict, limit_g: float = LIMIT_G) -> dict[str, Any]:
    """The crashworthiness report of an episode's damping commands, replayed from its initial state."""
    layout = Layout(t.kwargs)
    sc = crash_env.as_scenario(t.kwargs["scenario"]).to_dict()
    sc["gap"] = float(info["gap_m"])
    sc["trains"][0]["speed_kmh"] = float(info["speed_kmh"])
    c = np.stack([layout.core.damping_of_action(j, acts[:, k]) for k, j in enumerate(layout.semi)], axis=1)
    dt = layout.core.control_dt
    sim = crash_env.simulate(sc, duration=len(acts) * dt, controls={"damping": c}, sample_dt=dt)
    rep = report(sim, limit_g=limit_g)
    judged = [r for r in rep.vehicles if r.assessed]
    # The env's peak is the survival spaces' masses' (crush-zone masses left out).
    survival = {i for v in rep.vehicles for i in v.survival}
    peak = max(r.peak_decel_g for r in rep.carriages if r.index in survival)
    if not np.isclose(peak, info["peak_decel_g"], rtol=1e-9, atol=1e-9):
        raise RuntimeError(f"replay peak {peak} != episode peak {info['peak_decel_g']}")
    worst = max(judged, key=lambda r: abs(r.mean_decel_g))
    contact = next(e for e in rep.elements if e.kind == "contact")
    return {"speed_kmh": float(info["speed_kmh"]), "peak_decel_g": float(info["peak_decel_g"]),
            "mean_decel_g": [r.mean_decel_g for r in judged], "worst_mean_decel_g": abs(worst.mean_decel_g),
            "worst_vehicle": worst.index, "passes": all(r.passes for r in judged),
            "impact_window_s": [rep.t0, rep.t1], "front_crush_m": contact.max_deflection,
            "front_stroke_m": contact.stroke, "end_stop": contact.end_stop}


def controllers(t: Task, speed_kmh: float, settings: oracle.OracleSettings,
                ref: dict[str, Any] | None) -> dict[str, np.ndarray | Any]:
    """The reference controllers of the task at one speed (the oracle solved for that episode)."""
    layout = Layout(t.kwargs)
    ctrl = ref["controllers"] if ref and ref.get("status") == "ok" else {}
    out: dict[str, Any] = {reference.PASSIVE: layout.passive}
    if reference.FIXED in ctrl:
        out[reference.FIXED] = baselines.constant_damping(layout, ctrl[reference.FIXED]["damping_N_s_per_m"])
    if reference.FEEDBACK in ctrl:
        out[reference.FEEDBACK] = baselines.feedback_law(layout, ctrl[reference.FEEDBACK]["margin"])
    res = oracle.solve(oracle.Episode(t, EVAL_SEED, speed_kmh, layout), settings)
    out[reference.ORACLE] = np.asarray(res["actions"])
    return out


def en15227(run: str | Path | None = None, speeds: list[float] = (36.0,), budget_factor: float = 1.0,
            out: Path | None = None, quiet: bool = False) -> dict[str, Any]:
    t = task(TASK)
    ref = reference.load()["tasks"].get(t.id)
    settings = oracle.settings_for(t.id).scaled(budget_factor)
    policy = None
    if run is not None:
        from .runs import model_path_of, run_policy

        policy, _ = run_policy(run, task_id=t.id)
        out = out or model_path_of(run)[0]
    rows = []
    for v in speeds:
        ctrl = controllers(t, v, settings, ref)
        runs_of = {label: rollout(t, c, v) for label, c in ctrl.items()}
        if policy is not None:
            runs_of["policy"] = rollout(t, policy, v)
            if runs_of["policy"][1]["peak_decel_g"] < runs_of[reference.ORACLE][1]["peak_decel_g"]:
                # Below the oracle: it has not converged there; search around the policy's actions,
                # as ``reference --improve-from`` does on the evaluation set.
                ep = oracle.Episode(t, EVAL_SEED, v)
                res = oracle.improve(ep, {"policy": runs_of["policy"][0]}, settings)
                runs_of[reference.ORACLE] = rollout(t, res["actions"], v)
        for label, (acts, info) in runs_of.items():
            rows.append({"controller": label} | judge(t, acts, info))
    result = {"task": t.id, "limit_g": LIMIT_G, "run": None if run is None else str(run),
              "oracle_budget_factor": budget_factor, "rows": rows}
    write_report(out, "en15227", result, markdown(result), quiet)
    return result


def markdown(result: dict[str, Any]) -> str:
    lines = [f"### {result['task'].split('/', 1)[1]} judged by EN 15227's mean deceleration ({result['limit_g']:g} g)", "",
             "| speed (km/h) | controller | peak (g) | worst mean deceleration (g) | 5 g criterion | front crush / stroke (m) "
             "| end stop |", "|---:|---|---:|---:|---|---:|---|"]
    for r in result["rows"]:
        lines.append(f"| {r['speed_kmh']:g} | {r['controller']} | {r['peak_decel_g']:.2f} | {r['worst_mean_decel_g']:.2f} | "
                     f"{'pass' if r['passes'] else 'fail'} | {r['front_crush_m']:.3f} / {r['front_stroke_m']:.3f} | "
                     f"{'yes' if r['end_stop'] else 'no'} |")
    return "\n".join(lines) + "\n"


@command("crash_env_train.en15227")
def main(argv: list[str] | None = None) -> None:
    ap = parser("crash_env_train.en15227", __doc__)
    ap.add_argument("--run", default=None, help="a run trained on DampingEN15227-v0 (its policy is added)")
    ap.add_argument("--speeds", type=float, nargs="+", default=[36.0])
    ap.add_argument("--budget-factor", type=float, default=1.0, help="the oracle's budget")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    en15227(a.run, a.speeds, a.budget_factor, Path(a.out) if a.out else None)


if __name__ == "__main__":
    raise SystemExit(main())
