"""How a controller uses the brakes on a task's evaluation set: per episode, the mean brake command
of each train before the contact and during it, the share of approach steps at full braking, and
whether the trains met; for comparing a trained policy's braking with the reference controllers'
(:mod:`crash_env_train.baselines`) and the policy search's.

    python -m crash_env_train.braking_study --task Braking2v2-v0 --runs runs/ppo/latest runs/search/latest

With ``--sensitivity``, how the episode's peak (the largest deceleration averaged over a control step)
responds to small changes that no observation-driven rule anticipates: the tuned braking law's
peak at one grid episode against its gap shifted by millimetres (:func:`peak_vs_gap`), and, per
evaluation episode, the best of the law with the striking train's brake command capped a little
below full (:func:`capped_law_peaks`), with the same choice made by speed or gap-phase bins on
training episodes and applied to others (:func:`binned_cap_rule`).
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
    n_semi = layout.brake_col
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


def _capped(law: Any, own: int, caps: np.ndarray) -> Any:
    """``law`` with the brake command of train ``own`` capped at ``2·cap − 1``, lane ``i`` at ``caps[i % len(caps)]``."""
    def act(obs: np.ndarray) -> np.ndarray:
        a = np.array(law(obs))
        c = np.resize(np.asarray(caps, dtype=float), len(a))
        a[:, own] = np.minimum(a[:, own], 2 * c - 1)
        return a

    return act


def _tuned_law(t: Task) -> tuple[baselines.Layout, Any, int]:
    """``t``'s layout, its braking law as the shipped reference data tuned it, and the action column
    of the striking train's brake."""
    layout = baselines.Layout(t.kwargs)
    law = baselines.tuned_braking_law(layout, reference.load()["tasks"][t.id]["controllers"][reference.BRAKING_LAW])
    return layout, law, layout.brake_col + layout.approach()[4]


