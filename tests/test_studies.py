"""Study configs, case building, calibration logic and the report's judges (no 3-D solves)."""
import math
from pathlib import Path

import numpy as np
import pytest

from twistopt.config import ConfigError, load_config
from twistopt.models.full3d import actuator_topology, spec_from_config
from twistopt.studies import calibration, report
from twistopt.studies.runner import STUDIES, STUDY_DIR, load_study, polygon_edge_for_area


def test_every_study_config_parses_and_builds_its_cases():
    files = sorted(p.stem.replace("_", "-") for p in STUDY_DIR.glob("*.toml"))
    assert files == sorted(STUDIES)
    for name in STUDIES:
        study = load_study(name, overrides=["mesh.refinement=1"])
        assert len(study.cases) >= 2 and len({c.label for c in study.cases}) == len(study.cases)
        section, key = study.parameter.split(".")
        for case in study.cases:
            spec = spec_from_config(case.config)
            spec.design                                   # validates the geometry
            top = actuator_topology(spec)
            assert int(top.n) == case.config.geometry.polygon
            got = getattr(getattr(case.config, section), key)
            assert got == (None if case.value == "free" else pytest.approx(case.value))
            assert case.config.mesh.refinement == 1


def test_cross_section_cases_have_equal_core_area():
    study = load_study("cross-section")
    areas = [c.config.geometry.polygon * c.config.geometry.edge_um ** 2 / (4 * math.tan(math.pi / c.config.geometry.polygon))
             for c in study.cases]
    np.testing.assert_allclose(areas, 322.0 ** 2, rtol=1e-12)
    assert [c.config.geometry.polygon for c in study.cases] == [3, 4, 5, 6]


def test_polygon_edge_closed_forms_and_bad_input():
    assert polygon_edge_for_area(4, 9.0) == pytest.approx(3.0)
    assert polygon_edge_for_area(3, math.sqrt(3) / 4) == pytest.approx(1.0)      # unit equilateral triangle
    assert polygon_edge_for_area(6, 1.5 * math.sqrt(3)) == pytest.approx(1.0)    # unit regular hexagon
    with pytest.raises(ValueError, match="n = 2"):
        polygon_edge_for_area(2, 1.0)
    with pytest.raises(ValueError, match="area"):
        polygon_edge_for_area(4, -1.0)


def test_overrides_reach_the_study_table_and_every_case():
    study = load_study("environment", overrides=["study.values=[2.0, 11.0]", "load.T_end_K=300"])
    assert [c.value for c in study.cases] == [2.0, 11.0]
    assert all(c.config.load.T_end_K == 300.0 for c in study.cases)
    assert [c.config.load.ph for c in study.cases] == [2.0, 11.0]
    assert study.snapshots_K == (300.0,)          # the config's 306, 310, 320 K lie past the shortened ramp
    blocked = load_study("blocked-end")
    assert [c.config.load.block_at_rad for c in blocked.cases] == [None, pytest.approx(math.pi / 2)]


@pytest.mark.parametrize("overrides, match", [
    (["study.values=[]"], "at least one"),
    (["geometry.polygon=9"], "geometry.polygon"),
    (["study.bogus=1"], "bogus"),
])
def test_bad_study_input_names_the_key(overrides, match):
    with pytest.raises(ConfigError, match=match):
        load_study("cross-section", overrides=overrides)


def test_a_snapshot_outside_the_ramp_asked_for_is_refused():
    with pytest.raises(ConfigError, match=r"study.snapshots_K = 1000 is out of range \(allowed: within every "
                                          r"case's ramp, 290 .. 320 K\)"):
        load_study("size", overrides=["study.snapshots_K=[300.0, 1000.0]"])
    with pytest.raises(ConfigError, match="must be a list of temperatures"):
        load_study("size", overrides=['study.snapshots_K=["a"]'])
    assert load_study("size", overrides=["study.snapshots_K=[290.0, 320.0]"]).snapshots_K == (290.0, 320.0)


def test_unknown_study_name():
    with pytest.raises(ConfigError, match="not a study"):
        load_study("nonsense")


