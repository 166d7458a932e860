"""The memory limit means peak memory, and the system's refusals are errors, not aborts.

Each guarded call runs in a fresh subprocess under a small limit, at a size it admits (its own
estimate between 0.7 and 1 times the limit); the process's peak resident memory is reset just
before the call (``/proc/self/clear_refs``) and must not grow by more than 1.2 times the limit.
Under an address-space limit (``RLIMIT_AS``) that the memory limit does not know of, a call the
limit admits raises ``MemoryError``. ``CRASH_ENV_MAX_BYTES`` is parsed strictly: anything but a
whole number of bytes in ``[1 MiB, 2**64)`` is an error naming it, never a silent default.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LIMIT = 96 << 20

PRELUDE = textwrap.dedent(f"""
    import json, pickle, sys
    import numpy as np
    import crash_env
    from crash_env import _core
    from crash_env.crashworthiness import report, REPORT_COPIES
    LIMIT = {LIMIT}
    crash_env.set_memory_limit(8 * LIMIT)  # for the setup; the call runs under LIMIT

    def status(key):
        for line in open("/proc/self/status"):
            if line.startswith(key):
                return int(line.split()[1]) * 1024

    def measure(call):
        crash_env.set_memory_limit(LIMIT)
        open("/proc/self/clear_refs", "w").write("5")  # the peak so far := what is resident now
        before = status("VmRSS:")
        out = call()
        print(json.dumps({{"growth": status("VmHWM:") - before}}))
        return out

    def largest(lo, hi, fits):
        # The largest integer in [lo, hi] for which fits(n) (monotone), by bisection.
        while lo < hi:
            mid = (lo + hi + 1) // 2
            lo, hi = (mid, hi) if fits(mid) else (lo, mid - 1)
        return lo
""")

SC = "Scenario.preset('en15227-s2-wagon-36')"
CALLS = {
    # The time series of a simulation: its estimate is the series, allocated once at final size.
    "simulate": f"""
        sc = crash_env.{SC}
        dur = largest(1, 10**5, lambda d: _core.simulation_bytes(sc, d * 1e-2, sc.substep) <= 0.95 * LIMIT) * 1e-2
        assert _core.simulation_bytes(sc, dur, sc.substep) >= 0.7 * LIMIT
        measure(lambda: crash_env.simulate(sc, dur, sample_dt=sc.substep))
    """,
    # A vector env: the core's lanes and the face's buffers.
    "vector env": """
        crash_env.set_memory_limit(LIMIT)
        msg = ""
        try:
            crash_env.TrainCollisionVectorEnv(num_envs=2**24)
        except crash_env.EnvConfigError as e:
            msg = str(e)
        per_env = float(msg.split("about ")[1].split(" GiB")[0]) * 2**30 / 2**24
        n = int(0.9 * LIMIT / per_env)
        measure(lambda: crash_env.TrainCollisionVectorEnv(num_envs=n))
    """,
    # A snapshot: its text counted first, then built in the bytes object itself.
    "snapshot": """
        small = crash_env.TrainCollisionVectorEnv(num_envs=64)
        small.reset(seed=0)
        per_env = small.core.snapshot_size() / 64
        n = int(0.9 * LIMIT / per_env)
        env = crash_env.TrainCollisionVectorEnv(num_envs=n)
        env.reset(seed=0)
        size = env.core.snapshot_size()
        assert 0.7 * LIMIT <= size <= LIMIT, size / LIMIT
        del small
        measure(env.core.snapshot)
    """,
    # Restoring: parsing admitted at 16 bytes a value (of a bound on the values).
    "restore": """
        small = crash_env.TrainCollisionVectorEnv(num_envs=64)
        small.reset(seed=0)
        blob = small.core.snapshot()
        values = sum(blob.count(c) for c in (b",", b"[", b":")) + 1  # the core's bound on its values
        n = int(0.9 * LIMIT / (16 * values / 64))
        env = crash_env.TrainCollisionVectorEnv(num_envs=n)
        env.reset(seed=0)
        blob = env.core.snapshot()
        measure(lambda: env.core.restore(blob))
    """,
    # Pickling an env: the snapshot and pickle's stream, admitted as three snapshots.
    "pickle.dumps": """
        small = crash_env.TrainCollisionVectorEnv(num_envs=64)
        small.reset(seed=0)
        n = int(0.9 * LIMIT / (3 * small.core.snapshot_size() / 64))
        env = crash_env.TrainCollisionVectorEnv(num_envs=n)
        env.reset(seed=0)
        measure(lambda: pickle.dumps(env))
    """,
    # The crashworthiness report: its run and its own arrays, admitted as REPORT_COPIES runs.
    "report": f"""
        sc = crash_env.{SC}
        fits = lambda d: REPORT_COPIES * _core.simulation_bytes(sc, d * 1e-2, sc.substep) <= 0.95 * LIMIT
        dur = largest(1, 10**5, fits) * 1e-2
        measure(lambda: report(sc, duration=dur))
    """,
}


def run(code: str, env: dict | None = None, prelude: str = PRELUDE) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", prelude + textwrap.dedent(code)], capture_output=True, text=True,
                          cwd=ROOT, timeout=600, env={**os.environ, **(env or {})})


@pytest.mark.skipif(not Path("/proc/self/clear_refs").exists(), reason="needs Linux's /proc/self/clear_refs")
@pytest.mark.parametrize("call", list(CALLS))
def test_peak_memory_of_a_guarded_call_stays_within_the_limit(call):
    r = run(CALLS[call])
    assert r.returncode == 0, r.stderr[-3000:]
    import json

    growth = json.loads(r.stdout.strip().splitlines()[-1])["growth"]
    print(f"{call}: peak growth {growth / LIMIT:.2f} x the limit")
    assert growth <= 1.2 * LIMIT, f"{call}: grew by {growth / LIMIT:.2f} x the limit"
    assert growth >= 0.3 * LIMIT, f"{call}: grew by only {growth / LIMIT:.2f} x the limit; not a test of it"


ADDRESS_SPACE = """
    import resource
    def vm():
        for line in open("/proc/self/status"):
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    crash_env.set_memory_limit(8 << 30)  # the limit admits it; the system will not
    resource.setrlimit(resource.RLIMIT_AS, (vm() + (256 << 20),) * 2)
    try:
        {call}
    except MemoryError as e:
        print("MemoryError", e)
