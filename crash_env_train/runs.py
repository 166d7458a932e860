"""Run folders: ``runs/<algo>/<env>_<n>/``, the ``latest`` pointer, and loading a run's model
together with the ``VecNormalize`` statistics it was trained with.

A policy trained under ``VecNormalize`` only means something on observations normalised with
*its* statistics: the best model goes with ``vecnormalize_best.pkl``, the final ``model.zip``
with ``vecnormalize.pkl``, a checkpoint ``model_<k>_steps.zip`` with
``model_vecnormalize_<k>_steps.pkl``. :func:`load_run` pairs them and refuses a model whose run
normalised observations but whose statistics are missing."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from .config import ALGOS, env_kwargs_of, load_yaml, normalizes_obs

#: What trains a run folder: an SB3 algorithm, or the policy search (crash_env_train.search).
RUN_ALGOS = (*ALGOS, "search")


def algo_class(algo: str):
    """The class whose ``load`` reads a run's model files: SB3's, or the policy search's
    (:class:`crash_env_train.search.SearchPolicy`, ``.npz`` files)."""
    if algo not in RUN_ALGOS:
        raise ValueError(f"algo = {algo!r}: must be one of {', '.join(RUN_ALGOS)}")
    if algo == "search":
        from .search import SearchPolicy

        return SearchPolicy
    from stable_baselines3 import PPO, SAC, TD3

    return {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]


#: Suffix of the model files by algorithm (SB3: ``.zip``).
MODEL_SUFFIX = {"search": ".npz"}


def new_run_dir(root: Path, algo: str, label: str) -> Path:
    """A fresh ``root/algo/label_<n>`` (``n`` one above the highest taken)."""
    base = Path(root) / algo
    base.mkdir(parents=True, exist_ok=True)
    pat = re.compile(rf"^{re.escape(label)}_(\d+)$")
    taken = [int(m.group(1)) for p in base.iterdir() if (m := pat.match(p.name))]
    n = max(taken, default=0) + 1
    while True:
        d = base / f"{label}_{n}"
        try:
            d.mkdir()
            return d
        except FileExistsError:  # a concurrent run took it
            n += 1


def point_latest(run_dir: Path) -> None:
    """Point ``<algo>/latest`` at ``run_dir`` (a symlink, or ``latest.txt`` without symlinks)."""
    link = run_dir.parent / "latest"
    try:
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(run_dir.name, target_is_directory=True)
    except OSError:
        (run_dir.parent / "latest.txt").write_text(run_dir.name + "\n")


def resolve_run(path: str | os.PathLike) -> Path:
    """A run folder, following ``latest`` symlinks or ``latest.txt`` pointers."""
    p = Path(path)
    if not p.exists() and p.name == "latest" and (p.parent / "latest.txt").exists():
        p = p.parent / (p.parent / "latest.txt").read_text().strip()
    p = p.resolve()
    if not (p / "config.yml").exists():
        raise ValueError(f"{path}: not a run folder (no config.yml)")
    return p


#: What a run's ``config.yml`` must hold, and the type of each.
CONFIG_KEYS = {"algo": str, "scenario": (str, dict), "action_mode": str}


def read_config(run_dir: Path) -> dict[str, Any]:
    """A run folder's ``config.yml``, checked to be a run config (a ``ValueError`` naming what
    is missing or wrong otherwise)."""
    path = Path(run_dir) / "config.yml"
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read the run config ({e})") from None
    cfg = load_yaml(text, str(path))
    if not isinstance(cfg, dict):
        raise ValueError(f"{path}: a run config is a mapping, not {type(cfg).__name__}")
    for key, kind in CONFIG_KEYS.items():
        if not isinstance(cfg.get(key), kind):
            raise ValueError(f"{path}: {key} is missing or not a {getattr(kind, '__name__', 'str or mapping')}")
    if cfg["algo"] not in RUN_ALGOS:
        raise ValueError(f"{path}: algo = {cfg['algo']!r}: must be one of {', '.join(RUN_ALGOS)}")
    if cfg.get("env_kwargs") is not None and not isinstance(cfg["env_kwargs"], dict):
        raise ValueError(f"{path}: env_kwargs must be a mapping of env keyword arguments")
    return cfg


def stats_path_for(model_path: Path) -> Path:
    """The ``VecNormalize`` statistics saved with a model file of a run."""
    p = Path(model_path)
    if p.stem == "best_model":
        return p.with_name("vecnormalize_best.pkl")
    m = re.fullmatch(r"(.*)_(\d+)_steps", p.stem)
    if m:  # CheckpointCallback: <prefix>_<k>_steps.zip + <prefix>_vecnormalize_<k>_steps.pkl
        return p.with_name(f"{m.group(1)}_vecnormalize_{m.group(2)}_steps.pkl")
    return p.with_name("vecnormalize.pkl")


def model_path_of(run: str | os.PathLike, which: str = "best") -> tuple[Path, Path]:
    """(run folder, model file) for a run folder + ``which`` (``best``, falling back to the final
    model when no best one was saved, or ``final``), or for a model file inside a run folder."""
    p = Path(run)
    if p.suffix in (".zip", ".npz") and p.is_file():
        for d in (p.parent, p.parent.parent):
            if (d / "config.yml").exists():
                return d.resolve(), p.resolve()
        raise ValueError(f"{run}: model file outside a run folder (no config.yml beside it or above it)")
    if which not in ("best", "final"):
        raise ValueError(f"which = {which!r}: must be 'best' or 'final'")
    run_dir = resolve_run(p)
    suffix = MODEL_SUFFIX.get(read_config(run_dir).get("algo"), ".zip")
    best = run_dir / f"best_model{suffix}"
    return run_dir, best if which == "best" and best.exists() else run_dir / f"model{suffix}"


def load_run(run: str | os.PathLike, which: str = "best"):
    """``(model, config, VecNormalize or None, model path)`` of a run folder (``runs/ppo/latest``
    works) or of a model file inside one. ``which``: ``best`` (the model that scored best on the
    fixed-speed evaluation set; the final one if none was saved) or ``final``.

    The statistics are those saved with that very model; if the run normalised observations and
    they are missing, ``ValueError`` (a policy fed raw observations gives wrong numbers)."""
    run_dir, model_path = model_path_of(run, which)
    cfg = read_config(run_dir)
    if not model_path.is_file():
        raise ValueError(f"{run}: no model file {model_path.name} in {run_dir}")
    cls = algo_class(cfg["algo"])
    try:
        model = cls.load(str(model_path), device="cpu")
    except Exception as e:  # a file that is no SB3 model: a zip error, a pickle error, missing members, ...
        raise ValueError(f"{model_path}: not a {cfg['algo'].upper()} model file ({type(e).__name__}: {e})") from None
    stats = stats_path_for(model_path)
    norm = None
    if stats.exists():
        from stable_baselines3.common.vec_env import VecNormalize

        from crash_env.sb3 import TrainCollisionVecEnv

        venv = TrainCollisionVecEnv(1, 1, **env_kwargs_of(cfg))
        try:
            norm = VecNormalize.load(str(stats), venv)
        except Exception as e:  # not a pickle of VecNormalize statistics
            raise ValueError(f"{stats}: not VecNormalize statistics ({type(e).__name__}: {e})") from None
        norm.training, norm.norm_reward = False, False  # frozen for evaluation, raw rewards
    elif normalizes_obs(cfg):
        raise ValueError(f"{model_path}: the run trained on normalised observations (config.yml: normalize = "
                         f"{cfg['normalize']}) but its statistics {stats.name} are missing; refusing to run the "
                         "policy on raw observations")
    return model, cfg, norm, model_path


def load_policy(run: str | os.PathLike, which: str = "best"):
    """The deterministic policy of a training run as a batched ``obs (n, obs_dim) -> actions
    (n, act_dim)`` function on raw observations, with the normalisation statistics saved with
    its model (see :func:`load_run`): what :func:`crash_env.rollout`, :func:`crash_env.run_episodes`
    and :func:`crash_env.plot_episode` take as a policy. ``run``: a run folder (``runs/ppo/latest``)
    or a model file inside one."""
    return run_policy(run, which)[0]


def run_policy(run: str | os.PathLike, which: str = "best", task_id: str | None = None):
    """``(policy, run config)``: :func:`load_policy` and the config beside it; with ``task_id``, a
    ``ValueError`` unless the run was trained on that task."""
    model, cfg, norm, _ = load_run(run, which)
    if task_id is not None and cfg.get("task") != task_id:
        raise ValueError(f"{run}: trained on {cfg.get('task')}, not {task_id}")
    return policy_fn(model, norm), cfg


def policy_fn(model, norm):
    """Batched deterministic policy ``obs [n, d] -> actions [n, a]`` on raw observations
    (normalised with ``norm``'s statistics first, when given)."""
    from crash_env.rollout import sb3_policy

    act1 = sb3_policy(model, norm)

    def act(obs: np.ndarray) -> np.ndarray:
        return np.asarray(act1(obs), dtype=np.float32).reshape(obs.shape[0], -1)

    # An SB3 model's spaces, so that crash_env.rollout refuses an env of other spaces by name (a
    # search policy has none; crash_env.run_episodes still refuses actions of the wrong shape).
    if hasattr(model, "observation_space"):
        act.observation_space, act.action_space = model.observation_space, model.action_space
    return act


def write_report(out: str | os.PathLike | None, stem: str, data: dict[str, Any], md: str, quiet: bool = False) -> None:
    """A report as ``<stem>.json`` and ``<stem>.md`` in ``out`` (created; ``None``: not written),
    and its Markdown printed unless ``quiet``. NumPy scalars are written as numbers, any other
    value JSON has no type for as its string."""
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / f"{stem}.json").write_text(json.dumps(data, indent=1, default=_json_value) + "\n")
        (out / f"{stem}.md").write_text(md)
    if not quiet:
        print(md)


def _json_value(o: Any) -> Any:
    return o.item() if isinstance(o, np.generic) else str(o)
