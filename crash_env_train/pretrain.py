"""Start a PPO run from another policy (``init_from`` in the run's hyperparameters): behaviour
cloning of a teacher, e.g. the policy search's policy, into the PPO actor's mean, and of the
teacher's returns into the critic, before PPO learns.

The teacher (``run``: any run folder :func:`crash_env_train.runs.load_run` reads, a policy-search
run or an SB3 run; or ``controller``: a reference controller of the run's task as its reference
data tuned it, ``"braking law"``, so that a task's hyperparameters can name it) drives the
training env itself for ``steps`` env steps, so the observation statistics of ``VecNormalize``
are those of the teacher's episodes; the actor's mean is then fitted to the teacher's actions
(beyond the bound where the teacher's action is at one, ``saturated``) and the critic to the
discounted returns (normalised as PPO sees them) of the episodes that ended within the rollout,
by Adam on the mean squared errors."""

from __future__ import annotations

from typing import Any

import numpy as np

#: ``init_from`` keys and their defaults (``run`` or ``controller`` is required).
#: ``saturated``: the mean fitted where the teacher's action is at a bound (±1), in units of the
#: bound: 1 fits the bound itself; beyond it (PPO clips its actions to the bounds) a clone's small
#: error there no longer moves the action it takes.
DEFAULTS: dict[str, Any] = {"steps": 100_000, "epochs": 30, "batch_size": 1024, "learning_rate": 1e-3,
                            "saturated": 1.0}


def settings(spec: dict[str, Any]) -> dict[str, Any]:
    """``init_from`` with its defaults, checked."""
    extra = sorted(set(spec) - set(DEFAULTS) - {"run", "controller"})
    if extra:
        raise ValueError(f"init_from: unknown keys {extra} (have run or controller, {', '.join(DEFAULTS)})")
    if bool(spec.get("run")) == bool(spec.get("controller")):
        raise ValueError("init_from: needs one teacher, run (a run folder) or controller (a reference controller "
                         "of the task)")
    s = DEFAULTS | dict(spec)
    for k in ("steps", "epochs", "batch_size"):
        if isinstance(s[k], bool) or not isinstance(s[k], (int, float)) or int(s[k]) != s[k] or s[k] < 1:
            raise ValueError(f"init_from.{k} = {s[k]!r}: must be a whole number >= 1")
        s[k] = int(s[k])
    if not (isinstance(s["learning_rate"], (int, float)) and s["learning_rate"] > 0):
        raise ValueError(f"init_from.learning_rate = {s['learning_rate']!r}: must be a number > 0")
    sat = s["saturated"]
    if isinstance(sat, bool) or not isinstance(sat, (int, float)) or not 1.0 <= sat <= 10.0:
        raise ValueError(f"init_from.saturated = {sat!r}: must be a number in [1, 10]")
    return s