def peak_vs_gap(t: Task, controller: Any, episode: int, offsets_m: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Peaks (g) of ``controller`` on grid episode ``episode`` of ``t``'s evaluation set with its gap
    lengthened by each of ``offsets_m`` (its seed and speed kept), the episode's own gap (m) and
    its speed (km/h)."""
    import crash_env

    seed, speed = t.eval_set()[episode]
    if speed is None:
        raise ValueError(f"episode = {episode}: must be a speed-grid episode of {t.id} (a fixed speed)")
    gap = float(crash_env.TrainCollisionEnv(**t.kwargs).reset(seed=seed, options={"speed_kmh": speed})[1]["gap_m"])
    peaks = [crash_env.run_episodes(t.kwargs, controller, seeds=[seed],
                                    options={"speed_kmh": speed, "gap_m": gap + float(d)}).peaks[0]
             for d in offsets_m]
    return np.asarray(peaks), gap, float(speed)


def capped_law_peaks(t: Task, caps: np.ndarray) -> np.ndarray:
    """``[len(caps), episodes]``: the tuned braking law's peaks on ``t``'s evaluation set with the
    striking train's brake command capped at each of ``caps`` (brake level, 1 = the law)."""
    _, law, own = _tuned_law(t)
    return np.stack([reference.eval_peaks(t, _capped(law, own, np.array([c]))) for c in caps])


def binned_cap_rule(t: Task, caps: np.ndarray, n_train: int = 200, n_test: int = 200, bins: int = 10,
                    first_seed: int = 5000) -> dict[str, float]:
    """Whether the best cap can be told from what the controller observes at the start: on
    ``n_train`` training episodes (seeds from ``first_seed``) the cap with the lowest summed peak per
    bin of a start feature, applied by bin to ``n_test`` other episodes. Returns, per feature (the
    speed; the phase of the gap in units of the distance covered in one control step,
    ``frac(g/(v·dt))``; a random number), the test episodes' summed peak over the uncapped law's."""
    import crash_env

    layout, law, own = _tuned_law(t)
    iv, _, ig, _, _ = layout.approach()
    n, k = n_train + n_test, len(caps)
    seeds = np.repeat(first_seed + np.arange(n), k)
    first: list[np.ndarray] = []
    lanes = _capped(law, own, caps)

    def act(obs: np.ndarray) -> np.ndarray:
        if not first:
            first.append(np.array(obs[::k]))
        return lanes(obs)

    env = crash_env.episodes.make_batch(t.kwargs, len(seeds), 1)
    P = crash_env.run_episodes(env, act, seeds=list(seeds), summaries=False).peaks.reshape(n, k)
    v = first[0][:, iv] * layout.obs_scales[iv]
    g = first[0][:, ig] * layout.obs_scales[ig]
    dt = float(env.core.control_dt)
    feats = {"speed": (v - v.min()) / max(float(np.ptp(v)), 1e-9),
             "gap phase": (g / np.maximum(v * dt, 1e-9)) % 1.0,
             "random": np.random.default_rng(0).random(n)}
    full = int(np.argmax(caps))
    out = {}
    for name, f in feats.items():
        b = np.minimum((f * bins).astype(int), bins - 1)
        tr, te = np.arange(n) < n_train, np.arange(n) >= n_train
        got = sum(P[te & (b == i), int(np.argmin(P[tr & (b == i)].sum(axis=0)))].sum() if (tr & (b == i)).any()
                  else P[te & (b == i), full].sum() for i in range(bins))
        out[name] = float(got / P[te, full].sum())
    out["best per episode"] = float(P[n_train:].min(axis=1).sum() / P[n_train:, full].sum())
    return out


def sensitivity(t: Task, episode: int) -> None:
    """Print :func:`peak_vs_gap` at ``episode`` (offsets 0–0.32 m by 1 cm) and the cap tables."""
    layout, law, _ = _tuned_law(t)
    entry = reference.load()["tasks"][t.id]["controllers"]
    d = np.arange(33) * 0.01
    p, gap, speed = peak_vs_gap(t, law, episode, d)
    dt = float(layout.core.control_dt)
    spec = np.abs(np.fft.rfft(p - p.mean()))[1:]
    period = 1 / np.fft.rfftfreq(len(d), 0.01)[1:][int(np.argmax(spec))]
    print(f"braking law at {speed:g} km/h (episode {episode}, gap {gap:.3f} m), gap + 0..0.32 m by 1 cm: "
          f"peak {p.min():.3f}–{p.max():.3f} g ({p.max() / p.min() - 1:.1%} spread), dominant period {period:.3f} m; "
          f"one control step covers {speed / 3.6 * dt:.3f} m")
    caps = np.linspace(0.9, 1.0, 21)
    P = capped_law_peaks(t, caps)
    o = np.asarray(entry["oracle"]["peaks_g"])
    print(f"striking brake capped at 0.90–1.00 (21 levels): uncapped law {P[-1].mean() / o.mean():.4f} x the oracle, "
          f"best cap per evaluation episode {P.min(axis=0).mean() / o.mean():.4f} x, best single cap "
          f"{P.mean(axis=1).min() / o.mean():.4f} x")
    rule = binned_cap_rule(t, np.linspace(0.9, 1.0, 11))
    print("cap chosen per bin on 200 training episodes, applied to 200 others (summed peak / the uncapped law's): "
          + ", ".join(f"{k} {v:.4f}" for k, v in rule.items()))


@command("crash_env_train.braking_study")
def main(argv: list[str] | None = None) -> None:
    ap = parser("crash_env_train.braking_study", __doc__)
    ap.add_argument("--task", required=True)
    ap.add_argument("--runs", nargs="*", default=[], help="run folders (SB3 or policy search) trained on the task")
    ap.add_argument("--sensitivity", action="store_true", help="the peak's sensitivity study instead (see above)")
    ap.add_argument("--episode", type=int, default=15, help="grid episode of the gap scan (default 15: 57.5 km/h)")
    args = ap.parse_args(argv)
    from .runs import run_policy

    t = task(args.task)
    if args.sensitivity:
        sensitivity(t, args.episode)
        return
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
