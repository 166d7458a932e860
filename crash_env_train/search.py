"""Direct policy search on the native batch: a small closed-loop policy optimised by CMA-ES on the
task's own objective, the mean over training episodes of the episode's peak deceleration, with
no gradient and no reward shaping.

The policy (:class:`SearchPolicy`) maps an observation (the env's, already scaled to order one;
optionally standardised with statistics fixed at the start of the search) to actions through ``tanh``: linear (``a = tanh(W x + b)``) or a one-hidden-
layer MLP (``a = tanh(W₂ tanh(W₁ x + b₁) + b₂)``). Each generation, CMA-ES (``cma``, ask/tell)
proposes ``popsize`` parameter vectors; every candidate runs the same ``episodes`` training
episodes (seeds drawn afresh each generation, from a range disjoint from the evaluation sets),
all ``popsize × episodes`` of them in **one** native ``TrainCollisionVectorEnv`` stepped together,
the actions of every lane computed in one batched matrix product per control step. A lane's peak
is ``infos["peak_decel_g"]`` at the step where its episode ends; a candidate's fitness is the mean
of its lanes' peaks.

Every ``eval_every`` generations the distribution's mean is scored on a fixed validation set
(seeded episodes of the task's distribution, never an evaluation episode, in one native batch);
the best is kept as ``best_model.npz``. A run folder ``runs/search/<Task>_<n>/`` holds ``config.yml``,
``model.npz`` (the final mean), ``best_model.npz``, ``progress.csv`` and, at the end, the task
report against the oracle (:func:`crash_env_train.scores.task_report`), so ``evaluate --run``,
``reference --improve-from`` and the suite's tools load it like an SB3 run
(:func:`crash_env_train.runs.load_run`).

    python -m crash_env_train.search --task Both2v2-v0
    python -m crash_env_train.search --task Braking2v2-v0 --seed 1 --generations 60
    python -m crash_env_train.search --task Both2v2-v0 --init runs/search/Both2v2-v0_1 --episodes 96 --sigma0 0.1
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

import crash_env
from crash_env.tasks import EVAL_SEED, Task, task

from .cli import command, parser
from .config import hyperparams_file, hyperparams_table, plain

#: Training episodes are reset with seeds below this (the evaluation sets start at ``EVAL_SEED``).
TRAIN_SEED_LIMIT = EVAL_SEED
#: Seeds of the validation episodes (model selection; speeds and gaps drawn from the task's ranges):
#: well away from both.
VALIDATION_SEED = 3_000_000
#: Standard deviations of the observation statistics are floored at this (entries constant over the
#: probe, e.g. a deflection before any contact).
STD_FLOOR = 0.1
#: A gap (m) at or below this counts as closed (the contact made), for the approach features and the
#: contact-only residual.
GAP_CLOSED_M = 1e-3


@dataclass(frozen=True)
class SearchSettings:
    """One policy search. Defaults are the packaged ``hyperparams/search.yml``'s fallback."""

    #: ``linear`` or ``mlp`` (one hidden tanh layer of ``hidden`` units).
    policy: str = "linear"
    hidden: int = 16
    #: Standardise the inputs with their mean and standard deviation over a probe run of the
    #: initial policy (floored at ``STD_FLOOR``). Off by default: the env's observations are already
    #: scaled to order one, and entries the probe holds constant (a damping command, a deflection
    #: before the contact) would be amplified by the floor.
    normalize: bool = False
    #: Append what a braking controller needs to the observation (:func:`approach_features`): the
    #: deceleration that stops the striking train within the gap over its brake capacity, and the
    #: inverse time to contact (braking modes with a contact only).
    features: bool = False
    #: A reference controller the policy's output is added to (``a = clip(base(obs) + tanh(…))``,
    #: so zero parameters are that controller exactly): ``""`` (none) or ``"braking law"`` (with
    #: the parameters the task's reference data tuned it to, :func:`base_spec`).
    base: str = ""
    #: With a ``base``: the policy acts only while the first contact between trains is closed (its gap
    #: observed shut), the base alone on the approach, and there it reaches every action from the
    #: base's (``a = clip(base(obs) + 2·tanh(…))``; zero parameters are still the base exactly).
    contact_only: bool = False
    #: CMA-ES population (candidates per generation).
    popsize: int = 24
    #: Training episodes per candidate and generation (the batch holds ``popsize × episodes`` envs).
    episodes: int = 48
    generations: int = 200
    #: Initial CMA-ES step size, in parameter units (observations are standardised).
    sigma0: float = 0.5
    #: Independent restarts (IPOP: population doubled, from the best mean so far) after the first run,
    #: sharing ``generations``.
    restarts: int = 0
    #: Draw fresh training episodes every generation (else one fixed set for the whole search).
    resample: bool = True
    #: Generations between scores of the mean on the validation set.
    eval_every: int = 10
    #: Seeded random validation episodes (one native batch, run by the policy alone).
    validation_episodes: int = 64
    #: Native worker threads stepping the batch.
    threads: int = 1
    seed: int = 0

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SearchSettings:
        names = {f.name for f in fields(cls)}
        bad = sorted(set(d) - names)
        if bad:
            raise ValueError(f"search settings: unknown keys {bad}; allowed: {sorted(names)}")
        return cls(**d)

    def __post_init__(self):
        if self.contact_only and not self.base:
            raise ValueError("search settings: contact_only = true needs a base controller (base: 'braking law')")


