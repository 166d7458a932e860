"""crash_env.crashworthiness: energies add up on the crush presets, the mean-deceleration
definition on a hand-made constant-force crush, the verdict against each scenario's limit, the
absorber table, Markdown and the CLI."""

from __future__ import annotations

import math

import numpy as np
import pytest

import crash_env
from crash_env.crashworthiness import LIMIT_G, SCENARIO_LIMITS_G, main, report

EN15227 = ["en15227-s1-units-36", "en15227-s2-wagon-36", "en15227-s3-obstacle-110"]
PRESETS = [*EN15227, "lumped-unit-semiactive-36", "peer-c1-wall", "peer-ice1-wall"]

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
    # The per-element plastic parts add up to the ledger's plastic term; with absorber paths,
    # their work is the ledger's plastic part plus what they still hold (within its spring term).
    plastic = sum(el.plastic for el in r.elements)
    work = sum(a.work for a in r.absorbers)
    tol = 1e-5 * r.energy["initial"]
    if not r.absorbers:
        # (abs: the elastic structure links' first-order scheme error, a few J in MJ.)
        assert plastic == pytest.approx(r.energy["plastic"], rel=1e-4, abs=tol)
    else:
        assert r.energy["plastic"] - tol <= plastic + work <= r.energy["plastic"] + r.energy["spring"] + tol
    for a in r.absorbers:
        # Its stages' work adds up to its total (to what it released on shearing off).
        assert a.draft_gear + a.tube == pytest.approx(a.work, rel=1e-3, abs=2e-4 * r.energy["initial"])
    for el in r.elements:
        assert el.absorbed >= -1e-6 * r.energy["initial"]
        assert el.plastic <= el.absorbed + 1e-6 * r.energy["initial"]
        if el.crush:
            assert 0.0 <= el.final_crush <= el.max_deflection + 1e-12


def test_coarse_sampling_is_close_to_the_ledger():
    # The crush work is close; a sampled force lags its deflection by a substep, a bias that a
    # coarser sample does not shrink on elements that oscillate elastically (see the docs).
    r = report("lumped-unit-semiactive-36", duration=1.0, sample_dt=1e-3)
    assert sum(el.plastic for el in r.elements) == pytest.approx(r.energy["plastic"], rel=2e-2)
    assert abs(r.energy_check()) < 0.1
    # The absorber stack's energy at the contact too.
    r = report("en15227-s2-wagon-36", duration=1.0, sample_dt=1e-3)
    fine = report("en15227-s2-wagon-36", duration=1.0)
    assert r.elements[-1].kind == "contact"
    assert r.elements[-1].absorbed == pytest.approx(fine.elements[-1].absorbed, rel=5e-2)
    assert abs(r.energy_check()) < 0.1


def test_report_of_a_simulation_equals_report_of_the_scenario():
    sim = crash_env.simulate("en15227-s2-wagon-36", duration=1.0, sample_dt=1e-4)
    a, b = report(sim), report("en15227-s2-wagon-36", duration=1.0)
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
    r = report("en15227-s2-wagon-36")
    # The verdict is per vehicle: the unit's four cars (the cabs of two masses each, their
    # crush-zone masses left out of the survival space), the wagon another.
    assert [v.masses for v in r.vehicles] == [[0, 1], [2], [3], [4, 5], [6]]
    assert [v.survival for v in r.vehicles] == [[1], [2], [3], [4], [6]]
    # The wagon (train 1) is listed but not judged; the unit passes at 36 km/h into it.
    wagon = r.vehicles[-1]
    assert wagon.train == 1 and not wagon.assessed and wagon.passes is None
    assert r.passes and r.worst_mean_decel_g < LIMIT_G
    assert r.passes == all(v.passes for v in r.vehicles if v.assessed)
    # Below its worst vehicle's deceleration it fails; judging the wagon too adds it.
    assert not report("en15227-s2-wagon-36", limit_g=0.5 * r.worst_mean_decel_g).passes
    both = report("en15227-s2-wagon-36", assess_trains=[0, 1])
    assert both.vehicles[-1].assessed and both.vehicles[-1].passes is not None
    # The identical unit is judged on both sides.
    ident = report("en15227-s1-units-36")
    assert all(v.assessed for v in ident.vehicles) and len(ident.vehicles) == 8


