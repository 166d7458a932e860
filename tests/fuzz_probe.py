"""Subprocess side of tests/test_fuzz_api.py: runs fuzz cases against crash_env's public API.

``python tests/fuzz_probe.py < cases.pickle`` reads a pickled list of cases, ``(op, payload)``
each, and runs them in order. Before a case it prints ``> <index> <short repr>`` and after it
``= <index> <json outcome>``, flushing both, so a case that kills the interpreter (signal, abort)
or hangs (faulthandler's watchdog exits with status 1 after ``CASE_TIMEOUT`` s and dumps the
stack) is the last ``>`` line without its ``=`` line. An outcome is ``{"status": "ok"}``,
``{"status": "raised", "exc": ..., "mro": [...], "msg": ..., "where": ...}`` or
``{"status": "nonfinite", ...}`` (a successful step whose observations or rewards are not
finite), plus ``rss``, the process's peak resident memory so far in MiB.

The ops (``RUNNERS``) are: ``scenario`` (a Scenario entry point with args and kwargs; whatever
is accepted must round-trip through dict, TOML and JSON), ``file`` (bytes written to a file with a
given suffix, then ``Scenario.from_file``), ``simulate``, ``env`` (build one of the four env faces
with kwargs, then apply a list of calls to it) and ``restore`` (build an env, reset it, then
``core.restore`` the given bytes and step).
"""

from __future__ import annotations

import faulthandler
import json
import os
import pickle
import resource
import sys
import tempfile
import traceback
from typing import Any

import numpy as np

CASE_TIMEOUT = float(os.environ.get("CRASH_ENV_FUZZ_CASE_TIMEOUT", "30"))
MEMORY_LIMIT = 256 << 20  # bytes: crash_env refuses bigger batches, series and snapshots

ENV_ID = "crash_env/TrainCollision-v0"
_TMP = tempfile.mkdtemp(prefix="crash_env_fuzz_")


def _finite(*arrays: Any) -> bool:
    return all(np.all(np.isfinite(np.asarray(a, dtype=np.float64))) for a in arrays)


class NonFinite(Exception):
    """A successful call returned non-finite numbers (reported as status ``nonfinite``)."""


def _check_finite(what: str, *arrays: Any) -> None:
    if not _finite(*arrays):
        raise NonFinite(f"{what}: {[np.asarray(a).tolist() for a in arrays]!r}"[:500])


# --------------------------------------------------------------------------------------------
# Scenario entry points.
# --------------------------------------------------------------------------------------------


def _roundtrip(sc: Any) -> None:
    """An accepted scenario survives dict, TOML and JSON and reports finite numbers."""
    from crash_env import Scenario

    assert Scenario.from_dict(sc.to_dict()) == sc, "to_dict round trip"
    assert Scenario.from_toml(sc.to_toml()) == sc, "to_toml round trip"
    assert Scenario.from_json(sc.to_json()) == sc, "to_json round trip"
    _check_finite("scenario numbers", sc.masses, sc.lengths, [sc.substep, sc.g, sc.highest_natural_frequency()])
    # Without springs or end stops there is no stability limit: inf, but never NaN or below the substep.
    assert sc.max_stable_substep() >= sc.substep, f"max_stable_substep {sc.max_stable_substep()} < substep"
    sc.compiled()


def run_scenario(payload: tuple) -> None:
    import crash_env
    from crash_env import Scenario

    method, args, kwargs = payload
    if method == "as_scenario":
        sc = crash_env.as_scenario(*args, **kwargs)
    elif method == "replace":
        base, args = args[0], args[1:]
        sc = Scenario.preset(base).replace(*args, **kwargs)
    else:
        sc = getattr(Scenario, method)(*args, **kwargs)
    _roundtrip(sc)


def run_file(payload: tuple) -> None:
    from crash_env import Scenario

    suffix, content, how = payload
    path = os.path.join(_TMP, "scenario" + suffix)
    with open(path, "wb") as f:
        f.write(content)
    try:
        if how == "env":
            from crash_env import TrainCollisionEnv

            TrainCollisionEnv(scenario=path)
        else:
            _roundtrip(Scenario.from_file(path if how == "str" else __import__("pathlib").Path(path)))
    finally:
        os.unlink(path)


# --------------------------------------------------------------------------------------------
# The simulator.
# --------------------------------------------------------------------------------------------


def run_simulate(payload: tuple) -> None:
    import crash_env

    args, kwargs = payload
    sim = crash_env.simulate(*args, **kwargs)
    _check_finite("simulation", sim.t, sim.x, sim.v, sim.a, sim.force)


# --------------------------------------------------------------------------------------------
# Env faces and calls on them.
# --------------------------------------------------------------------------------------------


