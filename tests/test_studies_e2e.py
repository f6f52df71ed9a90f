"""One study end to end through the CLI on the coarsest mesh and a short ramp, then the report.

Two cases of the length study (L = 0.5 and 1 mm), refinement 1, 290 -> 292 K (one step):
checks the files and that the CSVs say what the histories say, plus physics that must hold
in every converged state of free twisting (zero net section moment; strips and core carry
opposite moments) and the VTU snapshot's Hencky field.
"""
import csv
import json

import meshio
import numpy as np
import pytest

from twistopt.cli import main


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _length_study(out, *settings):
    """The length study's two cases L = 0.5 and 1 mm, refinement 1, a 292 K snapshot, into out."""
    args = ["study", "length", "--set", "mesh.refinement=1", "--set", "study.values=[0.5, 1.0]",
            "--set", "study.snapshots_K=[292.0]", "--out", str(out)]
    for s in settings:
        args += ["--set", s]
    assert main(args) == 0
    return out


@pytest.fixture(scope="module")
def length_run(tmp_path_factory):
    return _length_study(tmp_path_factory.mktemp("studies"), "load.T_end_K=292", "solver.step_K=2.0")


def test_study_writes_its_files(length_run):
    folder = length_run / "length"
    for name in ("summary.csv", "study.json", "twist_moment.png"):
        assert (folder / name).stat().st_size > 0
    rows = _csv(folder / "summary.csv")
    assert [r["case"] for r in rows] == ["length_mm_0p5", "length_mm_1"]
    assert [float(r["value"]) for r in rows] == [0.5, 1.0]
    study = json.loads((folder / "study.json").read_text())
    assert [c["config"]["geometry"]["length_mm"] for c in study["cases"]] == [0.5, 1.0]
    for r in rows:
        case = folder / "cases" / r["case"]
        hist = _csv(case / "history.csv")
        T = np.array([float(h["temperature_K"]) for h in hist])
        tw = np.array([float(h["twist_rad"]) for h in hist])
        assert T[0] == 290.0 and T[-1] == pytest.approx(292.0)
        k = int(np.argmax(np.abs(tw)))
        assert float(r["max_twist_rad"]) == tw[k] and float(r["T_at_max_twist_K"]) == T[k]
        assert tw[-1] > 0.0                                  # the paper's pinwheel twists +z on heating
        strip = np.array([float(h["strip_moment_Nm"]) for h in hist[1:]])
        core = np.array([float(h["core_moment_Nm"]) for h in hist[1:]])
        section = np.array([float(h["section_moment_Nm"]) for h in hist[1:]])
        assert np.all(strip * core < 0)
        # net section moment = moment of the out-of-balance forces, which Newton leaves below
        # rtol * NkT a^2 (2-norm, N); over sqrt(dofs) components at lever arms <= a:
        NkT = 0.01 * 1.380649e-23 * 290.0 / 1e-28
        a = 200e-6
        bound = np.sqrt(float(r["dofs"])) * 1e-8 * NkT * a**3
        assert np.all(np.abs(section) <= bound)
        assert np.all(np.abs(section) <= 1e-2 * np.abs(core))   # free twisting: no net torque
        result = json.loads((case / "result.json").read_text())
        assert result["config"]["geometry"]["length_mm"] == float(r["value"])
        assert [s["snapshot_K"] for s in result["snapshots"]] == [292.0]
        mesh = meshio.read(case / "hencky_292K.vtu")
        hencky = mesh.cell_data["hencky_max_principal"][0]
        assert np.all(np.isfinite(hencky)) and np.abs(hencky).max() > 0
        assert mesh.points.max(axis=0)[2] == pytest.approx(float(r["value"]) * 1e-3)


def test_report_regenerates_from_the_files(length_run, tmp_path):
    rc = main(["study", "report", "--results", str(length_run), "--out", str(tmp_path)])
    assert rc == 0
    text = (tmp_path / "reproduction.md").read_text()
    assert "### length (complete; run without the config's value(s) 1.5, 2.0)" in text
    assert "| length_mm_0p5 | 0.5 |" in text
    assert "| Length: twist grows about linearly with L; the moment hardly depends on L |" in text


def test_unknown_study_is_a_usage_error(tmp_path, capsys):
    assert main(["study", "nonsense", "--out", str(tmp_path)]) == 2
    assert "nonsense" in capsys.readouterr().err


