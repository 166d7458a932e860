"""Ctrl-C reaches long native work: a SIGINT sent from outside during a long ``simulate()`` or a
long batch ``step()`` raises ``KeyboardInterrupt`` in the calling thread, and the env is left
clearly invalidated (it must be reset) rather than half-stepped. Each probe runs in its own
process, so a hang or a crash fails the test instead of the run, with SIGINT at its default
disposition whatever the test run inherited."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

PROBES = {
    "simulate": """
import crash_env
sc = crash_env.Scenario.preset("realistic").replace({"substep": 1e-6})
print("ready", flush=True)
try:
    crash_env.simulate(sc, 1e3, sample_dt=1e-3)
    print("finished")
except KeyboardInterrupt:
    print("interrupted")
""",
    "step": """
import numpy as np
import crash_env
env = crash_env.TrainCollisionVectorEnv(num_envs=4096, scenario=crash_env.Scenario.preset("realistic").replace({"substep": 1e-7}), control_dt=0.1, max_time=10.0)
env.reset(seed=0)
print("ready", flush=True)
try:
    env.step(np.zeros((4096, env.core.act_dim), np.float32))
    print("finished")
except KeyboardInterrupt:
    try:
        env.step(np.zeros((4096, env.core.act_dim), np.float32))
    except crash_env.StateError as e:
        assert "interrupted" in str(e), e
        env.reset(seed=0)
        print("interrupted")
""",
}


def _sigint_default() -> None:
    """In the child: SIGINT as a terminal gives it. A process started in the background (``cmd &``)
    inherits SIGINT ignored, and Python then installs no Ctrl-C handler at all."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.slow
@pytest.mark.parametrize("probe", sorted(PROBES))
def test_sigint_interrupts_long_native_work(probe):
    p = subprocess.Popen([sys.executable, "-c", PROBES[probe]], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=_sigint_default)
    try:
        assert p.stdout.readline().strip() == "ready"
        time.sleep(0.5)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=120)
    finally:
        p.kill()
    assert p.returncode == 0, err
    assert out.strip() == "interrupted", (out, err)
