"""Run configuration: the hyperparameter files (``hyperparams/<algo>.yml``, keyed by env id, then
action mode, with per-scenario overrides under ``scenarios:``, RL-Zoo style), command-line
overrides, and the resolved run config written to every run folder as ``config.yml``."""

from __future__ import annotations

import copy
import os
import re
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

import crash_env

ENV_ID = crash_env.ENV_ID
#: Short env id used in run-folder names.
ENV_SHORT = ENV_ID.split("/")[-1]
ALGOS = ("ppo", "sac", "td3")
ACTION_MODES = ("damping", "braking", "both")
#: ``train``'s scenario when neither ``--scenario`` nor ``--task`` names one.
DEFAULT_SCENARIO = "default-2v2"
#: Keys of a hyperparameter entry that configure the run rather than the SB3 constructor.
RUN_KEYS = (
    "n_envs", "n_timesteps", "policy", "normalize", "early_end", "eval_speeds_kmh", "eval_freq",
    "checkpoint_freq", "noise_type", "noise_std", "scenarios", "torch_threads", "shaping", "action_mean_init",
    "init_from",
)


def hyperparams_file(name: str) -> Any:
    """The packaged ``hyperparams/<name>.yml`` (an algorithm's, ``search`` or ``suite``; a path-like
    ``importlib.resources`` traversable)."""
    return resources.files("crash_env_train") / "hyperparams" / f"{name}.yml"


def load_hyperparams(algo: str, env_id: str, action_mode: str, scenario: str,
                     path: str | os.PathLike | None = None) -> dict:
    """The entry for ``env_id`` / ``action_mode`` of ``<algo>.yml`` (or ``path``), with the
    scenario's overrides applied."""
    src = Path(path) if path is not None else hyperparams_file(algo)
    table = hyperparams_table(src)
    if env_id not in table:
        raise ValueError(f"{src}: no entry for env id {env_id!r} (have {sorted(map(str, table))})")
    by_mode = table[env_id]
    if not isinstance(by_mode, dict) or action_mode not in by_mode:
        have = sorted(map(str, by_mode)) if isinstance(by_mode, dict) else by_mode
        raise ValueError(f"{src}: {env_id} has no entry for action mode {action_mode!r} (have {have})")
    hp = copy.deepcopy(by_mode[action_mode])
    if not isinstance(hp, dict):
        raise ValueError(f"{src}: {env_id} / {action_mode}: a mapping of hyperparameters, not {type(hp).__name__}")
    overrides = hp.pop("scenarios", None) or {}
    if not isinstance(overrides, dict):
        raise ValueError(f"{src}: {env_id} / {action_mode}: scenarios: a mapping of per-scenario overrides")
    if scenario in overrides:
        hp = deep_update(hp, overrides[scenario])
    return hp


def load_yaml(text: str, what: str) -> Any:
    """YAML (safe: plain data only, no tags that build objects), any YAML error as a
    ``ValueError`` naming ``what``."""
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ValueError(f"{what}: not valid YAML ({' '.join(str(e).split())})") from None


def hyperparams_table(src: Any) -> dict[str, Any]:
    """A hyperparameter file: a mapping of env ids (empty file: no entries)."""
    try:
        text = Path(src).read_text() if isinstance(src, (str, os.PathLike)) else src.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{src}: cannot read the hyperparameter file ({e})") from None
    table = load_yaml(text, str(src)) or {}
    if not isinstance(table, dict):
        raise ValueError(f"{src}: a hyperparameter file is a mapping of env ids, not {type(table).__name__}")
    return table


def deep_update(base: dict, new: dict) -> dict:
    out = dict(base)
    for k, v in new.items():
        out[k] = deep_update(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


#: A number in the notation YAML 1.1 leaves as a string (``1e-3``, ``3E5``, ``.5e2``).
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def parse_value(text: str, what: str = "value") -> Any:
    """A command-line value, the one parser of every CLI: YAML (numbers, lists ``[20, 60]``,
    booleans, strings; no tags that build objects), with numbers that YAML 1.1 leaves as strings
    (``3e-4``, ``1e6``) read as numbers."""
    v = load_yaml(text, what)
    if isinstance(v, str) and _NUMBER.fullmatch(v.strip()):
        return float(v)
    return v


def parse_pairs(items: list[str] | None, flag: str) -> dict[str, Any]:
    """``key=value`` items of a repeatable ``flag`` (values by :func:`parse_value`), in order."""
    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"{flag} {item!r}: expected key=value")
        out[key] = parse_value(value, f"{flag} {key}")
    return out