def build(face: str, kwargs: dict) -> Any:
    if face == "env":
        from crash_env import TrainCollisionEnv

        return TrainCollisionEnv(**kwargs)
    if face == "vector":
        from crash_env import TrainCollisionVectorEnv

        return TrainCollisionVectorEnv(**kwargs)
    if face == "sb3":
        from crash_env.sb3 import TrainCollisionVecEnv

        return TrainCollisionVecEnv(**kwargs)
    if face == "make":
        import gymnasium as gym

        import crash_env  # noqa: F401

        return gym.make(ENV_ID, **kwargs)
    if face == "make_vec":
        import gymnasium as gym

        import crash_env  # noqa: F401

        return gym.make_vec(ENV_ID, **kwargs)
    raise AssertionError(face)


def core_of(env: Any) -> Any:
    return env.core if hasattr(env, "core") else env.unwrapped.core


def call(env: Any, face: str, method: str, args: tuple, kwargs: dict) -> None:
    """One call on a built env; a successful step must give finite observations and rewards."""
    if method == "step":
        out = env.step(*args, **kwargs)
        _check_finite("step observation/reward", out[0], out[1])
    elif method == "reset":
        out = env.reset(*args, **kwargs)
        _check_finite("reset observation", out if face == "sb3" else out[0])
    elif method == "restore":
        core_of(env).restore(*args, **kwargs)
    elif method == "roundtrip_snapshot":
        core = core_of(env)
        core.restore(core.snapshot())
    elif method == "render":
        env.render()
    elif method == "pickle":
        pickle.loads(pickle.dumps(env))
    else:  # SB3: seed, set_options, env_method, get_attr, set_attr
        getattr(env, method)(*args, **kwargs)


def run_env(payload: tuple) -> None:
    face, kwargs, calls = payload
    env = build(face, kwargs)
    for method, args, kw in calls:
        try:
            call(env, face, method, args, kw)
        except NonFinite:
            raise
        except Exception as e:  # a refused call: the env must still work afterwards
            if not isinstance(e, ValueError) and not (face == "make" and type(e).__name__ == "ResetNeeded"):
                raise
    # Whatever was refused, the env still resets and steps finitely.
    good = _good_action(env, face)
    if face == "sb3":
        env.seed(0)
        env.set_options(None)
        _check_finite("reset after calls", env.reset())
        out = env.step(good)
    else:
        _check_finite("reset after calls", env.reset(seed=0)[0])
        out = env.step(good)
    _check_finite("step after calls", out[0], out[1])


def _good_action(env: Any, face: str) -> np.ndarray:
    core = core_of(env)
    if face in ("env", "make"):
        return np.zeros(core.act_dim, np.float32)
    return np.zeros((core.num_envs, core.act_dim), np.float32)


def _reset0(env: Any, face: str) -> None:
    if face == "sb3":
        env.seed(0)
        env.reset()
    else:
        env.reset(seed=0)


def run_restore(payload: tuple) -> None:
    face, kwargs, blob, steps = payload
    env = build(face, kwargs)
    _reset0(env, face)
    core_of(env).restore(blob)
    good = _good_action(env, face)
    for _ in range(steps):
        try:
            out = env.step(good)
        except ValueError:  # e.g. a restored episode that had already ended
            _reset0(env, face)
            continue
        _check_finite("step after restore", out[0], out[1])
        core = core_of(env)
        for e in range(core.num_envs):
            st = core.state(e)
            _check_finite("state after restore", *(v for v in st.values() if np.asarray(v).dtype.kind in "fiu"))


# --------------------------------------------------------------------------------------------
# The crashworthiness report, task ids, and actions in every memory layout.
# --------------------------------------------------------------------------------------------


def run_report(payload: tuple) -> None:
    from crash_env.crashworthiness import report

    args, kwargs = payload
    r = report(*args, **kwargs)
    _check_finite("report", [r.t0, r.t1, r.duration, r.worst_mean_decel_g, r.energy_check()],
                  [c.mean_decel_g for c in r.carriages], [c.peak_decel_g for c in r.carriages],
                  [e.absorbed for e in r.elements])
    # The verdict is what the numbers say, and it is a verdict on something.
    assert any(c.assessed for c in r.carriages), "no carriage assessed"
    assert r.passes == (r.worst_mean_decel_g <= r.limit_g), (r.passes, r.worst_mean_decel_g, r.limit_g)
    assert r.t0 <= r.t1 <= r.duration + 1e-12
    r.to_markdown()


def run_task(payload: tuple) -> None:
    import gymnasium as gym

    import crash_env  # noqa: F401  (registers the tasks)
    from crash_env.tasks import task

    how, task_id, overrides, steps = payload
    if how == "task":
        env = gym.make(task(task_id).id, **overrides)
    else:
        try:
            env = gym.make(task_id, **overrides) if how == "make" else gym.make_vec(task_id, **overrides)
        except gym.error.Error as e:  # Gymnasium's own refusal of an id it does not know
            raise ValueError(f"gymnasium: {type(e).__name__}: {e}") from None
    _check_finite("task reset", env.reset(seed=0)[0])
    zero = np.zeros(env.action_space.shape, np.float32)
    for _ in range(steps):
        out = env.step(zero)
        _check_finite("task step", out[0], out[1])