"""


@pytest.mark.parametrize("call", [
    "crash_env.simulate('en15227-s2-wagon-36', 2000.0, sample_dt=1e-3)",
    "crash_env.TrainCollisionVectorEnv(num_envs=2_000_000)",
])
def test_allocation_refused_by_the_system_is_a_memory_error(call):
    r = run(ADDRESS_SPACE.format(call=call))
    assert r.returncode == 0 and r.stdout.startswith("MemoryError"), (r.returncode, r.stdout, r.stderr[-2000:])


@pytest.mark.parametrize("value", ["abc", "-1", "1e9", "512MiB", "99999999999999999999999", "1", "1048575", "",
                                   " ", "0x10000000", "+1048576", "1048576.0"])
def test_max_bytes_variable_is_parsed_strictly(value):
    code = """
        import warnings
        warnings.simplefilter("error")
        import crash_env
        for call in (crash_env.memory_limit, lambda: crash_env.TrainCollisionEnv(),
                     lambda: crash_env.simulate("default-2v2", 1.0)):
            try:
                call()
            except crash_env.EnvConfigError as e:
                assert e.field == "CRASH_ENV_MAX_BYTES", e.field
                assert "1048576" in str(e) and "2**64" in str(e), str(e)
            else:
                raise AssertionError("accepted")
        crash_env.set_memory_limit(1 << 30)  # a limit set explicitly replaces the variable
        crash_env.TrainCollisionEnv()
        print("refused")
    """
    r = run(code, env={"CRASH_ENV_MAX_BYTES": value}, prelude="")
    assert r.returncode == 0 and r.stdout.strip() == "refused", (r.stdout, r.stderr[-2000:])
    assert r.stderr == "", r.stderr  # no warning, no noise


def test_max_bytes_variable_sets_the_limit():
    code = "import crash_env\nprint(crash_env.memory_limit())"
    for value, want in (("1048576", 1 << 20), (" 536870912 ", 512 << 20), ("18446744073709551615", 2**64 - 1)):
        r = run(code, env={"CRASH_ENV_MAX_BYTES": value}, prelude="")
        assert r.returncode == 0 and int(r.stdout) == want, (value, r.stdout, r.stderr)


def test_restore_refused_by_the_system_is_a_memory_error():
    code = """
        import resource
        def vm():
            for line in open("/proc/self/status"):
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
        env = crash_env.TrainCollisionVectorEnv(num_envs=20000)
        env.reset(seed=0)
        blob = env.core.snapshot()
        need = 16 * (blob.count(b",") + 1)  # what restore admits: 16 bytes a value
        resource.setrlimit(resource.RLIMIT_AS, (vm() + need // 16,) * 2)  # less than parsing takes
        try:
            env.core.restore(blob)
        except MemoryError as e:
            print("MemoryError", e)
    """
    r = run(code)
    assert r.returncode == 0 and r.stdout.startswith("MemoryError"), (r.returncode, r.stdout, r.stderr[-2000:])