def _fake_twist(slope_point=0.3):
    """max twist(x) = 4 + 2 tanh(x - 0.3): smooth, increasing, root known in closed form."""
    def evaluate(cfg, ratio, progress=None):
        x = math.log(ratio)
        return dict(shear_ratio=ratio, log_shear_ratio=x, max_twist_rad=4.0 + 2.0 * math.tanh(x - slope_point),
                    T_at_max_K=320.0, final_twist_rad=0.0, runtime_s=0.0, dofs=1, elements=1, snaps=[], steps=1)
    return evaluate


def test_calibration_finds_the_root_of_a_known_curve():
    cfg = load_config()
    target = 4.837
    x_star = 0.3 + math.atanh((target - 4.0) / 2.0)
    res = calibration.calibrate(cfg, target=target, rtol=1e-6, max_evaluations=12, evaluate=_fake_twist())
    assert res["converged"]
    assert math.log(res["elastomer_shear_ratio"]) == pytest.approx(x_star, abs=1e-5)
    exact_slope = 2.0 / math.cosh(x_star - 0.3) ** 2
    assert res["sensitivity_rad_per_log_ratio"] == pytest.approx(exact_slope, rel=1e-2)
    # resuming from the recorded evaluations repeats none of them
    calls = []
    ev = _fake_twist()
    again = calibration.calibrate(cfg, target=target, rtol=1e-6, max_evaluations=12,
                                  evaluate=lambda c, r, p=None: calls.append(r) or ev(c, r),
                                  previous=res["evaluations"])
    assert calls == [] and again["elastomer_shear_ratio"] == pytest.approx(res["elastomer_shear_ratio"])


def test_calibration_first_step_softens_an_elastomer_that_twists_too_little():
    """The measured twist falls as mu_e/NkT rises, so a too-small twist first tries a softer elastomer."""
    def falling(cfg, ratio, progress=None):
        return dict(_fake_twist()(cfg, 1.0 / ratio), shear_ratio=ratio, log_shear_ratio=math.log(ratio))
    cfg = load_config()
    for target, softer in ((5.9, True), (2.1, False)):
        res = calibration.calibrate(cfg, target=target, rtol=1e-6, max_evaluations=2, evaluate=falling)
        first, second = (e["shear_ratio"] for e in res["evaluations"])
        assert (second < first) == softer
        assert abs(res["evaluations"][1]["residual_rad"]) < abs(res["evaluations"][0]["residual_rad"])


def test_calibration_on_a_non_monotone_curve_never_repeats_a_ratio():
    """The graded level-1 mesh's twist against mu_e/NkT (`twistopt calibrate --set mesh.grading=3`):
    3.59 rad at 0.9658, 2.58 at 1.240, 5.85 at 0.7089, 3.38 at 0.8142, so the root lies in
    (0.7089, 0.8142), not next to the start.  A piecewise-linear curve through those points: the
    search must bracket between neighbours, converge, and evaluate no ratio twice."""
    xs = [math.log(r) for r in (0.7089, 0.8142, 0.9658, 1.2401)]
    ts = [5.85, 3.38, 3.59, 2.58]

    def evaluate(cfg, ratio, progress=None):
        x = math.log(ratio)
        return dict(shear_ratio=ratio, log_shear_ratio=x, max_twist_rad=float(np.interp(x, xs, ts)),
                    T_at_max_K=320.0, final_twist_rad=0.0, runtime_s=0.0, dofs=1, elements=1, snaps=[], steps=1)

    res = calibration.calibrate(load_config(), target=4.837, rtol=1e-4, max_evaluations=20, evaluate=evaluate)
    ratios = [round(e["log_shear_ratio"], 12) for e in res["evaluations"]]
    assert len(set(ratios)) == len(ratios)
    assert res["converged"]
    assert xs[0] < math.log(res["elastomer_shear_ratio"]) < xs[1]
    assert float(np.interp(math.log(res["elastomer_shear_ratio"]), xs, ts)) == pytest.approx(4.837, rel=1e-4)