def test_each_en15227_preset_is_judged_against_its_own_limit():
    # 5 g in scenarios 1 and 2 (the task's semi-active scenario 1 too), 7.5 g in scenario 3; a
    # scenario of another name: 5 g.
    semi = "en15227-s1-semiactive-36"
    assert SCENARIO_LIMITS_G == {EN15227[0]: 5.0, EN15227[1]: 5.0, EN15227[2]: 7.5, semi: 5.0}
    for name in [*EN15227, semi]:
        r = report(name)
        assert r.limit_g == SCENARIO_LIMITS_G[name] and f"≤ {r.limit_g:g} g" in r.to_markdown()
        assert r.passes and not r.end_stop_contact and not r.absorbers_used_up
    assert report(constant_force_wall(), duration=1.5).limit_g == LIMIT_G
    assert report(EN15227[2], limit_g=1.0).limit_g == 1.0


def test_the_absorber_table_reports_stroke_shear_off_and_energy_per_stage():
    r = report("en15227-s1-units-36")
    coupler, boxes = (a for a in r.absorbers if a.interface == 5)
    # The automatic couplers shear off at 1.4 MN, then the crash boxes engage after their gap.
    assert coupler.sheared_at is not None and coupler.peak_force < 1.4e6
    assert boxes.sheared_at is None and boxes.gap == pytest.approx(0.8) and boxes.used > 0.5
    assert boxes.peak_force == pytest.approx(3.0e6, rel=1e-3)
    for a in r.absorbers:
        assert 0.0 <= a.used < a.stroke and not a.used_up
    md = r.to_markdown()
    assert "| interface | absorber |" in md and "automatic coupler" in md
    assert "Absorbers used up: none" in md and r.to_dict()["absorbers_used_up"] == []
    # One crush stage a path (its tube): no table of stages in series; the tube's stage is the tube.
    assert "stage in series" not in md
    assert [len(a.stages) for a in r.absorbers] == [1] * len(r.absorbers)
    assert boxes.stages[0].used == pytest.approx(boxes.used) and boxes.stages[0].stroke == pytest.approx(3.0)
    # A path shorter than its use is flagged.
    d = constant_force_wall()
    d["barrier"] = {"absorbers": [{"name": "box", "tube": {"curve": [[0.0, F]], "unloading_stiffness": 1e9},
                                   "stroke": 1.0}]}
    d["substep"] = 1e-5  # the solid block's rebound (k = 1e9 N/m on 1 t) resolved to 1e-3
    short = report(d, duration=1.5)
    (box,) = short.absorbers
    assert box.used_up and short.absorbers_used_up == [0] and "Absorbers used up: **yes**" in short.to_markdown()
    # Used up, it is a solid block: it keeps F times its stroke, all in its tube, and gives the
    # rest back elastically (the mass rebounds with it).
    e_solid = 0.5 * M * 10.0**2 - F * 1.0
    assert box.stroke == 1.0 and box.used == pytest.approx(1.0 + math.sqrt(2 * e_solid / 1e9), rel=1e-3)
    assert box.work == pytest.approx(F * 1.0, rel=1e-3)
    assert box.tube == pytest.approx(box.work, rel=1e-3) and box.draft_gear == 0.0
    assert short.energy["kinetic"] == pytest.approx(e_solid, rel=1e-3)


