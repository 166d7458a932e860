"""What the fuzz tests share: the profile (``CRASH_ENV_FUZZ=long`` for the long run) and drawing a
batch of cases from a Hypothesis strategy up front, to run them in a probe process."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

PROFILE = os.environ.get("CRASH_ENV_FUZZ", "short")
LONG = PROFILE == "long"


def collect(strategy: st.SearchStrategy, n: int) -> list:
    """``n`` cases drawn by Hypothesis (derandomized in the short profile)."""
    cases: list = []

    @settings(max_examples=n, deadline=None, derandomize=not LONG, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(strategy)
    def gather(case):
        cases.append(case)

    gather()
    return cases
