"""The design commands: bad input (one line on stderr, exit 2) and a tiny optimise run
(reduced model, n = 4, one iteration, a 3-D verification cut by its budget) writing its files."""
import json

import pytest

import twistopt  # noqa: F401
from twistopt.cli import main


@pytest.mark.parametrize("argv, words", [
    (["optimise", "--out", "{tmp}", "--set", "design.polygons=[2, 4]"], ["design.polygons", "3..8"]),
    (["optimize", "--out", "{tmp}", "--set", "design.method=bfgs"], ["design.method", "bfgs"]),
    (["optimise", "--out", "{tmp}", "--set", "design.strip_fraction_max=1.0"], ["strip_fraction", "< 1"]),
    (["optimise", "--out", "{tmp}", "--set", "design.offset_ratio_max=0.1"], ["offset_ratio", "> 0"]),
    (["optimise", "--out", "{tmp}", "--set", "design.strip_aspect_min=2.0"], ["strip_aspect", "lower <= upper"]),
    (["optimise", "--out", "{tmp}", "--set", "design.max_iterations=0"], ["design.max_iterations", ">= 1"]),
    (["optimise", "--out", "{tmp}", "--set", "design.core_area_um2=-1"], ["design.core_area_um2"]),
    (["optimise"], ["--out"]),
    (["sweep", "--out", "{tmp}"], ["[sweep]", "no grid"]),
    (["sweep", "--out", "{tmp}", "--set", "sweep.polygon=[9]"], ["sweep.polygon", "3..8"]),
    (["sweep", "--out", "{tmp}", "--set", "sweep.strip_fraction=[1.0]"], ["strip_fraction"]),
    (["sweep", "--out", "{tmp}", "--set", "sweep.edge_um=[-5]"], ["sweep.edge_um", "> 0"]),
    (["simulate", "--out", "{tmp}", "--gradient", "--set", "load.block_at_rad=1.0"], ["--gradient"]),
])
def test_bad_input_one_line_exit_2(argv, words, tmp_path, capsys):
    argv = [a.replace("{tmp}", str(tmp_path / "out")) for a in argv]
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)


@pytest.mark.slow
def test_optimise_tiny_run_writes_results(tmp_path):
    out = tmp_path / "opt"
    argv = ["optimise", "--out", str(out), "--set", "design.polygons=[4]", "--set", "design.max_iterations=1",
            "--set", "design.verify_budget_s=1", "--set", "design.length_ratio_max=6.0"]
    assert main(argv) == 0
    best = json.loads((out / "best.json").read_text())
    # the 3-D verification stops at its (tiny) wall-clock budget and says so, with a state
    ver = best["verification"]
    assert ver["model"] == "full3d" and ver["converged"] and not ver["reached_T_end"]
    assert 290.0 < ver["T_reached_K"] < 320.0 and "verify_budget_s" in ver["message"]
    assert (out / "best.vtu").stat().st_size > 0
    assert best["polygon"] == 4 and best["constraint"]["satisfied"]
    assert best["objective"] >= best["paper_design"]["objective"]        # never worse than its start
    assert best["design"]["edge_um"] == pytest.approx(200.0, rel=1e-12)    # equal core area 200 um x 200 um
    assert 5.0 <= best["design"]["length_mm"] / best["design"]["edge_um"] * 1e3 <= 6.0
    assert (out / "history.csv").read_text().count("\n") == 2              # header + 1 iteration
    assert (out / "convergence.png").stat().st_size > 0
    # a rerun on the same folder resumes from the checkpoint: nothing is recomputed
    assert main(argv) == 0
    assert json.loads((out / "best.json").read_text())["objective"] == best["objective"]


def test_sweep_writes_a_row_per_design(tmp_path):
    import csv

    out = tmp_path / "sweep"
    assert main(["sweep", "--out", str(out), "--set", "sweep.strip_aspect=[0.9, 1.0]", "--set", "sweep.path=continuation"]) == 0
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    assert [float(r["strip_aspect"]) for r in rows] == [0.9, 1.0]
    assert all(r["converged"] == "True" for r in rows)
    tw = [float(r["twist_rad"]) for r in rows]
    assert all(t > 0.5 for t in tw)                    # past the bifurcation at 320 K, chirality's sign
    # the same design through the reduced model's own ramp (the sweep reaches it by design continuation)
    import numpy as np
    from twistopt.config import load_config
    from twistopt.mesh import actuator
    from twistopt.models import reduced as R
    from twistopt.models import reduced_diagnostics as RD

    cfg = load_config()
    am = R.make_reduced_model(actuator.build_section_topology(4, 1))
    g = cfg.geometry
    d = actuator.make_design(g.edge_um * 1e-6, 1.0, g.strip_fraction, 0.0, g.length_mm * 1e-3)
    ref = R.solve_ramp(am, d, R.MaterialVector(mu_ratio=cfg.material.elastomer_shear_ratio), cfg.load.ph,
                       np.arange(290.0, 320.0 + 1e-9, 1.0))
    assert tw[1] == pytest.approx(float(ref.theta[-1]), rel=1e-8)
    # a state that broke the section's symmetry says so in its row (and only then)
    assert ("4-fold symmetry" in rows[1]["message"]) == (ref.asymmetry[-1] > RD.ASYMMETRY_WARNING)
    assert json.loads((out / "sweep.json").read_text())["model"] == "reduced"