def test_stages_in_series_crush_weakest_first_and_report_the_path_stroke():
    # A draft gear (0.1 m), then two constant-force stages listed strong first: 2F over 2 m and F
    # over 1 m; 50 kJ into them. The weaker takes its full metre (F * 1 m = 10 kJ), the stronger
    # the rest at 2F: 2 m of use at most, well inside the stages' 3 m.
    d = constant_force_wall()
    dg = {"stiffness": 1e5, "stroke": 0.1}
    stages = [{"name": "crumple zone", "crush": {"curve": [[0.0, 2 * F]], "unloading_stiffness": 1e9}, "stroke": 2.0},
              {"name": "crash boxes", "crush": {"curve": [[0.0, F]], "unloading_stiffness": 1e9}, "stroke": 1.0}]
    d["barrier"] = {"absorbers": [{"name": "series", "draft_gear": dg, "stages": stages}]}
    sc = crash_env.Scenario.from_dict(d)
    assert crash_env.Scenario.from_dict(sc.to_dict()) == sc
    assert [st["name"] for st in sc.to_dict()["barrier"]["absorbers"][0]["stages"]] == ["crumple zone", "crash boxes"]
    assert sc.absorber_strokes == [pytest.approx(3.1)]
    r = report(sc, duration=1.5)
    (a,) = r.absorbers
    e0, e_dg = 0.5 * M * 10.0**2, 0.5 * 1e5 * 0.1**2
    x2 = (e0 - e_dg - F * 1.0) / (2 * F)
    assert a.stroke == pytest.approx(3.1) and not a.used_up
    assert a.used == pytest.approx(0.1 + 1.0 + x2, rel=1e-3) and a.peak_force == pytest.approx(2 * F, rel=1e-3)
    # The draft gear gives back what it held (the mass rebounds with it), the stages keep theirs.
    assert a.work == pytest.approx(e0 - e_dg, rel=1e-4) and a.tube == pytest.approx(e0 - e_dg, rel=1e-4)
    assert abs(a.draft_gear) < 1e-3 * e_dg
    # Stage by stage: the crash boxes their full metre at F, the crumple zone x2 at 2F.
    zone, boxes = a.stages
    assert (zone.name, zone.stroke, boxes.name, boxes.stroke) == ("crumple zone", 2.0, "crash boxes", 1.0)
    assert boxes.used == pytest.approx(1.0, abs=1e-4) and boxes.work == pytest.approx(F * 1.0, rel=1e-3)
    assert zone.used == pytest.approx(x2, rel=1e-3) and zone.work == pytest.approx(2 * F * x2, rel=1e-3)
    md = r.to_markdown()
    assert "| stage in series |" in md and "| 0: series | 1: crash boxes | 1.000 |" in md


def two_mass_vehicle(crush_zone: list[int]) -> dict:
    """A 2-mass vehicle (front mass 1/4 of the total) joined by a stiff bilateral spring, into a
    barrier through a constant-force crush element; no friction."""
    d = constant_force_wall()
    d["trains"][0]["carriages"] = [{"mass": 3 * M}, {"mass": M}]
    d["trains"][0]["vehicles"] = [{"masses": 2, "structure": {"stiffness": 1e8}, "crush_zone": crush_zone}]
    return d


@pytest.mark.parametrize("crush_zone", [[], [1]])
def test_survival_space_deceleration_is_the_centre_of_mass_one(crush_zone):
    r = report(two_mass_vehicle(crush_zone), duration=1.0)
    (veh,) = r.vehicles
    sim = crash_env.simulate(two_mass_vehicle(crush_zone), duration=1.0, sample_dt=H)
    k0, k1 = int(round(r.t0 / H)), int(round(r.t1 / H))
    surv = [0] if crush_zone else [0, 1]
    m = np.array([3 * M, M])[surv]
    v_cm = sim.v[:, surv] @ m / m.sum()
    assert veh.survival == surv and veh.mass == pytest.approx(m.sum())
    assert veh.mean_decel_g * r.g == pytest.approx((v_cm[k0] - v_cm[k1]) / (r.t1 - r.t0), rel=1e-12)
    if not crush_zone:
        # Without friction the vehicle's momentum changes only by the barrier's impulse: the
        # centre-of-mass deceleration is that impulse over the total mass and the window.
        impulse = float(np.sum(sim.force[k0 + 1:k1 + 1, -1]) * H)
        assert veh.mean_decel_g * r.g * (r.t1 - r.t0) * 4 * M == pytest.approx(impulse, rel=1e-9)
        assert veh.mean_decel_g * r.g == pytest.approx(F / (4 * M), rel=1e-3)
    # The structure is a structure link, within its elastic range (a spring: unlimited).
    assert r.elements[0].kind == "structure" and not r.elements[0].beyond_elastic


