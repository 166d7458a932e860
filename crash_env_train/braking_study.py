"""How a controller uses the brakes on a task's evaluation set: per episode, the mean brake command
of each train before the contact and during it, the share of approach steps at full braking, and
whether the trains met; for comparing a trained policy's braking with the reference controllers'
(:mod:`crash_env_train.baselines`) and the policy search's.

    python -m crash_env_train.braking_study --task Braking2v2-v0 --runs runs/ppo/latest runs/search/latest
"""

from __future__ import annotations

from typing import Any

import numpy as np

from crash_env.tasks import Task, task

from . import baselines, reference
from .cli import command, parser


def brake_statistics(t: Task, controller: Any) -> dict[str, Any]:
    """Brake use of ``controller`` (obs batch -> actions) on the evaluation set of ``t``: per train
    the mean command ``u = (a+1)/2`` over the approach (the gap open) and over the contact, the share
    of approach steps with ``u > 0.95``, averaged over the episodes, and the episodes with a contact.
    The episodes are recorded by :func:`crash_env_train.reference.eval_episodes`; a step belongs to the approach when
    the contact's deflection was negative (the gap open) before it."""
    layout = baselines.Layout(t.kwargs)
    j = layout.contact
    n_semi = len(layout.semi) if layout.action_mode == "both" else 0
    ep = reference.eval_episodes(t, controller, summaries=False, record=True)
    nb = layout.act_dim - n_semi
    means: dict[str, list[np.ndarray]] = {"approach": [], "contact": []}
    full, met = [], []
    for acts, states in zip(ep.actions, ep.states, strict=True):
        u = (np.clip(acts[:, n_semi:], -1, 1) + 1) / 2
        open_ = states["deflection"][:-1, j] < 0
        for k, m in (("approach", open_), ("contact", ~open_)):
            means[k].append(u[m].mean(axis=0) if m.any() else np.full(nb, np.nan))
        full.append((u[open_] > 0.95).sum(axis=0) / max(int(open_.sum()), 1))
        met.append(bool((~open_).any()))
    out: dict[str, Any] = {"episodes_with_contact": int(sum(met)), "episodes": len(met)}
    for k, rows in means.items():
        out[f"brake_{k}"] = [float(np.nanmean(np.stack(rows)[:, b])) for b in range(nb)]
    out["full_brake_share_approach"] = [float(np.mean(np.stack(full)[:, b])) for b in range(nb)]
    return out


@command("crash_env_train.braking_study")
def main(argv: list[str] | None = None) -> None:
    ap = parser("crash_env_train.braking_study", __doc__)
    ap.add_argument("--task", required=True)
    ap.add_argument("--runs", nargs="*", default=[], help="run folders (SB3 or policy search) trained on the task")
    args = ap.parse_args(argv)
    from .runs import run_policy

    t = task(args.task)
    layout = baselines.Layout(t.kwargs)
    ctrl: dict[str, Any] = {reference.BRAKING: baselines.emergency_braking(layout)}
    ref = reference.load()["tasks"][t.id]["controllers"]
    if reference.BRAKING_LAW in ref:
        ctrl[reference.BRAKING_LAW] = baselines.tuned_braking_law(layout, ref[reference.BRAKING_LAW])
    for r in args.runs:
        ctrl[str(r)] = run_policy(r)[0]
    print("| controller | mean peak (g) | brake, approach (striking, struck) | brake, contact | full-brake share "
          "of the approach | episodes with a contact |")
    print("|---|---:|---|---|---|---:|")
    for name, c in ctrl.items():
        s = brake_statistics(t, c)
        pk = reference.eval_peaks(t, c).mean()
        f = ", ".join
        print(f"| {name} | {pk:.3f} | {f(f'{x:.2f}' for x in s['brake_approach'])} | "
              f"{f(f'{x:.2f}' for x in s['brake_contact'])} | {f(f'{x:.2f}' for x in s['full_brake_share_approach'])} | "
              f"{s['episodes_with_contact']} of {s['episodes']} |")


if __name__ == "__main__":
    raise SystemExit(main())
