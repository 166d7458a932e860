"""Independent pieces of work (the oracle's episodes, the suite's runs) run one after another,
in a pool of local workers, or as Ray tasks on a cluster, with the same results in the same order.

Each piece is a picklable call (a module-level function, or a ``functools.partial`` of one) that
depends on its own arguments alone, so where it runs does not change what it returns: the oracle
of an episode is a deterministic search given its settings and seed, a suite run a seeded
training run."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

T = TypeVar("T")


def run_all(fn: Callable[[Any], T], items: Iterable[Any], address: str | None = None, jobs: int = 1,
            num_cpus: float = 1.0) -> list[T]:
    """``[fn(x) for x in items]``: in this process (``jobs`` threads, for work that runs in
    subprocesses or releases the GIL), or, given a Ray ``address`` (``host:6379``,
    ``ray://host:10001``, or ``local`` for a new local instance), as one Ray task of ``num_cpus``
    CPUs each."""
    items = list(items)
    if address is None:
        if jobs <= 1:
            return [fn(x) for x in items]
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            return list(pool.map(fn, items))
    from .rllib import init_ray

    ray = init_ray(None if address == "local" else address)
    remote = ray.remote(num_cpus=num_cpus)(_call)
    ref = ray.put(fn)
    return ray.get([remote.remote(ref, x) for x in items])


def _call(fn: Callable[[Any], T], x: Any) -> T:
    """What a Ray task runs: ``fn(x)`` (Ray takes functions, not ``functools.partial`` objects)."""
    return fn(x)