def test_calibration_says_when_the_target_lies_in_a_jump():
    """Measured on the graded level-1 mesh: the max twist jumps from 5.81 to 3.47 rad between
    mu_e/NkT = 0.7219 and 0.7232.  A step curve with that jump: no convergence, and the result names it."""
    def evaluate(cfg, ratio, progress=None):
        twist = 5.81 if ratio < 0.7225 else 3.47
        return dict(shear_ratio=ratio, log_shear_ratio=math.log(ratio), max_twist_rad=twist - 0.3 * math.log(ratio),
                    T_at_max_K=320.0, final_twist_rad=0.0, runtime_s=0.0, dofs=1, elements=1, snaps=[], steps=1)

    res = calibration.calibrate(load_config(), target=4.837, rtol=2e-3, max_evaluations=30, evaluate=evaluate)
    assert not res["converged"]
    jump = res["jump"]
    assert jump is not None and jump["ratios"][0] < 0.7225 < jump["ratios"][1]
    assert jump["twists_rad"][0] > 4.837 > jump["twists_rad"][1] and "change of branch" in jump["message"]
    # a smooth curve that simply ran out of evaluations is not a jump
    short = calibration.calibrate(load_config(), target=4.837, rtol=1e-12, max_evaluations=3, evaluate=_fake_twist())
    assert short["jump"] is None


#: `twistopt calibrate --set mesh.refinement=2` (2026-12-21): (mu_e/NkT, max twist [rad]) in the order evaluated.
REFINEMENT2_EVALUATIONS = [
    (0.9674, 3.3801814480611605),
    (0.7534118775432771, 5.840829104473667),
    (0.834306100764264, 5.301623095136384),
    (0.8647072552122529, 5.0237376534652105),
    (0.8758031514430464, 4.937958865933401),
    (0.8845582992163932, 4.670069863368399),
    (0.87909246724503, 4.734025928282018),
    (0.8774300161282104, 4.925459786900769),
]


def test_calibration_inside_a_small_jump_interpolates_in_the_bracket():
    """The measured refinement-2 curve: smooth secants -5 .. -8 rad per log ratio, then 0.19 rad (4 %
    of the target) between 0.8774 and 0.8791.  Replayed from its records, the search names that jump
    and puts the value inside it; the secant of the two closest evaluations (0.8774, 0.8758: one side
    of the jump) extrapolated to 0.889, where the twist is 4.67 rad."""
    previous = [dict(shear_ratio=r, log_shear_ratio=math.log(r), max_twist_rad=t, T_at_max_K=320.0,
                     final_twist_rad=t, runtime_s=0.0, dofs=9660, elements=2560, snaps=[], steps=1)
                for r, t in REFINEMENT2_EVALUATIONS]

    def must_not_run(cfg, ratio, progress=None):
        raise AssertionError(f"evaluated {ratio}: every ratio is in the records")

    cfg = load_config(None, ["material.elastomer_shear_ratio=0.9674"])
    res = calibration.calibrate(cfg, target=4.837, rtol=2e-3, max_evaluations=8, evaluate=must_not_run,
                                previous=previous)
    assert [e["shear_ratio"] for e in res["evaluations"]] == [r for r, _ in REFINEMENT2_EVALUATIONS]
    assert not res["converged"]
    assert REFINEMENT2_EVALUATIONS[7][0] < res["elastomer_shear_ratio"] < REFINEMENT2_EVALUATIONS[6][0]
    assert res["jump"] is not None and res["jump"]["ratios"] == [REFINEMENT2_EVALUATIONS[7][0], REFINEMENT2_EVALUATIONS[6][0]]
    assert -8.0 < res["sensitivity_rad_per_log_ratio"] < -5.0        # the smooth branch's slope


def test_calibration_out_of_budget_reports_not_converged():
    res = calibration.calibrate(load_config(), target=4.837, rtol=1e-12, max_evaluations=3, evaluate=_fake_twist())
    assert not res["converged"] and len(res["evaluations"]) == 3
    with pytest.raises(ValueError, match="target"):
        calibration.calibrate(load_config(), target=-1.0, evaluate=_fake_twist())