def test_a_failed_case_is_kept_and_the_study_goes_on(tmp_path, monkeypatch):
    import twistopt.models.full3d as full3d
    from twistopt.solve import SolveFailure
    from twistopt.studies.report import write_report

    real = full3d.simulate

    def flaky(spec, *args, on_step=None, **kwargs):
        if spec.length < 0.75e-3:         # the first case walks one step, then fails
            raise SolveFailure("load stepping failed at lam=291 -> 292: test", load=291.0, step=1.0,
                               residual_history=[], tried=[], path=[dict(T=291.0, twist=0.01, strip_moment=1e-12)])
        return real(spec, *args, on_step=on_step, **kwargs)

    monkeypatch.setattr(full3d, "simulate", flaky)
    rc = main(["study", "length", "--set", "mesh.refinement=1", "--set", "load.T_end_K=292",
               "--set", "solver.step_K=2.0", "--set", "study.values=[0.5, 1.0]",
               "--set", "study.snapshots_K=[]", "--out", str(tmp_path)])
    assert rc == 1                                        # a numerical failure: exit 1, after the files
    rows = _csv(tmp_path / "length" / "summary.csv")
    assert [r["converged"] for r in rows] == ["False", "True"]
    assert rows[0]["message"].startswith("FAILED at T = 291.0000 K")
    assert json.loads((tmp_path / "length" / "study.json").read_text())["failed"] == ["length_mm_0p5"]
    assert [float(r["temperature_K"]) for r in _csv(tmp_path / "length" / "cases" / "length_mm_0p5" / "history.csv")] == [291.0]
    text = write_report(tmp_path, tmp_path).read_text()
    assert "| length_mm_0p5 | 0.5 | FAILED |" in text


@pytest.fixture(scope="module")
def reduced_length_run(tmp_path_factory):
    return _length_study(tmp_path_factory.mktemp("studies_reduced"), "model.kind=reduced", "load.T_end_K=314")