def arrange(a: np.ndarray, how: str) -> Any:
    """``a`` (C-contiguous) with the same logical values in another memory layout or type."""
    if how == "C":
        return a
    if how == "F":
        return np.asfortranarray(a)
    if how == "float64 F":
        return np.asfortranarray(a.astype(np.float64))
    if how == "transposed":
        return np.ascontiguousarray(a.T).T
    if how == "strided":
        big = np.zeros((*a.shape[:-1], 3 * a.shape[-1]), a.dtype)
        big[..., ::3] = a
        return big[..., ::3]
    if how == "negative":
        return np.ascontiguousarray(a[(slice(None, None, -1),) * a.ndim])[(slice(None, None, -1),) * a.ndim]
    if how in ("unaligned", "unaligned F"):
        shape = a.shape if how == "unaligned" else a.shape[::-1]
        raw = np.zeros(a.nbytes + 1, np.uint8)[1:].view(a.dtype).reshape(shape)
        raw = raw if how == "unaligned" else raw.T
        raw[...] = a
        return raw
    if how == "list":
        return a.tolist()
    if how == "readonly":
        b = a.copy()
        b.flags.writeable = False
        return b
    raise AssertionError(how)


def run_layout(payload: tuple) -> None:
    """Actions in a memory layout step exactly as their C-contiguous copy steps a twin."""
    face, kwargs, steps = payload
    env = build(face, kwargs)
    _reset0(env, face)
    for values, how in steps:
        twin = pickle.loads(pickle.dumps(env))
        results = []
        for e, a in ((twin, np.ascontiguousarray(values)), (env, arrange(values, how))):
            try:
                results.append(("ok", e.step(a)))
            except ValueError as x:
                results.append((type(x).__name__, None))
        (want_kind, want), (got_kind, got) = results
        assert got_kind == want_kind, f"{how}: {got_kind}, its C copy: {want_kind}"
        if want is not None:
            for g, w in zip(got[:-1], want[:-1], strict=True):
                assert np.array_equal(np.asarray(g), np.asarray(w)), f"{how}: differs from its C copy"
            if any(np.any(np.asarray(d)) for d in want[2:-1]):
                _reset0(env, face)


RUNNERS = {
    "scenario": run_scenario,
    "file": run_file,
    "simulate": run_simulate,
    "env": run_env,
    "restore": run_restore,
    "report": run_report,
    "task": run_task,
    "layout": run_layout,
}


# --------------------------------------------------------------------------------------------
# The driver.
# --------------------------------------------------------------------------------------------


def short_repr(x: Any, limit: int = 300) -> str:
    try:
        r = repr(x)
    except Exception as e:  # noqa: BLE001
        r = f"<unrepresentable {type(e).__name__}>"
    r = r.replace("\n", "\\n")
    return r if len(r) <= limit else r[: limit - 3] + "..."


def outcome(fn, payload) -> dict:
    try:
        fn(payload)
    except NonFinite as e:
        return {"status": "nonfinite", "msg": str(e)}
    except BaseException as e:  # noqa: BLE001  (everything is reported; the test judges)
        if isinstance(e, (KeyboardInterrupt, SystemExit)):
            raise
        tb = traceback.extract_tb(e.__traceback__)
        where = f"{os.path.basename(tb[-1].filename)}:{tb[-1].lineno} {tb[-1].name}" if tb else ""
        msg = str(e).splitlines()[0][:300] if str(e) else ""
        return {"status": "raised", "exc": type(e).__name__, "mro": [c.__name__ for c in type(e).__mro__],
                "msg": msg, "where": where}
    return {"status": "ok"}


def main() -> int:
    import warnings

    warnings.simplefilter("ignore")
    faulthandler.enable()
    import crash_env

    crash_env.set_memory_limit(MEMORY_LIMIT)
    cases = pickle.load(sys.stdin.buffer)
    if "'sb3'" in repr(cases):
        # Imported before the first case's watchdog starts: importing SB3 (torch) is not the case.
        import crash_env.sb3  # noqa: F401
    out = sys.stdout
    for i, (op, payload, *_) in enumerate(cases):
        out.write(f"> {i} {op} {short_repr(payload)}\n")
        out.flush()
        faulthandler.dump_traceback_later(CASE_TIMEOUT, exit=True)
        res = outcome(RUNNERS[op], payload)
        faulthandler.cancel_dump_traceback_later()
        res["rss"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024
        out.write(f"= {i} {json.dumps(res, default=str)}\n")
        out.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
