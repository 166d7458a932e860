"""How a controller uses the brakes on a task's evaluation set: per episode, the mean brake command
of each train before the contact and during it, the share of approach steps at full braking, and
whether the trains met; for comparing a trained policy's braking with the reference controllers'
(:mod:`crash_env_train.baselines`) and the policy search's.

    python -m crash_env_train.braking_study --task Braking2v2-v0 --runs runs/ppo/latest runs/search/latest
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from crash_env.sb3 import TrainCollisionVecEnv
from crash_env.tasks import Task, task

from . import baselines, prog, reference


def brake_statistics(t: Task, controller: Any) -> dict[str, Any]:
    """Brake use of ``controller`` (obs batch -> actions) on the evaluation set of ``t``: per train
    the mean command ``u = (a+1)/2`` over the approach (the gap open) and over the contact, the share
    of approach steps with ``u > 0.95``, averaged over the episodes, and the episodes with a contact."""
    layout = baselines.Layout(t.kwargs)
    kinds = list(layout.model["kind"])
    j = kinds.index("contact")
    ig = layout.names.index(f"gap[{j}]")
    n_semi = len(layout.semi) if layout.action_mode == "both" else 0
    es = t.eval_set()
    n = len(es)
    venv = TrainCollisionVecEnv(n, 1, **t.kwargs)
    venv.set_options([{"speed_kmh": float(v)} if v is not None else {} for _, v in es])
    venv.seed([int(s) for s, _ in es])
    obs = venv.reset()
    running = np.ones(n, dtype=bool)
    nb = layout.act_dim - n_semi
    sums = {k: np.zeros((n, nb)) for k in ("approach", "contact")}
    counts = {k: np.zeros(n) for k in ("approach", "contact")}
    full = np.zeros((n, nb))
    met = np.zeros(n, dtype=bool)
    while running.any():
        a = np.asarray(controller(obs) if callable(controller) else np.broadcast_to(controller, (n, layout.act_dim)),
                       dtype=np.float64).reshape(n, -1)
        u = (np.clip(a[:, n_semi:], -1, 1) + 1) / 2
        open_ = obs[:, ig] > 0
        for k, m in (("approach", open_ & running), ("contact", ~open_ & running)):
            sums[k][m] += u[m]
            counts[k][m] += 1
        full[open_ & running] += u[open_ & running] > 0.95
        met |= ~open_ & running
        obs, _, dones, _ = venv.step(a.astype(np.float32))
        running &= ~dones
    out: dict[str, Any] = {"episodes_with_contact": int(met.sum()), "episodes": n}
    for k in sums:
        with np.errstate(invalid="ignore"):
            mean = sums[k] / counts[k][:, None]
        out[f"brake_{k}"] = [float(np.nanmean(mean[:, b])) for b in range(nb)]
    out["full_brake_share_approach"] = [float(np.mean(full[:, b] / np.maximum(counts["approach"], 1)))
                                        for b in range(nb)]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=prog("crash_env_train.braking_study"), description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", required=True)
    ap.add_argument("--runs", nargs="*", default=[], help="run folders (SB3 or policy search) trained on the task")
    args = ap.parse_args(argv)
    from .runs import load_run, policy_fn

    t = task(args.task)
    layout = baselines.Layout(t.kwargs)
    ctrl: dict[str, Any] = {reference.BRAKING: baselines.emergency_braking(layout)}
    ref = reference.load()["tasks"][t.id]["controllers"]
    if reference.BRAKING_LAW in ref:
        e = ref[reference.BRAKING_LAW]
        ctrl[reference.BRAKING_LAW] = baselines.braking_law(
            layout, **{k: e[k] for k in ("release_ttc", "safety", "struck_brake", "margin")})
    for r in args.runs:
        model, _, norm, _ = load_run(r)
        ctrl[str(r)] = policy_fn(model, norm)
    print("| controller | mean peak (g) | brake, approach (striking, struck) | brake, contact | full-brake share "
          "of the approach | episodes with a contact |")
    print("|---|---:|---|---|---|---:|")
    for name, c in ctrl.items():
        s = brake_statistics(t, c)
        pk = reference.eval_peaks(t, c)[0].mean()
        f = ", ".join
        print(f"| {name} | {pk:.3f} | {f(f'{x:.2f}' for x in s['brake_approach'])} | "
              f"{f(f'{x:.2f}' for x in s['brake_contact'])} | {f(f'{x:.2f}' for x in s['full_brake_share_approach'])} | "
              f"{s['episodes_with_contact']} of {s['episodes']} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
