"""A PPO features extractor that appends what a braking controller needs to the observation: the
deceleration that stops the striking train within the open gap over its brake capacity, and the
inverse time to contact (:func:`crash_env_train.search.approach_features`, the same quantities
the policy search can append, from the same code). For raw observations: train with ``normalize.norm_obs: false``
(the env scales every entry to order one).

    python -m crash_env_train.train --task Braking2v2-v0 --hp normalize.norm_obs=false \\
        --hp policy_kwargs.features_extractor_class=approach
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from .search import approach_spec, approach_terms

#: ``policy_kwargs.features_extractor_class`` naming :class:`ApproachFeatures`.
NAME = "approach"


class ApproachFeatures(BaseFeaturesExtractor):
    """``[obs, need, inv_ttc]``: the observation and its two approach features (``spec``: the task's
    :func:`crash_env_train.search.approach_spec`, 6 numbers)."""

    def __init__(self, observation_space: gym.spaces.Box, spec: list[float]):
        super().__init__(observation_space, int(observation_space.shape[0]) + 2)
        if len(spec) != 6:
            raise ValueError(f"approach features: spec has {len(spec)} values, not 6")
        self.spec = [float(x) for x in spec]

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        need, inv_ttc = approach_terms(obs, self.spec)
        return torch.cat([obs, need[:, None], inv_ttc[:, None]], dim=1)


def resolve(pk: dict[str, Any], task_id: str | None) -> dict[str, Any]:
    """``policy_kwargs`` with ``features_extractor_class: approach`` made the class and its spec
    (from the run's task)."""
    if pk.get("features_extractor_class") != NAME:
        return pk
    if task_id is None:
        raise ValueError("policy_kwargs.features_extractor_class = approach: only for a task (--task)")
    from crash_env.tasks import task

    out = dict(pk)
    out["features_extractor_class"] = ApproachFeatures
    out["features_extractor_kwargs"] = {"spec": [float(x) for x in approach_spec(task(task_id))]}
    return out
