"""crash_env.crashworthiness: energies add up on the crush presets, the mean-deceleration
definition on a hand-made constant-force crush, the 5 g verdict, Markdown and the CLI."""

from __future__ import annotations

import numpy as np
import pytest

import crash_env
from crash_env.crashworthiness import LIMIT_G, main, report

PRESETS = ["en15227-identical-36", "en15227-wagon-36", "en15227-obstacle-110", "en15227-semiactive-36",
           "peer-c1-wall", "peer-ice1-wall"]

M, H, F = 1e3, 1e-4, 1e4  # kg, s, N: F/m = 10 m/s^2


def constant_force_wall(force: float = F, speed_kmh: float = 36.0, mu: float = 0.0) -> dict:
    """One carriage into a barrier through a constant-force crush element. Its unloading
    stiffness 2m/h^2 releases the elastic deflection F/k_u within one substep, so the force is F
    in every substep of the impact and the mean deceleration over it is exactly F/m."""
    return {
        "name": "constant-force-wall",
        "trains": [{"speed_kmh": speed_kmh, "carriages": [{"mass": M}]}],
        "barrier": {"crush": {"curve": [[0.0, force], [10.0, force]], "unloading_stiffness": 2 * M / H**2}},
        "resistance": {"mu_s": mu, "mu_k": mu},
        "substep": H,
    }


@pytest.fixture(scope="module", params=PRESETS)
def preset_report(request):
    return request.param, report(request.param)


def test_every_preset_runs_and_the_impact_ends(preset_report):
    name, r = preset_report
    sc = crash_env.Scenario.preset(name)
    assert r.scenario == name and r.impact_ended
    assert len(r.carriages) == sc.n_carriages and len(r.elements) == sc.n_interfaces
    assert 0.0 <= r.t0 < r.t1 <= r.duration
    assert all(c.peak_decel_g >= abs(c.mean_decel_g) for c in r.carriages)


def test_energies_add_up(preset_report):
    # absorbed per element + friction + brakes + remaining kinetic = initial (the ledger's).
    _, r = preset_report
    assert abs(r.energy_check()) < 1e-4
    # The per-element plastic parts add up to the ledger's plastic term.
    plastic = sum(el.plastic for el in r.elements)
    assert plastic == pytest.approx(r.energy["plastic"], rel=1e-4, abs=1.0)
    for el in r.elements:
        assert el.absorbed >= -1e-6 * r.energy["initial"]
        assert el.plastic <= el.absorbed + 1e-6 * r.energy["initial"]
        if el.crush:
            assert 0.0 <= el.final_crush <= el.max_deflection + 1e-12


def test_coarse_sampling_is_close_to_the_ledger():
    r = report("en15227-wagon-36", duration=1.0, sample_dt=1e-3)
    assert abs(r.energy_check()) < 2e-2
    assert sum(el.plastic for el in r.elements) == pytest.approx(r.energy["plastic"], rel=5e-2)


def test_report_of_a_simulation_equals_report_of_the_scenario():
    sim = crash_env.simulate("en15227-wagon-36", duration=1.0, sample_dt=1e-4)
    a, b = report(sim), report("en15227-wagon-36", duration=1.0)
    assert a.to_dict() == b.to_dict()


def test_mean_deceleration_of_a_constant_force_crush_is_f_over_m():
    r = report(constant_force_wall(), duration=1.5)
    c, el = r.carriages[0], r.elements[0]
    v0 = 10.0
    assert r.impact_ended
    assert c.mean_decel_g * r.g == pytest.approx(F / M, rel=1e-9)
    # Definition: speed change over the window / window; the window is the crush phase plus the
    # one-substep release: v0 / (F/m) + h long, starting one substep in (when the gap closes).
    assert c.v_start == v0
    assert (c.v_start - c.v_end) / (r.t1 - r.t0) == pytest.approx(c.mean_decel_g * r.g, rel=1e-12)
    assert r.t0 == pytest.approx(H) and r.t1 - r.t0 == pytest.approx(v0 / (F / M) + H, rel=1e-9)
    # The constant-force element took all the kinetic energy, all of it plastically.
    assert el.absorbed == pytest.approx(0.5 * M * v0**2 - r.energy["kinetic"], rel=1e-9)
    assert el.plastic == pytest.approx(el.absorbed, rel=1e-9)
    assert el.final_crush == pytest.approx(v0**2 / (2 * F / M), rel=1e-3)
    assert c.peak_decel_g * r.g == pytest.approx(F / M, rel=1e-6)


@pytest.mark.parametrize("decel_g, passes", [(4.9, True), (4.99, True), (5.01, False), (12.0, False)])
def test_pass_fail_at_the_limit(decel_g, passes):
    # A constant force of decel_g * g * m: the mean deceleration is exactly that (to rounding),
    # with a speed that the force takes away in a whole number of substeps.
    a = decel_g * 9.81
    kmh = 3.6 * round(10.0 / (H * a)) * H * a
    r = report(constant_force_wall(force=a * M, speed_kmh=kmh), duration=1.0)
    assert r.carriages[0].mean_decel_g == pytest.approx(decel_g, rel=1e-9)
    assert r.carriages[0].passes is passes and r.passes is passes
    assert ("**pass**" in r.to_markdown()) is passes and ("**FAIL**" in r.to_markdown()) is not passes
    # On the limit itself it passes (the criterion is mean <= limit).
    on_limit = report(constant_force_wall(force=a * M, speed_kmh=kmh), duration=1.0,
                      limit_g=r.carriages[0].mean_decel_g)
    assert on_limit.passes is True


def test_overall_verdict_and_assessed_trains():
    r = report("en15227-wagon-36")
    # The wagon (train 1) is listed but not judged; the unit fails at 36 km/h into it.
    wagon = r.carriages[-1]
    assert wagon.train == 1 and not wagon.assessed and wagon.passes is None
    assert not r.passes and r.worst_mean_decel_g > LIMIT_G
    assert r.passes == all(c.passes for c in r.carriages if c.assessed)
    # With a generous limit everything passes; judging the wagon too changes the worst carriage.
    assert report("en15227-wagon-36", limit_g=20.0).passes
    both = report("en15227-wagon-36", assess_trains=[0, 1])
    assert both.carriages[-1].assessed and both.carriages[-1].passes is not None
    # The identical unit is judged on both sides.
    ident = report("en15227-identical-36")
    assert all(c.assessed for c in ident.carriages)


def test_markdown_and_main(capsys):
    assert main(["peer-c1-wall", "--duration", "1.0"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("**peer-c1-wall**") and "| carriage |" in out and "Verdict" in out
    with pytest.raises(SystemExit):
        main(["no-such-preset"])


def test_no_contact_gives_an_empty_window():
    d = constant_force_wall(speed_kmh=0.0)
    r = report(d, duration=0.1)
    assert r.t0 == r.t1 == 0.0 and r.passes
    assert np.all([c.mean_decel_g == 0.0 for c in r.carriages])
