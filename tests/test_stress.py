"""The numerical stress test: a tiny subset end to end, the summary format, and the classifier.

The classifier tests feed fabricated runners (NaN, a sanity violation, a diagnosed and an
undiagnosed failure), so "no case is BAD" below is a check that can fail.
"""
import csv
import json
import math

import numpy as np
import pytest

from twistopt import stress
from twistopt.cli import main
from twistopt.config import load_config
from twistopt.solve.stepping import SolveFailure

SUBSET = ["swell-pH14-exact", "3d-mesh-m0", "3d-mesh-m1"]


def test_subset_end_to_end(tmp_path, capsys):
    out = tmp_path / "st"
    code = main(["stress", "--out", str(out), "--quick", "--only", *SUBSET])
    printed = capsys.readouterr().out
    data = json.loads((out / "stress.json").read_text())
    assert data["complete"] is True and data["quick"] is True
    names = [c["name"] for c in data["cases"]]
    assert names == SUBSET
    assert set(data["counts"]) == set(stress.OUTCOMES) and sum(data["counts"].values()) == len(SUBSET)
    assert data["counts"]["BAD"] == 0, data["cases"]
    assert code == 0
    for c in data["cases"]:
        assert c["outcome"] in stress.OUTCOMES
        if c["outcome"] != "ok":
            assert c["message"], c
    by = {c["name"]: c for c in data["cases"]}
    # free swelling: every physical check ran and passed; the exact-mixing jump is hysteretic
    assert by["swell-pH14-exact"]["outcome"] == "ok"
    assert {"g = 0", "stable", "heating >= cooling", "jump order"} <= set(by["swell-pH14-exact"]["checks"].split(";"))
    # one layer in the middle region cannot give a twist rate: a diagnosed failure, not a number
    assert by["3d-mesh-m0"]["outcome"] == "failed" and "layers" in by["3d-mesh-m0"]["message"]
    # the coarsest useful mesh converges and passes the section checks
    m1 = by["3d-mesh-m1"]
    assert m1["outcome"] == "ok", m1
    assert {"finite", "moment balance", "strip symmetry"} <= set(m1["checks"].split(";"))
    assert math.isfinite(m1["twist_last_rad"]) and m1["T_last_K"] == pytest.approx(300.0)
    with open(out / "stress.csv") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == stress.SUMMARY_COLUMNS
    assert [r[0] for r in rows[1:]] == SUBSET
    for name in SUBSET:
        assert name in printed
    assert "outcomes: ok 2, failed 1, BAD 0" in printed


def _fake(runner):
    return stress.StressCase("fake", "test", "fake"), dict(stress.RUNNERS, fake=runner)


@pytest.mark.parametrize("runner, outcome, words", [
    (lambda cfg, case, cache, checks: dict(message="x", dofs=1, T_last=300.0, twist=float("nan"), moment=0.0),
     "BAD", ["non-finite", "twist"]),
    (lambda cfg, case, cache, checks: (_ for _ in ()).throw(stress.SanityError("moment balance violated")),
     "BAD", ["sanity", "moment balance"]),
    (lambda cfg, case, cache, checks: (_ for _ in ()).throw(SolveFailure(
        "load stepping failed at lam=307.4", load=307.4, step=1e-4, residual_history=[], tried=[])),
     "failed", ["SolveFailure", "307.4"]),
    (lambda cfg, case, cache, checks: (_ for _ in ()).throw(TypeError("unsupported operand")),
     "BAD", ["undiagnosed TypeError"]),
    (lambda cfg, case, cache, checks: (_ for _ in ()).throw(RuntimeError("")),
     "BAD", ["without a message"]),
    (lambda cfg, case, cache, checks: dict(message="", dofs=1, T_last=300.0, twist=0.1, moment=0.0, failed=True),
     "BAD", ["without a message"]),
    (lambda cfg, case, cache, checks: dict(message="fine", dofs=1, T_last=300.0, twist=0.1, moment=0.0),
     "ok", []),
])
def test_classifier(runner, outcome, words, monkeypatch):
    case, runners = _fake(runner)
    monkeypatch.setattr(stress, "RUNNERS", runners)
    r = stress.run_case(case, load_config())
    assert r.outcome == outcome, r
    for w in words:
        assert w in r.message, (w, r.message)


def _row(T, strips, core, stretch=1.0):
    strips = np.asarray(strips, float)
    return dict(T=T, twist=0.1, strip_moment=float(strips.mean()), strip_moments=strips, core_moment=core,
                section_moment=float(strips.sum() + core), axial_stretch=stretch)