def settings_for(t: Task, path: str | Path | None = None) -> SearchSettings:
    """The settings of task ``t`` in the search hyperparameter file: ``default`` updated by the
    task's own entry."""
    src = Path(path) if path else hyperparams_file("search")
    data = hyperparams_table(src)
    d: dict[str, Any] = {}
    own = t.id if data.get(t.id) else t.name  # the task's entry, under its id or its name
    for key, entry in (("default", data.get("default")), (own, data.get(own))):
        if not isinstance(entry, dict | None):
            raise ValueError(f"{src}: entry {key!r} must be a mapping of settings, not {type(entry).__name__}")
        d.update(entry or {})
    return SearchSettings.from_dict(d)


# --- The policy ---
def approach_spec(t: Task) -> np.ndarray:
    """What :func:`approach_features` needs of task ``t``'s layout: the observation indices of the
    velocities either side of the contact and of its gap, their scales, and the striking train's
    brake capacity (m/s²), as 6 floats (read from the native core and the compiled scenario)."""
    from .baselines import Layout

    L = Layout(t.kwargs)
    if L.action_mode == "damping" or L.contact is None:
        raise ValueError(f"{t.id}: approach features need a braking action mode and a contact")
    iv0, iv1, ig, a_max, _ = L.approach()
    return np.array([iv0, iv1, ig, L.obs_scales[iv0], L.obs_scales[ig], a_max], dtype=np.float64)


def base_spec(t: Task, name: str, contact_only: bool = False) -> dict[str, Any]:
    """The reference controller ``name`` of task ``t`` as the shipped reference data tuned it: what
    :func:`base_controller` rebuilds it from, and (``contact_only``) whether a policy on it acts only
    in the contact (:attr:`SearchSettings.contact_only`)."""
    from . import reference
    from .baselines import BRAKING_LAW_PARAMS

    if name != reference.BRAKING_LAW:
        raise ValueError(f"base = {name!r}: must be '' or {reference.BRAKING_LAW!r}")
    entry = reference.load()["tasks"].get(t.id, {}).get("controllers", {}).get(name)
    if entry is None:
        raise ValueError(f"{t.id}: no {name!r} in the reference data (python -m crash_env_train.reference --controllers)")
    spec = {"task": t.id, "controller": name, "params": {k: entry[k] for k in BRAKING_LAW_PARAMS}}
    return {**spec, "contact_only": True} if contact_only else spec


def base_controller(spec: dict[str, Any]):
    """The controller of a :func:`base_spec`."""
    from .baselines import Layout, braking_law

    return braking_law(Layout(task(spec["task"]).kwargs), **spec["params"])