def discounted_returns(rewards: np.ndarray, dones: np.ndarray, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """Discounted returns ``[T, n]`` of rewards ``[T, n]`` whose episodes end where ``dones``, and
    the mask of the steps whose episode ended within the ``T`` steps (the others have no return)."""
    ret = np.zeros_like(rewards, dtype=np.float64)
    acc = np.zeros(rewards.shape[1])
    known = np.zeros(rewards.shape[1], dtype=bool)
    mask = np.zeros(rewards.shape, dtype=bool)
    for k in range(rewards.shape[0] - 1, -1, -1):
        known |= dones[k]
        acc = rewards[k] + gamma * acc * ~dones[k]
        ret[k], mask[k] = acc, known
    return ret, mask


def teacher_of(s: dict[str, Any], task_id: str | None):
    """The teacher of checked ``init_from`` settings ``s``: a batched policy ``obs [n, d] -> actions
    [n, a]`` on raw observations, and its name."""
    if s.get("controller"):
        if task_id is None:
            raise ValueError(f"init_from.controller = {s['controller']!r}: only for a task (--task)")
        from crash_env.tasks import task

        from .search import base_controller, base_spec

        try:
            spec = base_spec(task(task_id), s["controller"])
        except ValueError as e:
            raise ValueError(f"init_from.controller: {e}") from None
        return base_controller(spec), f"{s['controller']} ({task_id})"
    from .runs import load_run, policy_fn

    teacher_model, _, teacher_norm, _ = load_run(s["run"])
    return policy_fn(teacher_model, teacher_norm), str(s["run"])


def clone_into(model, train_env, spec: dict[str, Any], seed: int = 0, task_id: str | None = None) -> dict[str, Any]:
    """Fit ``model``'s (PPO) actor mean and critic to the teacher of ``spec`` on ``train_env``
    (updated ``VecNormalize`` statistics included; ``task_id``: the run's task, which a
    ``controller`` teacher belongs to); returns what it did (env steps, losses)."""
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    s = settings(spec)
    teacher, teacher_name = teacher_of(s, task_id)
    policy = model.policy
    if not hasattr(policy, "action_net"):
        raise ValueError("init_from: only for PPO (an actor with an action layer)")
    norm = train_env if isinstance(train_env, VecNormalize) else None
    n = train_env.num_envs
    obs = train_env.reset()
    raws, acts, rews, dones = [], [], [], []
    for _ in range(max(s["steps"] // n, 1)):
        raw = norm.get_original_obs() if norm is not None else obs
        a = np.clip(teacher(np.asarray(raw, dtype=np.float32)), -1, 1)
        if a.shape[1] != train_env.action_space.shape[0]:
            raise ValueError(f"init_from {teacher_name}: the teacher has {a.shape[1]} actions, the task "
                             f"{train_env.action_space.shape[0]}")
        raws.append(raw.copy())
        acts.append(a)
        obs, rew, done, _ = train_env.step(a)
        rews.append(norm.get_original_reward() if norm is not None else rew)
        dones.append(done)
    raw_all, act_all = np.stack(raws), np.stack(acts)
    rew_all, done_all = np.stack(rews).astype(np.float64), np.stack(dones).astype(bool)
    if norm is not None and norm.norm_reward:
        rew_all = rew_all / np.sqrt(norm.ret_rms.var + norm.epsilon)
        if norm.clip_reward:
            rew_all = np.clip(rew_all, -norm.clip_reward, norm.clip_reward)
    ret, known = discounted_returns(rew_all, done_all, float(model.gamma))
    x = raw_all.reshape(-1, raw_all.shape[-1])
    if norm is not None and norm.norm_obs:
        x = norm.normalize_obs(x)
    x_t = torch.as_tensor(np.asarray(x, dtype=np.float32))
    at_bound = np.abs(act_all) >= 1.0 - 1e-6
    fit = np.where(at_bound, np.sign(act_all) * s["saturated"], act_all)
    a_t = torch.as_tensor(fit.reshape(-1, fit.shape[-1]), dtype=torch.float32)
    r_t = torch.as_tensor(ret.reshape(-1), dtype=torch.float32)
    k_t = torch.as_tensor(known.reshape(-1))
    opt = torch.optim.Adam(policy.parameters(), lr=s["learning_rate"])
    gen = torch.Generator().manual_seed(seed)
    losses = {}
    policy.set_training_mode(True)
    for _ in range(s["epochs"]):
        perm = torch.randperm(len(x_t), generator=gen)
        tot_a = tot_v = 0.0
        for b in range(0, len(perm), s["batch_size"]):
            i = perm[b:b + s["batch_size"]]
            # The actor's mean (the action layer's output) and the critic, each through its own features.
            loss_a = torch.mean((policy.get_distribution(x_t[i]).distribution.mean - a_t[i]) ** 2)
            ki = k_t[i]
            v = policy.predict_values(x_t[i]).flatten()
            loss_v = torch.mean((v[ki] - r_t[i][ki]) ** 2) if bool(ki.any()) else torch.zeros(())
            opt.zero_grad()
            (loss_a + 0.5 * loss_v).backward()
            opt.step()
            tot_a += loss_a.item() * len(i)
            tot_v += loss_v.item() * len(i)
        losses = {"action_mse": tot_a / len(perm), "value_mse": tot_v / len(perm)}
    policy.set_training_mode(False)
    return {"teacher": teacher_name, "env_steps": int(raw_all.shape[0] * n),
            "episodes_ended": int(done_all.sum()), **losses}