def test_history_checks_catch_violations():
    scale = 1e-9
    good = [_row(300.0, [1e-10] * 4, -4e-10)]
    checks = []
    stress.check_history(good, moment_scale=scale, checks=checks)
    assert "moment balance" in checks
    for bad, word in (([_row(300.0, [1e-10] * 4, 0.0)], "balance"),
                      ([_row(300.0, [1e-10, 2e-10, 1e-10, 1e-10], -5e-10)], "symmetry"),
                      ([_row(300.0, [1e-10] * 4, -4e-10, stretch=-0.1)], "stretch"),
                      ([dict(_row(300.0, [1e-10] * 4, -4e-10), twist=float("nan"))], "not finite")):
        with pytest.raises(stress.SanityError, match=word):
            stress.check_history(bad, moment_scale=scale, checks=[])


def test_strip_moments_may_differ_only_past_an_instability():
    """A symmetric path cannot lose its n-fold symmetry smoothly: unequal strip moments are
    accepted only at or after a snap, saddle or negative tangent eigenvalue (instabilities),
    and a reduced state whose moments differ must also be geometrically asymmetric."""
    scale = 1e-9
    path = [_row(300.0, [1e-10] * 4, -4e-10), _row(309.0, [1e-10, 2e-10, 1e-10, 2e-10], -6e-10)]
    with pytest.raises(stress.SanityError, match="no snap, saddle or negative tangent eigenvalue"):
        stress.check_history(path, moment_scale=scale, checks=[])
    with pytest.raises(stress.SanityError, match="no snap"):       # the instability comes after the break
        stress.check_history(path, moment_scale=scale, checks=[], instabilities=[309.5])
    checks = []
    assert stress.check_history(path, moment_scale=scale, checks=checks, instabilities=[308.2]) == (309.0, 308.2)
    assert "strip symmetry up to an instability" in checks
    with pytest.raises(stress.SanityError, match="section state is symmetric"):
        stress.check_history(path, moment_scale=scale, checks=[], instabilities=[308.2], asymmetry=[0.0, 1e-12])
    assert stress.check_history(path, moment_scale=scale, checks=[], instabilities=[308.2],
                                asymmetry=[0.0, 0.6]) == (309.0, 308.2)
    assert stress.check_history(path[:1], moment_scale=scale, checks=[]) is None


def test_3d_symmetry_break_warning():
    from twistopt.models.full3d import path_warnings, symmetry_break, symmetry_order

    calm = [dict(T=290.0, twist=0.0, strip_moments=np.array([1e-20, -3e-20, 2e-20, 0.0])),   # round-off
            dict(T=300.0, twist=0.01, strip_moments=np.full(4, 1e-10))]
    assert symmetry_break(calm) is None and path_warnings(calm) == []
    broken = calm + [dict(T=309.25, twist=0.02, strip_moments=np.array([1e-10, 2e-10, 1e-10, 2e-10]))]
    T, spread, n = symmetry_break(broken)
    assert T == 309.25 and spread == pytest.approx(0.5) and n == 4
    (msg,) = path_warnings(broken)
    assert msg.startswith("the state broke the section's 4-fold symmetry at T = 309.25 K (strip moments spread "
                          "50 % of the largest); the state at 309.25 K keeps 2-fold symmetry")
    lopsided = broken + [dict(T=320.0, twist=0.03, end_deflection=1.07e-6,
                              strip_moments=np.array([1.35e-9, 2.73e-9, 0.97e-9, 2.62e-9]))]
    assert "the state at 320 K keeps no rotational symmetry (end face deflected 1.07 um)" in path_warnings(lopsided)[0]
    quiet = broken + [dict(T=320.0, twist=0.03, strip_moments=np.zeros(0))]      # a twist-only last step
    assert "keeps" not in path_warnings(quiet)[0]
    with pytest.raises(ValueError, match="strip_moments"):
        symmetry_order(np.zeros(0))


@pytest.mark.parametrize("moments,order", [
    ([2.0, 2.0, 2.0, 2.0], 4), ([4.9, 0.66, 4.9, 0.66], 2), ([1.35, 2.73, 0.97, 2.62], 1),
    ([1.0, 2.0, 1.0, 2.0, 1.0, 2.0], 3), ([1.0, 2.0, 3.0, 1.0, 2.0, 3.0], 2), ([1.0, 2.0, 3.0], 1),
    ([5.0, 5.0, 5.0], 3), ([1.0, 1.0 + 1e-9, 1.0, 1.0 - 1e-9], 4), ([1.0, 1.0 + 1e-3, 1.0, 1.0 + 1e-3], 2),
])
def test_symmetry_order_of_strip_moments(moments, order):
    """The largest rotation (strip i -> i + n/k) that maps the moments onto themselves; the
    3-D states of docs/measurements.md (2026-12-24): level 3 (2-fold) and level 2 (none)."""
    from twistopt.models.full3d import symmetry_order

    assert symmetry_order(np.array(moments)) == order
    assert symmetry_order(-np.array(moments)) == order           # the sign of the twist does not matter


