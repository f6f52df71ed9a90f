"""Bad input on the command line: one line on stderr, exit code 2, no traceback."""
import pytest

from twistopt.cli import main


@pytest.mark.parametrize("argv, words", [
    (["swell", "--set", "geometry.polygon=2"], ["geometry.polygon", "2", ">= 3"]),
    (["swell", "--set", "load.ph=15"], ["load.ph", "15"]),
    (["swell", "--ph", "15"], ["--ph", "15", "0..14"]),
    (["swell", "--ph", "-0.5"], ["--ph", "-0.5"]),
    (["swell", "--temperatures", "290:330"], ["--temperatures", "START:STOP:COUNT"]),
    (["swell", "--temperatures", "0:330:5"], ["--temperatures", "273.15..373.15", "liquid water"]),
    (["swell", "--temperatures", "290:400:5"], ["--temperatures", "290:400:5", "273.15..373.15"]),
    (["swell", "--mixing", "hong"], ["--mixing", "hong"]),
    (["swell", "--ph", "abc"], ["--ph", "abc"]),
    (["swell", "--plot", "out.txt"], ["--plot", "out.txt"]),
    (["swell", "nonexistent.toml"], ["nonexistent.toml", "does not exist"]),
    (["swell", "--set", "nonsense"], ["section.key=value"]),
    (["swell", "--set", "model.kind=fem2d"], ["model.kind", "fem2d"]),
    (["swell", "--set", "model.reduced_kinematics=bent"], ["model.reduced_kinematics", "bent", "helical"]),
    (["optimise", "--set", "model.reduced_kinematics=helical", "--out", "OUT"],
     ["model.reduced_kinematics", "helical", "'twist'"]),
    (["sweep", "--set", "model.reduced_kinematics=helical", "--set", "sweep.strip_aspect=[0.5, 1.0]",
      "--out", "OUT"], ["model.reduced_kinematics", "helical", "'twist'"]),
    (["frobnicate"], ["frobnicate"]),
    # refused before the output folder exists (checked below: `out` is never created)
    (["simulate", "--set", "model.kind=reduced", "--set", "load.block_at_rad=1.0", "--out", "OUT"],
     ["load.block_at_rad", "full3d"]),
    (["simulate", "--gradient", "--set", "model.kind=reduced", "--out", "OUT"], ["--gradient", "full3d"]),
    (["study", "size", "--set", "study.snapshots_K=[1000.0]", "--out", "OUT"],
     ["study.snapshots_K", "1000", "290 .. 320 K"]),
    (["study", "report", "--results", "NOWHERE", "--out", "OUT"], ["--results", "is not a folder"]),
    (["study", "report", "--compare", "NOWHERE", "--out", "OUT"], ["--compare", "is not a folder"]),
    (["swell", "--set", "swell.temperatures=[-1.0]"], ["swell.temperatures", "START:STOP:COUNT"]),
    (["stress", "--random", "0", "--out", "OUT"], ["--random", "count", ">= 1", "0"]),
    (["stress", "--random", "2", "--seed", "-3", "--out", "OUT"], ["--seed", ">= 0", "-3"]),
    (["stress", "--random", "2", "--only", "rand9", "--out", "OUT"], ["--only", "rand9", "rand0-0-red"]),
    (["stress", "--seed", "4", "--out", "OUT"], ["--seed", "4", "--random"]),
    # calibrate's own settings (a negative --rtol used to start the 3-D ramps)
    (["calibrate", "--rtol", "-1", "--out", "OUT"], ["--rtol", "-1", "> 0 and < 1"]),
    (["calibrate", "--target", "nan", "--out", "OUT"], ["--target", "nan", "> 0"]),
    (["calibrate", "--max-evaluations", "1", "--out", "OUT"], ["--max-evaluations", "1", "2 .. 100"]),
])
def test_bad_input_one_line_exit_2(argv, words, capsys, tmp_path):
    out = tmp_path / "out"
    code = main([str(out) if a == "OUT" else str(tmp_path / "nowhere") if a == "NOWHERE" else a for a in argv])
    captured = capsys.readouterr()
    assert code == 2
    err = captured.err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)
    assert captured.out == ""
    assert not out.exists()                     # nothing written, not even the folder