def test_sweep_by_ramp_heats_every_design_and_matches_the_host_ramp(tmp_path):
    import csv

    import numpy as np
    from twistopt.config import load_config
    from twistopt.mesh import actuator
    from twistopt.models import reduced as R
    from twistopt.models import reduced_diagnostics as RD

    out = tmp_path / "sweep"
    assert main(["sweep", "--out", str(out), "--set", "sweep.strip_aspect=[0.8, 1.0]", "--set", "sweep.path=ramp"]) == 0
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    assert all(r["converged"] == "True" for r in rows)
    cfg = load_config()
    am = R.make_reduced_model(actuator.build_section_topology(4, 1))
    g = cfg.geometry
    for r in rows:
        d = actuator.make_design(g.edge_um * 1e-6, float(r["strip_aspect"]), g.strip_fraction, 0.0, g.length_mm * 1e-3)
        ref = R.solve_ramp(am, d, R.MaterialVector(mu_ratio=cfg.material.elastomer_shear_ratio), cfg.load.ph,
                           np.arange(290.0, 320.0 + 1e-9, 1.0))
        assert float(r["twist_rad"]) == pytest.approx(float(ref.theta[-1]), rel=1e-8)
        assert float(r["max_twist_rad"]) == pytest.approx(float(ref.theta[np.argmax(np.abs(ref.theta))]), rel=1e-8)
        broken = RD.symmetry_break(ref.T, ref.asymmetry)        # the compiled ramp measures it as the host does
        assert r["message"] == ("" if broken is None else f"the state broke the section's 4-fold symmetry at "
                                                          f"T = {broken[0]:.6g} K (asymmetry {broken[1]:.2g})")
    assert json.loads((out / "sweep.json").read_text())["path"] == "ramp"


def test_sweep_over_size_and_length_runs_one_ramp_per_dimensionless_scene(tmp_path):
    """a and L swept at zero offset are one dimensionless scene: one compiled ramp, rescaled,
    must equal each design's own host ramp (an independent program, run at that a and L)."""
    import csv

    import numpy as np
    from twistopt.config import load_config
    from twistopt.mesh import actuator
    from twistopt.models import reduced as R

    out = tmp_path / "sweep"
    assert main(["sweep", "--out", str(out), "--set", "sweep.edge_um=[100.0, 200.0]",
                 "--set", "sweep.length_mm=[0.5, 1.0]"]) == 0
    assert json.loads((out / "sweep.json").read_text())["solves"] == 1
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    assert len(rows) == 4 and all(r["converged"] == "True" for r in rows)
    cfg = load_config()
    am = R.make_reduced_model(actuator.build_section_topology(4, 1))
    g = cfg.geometry
    for r in rows:
        a, L = float(r["edge_um"]) * 1e-6, float(r["length_mm"]) * 1e-3
        d = actuator.make_design(a, g.strip_aspect, g.strip_fraction, 0.0, L)
        ref = R.solve_ramp(am, d, R.MaterialVector(mu_ratio=cfg.material.elastomer_shear_ratio), cfg.load.ph,
                           np.arange(290.0, 320.0 + 1e-9, 1.0))
        assert abs(float(ref.theta[-1])) > 1.0                   # the scene twists: a check that can fail
        assert float(r["twist_rad"]) == pytest.approx(float(ref.theta[-1]), rel=1e-8)
        assert float(r["twist_rate_rad_per_m"]) == pytest.approx(float(ref.tau[-1]), rel=1e-8)
        assert float(r["strip_moment_Nm"]) == pytest.approx(float(ref.strip_moment[-1][0]), rel=1e-7)
        assert float(r["max_twist_rad"]) == pytest.approx(float(ref.theta[np.argmax(np.abs(ref.theta))]), rel=1e-8)