def _values(cases, key):
    out = set()
    for c in cases:
        for o in c.overrides:
            k, v = o.split("=", 1)
            if k == key:
                out.add(float(v))
    return out


@pytest.mark.parametrize("quick", [True, False])
def test_sweep_covers_the_issue_ranges(quick):
    cases = stress.stress_cases(quick)
    assert len({c.name for c in cases}) == len(cases)
    assert {0.0, 14.0} <= _values(cases, "load.ph")
    assert {0.01, 1000.0} <= _values(cases, "material.elastomer_shear_ratio")
    assert {0.2, 3.0} <= _values(cases, "geometry.strip_aspect")
    assert {0.1, 1.0} <= _values(cases, "geometry.strip_fraction")
    assert {3, 4, 5, 6, 7, 8} <= _values(cases, "geometry.polygon")
    la = {round(v / 0.2, 9) for v in _values(cases, "geometry.length_mm")}   # default a = 200 um
    assert {1.0, 50.0} <= la
    swell = [c for c in cases if c.model == "swelling"]
    assert min(c.temperatures[0] for c in swell) <= 280.0 and max(c.temperatures[1] for c in swell) >= 340.0
    assert any('material.mixing="exact"' in c.overrides for c in swell)
    assert any(c.mirror for c in cases)
    assert any(c.temperatures[-1] < c.temperatures[0] for c in cases if c.model == "full3d")   # cooling


def test_edge_ratio_of_a_known_box():
    from twistopt.mesh.quality import check_edge_ratio, edge_ratio
    from twistopt.models.verification import box_mesh

    X, cells = box_mesh(1, 2, 1, (1.0, 1.0, 10.0))     # cells 1 x 0.5 x 10
    assert edge_ratio(X, cells) == pytest.approx(20.0)
    assert check_edge_ratio(X, cells) == pytest.approx(20.0)          # 20 is still allowed
    X, cells = box_mesh(1, 2, 1, (1.0, 1.0, 10.5))
    with pytest.raises(ValueError, match="edge ratio 21"):
        check_edge_ratio(X, cells)
    X, cells = box_mesh(2, 2, 2)
    assert edge_ratio(X, cells) == pytest.approx(1.0)


def test_a_needle_refusal_names_the_setting_that_fixes_it():
    from twistopt.mesh.quality import check_edge_ratio
    from twistopt.models.verification import box_mesh

    X, cells = box_mesh(1, 2, 1, (1.0, 1.0, 10.5))     # axial edges 21 x the thinnest
    with pytest.raises(ValueError, match=r"axial layers .* mesh.axial_refinement = 2 \(now 1\) or more"):
        check_edge_ratio(X, cells, "simulate", axial_refinement=1)
    with pytest.raises(ValueError, match=r"mesh.axial_refinement = 4 \(now 3\)"):
        check_edge_ratio(X, cells, "simulate", axial_refinement=3)   # ceil(3 x 21 / 20) = 4
    # more than the config allows: say so instead of suggesting a value it refuses (b/c = 1e-6 got 100001)
    with pytest.raises(ValueError, match=r"it would take mesh.axial_refinement = 4 \(allowed up to 3\): make "
                                         r"that segment thicker"):
        check_edge_ratio(X, cells, "simulate", axial_refinement=3, max_axial_refinement=3)
    X, cells = box_mesh(1, 1, 1, (21.0, 1.0, 1.0))     # a thin in-plane segment, not the layers
    with pytest.raises(ValueError, match="cross-section segment .* mesh.refinement"):
        check_edge_ratio(X, cells, "simulate", axial_refinement=1)


def test_needle_mesh_case_is_refused_not_bad():
    cases = {c.name: c for c in stress.stress_cases(quick=True)}
    # L/a = 1 gets the product's minimum of 4 layers (node layers at L/4, L/2, 3L/4 for the middle)
    assert cases["3d-L50a"].resolution[4] == 40 and cases["3d-L1a"].resolution[4] == 4
    assert cases["3d-L50a-4-layers"].resolution[4] == 4