def _rows(values, twists, moments, T=None):
    T = np.linspace(290, 320, 31) if T is None else T
    return dict(complete=True, planned=len(values), rows=[
        dict(case=str(v), value=str(v), max_twist_rad=t, max_strip_moment_Nm=m, max_reaction_moment_Nm=0.0,
             T=T, twist=t * np.clip((T - 300.0) / 10.0, 0, 1), moment=np.zeros_like(T))
        for v, t, m in zip(values, twists, moments)])


def test_report_judges_follow_the_stated_trends():
    assert report.judge_shape(_rows([3, 4, 5, 6], [1.0, 5.0, 3.0, 2.0], [1, 1, 1, 1]))[0] == "agree"
    assert report.judge_shape(_rows([3, 4, 5, 6], [6.0, 5.0, 3.0, 2.0], [1, 1, 1, 1]))[0] == "disagree"
    assert "3: 0 (untwisted), 4: 5" in report.judge_shape(_rows([3, 4], [1e-67, 5.0], [1, 1]))[1]
    assert report.judge_size(_rows([100, 200], [5.0, 3.0], [1e-10, 8e-10]))[0] == "agree"
    assert report.judge_size(_rows([100, 200], [3.0, 5.0], [1e-10, 8e-10]))[0] == "disagree"
    assert report.judge_length(_rows([0.5, 1.0, 2.0], [1.0, 2.0, 4.0], [1.0, 1.0, 1.05]))[0] == "agree"
    assert report.judge_length(_rows([0.5, 1.0, 2.0], [1.0, 1.0, 1.0], [1.0, 1.0, 1.0]))[0] == "disagree"
    verdict, evidence = report.judge_length(_rows([0.5, 1.0, 2.0], [3.5, 5.0, 8.0], [1.0, 1.0, 1.0]))
    assert verdict == "disagree" and "twist = 2 rad + 3 rad/mm x L (largest residual 0 %" in evidence
    T = np.linspace(290, 320, 31)
    assert report.onset_temperature(T, np.clip(T - 300.0, 0, None)) == pytest.approx(302.0)  # 10 % of 20
    assert report.steepest_temperature(T, np.where(T > 305.0, 1.0, 0.0)) == pytest.approx(305.5)


def test_transition_is_judged_on_the_base_ph_runs():
    T = np.linspace(290, 320, 31)

    def run(ph, jump):
        return dict(ph=ph, T=T, twist=np.where(T > jump, 1.0, 0.0))

    # pH 9 jumps later (the paper's own pH finding): it is reported, not judged
    verdict, evidence = report.judge_transition([run(2.0, 305.0), run(2.0, 307.0), run(9.0, 314.0)])
    assert verdict == "agree" and "305.5-307.5 K over the 2 runs at pH 2" in evidence and "305.5-314.5 K" in evidence
    assert report.judge_transition([run(2.0, 312.0), run(9.0, 305.0)])[0] == "disagree"
    assert report.judge_transition([run(9.0, 305.0)]) is None


def test_report_without_results_says_not_run(tmp_path):
    path = report.write_report(tmp_path / "none", tmp_path / "docs")
    text = Path(path).read_text()
    assert text.count("| not run |") == len(report.FINDINGS)
    assert "## Calibration" in text and "## Mesh and what is not converged" in text


def test_default_elastomer_modulus_is_the_recorded_calibration():
    import json
    from pathlib import Path

    from twistopt.config import CALIBRATED_SHEAR_RATIO

    rec = json.loads((Path(calibration.__file__).resolve().parents[1] / "data" / "calibration.json").read_text())
    # converged, or the target lies in a recorded jump and the value inside it
    assert rec["converged"] or rec["jump"]["ratios"][0] < rec["elastomer_shear_ratio"] < rec["jump"]["ratios"][1]
    assert abs(rec["elastomer_shear_ratio"] - CALIBRATED_SHEAR_RATIO) < 5e-5
    assert load_config().material.elastomer_shear_ratio == CALIBRATED_SHEAR_RATIO     # configs/default.toml
    assert load_config().mesh.refinement == rec["mesh"]["refinement"]                  # calibrated on that mesh
