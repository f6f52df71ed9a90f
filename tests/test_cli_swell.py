"""`twistopt swell` end to end, against the independent scipy reference of the equations."""
import json

import numpy as np
import pytest

from reference_swelling import Ref
from twistopt.cli import main


def test_swell_json_matches_independent_reference(capsys):
    assert main(["swell", "--ph", "2", "--temperatures", "290:320:7", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("temperature_K", "stretch", "stretch_ratio", "reference_stretch", "transitions", "branch",
                "config"):
        assert key in out
    ref = Ref(2.0, "truncated")
    T = np.asarray(out["temperature_K"])
    np.testing.assert_allclose(T, np.linspace(290, 320, 7))
    expected = np.array([ref.stretch(t, "heating") for t in T])
    np.testing.assert_allclose(out["stretch"], expected, rtol=1e-6)
    np.testing.assert_allclose(out["stretch_ratio"], expected / ref.stretch(290.0), rtol=1e-6)
    tr = ref.transitions()
    assert out["transitions"]["kind"] == tr["kind"] == "continuous"
    assert abs(out["transitions"]["steepest_K"] - tr["steepest_K"]) < 1e-3
    assert out["config"]["material"]["mixing"] == "truncated"


def test_swell_exact_mixing_reports_the_hysteresis_loop(capsys):
    assert main(["swell", "--mixing", "exact", "--temperatures", "300:310:11", "--json",
                 "--branch", "cooling"]) == 0
    out = json.loads(capsys.readouterr().out)
    ref = Ref(2.0, "exact").transitions()
    tr = out["transitions"]
    assert tr["kind"] == "discontinuous"
    for key in ("heating_jump_K", "cooling_jump_K", "equal_energy_K"):
        assert abs(tr[key] - ref[key]) < 1e-3
    assert tr["cooling_jump_K"] < tr["equal_energy_K"] < tr["heating_jump_K"]
    heat, cool = np.asarray(out["stretch_heating"]), np.asarray(out["stretch_cooling"])
    inside = (np.asarray(out["temperature_K"]) > tr["cooling_jump_K"]) & \
             (np.asarray(out["temperature_K"]) < tr["heating_jump_K"])
    assert inside.any() and np.all(heat[inside] > cool[inside])   # swollen on heating, collapsed on cooling
    assert out["branch"] == "cooling" and out["stretch"] == out["stretch_cooling"]


def test_swell_table_plot_and_saved_config(tmp_path, capsys):
    plot = tmp_path / "swell.png"
    assert main(["swell", "--ph", "2", "7", "--temperatures", "290:320:4", "--plot", str(plot),
                 "--out", str(tmp_path / "run"), "--set", "material.f=0.04"]) == 0
    table = capsys.readouterr().out
    assert "pH 2" in table and "pH 7" in table and "lambda/l0" in table
    assert plot.stat().st_size > 1000 and plot.read_bytes()[:4] == b"\x89PNG"
    saved = json.loads((tmp_path / "run" / "swell.json").read_text())
    assert saved["config"]["material"]["f"] == pytest.approx(0.04)
    assert [c["ph"] for c in saved["curves"]] == [2.0, 7.0]
    assert not [p for p in (tmp_path / "run").iterdir() if p.name.startswith(".")]  # no temp files left