def test_structure_beyond_its_elastic_range_is_flagged():
    # The peer's ice1 car crushes its structure (as the peer's does): flagged; the EN 15227
    # unit's cab structures stay elastic.
    ice1 = report("peer-ice1-wall")
    flagged = [el.interface for el in ice1.elements if el.beyond_elastic]
    assert flagged and all(ice1.elements[j].kind == "structure" for j in flagged)
    assert "beyond elastic range" in ice1.to_markdown()
    ident = report("en15227-s1-units-36")
    assert not any(el.beyond_elastic for el in ident.elements)
    assert all(el.elastic_range == pytest.approx(0.01) for el in ident.elements if el.kind == "structure")


def test_markdown_and_main(capsys):
    assert main(["peer-c1-wall", "--duration", "1.0"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("**peer-c1-wall**") and "| vehicle |" in out and "| mass |" in out and "Verdict" in out
    with pytest.raises(SystemExit):
        main(["no-such-preset"])


def test_no_contact_gives_an_empty_window():
    d = constant_force_wall(speed_kmh=0.0)
    r = report(d, duration=0.1)
    assert r.t0 == r.t1 == 0.0 and r.passes
    assert np.all([c.mean_decel_g == 0.0 for c in r.carriages])
    assert np.all([v.mean_decel_g == 0.0 for v in r.vehicles])


def test_cfc_filter_gain_and_phase():
    from crash_env.crashworthiness import cfc_filter

    dt = 1e-4
    t = np.arange(0.0, 0.4, dt)
    # A constant passes unchanged.
    assert np.allclose(cfc_filter(np.full((len(t), 2), 3.5), dt), 3.5, rtol=0, atol=1e-12)
    # -3 dB at 1.6667 * CFC (100 Hz for CFC 60): the two passes give |H|^2 of the Butterworth,
    # 1 / (1 + (f / (2.0775 CFC))^4); and no phase shift.
    mid = slice(len(t) // 4, 3 * len(t) // 4)
    for f in (20.0, 100.0, 300.0):
        x = np.sin(2 * np.pi * f * t)
        y = cfc_filter(x, dt, 60.0)
        want = 1.0 / (1.0 + (f / (2.0775 * 60.0)) ** 4)
        gain = np.max(np.abs(y[mid])) / np.max(np.abs(x[mid]))
        assert gain == pytest.approx(want, rel=1e-2), f
        # Zero phase: the filtered sine is the input scaled (its least-squares fit has no cosine).
        c = np.cos(2 * np.pi * f * t)
        assert abs(np.dot(y[mid], c[mid]) / np.dot(c[mid], c[mid])) < 1e-3 * max(want, 1e-2)
    assert 1.0 / (1.0 + (100.0 / (2.0775 * 60.0)) ** 4) == pytest.approx(0.5 ** 0.5, rel=2e-3)
    with pytest.raises(ValueError, match="cfc"):
        cfc_filter(t, dt, 0.0)
    with pytest.raises(ValueError, match="cfc"):
        cfc_filter(t, 5e-3, 60.0)


def test_report_with_cfc_60_lowers_the_peaks_not_the_means():
    raw, filt = report("en15227-s2-wagon-36"), report("en15227-s2-wagon-36", cfc=60)
    assert filt.cfc == 60.0 and "CFC 60" in filt.to_markdown()
    for a, b in zip(raw.vehicles + raw.carriages, filt.vehicles + filt.carriages, strict=True):
        # (A plateau can come out a little higher: the filter's step response overshoots.)
        assert b.peak_decel_g <= 1.1 * a.peak_decel_g and b.mean_decel_g == a.mean_decel_g
    # The lumped masses' structure-borne spikes are what the filter takes out.
    assert max(c.peak_decel_g for c in filt.carriages) < 0.85 * max(c.peak_decel_g for c in raw.carriages)


def test_a_vehicle_without_tension_is_a_value_error_naming_the_field():
    d = two_mass_vehicle([])
    d["trains"][0]["vehicles"][0]["structure"] = {"crush": {"curve": [[0.0, 0.0], [0.08, 1e7]],
                                                            "unloading_stiffness": 1.25e8}}
    with pytest.raises(ValueError, match=r"trains\[0\]\.vehicles\[0\]\.structure.*carry tension"):
        crash_env.Scenario.from_dict(d)
    # The same crush element made bilateral is a structure; masses that do not add up are not.
    d["trains"][0]["vehicles"][0]["structure"]["crush"]["tension_force"] = 1e7
    crash_env.Scenario.from_dict(d)
    d["trains"][0]["vehicles"][0]["masses"] = 3
    with pytest.raises(ValueError, match=r"trains\[0\]\.vehicles"):
        crash_env.Scenario.from_dict(d)


def test_end_stop_contact_and_stroke_margin_are_reported():
    r = report("lumped-unit-semiactive-36")
    # Its front absorbers run out of stroke (0.950 m): the end stop engages at the contact.
    assert r.end_stop_contact == [6] and r.to_dict()["end_stop_contact"] == [6]
    md = r.to_markdown()
    assert "End-stop contact: **yes**, at interface 6" in md and "| margin (m) |" in md
    el = r.elements[6]
    assert f"| {el.stroke - el.max_deflection:.4f} |" in md and el.stroke - el.max_deflection < 0
    assert "End-stop contact: none" in report(constant_force_wall(), duration=1.5).to_markdown()


@pytest.mark.parametrize("absorber, field, allowed", [
    ({"draft_gear": {"stiffness": 1e7, "stroke": 0.1, "friction": 1.2}}, "absorbers[0].draft_gear.friction",
     "<= 0.999"),
    ({"tube": {"curve": [[0.0, 1e6]], "unloading_stiffness": 1e9}, "gap": -0.1}, "absorbers[0].gap", ">= 0"),
    ({"tube": {"curve": [[0.0, 1e6]], "unloading_stiffness": 1e9}, "shear_off": -1.0}, "absorbers[0].shear_off",
     "> 0"),
    ({}, "absorbers[0]", "a draft_gear, a tube or stages"),
    ({"stages": [{"crush": {"curve": [[0.0, 1e6]], "unloading_stiffness": 1e9}, "stroke": 0.0}]},
     "absorbers[0].stages[0].stroke", "> 0"),
    ({"stages": [{"crush": {"curve": [[0.0, 1e6]], "unloading_stiffness": 1e9}, "stroke": 0.2}], "stroke": 0.5},
     "absorbers[0].stroke", "omit it with stages"),
    ({"stages": [{"crush": {"curve": [[0.0, 1e6]], "unloading_stiffness": 1e9}}]}, "stroke", "missing"),
    ({"draft_gear": {"stiffness": 1e7, "stroke": 0.1, "bilateral": True}}, "barrier.absorbers[0].draft_gear.bilateral",
     "never pulls"),
])
def test_a_bad_absorber_is_a_value_error_naming_the_field_and_range(absorber, field, allowed):
    d = constant_force_wall()
    d["barrier"] = {"absorbers": [absorber]}
    with pytest.raises(ValueError, match=r"barrier\.absorbers") as ei:
        crash_env.Scenario.from_dict(d)
    assert field in str(ei.value) and allowed in str(ei.value)


def test_the_absorber_example_of_the_scenario_page_runs():
    import re
    from pathlib import Path

    page = (Path(__file__).resolve().parents[1] / "docs" / "scenarios.md").read_text(encoding="utf-8")
    (doc,) = [b for b in re.findall(r"```toml\n(.*?)```", page, flags=re.S) if "[[barrier.absorbers]]" in b]
    r = report(crash_env.Scenario.from_toml(doc))
    coupler, boxes = r.absorbers
    # 1.39 MJ: the coupler takes some and shears off, the crash boxes most of the rest, friction
    # (the default μk) a little, and what is left rebounds.
    assert coupler.name == "coupler" and coupler.sheared_at is not None
    assert boxes.used < boxes.stroke and not r.end_stop_contact and not r.absorbers_used_up
    # The crash boxes (1.5 MN over 0.4 m) crush first, then the crumple zone at 3 MN.
    assert boxes.stroke == pytest.approx(0.8) and boxes.used > 0.4
    assert boxes.peak_force == pytest.approx(3e6, rel=1e-3)
    e = r.energy
    assert e["initial"] == pytest.approx(0.5 * 40000 * (30 / 3.6) ** 2, rel=1e-12)
    assert coupler.work + boxes.work + e["friction"] + e["kinetic"] == pytest.approx(e["initial"], rel=1e-6)
    assert boxes.work > coupler.work > 0.1e6
