"""Shared test fixtures: a non-interactive matplotlib backend, and one local Ray instance per test
worker (the ``ray`` tests run in the Ray venv: ``make test-ray``)."""

from __future__ import annotations

import importlib.util

import matplotlib
import pytest

matplotlib.use("Agg")

# The Ray tests need Ray, which pins an older gymnasium and so lives in its own venv
# (`make test-ray`); where Ray is not installed their module is not collected at all.
collect_ignore = [] if importlib.util.find_spec("ray") else ["test_ray.py", "test_ray_tune.py"]


@pytest.fixture(scope="session")
def ray_local():
    """One local Ray instance (2 CPUs, no dashboard) for every test of the worker that needs one."""
    import ray

    if ray.is_initialized():
        ray.shutdown()
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="session")
def env_spec():
    """The RLlib tests' task: (env id, env config) of ``crash_env_train.rllib.DEFAULT_TASK``."""
    from crash_env_train import rllib as rl

    return rl.resolve_env(rl.DEFAULT_TASK)


def pytest_collection_modifyitems(config, items):
    """Files with tests marked ``install`` first, then those marked ``slow``, each file's tests
    kept together and in order: the two pytest workers take whole files in this order (``make
    test-python``), so the longest files start first and the short ones fill in around them."""
    rank: dict[str, int] = {}
    for item in items:
        weight = 0 if item.get_closest_marker("install") else 1 if item.get_closest_marker("slow") else 2
        rank[item.path] = min(rank.get(item.path, 2), weight)
    items.sort(key=lambda item: rank[item.path])