@pytest.fixture
def study_not_run(monkeypatch):
    """`twistopt study` with run_study replaced by a stub that records the study it was given."""
    import twistopt.studies.runner as runner

    seen = {}

    def no_work(study, out, progress=None, reuse=(), same_code=False):
        seen["snapshots"] = study.snapshots_K
        return dict(runtime_s=0.0, failed=[])

    monkeypatch.setattr(runner, "run_study", no_work)
    return seen


def test_study_snapshots_past_a_shortened_ramp_are_dropped_and_said(tmp_path, capsys, study_not_run):
    seen = study_not_run
    assert main(["study", "size", "--set", "load.T_end_K=308", "--out", str(tmp_path)]) == 0
    assert seen["snapshots"] == (300.0, 306.0)
    err = capsys.readouterr().err
    assert "snapshot(s) 310, 320 K lie outside the ramp" in err


def test_a_single_study_snapshot_need_not_be_a_list(tmp_path, capsys, study_not_run):
    """study.snapshots_K = 300 (a number, not a list) is one snapshot, not a traceback."""
    seen = study_not_run
    assert main(["study", "size", "--set", "study.snapshots_K=300", "--out", str(tmp_path)]) == 0
    assert seen["snapshots"] == (300.0,)
    assert "lie outside" not in capsys.readouterr().err


def test_unknown_key_in_config_file(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[geometry]\npolgon = 4\n")
    assert main(["swell", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "geometry.polgon" in err and len(err.strip().splitlines()) == 1


def test_unwritable_output_folder(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["swell", "--out", str(blocker / "sub")]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and len(err.strip().splitlines()) == 1


def test_numerical_failure_is_one_line_exit_1_and_keeps_a_result(tmp_path, capsys, monkeypatch):
    import json

    import twistopt.models.scene as scene

    def fail(*args, **kwargs):
        raise RuntimeError("reduced model: leaving the unstable state at T = 309 K failed: test\nsecond line")

    monkeypatch.setattr(scene, "simulate_reduced", fail)
    code = main(["simulate", "--set", "model.kind=reduced", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert code == 1
    assert err.splitlines() == ["error: numerical failure: reduced model: leaving the unstable state at T = "
                                "309 K failed: test"]
    saved = json.loads((tmp_path / "result.json").read_text())
    assert saved["converged"] is False and "309 K" in saved["message"] and saved["model"] == "reduced"


def test_simulate_refuses_needle_elements(tmp_path, capsys):
    # thin, narrow strips: elements of ~0.01 a across the strip under layers of a/2
    code = main(["simulate", "--out", str(tmp_path / "o"), "--set", "mesh.refinement=1",
                 "--set", "geometry.strip_fraction=0.1", "--set", "geometry.strip_aspect=0.2"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert "edge ratio" in err and "20" in err
    assert not (tmp_path / "o" / "result.json").exists()


def test_full3d_failure_keeps_the_path_it_walked(tmp_path, capsys, monkeypatch):
    import csv
    import json

    import twistopt.models.full3d as full3d
    from twistopt.solve import SolveFailure

    def walk_then_fail(spec, T_start, T_end, **kwargs):     # full3d.simulate's failure: the path it walked
        path = [dict(T=T, twist=tw, strip_moment=1e-12) for T, tw in ((291.0, 0.01), (292.5, 0.03))]
        raise SolveFailure("load stepping failed at lam=292.5 -> 292.6: test", load=292.5, step=0.1,
                           residual_history=[], tried=[], path=path)

    monkeypatch.setattr(full3d, "simulate", walk_then_fail)
    code = main(["simulate", "--set", "mesh.refinement=1", "--out", str(tmp_path)])
    assert code == 1 and "292.5" in capsys.readouterr().err
    saved = json.loads((tmp_path / "result.json").read_text())
    assert saved["converged"] is False and saved["T_reached_K"] == 292.5 and saved["twist_reached_rad"] == 0.03
    rows = list(csv.DictReader(open(tmp_path / "history.csv")))
    assert [float(r["temperature_K"]) for r in rows] == [291.0, 292.5]
    assert [float(r["twist_rad"]) for r in rows] == [0.01, 0.03]


def test_version_names_twistopt_and_jax(capsys):
    import jax

    import twistopt
    from twistopt.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip().startswith(f"twistopt {twistopt.__version__} (jax {jax.__version__},")