def apply_overrides(hp: dict, items: list[str] | None) -> dict:
    """``key=value`` overrides (values by :func:`parse_value`; dotted keys reach into dicts), in
    place."""
    for key, value in parse_pairs(items, "--hp").items():
        node = hp
        *parents, leaf = key.split(".")
        for depth, p in enumerate(parents):
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ValueError(f"--hp {key}={value!r}: {'.'.join(parents[:depth + 1])} is "
                                 f"{type(node).__name__}, not a mapping to set {leaf!r} in")
        if not leaf:
            raise ValueError(f"--hp {key}: empty key")
        node[leaf] = value
    return hp


def resolve_config(args: Any) -> dict[str, Any]:
    """The run config from parsed ``train`` arguments: the hyperparameter entry, its overrides,
    the run keys split off. ``env_kwargs`` holds only the env arguments this run sets; the env's
    resolved configuration (defaults included, as the core reports it) is ``env_config``."""
    t = task_of(args.task)
    if t is not None:
        # A task fixes the env; its hyperparameters are under its id (the configurable env's
        # entry for its action mode where the file has none).
        if args.scenario is not None or args.action_mode is not None:
            raise ValueError("--task fixes the scenario and the action mode; drop --scenario / --action-mode")
        args.scenario, args.action_mode = t.kwargs["scenario"], t.action_mode
        table = hyperparams_table(Path(args.hyperparams) if args.hyperparams else hyperparams_file(args.algo))
        env_id = t.id if t.id in table else ENV_ID
    else:
        env_id = ENV_ID
        args.scenario = args.scenario or DEFAULT_SCENARIO
        args.action_mode = args.action_mode or ACTION_MODES[0]
    hp = load_hyperparams(args.algo, env_id, args.action_mode, args.scenario, args.hyperparams)
    if t is not None:
        # The file's speeds (the configurable env's, on the task's grid) would select the model on
        # evaluation episodes: a task selects on training_grid(t) unless --hp says otherwise.
        hp.pop("eval_speeds_kmh", None)
    apply_overrides(hp, args.hp)
    run = {k: hp.pop(k) for k in list(hp) if k in RUN_KEYS}
    for key in ("n_envs", "n_timesteps", "eval_freq", "torch_threads"):
        if getattr(args, key) is not None:
            run[key] = getattr(args, key)
    env_kwargs: dict[str, Any] = {}
    if t is not None:
        if args.speed_range is not None or args.max_time is not None:
            raise ValueError("--task fixes the speed range and the time limit; drop --speed-range / --max-time")
        env_kwargs = plain({k: v for k, v in t.kwargs.items() if k not in ("scenario", "action_mode")})
    if args.speed_range is not None:
        env_kwargs["speed_range_kmh"] = [float(v) for v in args.speed_range]
    if args.max_time is not None:
        env_kwargs["max_time"] = float(args.max_time)
    cfg: dict[str, Any] = {"algo": args.algo, "env_id": t.id if t is not None else ENV_ID,
                           "task": t.id if t is not None else None, "scenario": args.scenario,
                           "action_mode": args.action_mode, "env_kwargs": env_kwargs}
    env_config = resolved_env_config(cfg)
    speed_lo, speed_hi = env_config["speed_range_kmh"]
    cfg |= {
        "env_config": env_config, "seed": args.seed, "num_threads": args.threads,
        # One torch thread unless told: on a small shared machine more threads are much slower.
        "torch_threads": _count(run, "torch_threads", 1, 0),
        "n_envs": _count(run, "n_envs", 16),
        "n_timesteps": _count(run, "n_timesteps", 200_000),
        "policy": run.get("policy", "MlpPolicy"),
        "normalize": run.get("normalize", {"norm_obs": True, "norm_reward": False}),
        "early_end": bool(run.get("early_end", True)),
        "eval_speeds_kmh": _floats(run, "eval_speeds_kmh", np.linspace(speed_lo, speed_hi, 9) if t is None
                                   else training_grid(t), "finite speeds >= 0 (km/h)", lo=0.0),
        "eval_freq": _count(run, "eval_freq", 20_000),
        "checkpoint_freq": _count(run, "checkpoint_freq", 100_000),
        "noise_type": run.get("noise_type"),
        "noise_std": run.get("noise_std", 0.1),
        "shaping": _mapping(run, "shaping"),
        "action_mean_init": _floats(run, "action_mean_init", None, "finite numbers, one per action entry"),
        "init_from": _mapping(run, "init_from"),
        "hyperparams": hp,
    }
    if isinstance(cfg["normalize"], bool):
        cfg["normalize"] = {"norm_obs": cfg["normalize"], "norm_reward": False}
    if not isinstance(cfg["normalize"], dict):
        raise ValueError(f"normalize = {cfg['normalize']!r}: must be a boolean or a mapping (norm_obs, norm_reward, ...)")
    # At least one evaluation, so that every run selects a best model: an evaluation interval
    # beyond the whole run is cut to the run's length (evaluated once, at its end).
    cfg["eval_freq"] = min(cfg["eval_freq"], cfg["n_timesteps"])
    return cfg


