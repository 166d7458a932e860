"""The ``rgb_array`` frame: the stroke gauges draw compression only (an open gap before contact
is an empty gauge, not one past its end stop) and the time bar spans the episode's time limit."""

from __future__ import annotations

import numpy as np
import pytest

import crash_env
from crash_env.render import GAUGE_PX, WIDTH, Renderer, gauge_fraction

RED, BLUE = (200, 30, 30), (40, 90, 200)
GAUGES = slice(140, 182)  # the gauges' rows


def _count(img: np.ndarray, colour: tuple[int, int, int]) -> int:
    return int(np.all(img[GAUGES] == np.array(colour, dtype=np.uint8), axis=-1).sum())


def test_gauge_fraction_is_compression_over_stroke():
    assert gauge_fraction(-12.0, 1.0) == 0.0  # a contact 12 m open
    assert gauge_fraction(-0.05, 0.1) == 0.0  # a coupler in tension
    assert gauge_fraction(0.25, 1.0) == 0.25
    assert gauge_fraction(1.1, 1.0) == pytest.approx(1.1)  # past the end stop
    assert gauge_fraction(0.5, float("inf")) == 0.0  # unlimited stroke: no gauge


@pytest.mark.parametrize("gap_m", [0.5, 12.0])
def test_open_gap_draws_an_empty_gauge(gap_m):
    """Before contact every gauge is empty: the contact's deflection is minus the gap (12 m is
    twelve strokes of its 1 m absorber), the couplers are at rest length."""
    env = crash_env.TrainCollisionEnv(action_mode="braking", render_mode="rgb_array")
    env.reset(seed=0, options={"gap_m": gap_m})
    assert env.state()["deflection"][1] == pytest.approx(-gap_m)
    img = env.render()
    assert _count(img, RED) == 0 and _count(img, BLUE) == 0


def test_gauge_turns_red_past_the_end_stop_only():
    env = crash_env.TrainCollisionEnv(scenario="single-1v1", render_mode="rgb_array")
    r = Renderer(env.scenario, env.core.max_time)
    env.reset(seed=0)
    state, info = env.state(), env.core.info(0)
    stroke = env.scenario.strokes[0]
    half = r.frame({**state, "deflection": [0.5 * stroke]}, info)
    assert _count(half, RED) == 0 and _count(half, BLUE) == 8 * (GAUGE_PX // 2)
    past = r.frame({**state, "deflection": [1.1 * stroke]}, info)
    assert _count(past, BLUE) == 0 and _count(past, RED) > 0


@pytest.mark.parametrize("max_time", [0.8, 3.0])
def test_time_bar_spans_the_time_limit(max_time):
    env = crash_env.TrainCollisionEnv(max_time=max_time, render_mode="rgb_array")
    env.reset(seed=0)
    state, info = env.state(), env.core.info(0)
    r = Renderer(env.scenario, env.core.max_time)
    full = WIDTH - 20

    def bar(t: float) -> int:
        return int((r.frame({**state, "time": t}, info)[42] == 120).all(axis=-1).sum())

    assert bar(0.0) == 0
    assert bar(0.5 * max_time) == full // 2
    assert bar(max_time) == full
    # The env's own renderer uses the env's limit.
    env.render()
    assert env._renderer.max_time == max_time