def test_a_reduced_study_matches_simulate_and_writes_swept_snapshots(reduced_length_run, tmp_path):
    folder = reduced_length_run / "length"
    rows = _csv(folder / "summary.csv")
    assert [r["model"] for r in rows] == ["reduced", "reduced"]
    assert json.loads((folder / "study.json").read_text())["models"] == ["reduced"]
    # the same case through `twistopt simulate` (its own path through the CLI and the files)
    rc = main(["simulate", "--set", "model.kind=reduced", "--set", "mesh.refinement=1", "--set", "load.T_end_K=314",
               "--set", "geometry.length_mm=1.0", "--set", "output.plot=false", "--out", str(tmp_path / "sim")])
    assert rc == 0
    sim = json.loads((tmp_path / "sim" / "result.json").read_text())
    case = folder / "cases" / "length_mm_1"
    hist = _csv(case / "history.csv")
    assert [float(h["temperature_K"]) for h in hist] == pytest.approx(sim["temperature_K"], abs=1e-12)
    assert [float(h["twist_rad"]) for h in hist] == pytest.approx(sim["twist_rad"], rel=1e-9)
    assert float(rows[1]["max_strip_moment_Nm"]) == pytest.approx(sim["max_strip_moment_Nm"], rel=1e-9)
    assert sim["max_twist_rad"] > 0.0
    # past the twist onset a reduced run says how far it is known to agree with 3-D
    assert any("placeholder l_c = 0" in w and "n = 4" in w for w in sim["warnings"])
    # the snapshot is the uniform state swept over the rod: every layer the same state
    snap = json.loads((case / "result.json").read_text())["snapshots"]
    assert [x["snapshot_K"] for x in snap] == [292.0] and snap[0]["T_K"] >= 292.0
    mesh = meshio.read(case / "hencky_292K.vtu")
    J = mesh.cell_data["J"][0]
    assert mesh.points.max(axis=0)[2] == pytest.approx(1e-3) and np.all(J > 0)
    layers = len(np.unique(mesh.points[:, 2])) - 1
    assert np.allclose(J.reshape(layers, -1), J[: J.size // layers], rtol=1e-10)
    # the uniform state does not know L: the twist rate is the same for both lengths
    rates = [float(_csv(folder / "cases" / r["case"] / "history.csv")[-1]["twist_rate_rad_per_m"]) for r in rows]
    assert rates[0] == pytest.approx(rates[1], rel=1e-9)


def test_report_sets_the_reduced_studies_beside_the_3d(length_run, reduced_length_run, tmp_path):
    rc = main(["study", "report", "--results", str(length_run), "--compare", str(reduced_length_run),
               "--out", str(tmp_path)])
    assert rc == 0
    text = (tmp_path / "reproduction.md").read_text()
    assert "| finding (STUDIES.md) | 3-D verdict | 3-D computed | reduced verdict | reduced computed |" in text
    assert "### reduced: length (complete; run without" in text and "### length (complete; run without" in text
    line = next(s for s in text.splitlines() if s.startswith("| Length:"))
    assert line.count(" | ") == 4 and "not run" not in line     # five cells: both models judged
    assert "--set model.kind=reduced" in text
    blocked = next(s for s in text.splitlines() if s.startswith("| Blocked end:"))
    assert blocked.endswith("| not run | study `blocked-end` has no (or too few) results on disk | - | "
                            "3-D only: the reduced model has no ends |")


def test_reduced_blocked_end_study_is_refused_before_any_file(tmp_path, capsys):
    rc = main(["study", "blocked-end", "--set", "model.kind=reduced", "--out", str(tmp_path / "b")])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "load.block_at_rad" in err and "full3d" in err
    assert not (tmp_path / "b").exists()


def _size_400(out, *extra):
    """The size study's a = 400 um case (L = 1 mm: L/a = 2.5, the length run's L = 0.5 mm case
    at a = 200 um scaled by 2), with the length run's settings."""
    return main(["study", "size", "--set", "mesh.refinement=1", "--set", "study.values=[400.0]",
                 "--set", "study.snapshots_K=[292.0]", "--set", "load.T_end_K=292", "--set", "solver.step_K=2.0",
                 "--out", str(out), *extra])


def test_a_case_of_the_same_dimensionless_scene_is_rescaled_not_solved(length_run, tmp_path):
    """--reuse: the size study's a = 400 um case comes from the length study's (a = 200 um,
    L = 0.5 mm) case; checked against the same case solved (GEOMETRY.md scale invariance)."""
    assert _size_400(tmp_path / "reused", "--reuse", str(length_run)) == 0
    assert _size_400(tmp_path / "solved") == 0
    case = "size/cases/edge_um_400"
    reused = json.loads((tmp_path / "reused" / case / "result.json").read_text())
    solved = json.loads((tmp_path / "solved" / case / "result.json").read_text())
    source = json.loads((length_run / "length/cases/length_mm_0p5/result.json").read_text())
    assert reused["reused_from"]["case"].endswith("length_mm_0p5") and reused["reused_from"]["edge_scale"] == 2.0
    assert "reused_from" not in solved
    assert reused["config"] == solved["config"] and reused["dofs"] == solved["dofs"]
    assert reused["twist_rad"] == source["twist_rad"]                      # copied, not recomputed
    # the independent solve of the scaled design: equal twist and strains, moments x 2^3, rates / 2
    np.testing.assert_allclose(reused["twist_rad"], solved["twist_rad"], rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(reused["max_hencky_strain"], solved["max_hencky_strain"], rtol=1e-7)
    for key in ("strip_moment_Nm", "core_moment_Nm", "twist_rate_rad_per_m"):
        r, s = np.array(reused[key][1:]), np.array(solved[key][1:])
        np.testing.assert_allclose(r, s, rtol=1e-6, err_msg=key)
    np.testing.assert_allclose(np.array(reused["strip_moment_Nm"][1:]),
                               8.0 * np.array(source["strip_moment_Nm"][1:]), rtol=1e-14)
    hist_r = _csv(tmp_path / "reused" / case / "history.csv")
    hist_s = _csv(tmp_path / "solved" / case / "history.csv")
    np.testing.assert_allclose([float(h["core_moment_Nm"]) for h in hist_r[1:]],
                               [float(h["core_moment_Nm"]) for h in hist_s[1:]], rtol=1e-6)
    vr = meshio.read(tmp_path / "reused" / case / "hencky_292K.vtu")
    vs = meshio.read(tmp_path / "solved" / case / "hencky_292K.vtu")
    np.testing.assert_allclose(vr.points, vs.points, rtol=0, atol=1e-12 * 400e-6)
    np.testing.assert_allclose(vr.point_data["displacement"], vs.point_data["displacement"], rtol=0,
                               atol=1e-7 * np.abs(vs.point_data["displacement"]).max())
    np.testing.assert_allclose(vr.cell_data["hencky"][0], vs.cell_data["hencky"][0], rtol=0, atol=1e-9)
    rows = _csv(tmp_path / "reused" / "size" / "summary.csv")
    assert rows[0]["reused_from"].endswith("length_mm_0p5")
    from twistopt.studies.report import write_report

    text = write_report(tmp_path / "reused", tmp_path / "doc").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| edge_um_400 |"))
    assert row.endswith(f"| {source['runtime_s']:.0f} (solved as length/length_mm_0p5; rescaled here in "
                        f"{reused['runtime_s']:.1f}) |")
    assert "1 case(s) were rescaled from a solve of the same dimensionless scene" in text
    # the code that solved the states is the source's (result.json software.source; None outside git)
    assert reused["reused_from"]["software"] == source["software"]
    commit = source["software"]["source"]
    # one clean commit: True; unrecorded, or one commit with uncommitted changes (which may differ): None
    assert reused["reused_from"]["same_code"] is (True if commit and not commit.endswith("+dirty") else None)
    name = (commit[:7] + ("+dirty" if commit.endswith("+dirty") else "")) if commit else "unrecorded"
    assert f"result.json `software.source`): {name} (1)." in text
    assert _csv(tmp_path / "solved" / "size" / "summary.csv")[0]["reused_from"] == ""


def test_reuse_matches_only_the_same_scene(length_run):
    from twistopt.config import load_config
    from twistopt.studies.reuse import candidate_cases, find_source

    cases = candidate_cases([length_run])
    base = {"mesh.refinement": 1, "load.T_end_K": 292, "solver.step_K": 2.0, "geometry.edge_um": 400.0,
            "geometry.length_mm": 1.0}
    def cfg(**more):
        return load_config(None, overrides=[f"{k}={v}" for k, v in dict(base, **more).items()]).to_dict()
    assert find_source(cfg(), [292.0], cases).name == "length_mm_0p5"
    assert find_source(cfg(**{"geometry.length_mm": 2.0}), [292.0], cases).name == "length_mm_1"
    assert find_source(cfg(**{"output.fields": "true"}), [292.0], cases).name == "length_mm_0p5"  # output only
    for other in ({"load.ph": 5.0}, {"geometry.length_mm": 1.2}, {"mesh.refinement": 2},
                  {"material.elastomer_shear_ratio": 0.9}, {"solver.rtol": 1e-9}, {"load.T_end_K": 294}):
        assert find_source(cfg(**other), [292.0], cases) is None, other
    assert find_source(cfg(), [300.0], cases) is None                     # no snapshot at 300 K there


def test_a_source_solved_by_other_code_is_flagged(length_run, tmp_path, capsys):
    """A source whose result.json names another commit is still rescaled (the scene is the same)
    but the run warns and the result says same_code = false."""
    src = _older_source(length_run, tmp_path, "0" * 40)
    capsys.readouterr()
    assert _size_400(tmp_path / "out", "--reuse", str(tmp_path / "older")) == 0
    err = capsys.readouterr().err
    assert f"edge_um_400 is rescaled from {src}, solved by {'0' * 40}" in err
    reused = json.loads((tmp_path / "out" / "size" / "cases" / "edge_um_400" / "result.json").read_text())
    assert reused["reused_from"]["same_code"] is False
    assert reused["reused_from"]["software"]["source"] == "0" * 40


def _older_source(length_run, tmp_path, commit):
    """A copy of the length run's L = 0.5 mm case whose result.json says `commit` solved it."""
    import shutil

    src = tmp_path / "older" / "length" / "cases" / "length_mm_0p5"
    shutil.copytree(length_run / "length" / "cases" / "length_mm_0p5", src)
    result = json.loads((src / "result.json").read_text())
    result["software"]["source"] = commit
    (src / "result.json").write_text(json.dumps(result))
    return src


def _this_commit(monkeypatch, commit):
    """Make this run's code the given commit (result.json software.source)."""
    import twistopt.commands.simulate as simulate

    real = simulate.software
    monkeypatch.setattr(simulate, "software", lambda: dict(real(), source=commit))


def test_reuse_same_code_solves_what_another_commit_solved(length_run, tmp_path, capsys, monkeypatch):
    """--reuse-same-code: a source solved by another commit is not rescaled but solved again
    (no warning, no reused_from); one solved by this commit is rescaled."""
    _this_commit(monkeypatch, "1" * 40)
    _older_source(length_run, tmp_path / "a", "0" * 40)
    capsys.readouterr()
    assert _size_400(tmp_path / "a" / "out", "--reuse", str(tmp_path / "a" / "older"), "--reuse-same-code") == 0
    assert "rescaled" not in capsys.readouterr().err
    solved = json.loads((tmp_path / "a" / "out" / "size" / "cases" / "edge_um_400" / "result.json").read_text())
    assert "reused_from" not in solved and solved["converged"] and solved["software"]["source"] == "1" * 40
    src = _older_source(length_run, tmp_path / "b", "1" * 40)
    assert _size_400(tmp_path / "b" / "out", "--reuse", str(tmp_path / "b" / "older"), "--reuse-same-code") == 0
    reused = json.loads((tmp_path / "b" / "out" / "size" / "cases" / "edge_um_400" / "result.json").read_text())
    assert reused["reused_from"]["case"] == str(src) and reused["reused_from"]["same_code"] is True
    np.testing.assert_allclose(reused["twist_rad"], solved["twist_rad"], rtol=1e-7, atol=1e-12)


def test_reuse_same_code_needs_a_clean_commit(length_run, tmp_path, capsys, monkeypatch):
    """Uncommitted changes make "the same code" unknowable: one line, exit 2, nothing written."""
    _this_commit(monkeypatch, "1" * 40 + "+dirty")
    _older_source(length_run, tmp_path, "1" * 40 + "+dirty")
    rc = _size_400(tmp_path / "out", "--reuse", str(tmp_path / "older"), "--reuse-same-code")
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--reuse-same-code" in err[0] and "+dirty" in err[0]
    assert not (tmp_path / "out").exists()


def test_reuse_of_a_missing_folder_is_a_usage_error(tmp_path, capsys):
    assert _size_400(tmp_path / "out", "--reuse", str(tmp_path / "nowhere")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--reuse" in err[0] and "nowhere" in err[0]
    assert not (tmp_path / "out").exists()                                # refused before any file


def test_report_names_the_config_values_a_run_left_out(length_run, tmp_path):
    from twistopt.studies.report import write_report

    text = write_report(length_run, tmp_path).read_text()
    assert "### length (complete; run without the config's value(s) 1.5, 2.0)" in text
    assert "(without the config's value(s) 1.5, 2.0)" in text


def test_report_re_checks_the_calibration_on_the_studies_code(length_run, tmp_path):
    """The calibration section names its file and code, and finds the study case that is the
    calibration's scene at the calibrated mu_e/NkT (here L = 1 mm, a = 200 um: the paper's square)."""
    import shutil

    results = tmp_path / "results"
    shutil.copytree(length_run / "length", results / "length")
    case = json.loads((results / "length" / "cases" / "length_mm_1" / "result.json").read_text())
    ratio = case["config"]["material"]["elastomer_shear_ratio"]
    cfg = json.loads(json.dumps(case["config"]))
    cfg["material"]["elastomer_shear_ratio"] = 0.9674          # the calibration's first guess, not its value
    twist = float(_csv(results / "length" / "summary.csv")[1]["max_twist_rad"])
    # the config keeps the calibrated ratio to 4 digits: the record holds it unrounded
    cal = dict(elastomer_shear_ratio=ratio * (1 + 3e-6), best_evaluated_ratio=ratio, best_evaluated_twist_rad=twist,
               converged=True, target_max_twist_rad=round(2.0 * twist, 6), sensitivity_rad_per_log_ratio=-6.7,
               mesh=dict(refinement=1, dofs=1, mesh_converged=False, note="test"), evaluations=[],
               config=cfg, software=dict(source="0123456789abcdef"))
    (results / "calibration").mkdir()
    (results / "calibration" / "calibration.json").write_text(json.dumps(cal))
    assert main(["study", "report", "--results", str(results), "--out", str(tmp_path / "docs")]) == 0
    text = (tmp_path / "docs" / "reproduction.md").read_text()
    assert f"calibration.json`; code that ran its ramps: 0123456" in text
    line = next(x for x in text.splitlines() if "re-solved by the studies" in x)
    assert "`length/length_mm_1`" in line and "-50.0 % from the target" in line
    cal["elastomer_shear_ratio"] = 1.001 * ratio                  # another modulus: not the calibration's case
    (results / "calibration" / "calibration.json").write_text(json.dumps(cal))
    assert main(["study", "report", "--results", str(results), "--out", str(tmp_path / "docs")]) == 0
    assert "re-solved by the studies" not in (tmp_path / "docs" / "reproduction.md").read_text()


def test_calibrate_records_the_code_that_ran_it(tmp_path, monkeypatch):
    from twistopt.commands import simulate
    from twistopt.studies import calibration

    def fake(cfg, **kw):
        return dict(elastomer_shear_ratio=0.9, converged=True, sensitivity_rad_per_log_ratio=-6.0, jump=None,
                    evaluations=[dict(dofs=10, elements=1, runtime_s=1.0)])

    monkeypatch.setattr(calibration, "calibrate", fake)
    assert main(["calibrate", "--out", str(tmp_path), "--no-package-data"]) == 0
    rec = json.loads((tmp_path / "calibration.json").read_text())
    assert rec["software"] == simulate.software() and "source" in rec["software"]