def _count(run: dict[str, Any], key: str, default: int, lo: int = 1) -> int:
    """A whole-number run key, at least ``lo``."""
    v = run.get(key, default)
    if isinstance(v, float) and v.is_integer():
        v = int(v)
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise ValueError(f"{key} = {v!r}: must be a whole number >= {lo}")
    return v


def _mapping(run: dict[str, Any], key: str) -> dict[str, Any] | None:
    """An optional run key holding a mapping of settings (``None``, ``false`` or absent: off)."""
    v = run.get(key)
    if v is None or v is False:
        return None
    if not isinstance(v, dict):
        raise ValueError(f"{key} = {v!r}: must be a mapping of settings (or null)")
    return dict(v)


def _floats(run: dict[str, Any], key: str, default: Any, what: str, lo: float = -np.inf) -> list[float] | None:
    """A run key holding a non-empty list of finite numbers ``>= lo`` (``what`` they are, for the
    message), or ``None`` where it and ``default`` are."""
    v = run.get(key, default)
    if v is None:
        return None
    try:
        out = [] if isinstance(v, (str, bytes, dict)) else [float(x) for x in v]
    except (TypeError, ValueError):
        out = []
    if not out or not all(np.isfinite(out)) or min(out) < lo:
        raise ValueError(f"{key} = {v!r}: must be a non-empty list of {what}")
    return out


def plain(kwargs: dict[str, Any]) -> dict[str, Any]:
    """Env keyword arguments as YAML/JSON write them: pairs (tuples) as lists."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in kwargs.items()}


def task_of(name: str | None):
    """The task ``--task`` names, or ``None``."""
    if name is None:
        return None
    from crash_env.tasks import task

    try:
        return task(name)
    except ValueError as e:
        raise ValueError(f"--task: {e}") from None


def training_grid(t: Any) -> list[float]:
    """The speeds a run on task ``t`` selects its best model on: the midpoints of the task's
    evaluation grid, so model selection never sees an evaluation episode."""
    g = np.asarray(t.eval_speeds_kmh, dtype=float)
    return [float(v) for v in (g[1:] + g[:-1]) / 2]


def env_kwargs_of(cfg: dict[str, Any]) -> dict[str, Any]:
    """Env keyword arguments of a run config: the scenario, the action mode and what the run set
    (``env_kwargs``; a top-level ``speed_range_kmh`` of older run folders is honoured)."""
    kw: dict[str, Any] = {"scenario": cfg["scenario"], "action_mode": cfg["action_mode"]}
    if "speed_range_kmh" in cfg:  # run folders written before env_kwargs held only what was set
        kw["speed_range_kmh"] = tuple(cfg["speed_range_kmh"])
    for k, v in (cfg.get("env_kwargs") or {}).items():
        kw[k] = tuple(v) if isinstance(v, list) else v
    return kw


def resolved_env_config(cfg: dict[str, Any]) -> dict[str, Any]:
    """The env configuration the core resolves from a run config (defaults filled in)."""
    core = crash_env.TrainCollisionEnv(**env_kwargs_of(cfg)).core
    return plain(dict(core.config))


def normalizes_obs(cfg: dict[str, Any]) -> bool:
    """Whether the run trained on ``VecNormalize``-normalised observations."""
    norm = cfg.get("normalize")
    return bool(norm.get("norm_obs")) if isinstance(norm, dict) else bool(norm)


def scenario_name(name: Any) -> str:
    if isinstance(name, str):
        return Path(name).stem if os.path.splitext(name)[1] else name
    return crash_env.as_scenario(name).name


def env_label(cfg: dict) -> str:
    if cfg.get("task"):
        return cfg["task"].split("/", 1)[1]
    return f"{ENV_SHORT}-{scenario_name(cfg['scenario'])}-{cfg['action_mode']}"