def approach_features(obs: np.ndarray, spec: np.ndarray) -> np.ndarray:
    """``[..., 2]``: the deceleration ``v²/(2g)`` that stops the striking train within the open gap
    ``g`` at its closing speed ``v``, over its brake capacity (clipped to [0, 4]), and the inverse
    time to contact ``v/g`` (1/s, clipped to [0, 10]); both 0 once the gap has closed."""
    return np.stack(approach_terms(obs, spec), axis=-1)


def approach_terms(obs: Any, spec: Any) -> tuple[Any, Any]:
    """The two :func:`approach_features` of ``obs``, a NumPy array or a torch tensor alike."""
    iv0, iv1, ig = (int(k) for k in spec[:3])
    v = (obs[..., iv0] - obs[..., iv1]).clip(min=0.0) * spec[3]
    g = obs[..., ig].clip(min=0.0) * spec[4]
    open_ = g > GAP_CLOSED_M
    gs = g.clip(min=GAP_CLOSED_M)
    return open_ * (v**2 / (2 * gs) / spec[5]).clip(max=4.0), open_ * (v / gs).clip(max=10.0)


class SearchPolicy:
    """A deterministic ``tanh`` policy on standardised observations: linear or one hidden layer.

    ``predict(obs, deterministic=True)`` has Stable-Baselines3's signature and returns
    ``(actions, None)`` for one observation or a batch, so the tools that run SB3 models run it;
    it takes **raw** observations (the standardisation is part of the policy)."""

    def __init__(self, obs_mean: np.ndarray, obs_std: np.ndarray, act_dim: int, kind: str = "linear",
                 hidden: int = 16, params: np.ndarray | None = None, features: np.ndarray | None = None,
                 base: dict[str, Any] | None = None):
        if kind not in ("linear", "mlp"):
            raise ValueError(f"policy kind {kind!r}: must be 'linear' or 'mlp'")
        #: :func:`base_spec` of the controller the output is added to, if any.
        self.base = base or None
        self._base = base_controller(self.base) if self.base else None
        #: ``(index, scale)`` of the contact's gap in the observation if the policy acts only in the contact.
        self._gate = None
        if self.base and self.base.get("contact_only"):
            g = approach_spec(task(self.base["task"]))
            self._gate = (int(g[2]), float(g[4]))
        #: :func:`approach_spec` of the task if the inputs include :func:`approach_features`.
        self.features = None if features is None or len(features) == 0 else np.asarray(features, dtype=np.float64)
        self.obs_mean = np.asarray(obs_mean, dtype=np.float64)
        self.obs_std = np.asarray(obs_std, dtype=np.float64)
        #: Inputs: the observation, then the approach features if any.
        self.in_dim = len(self.obs_mean)
        self.obs_dim = self.in_dim - (0 if self.features is None else 2)
        self.act_dim = int(act_dim)
        self.kind = kind
        self.hidden = int(hidden)
        self.params = np.zeros(self.n_params) if params is None else np.asarray(params, dtype=np.float64)
        if self.params.shape != (self.n_params,):
            raise ValueError(f"params: {self.params.shape} values, the {kind} policy has {self.n_params}")

    @property
    def shapes(self) -> list[tuple[int, ...]]:
        d, a, h = self.in_dim, self.act_dim, self.hidden
        return [(d, a), (a,)] if self.kind == "linear" else [(d, h), (h,), (h, a), (a,)]

    @property
    def n_params(self) -> int:
        return int(sum(math.prod(s) for s in self.shapes))

    def unpack(self, theta: np.ndarray) -> list[np.ndarray]:
        """Weights of a batch of parameter vectors ``theta [P, n]``: arrays ``[P, *shape]``."""
        theta = np.atleast_2d(theta)
        cuts = np.cumsum([math.prod(s) for s in self.shapes])[:-1]
        return [w.reshape(theta.shape[0], *s) for w, s in zip(np.split(theta, cuts, axis=1), self.shapes, strict=True)]

    def batch_actions(self, theta: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """Actions ``[P, E, act_dim]`` of ``P`` parameter vectors, each on its ``E`` raw observations
        ``obs [P, E, obs_dim]``: one batched matrix product per layer."""
        out = (self.inputs(obs) - self.obs_mean) / self.obs_std
        w = self.unpack(theta)
        for k in range(0, len(w), 2):  # (weights, bias) per tanh layer
            out = np.tanh(np.matmul(out, w[k]) + w[k + 1][:, None, :])
        if self._base is None:
            return out
        base = np.asarray(self._base(obs.reshape(-1, obs.shape[-1])), dtype=np.float64).reshape(out.shape)
        if self._gate is not None:
            ig, scale = self._gate
            out = 2.0 * out * (obs[..., ig:ig + 1] * scale <= GAP_CLOSED_M)
        return np.clip(base + out, -1.0, 1.0)

    def inputs(self, obs: np.ndarray) -> np.ndarray:
        """The policy's raw inputs: the observation, with the approach features appended if any."""
        return obs if self.features is None else np.concatenate([obs, approach_features(obs, self.features)], axis=-1)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Batched controller ``obs [n, obs_dim] -> actions [n, act_dim]`` (float32)."""
        obs = np.asarray(obs, dtype=np.float64)
        return self.batch_actions(self.params[None], obs.reshape(1, -1, self.obs_dim))[0].astype(np.float32)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        obs = np.asarray(observation, dtype=np.float64)
        a = self(obs.reshape(-1, self.obs_dim))
        return (a[0] if obs.ndim == 1 else a), None

    def with_params(self, params: np.ndarray) -> SearchPolicy:
        return SearchPolicy(self.obs_mean, self.obs_std, self.act_dim, self.kind, self.hidden, params, self.features,
                            self.base)

    def save(self, path: str | Path) -> None:
        np.savez(Path(path), params=self.params, obs_mean=self.obs_mean, obs_std=self.obs_std,
                 act_dim=self.act_dim, kind=self.kind, hidden=self.hidden,
                 features=np.zeros(0) if self.features is None else self.features,
                 base=json.dumps(self.base or {}))

    @classmethod
    def load(cls, path: str | Path, device: Any = None, **_: Any) -> SearchPolicy:
        """A saved policy (``device`` and other keywords are accepted for SB3's ``load`` signature)."""
        with np.load(Path(path)) as z:
            return cls(z["obs_mean"], z["obs_std"], int(z["act_dim"]), str(z["kind"]), int(z["hidden"]), z["params"],
                       z["features"] if "features" in z else None,
                       json.loads(str(z["base"])) if "base" in z else None)

    def get_vec_normalize_env(self) -> None:
        """No ``VecNormalize``: the policy standardises its raw observations itself."""
        return None


def initial_policy(run: str | Path, t: Task, s: SearchSettings) -> SearchPolicy:
    """The best policy of search run folder ``run`` (or a ``.npz`` model file in one), to start a
    search on task ``t`` from (:func:`search`'s ``init``): its parameters, inputs and
    standardisation. ``ValueError`` unless it is a policy search run of task ``t`` whose policy is
    of ``s``'s form (``policy``, ``hidden``, ``features``, ``base``, ``contact_only``)."""
    from .runs import model_path_of, read_config

    run_dir, model = model_path_of(run)
    cfg = read_config(run_dir)
    if cfg.get("algo") != "search" or cfg.get("task") != t.id:
        raise ValueError(f"init = {str(run)!r}: a policy search run of {t.id} is needed, not "
                         f"{cfg.get('algo')!r} on {cfg.get('task')!r}")
    pol = SearchPolicy.load(model)
    want = {"policy": s.policy, "hidden": s.hidden if s.policy == "mlp" else None, "features": s.features,
            "base": base_spec(t, s.base, s.contact_only) if s.base else None}
    got = {"policy": pol.kind, "hidden": pol.hidden if pol.kind == "mlp" else None,
           "features": pol.features is not None, "base": pol.base}
    bad = sorted(k for k in want if want[k] != got[k])
    if bad:
        raise ValueError(f"init = {str(run)!r}: its policy differs from the settings in {bad} "
                         f"(run: {[got[k] for k in bad]}, settings: {[want[k] for k in bad]})")
    return pol


# --- One native batch per generation ---
class Batch:
    """``popsize × episodes`` lanes of one native vector env: lane ``p·E + e`` runs candidate ``p`` on
    training episode ``e``."""

    def __init__(self, t: Task, popsize: int, episodes: int, threads: int = 1):
        self.t, self.P, self.E = t, int(popsize), int(episodes)
        self.env = crash_env.episodes.make_batch(t.kwargs, self.P * self.E, threads)
        self.max_steps = int(self.env.core.max_steps)
        self.obs_dim = int(self.env.single_observation_space.shape[0])
        self.act_dim = int(self.env.core.act_dim)
        #: Env steps taken (every lane of every step, the lanes past their episode's end included).
        self.env_steps = 0

    def _run(self, policy: Any, seeds: np.ndarray) -> crash_env.Episodes:
        """One episode per lane on :func:`crash_env.run_episodes`, counting the env steps."""
        ep = crash_env.run_episodes(self.env, policy, seeds=[int(s) for s in seeds], summaries=False)
        self.env_steps += int(ep.steps.max()) * self.P * self.E
        return ep

    def peaks(self, policy: SearchPolicy, theta: np.ndarray, seeds: np.ndarray) -> np.ndarray:
        """Peaks ``[P, E]`` of candidates ``theta [P, n]`` on the episodes reset with ``seeds [E]``."""
        P, E = theta.shape[0], len(seeds)
        if P * E != self.P * self.E:
            raise ValueError(f"{P} candidates x {E} episodes do not fill the batch of {self.P * self.E}")

        def act(obs: np.ndarray) -> np.ndarray:
            return policy.batch_actions(theta, obs.reshape(P, E, -1).astype(np.float64)).reshape(P * E, -1)

        return self._run(act, np.tile(seeds, P)).peaks.reshape(P, E)

    def probe(self, policy: SearchPolicy, seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``policy`` alone on one episode per lane (``seeds``, as many as lanes): the peaks and every
        observation the lanes saw before their episode ended."""
        seen: list[np.ndarray] = []

        def act(obs: np.ndarray) -> np.ndarray:
            seen.append(np.array(obs))
            return policy(obs)

        ep = self._run(act, seeds)
        # Step t's observations of the lanes whose episode was still running then.
        kept = [o[ep.steps > t] for t, o in enumerate(seen)]
        return ep.peaks, np.concatenate(kept).astype(np.float64)


# --- The search ---
def search(t: Task, s: SearchSettings, run_dir: Path | None = None, progress: bool = True,
           init: SearchPolicy | None = None) -> dict[str, Any]:
    """CMA-ES over the policy's parameters (:mod:`cma`, ask/tell), one native batch per generation.
    Returns the final policy (the distribution's mean), the best one on the validation set, the
    history and the cost; with ``run_dir``, writes ``model.npz``, ``best_model.npz`` and
    ``progress.csv`` there (the models after every validation)."""
    import cma
    from tqdm.auto import tqdm

    t0 = time.perf_counter()
    rng = np.random.default_rng(s.seed)
    batch = Batch(t, s.popsize, s.episodes, s.threads)
    val_batch = Batch(t, 1, s.validation_episodes, s.threads)
    val_seeds = VALIDATION_SEED + np.arange(s.validation_episodes)

    fixed = rng.integers(0, TRAIN_SEED_LIMIT, size=s.episodes)

    def draw() -> np.ndarray:
        return rng.integers(0, TRAIN_SEED_LIMIT, size=s.episodes) if s.resample else fixed

    # Observation statistics, fixed for the whole search: the initial policy (or, without one,
    # zero parameters: every action 0) on one generation's worth of training episodes.
    if init is None:
        spec = approach_spec(t) if s.features else None
        base = base_spec(t, s.base, s.contact_only) if s.base else None
        d = batch.obs_dim + (0 if spec is None else 2)
        probe = SearchPolicy(np.zeros(d), np.ones(d), batch.act_dim, s.policy, s.hidden, features=spec, base=base)
        seeds = rng.integers(0, TRAIN_SEED_LIMIT, size=s.popsize * s.episodes)
        _, seen = batch.probe(probe, seeds)
        seen = probe.inputs(seen)
        mean, std = (seen.mean(axis=0), np.maximum(seen.std(axis=0), STD_FLOOR)) if s.normalize else \
            (np.zeros(d), np.ones(d))
        policy = SearchPolicy(mean, std, batch.act_dim, s.policy, s.hidden, features=spec, base=base)
    else:
        policy = init
    x0 = policy.params.copy()
    history: list[dict[str, float]] = []
    # Generation 0: the initial policy on the validation set, so the best is never worse than it.
    best = {"validation_g": float(val_batch.peaks(policy, x0[None], val_seeds).mean()), "generation": 0, "params": x0}
    bar = tqdm(total=s.generations, desc="generations", unit="gen", disable=not progress, dynamic_ncols=True)
    gen, fbest = 0, math.inf
    runs = s.restarts + 1
    share = [s.generations // runs + (1 if r < s.generations % runs else 0) for r in range(runs)]
    x_start = x0
    for r in range(runs):
        opts = {"popsize": s.popsize * 2**r, "seed": s.seed * 1000 + r + 1, "verbose": -9, "maxiter": share[r]}
        if s.popsize * 2**r != batch.P:  # an IPOP restart: a batch for the doubled population
            steps = batch.env_steps
            batch = Batch(t, s.popsize * 2**r, s.episodes, s.threads)
            batch.env_steps = steps
        es = cma.CMAEvolutionStrategy(x_start, s.sigma0, opts)
        for _ in range(share[r]):
            X = np.asarray(es.ask())
            seeds = draw()
            f = batch.peaks(policy, X, seeds).mean(axis=1)
            es.tell(list(X), list(f))
            fbest = min(fbest, float(f.min()))
            gen += 1
            row = {"generation": gen, "restart": r, "env_steps": batch.env_steps,
                   "wall_time_s": round(time.perf_counter() - t0, 2), "train_mean_g": float(f.mean()),
                   "train_best_g": float(f.min()), "sigma": float(es.sigma), "validation_g": math.nan}
            if gen % s.eval_every == 0 or gen == s.generations:
                cand = policy.with_params(np.asarray(es.mean))
                v = float(val_batch.peaks(cand, cand.params[None], val_seeds).mean())
                row["validation_g"] = v
                if v < best["validation_g"]:
                    best = {"validation_g": v, "generation": gen, "params": cand.params.copy()}
                _save(run_dir, cand, policy.with_params(best["params"]))
            history.append(row)
            _log(run_dir, history)
            bar.update(1)
            bar.set_postfix_str(f"train {row['train_mean_g']:.3f} g, best {best['validation_g']:.3f} g (val)")
        x_start = best["params"]
    bar.close()
    final = policy.with_params(np.asarray(es.mean))
    _save(run_dir, final, policy.with_params(best["params"]))
    return {"policy": final, "best": policy.with_params(best["params"]), "best_generation": best["generation"],
            "best_validation_g": best["validation_g"], "history": history,
            "env_steps": batch.env_steps + val_batch.env_steps, "validation_env_steps": val_batch.env_steps,
            "wall_time_s": time.perf_counter() - t0, "n_params": policy.n_params}


def _log(run_dir: Path | None, history: list[dict[str, Any]]) -> None:
    """``progress.csv`` of a run folder (nothing without one), rewritten after every generation."""
    if run_dir is not None:
        with open(run_dir / "progress.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(history[0]))
            w.writeheader()
            w.writerows(history)


def _save(run_dir: Path | None, final: SearchPolicy, best: SearchPolicy) -> None:
    """The models of a run folder (nothing without one)."""
    if run_dir is not None:
        final.save(run_dir / "model.npz")
        best.save(run_dir / "best_model.npz")


def run_config(t: Task, s: SearchSettings) -> dict[str, Any]:
    """The run folder's ``config.yml``: what :func:`crash_env_train.config.env_kwargs_of` rebuilds the env
    from, the task, and the search settings."""
    kw = plain(dict(t.kwargs))
    return {"algo": "search", "task": t.id, "scenario": kw.pop("scenario"), "action_mode": kw.pop("action_mode"),
            "env_kwargs": kw, "seed": s.seed, "search": asdict(s)}


def train(t: Task, s: SearchSettings, runs_root: str | Path = "runs", progress: bool = True,
          evaluate: bool = True, quiet: bool = False, init: str | Path | None = None) -> dict[str, Any]:
    """A policy search in a new run folder ``runs_root/search/<Task>_<n>/``, then (``evaluate``) its
    best policy's task report against the oracle. With ``init`` (a search run folder of the task),
    the search starts from that run's best policy (:func:`initial_policy`). Returns the search's
    result and the report."""
    import yaml

    from .runs import new_run_dir, point_latest

    start = initial_policy(init, t, s) if init else None
    run_dir = new_run_dir(Path(runs_root), "search", t.name)
    cfg = run_config(t, s)
    if init:
        cfg["init"] = str(Path(init).resolve())
    (run_dir / "config.yml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    point_latest(run_dir)
    res = search(t, s, run_dir, progress, init=start)
    cost = {"env_steps": res["env_steps"], "wall_time_s": round(res["wall_time_s"], 1), "n_params": res["n_params"],
            "best_generation": res["best_generation"], "best_validation_g": res["best_validation_g"]}
    (run_dir / "search.yml").write_text(yaml.safe_dump(plain(cost), sort_keys=False))
    # As SB3 runs record it, for the suite's leaderboard.
    (run_dir / "train_summary.json").write_text(json.dumps(plain(cost), indent=1))
    out = {"run": str(run_dir), **cost}
    if evaluate:
        from .scores import task_report

        rep = task_report(run_dir, quiet=True)
        out["report"] = rep
        if not quiet:
            print(summary(rep, cost))
    return out


def summary(rep: dict[str, Any], cost: dict[str, Any]) -> str:
    """The task report against the oracle (:func:`crash_env_train.scores.markdown`), then the cost."""
    from .scores import markdown

    return markdown(rep, f"policy search on {rep['task'].split('/', 1)[1]}") + (
        f"- cost: {cost['env_steps']:,} env steps, {cost['wall_time_s']:.0f} s, {cost['n_params']} parameters "
        f"(best on validation at generation {cost['best_generation']})\n")


def _yes_no(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"{text!r}: must be 1/true/yes or 0/false/no")


@command("crash_env_train.search")
def main(argv: list[str] | None = None) -> None:
    ap = parser("crash_env_train.search", __doc__, raw=True)
    ap.add_argument("--task", required=True, help="a task of the suite, e.g. Both2v2-v0")
    ap.add_argument("--hyperparams", default=None, help="settings file (default: the packaged hyperparams/search.yml)")
    ap.add_argument("--runs", default="runs", help="root of the run folders (default ./runs)")
    ap.add_argument("--seed", type=int, default=None)
    for f in fields(SearchSettings):
        if f.name != "seed":
            kind = _yes_no if isinstance(f.default, bool) else type(f.default)
            ap.add_argument("--" + f.name.replace("_", "-"), type=kind, default=None,
                            help=f"override the file's {f.name}")
    ap.add_argument("--init", default=None, metavar="RUN",
                    help="start from this policy search run's best policy (same task and policy form), "
                         "e.g. with more --episodes and a smaller --sigma0")
    ap.add_argument("--no-evaluate", action="store_true", help="skip the task report at the end")
    ap.add_argument("--quiet", action="store_true", help="no progress bar or table")
    args = ap.parse_args(argv)
    t = task(args.task)
    s = settings_for(t, args.hyperparams)
    over = {f.name: getattr(args, f.name) for f in fields(SearchSettings) if getattr(args, f.name) is not None}
    s = replace(s, **over)
    out = train(t, s, args.runs, progress=not args.quiet, evaluate=not args.no_evaluate, quiet=args.quiet,
                init=args.init)
    print(f"run folder: {out['run']}")


if __name__ == "__main__":
    raise SystemExit(main())