def test_random_designs_are_reproducible_valid_and_spread_over_the_ranges():
    from twistopt.models.full3d import spec_from_config

    cases = stress.random_cases(60, seed=5, quick=False)
    assert cases == stress.random_cases(60, seed=5, quick=False)
    assert stress.random_cases(6, seed=5, quick=False) == cases[:8]      # design i depends on (seed, i) only
    assert [c.overrides for c in stress.random_cases(6, seed=6, quick=False)] != [c.overrides for c in cases[:8]]
    assert len({c.name for c in cases}) == len(cases)
    base = load_config()
    three_d = [c for c in cases if c.model == "full3d"]
    assert len(three_d) == 60 // stress.RANDOM_3D_EVERY and all(c.mirror for c in three_d)
    for c in cases:      # every drawn design is a valid config and geometry
        spec = spec_from_config(stress._case_config(base, c))
        spec.design
        assert c.temperatures[0] == 290.0 and 300.0 <= max(c.temperatures) <= 335.0
        if c.model == "full3d":
            assert "mesh.refinement=1" in c.overrides and spec.length / spec.edge <= 10.0 + 1e-9
            twin = next(r for r in cases if r.name == c.name.replace("-3d", "-red"))    # the same rod
            assert set(c.overrides) - set(twin.overrides) == {"mesh.refinement=1"}
    assert _values(cases, "geometry.polygon") == {3, 4, 5, 6, 7, 8}
    offsets = _values(cases, "geometry.offset_um")
    assert 0.0 in offsets and len(offsets) > 10
    for key, name in (("load.ph", "ph"), ("geometry.strip_aspect", "strip_aspect"),
                      ("material.elastomer_shear_ratio", "elastomer_shear_ratio")):
        lo, hi = stress.RANDOM_RANGES[name][:2]
        vals = _values(cases, key)
        assert lo <= min(vals) and max(vals) <= hi and max(vals) / max(min(vals), 1e-3) > 3.0
    assert {'material.mixing="exact"', 'material.mixing="truncated"'} <= {o for c in cases for o in c.overrides}
    assert any(c.temperatures[-1] == 290.0 and len(c.temperatures) > 2 for c in cases)      # cooled back
    assert all(max(c.temperatures) == 300.0 for c in stress.random_cases(6, seed=5, quick=True))


def test_a_random_design_end_to_end_records_its_overrides(tmp_path):
    out = tmp_path / "rnd"
    assert main(["stress", "--random", "2", "--quick", "--only", "rand0-1-red", "--out", str(out)]) == 0
    data = json.loads((out / "stress.json").read_text())
    assert data["complete"] is True and data["random"] == 2 and data["seed"] == 0
    (case,) = data["cases"]
    assert case["name"] == "rand0-1-red" and case["outcome"] == "ok", case
    assert case["overrides"].split() == list(stress.random_cases(2, quick=True)[1].overrides)


def test_the_mirror_check_scales_with_the_path_and_catches_a_wrong_chirality(monkeypatch):
    """A heat-cool cycle ends at a twist of ~1e-16 rad, solver noise that the mirror image does not
    cancel digit for digit: compared with the path's largest twist it passes (it was BAD against
    the end twist itself, random seed 2).  A mirror image that twists the same way is BAD."""
    case = stress.StressCase("mirror-cycle", "pH/T", "full3d", (), (290.0, 300.0, 290.0), (2, 2, 2, 2, 4),
                             mirror=True)
    r = stress.run_case(case, load_config())
    assert r.outcome == "ok" and "mirror twist" in r.checks, r.message
    assert abs(r.twist_last_rad) < 1e-12
    real = stress._run_full3d_once
    monkeypatch.setattr(stress, "_run_full3d_once", lambda cfg, case, cache, checks, chirality=None:
                        real(cfg, case, cache, checks))               # the "mirror" keeps its chirality
    wrong = stress.run_case(case._replace(temperatures=(290.0, 300.0)), load_config())
    assert wrong.outcome == "BAD" and "mirror image twists" in wrong.message


def test_a_segmented_3d_path_regains_the_symmetry_an_earlier_segment_released():
    """The stress test runs a path 290 -> T1 -> T2 as segments; the tiny square releases its 4-fold
    symmetry at ~308.31 K in the first and regains 2-fold symmetry at ~308.58 K in the second
    (`test_fem_cyclic`), which therefore ends on the 2-fold states, not on the whole rod's."""
    stepping = ("solver.max_newton=30", "solver.min_step_K=0.002")     # run_ramp's defaults, as test_fem_cyclic
    case = stress.StressCase("seg", "n", "full3d", ("model.symmetry=4", *stepping), (290.0, 308.45, 308.8),
                             (2, 2, 2, 2, 4))
    checks: list = []
    model, history = stress._run_full3d_once(stress._case_config(load_config(), case), case, stress.ModelCache(),
                                             checks)
    imposed = [h["imposed_symmetry"] for h in history]
    assert imposed[0] == 4 and 1 in imposed and imposed[-1] == 2 and model.spec.symmetry == 2
    assert "strip symmetry up to an instability" in checks
