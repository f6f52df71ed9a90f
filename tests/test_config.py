"""Config loading: defaults, overrides, and every rejection names key, value and range."""
import dataclasses

import pytest

from twistopt.config import DEFAULT_CONFIG, Config, ConfigError, apply_overrides, from_dict, load_config, parse_range


def test_default_file_matches_builtin_defaults():
    # configs/default.toml states the defaults explicitly; it must not drift from the code.
    assert load_config() == load_config(DEFAULT_CONFIG) == Config()


def test_config_is_frozen():
    cfg = load_config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.geometry.edge_um = 1.0


def test_overrides_are_typed_and_validated():
    cfg = load_config(overrides=["geometry.polygon=6", "model.kind=reduced", "load.block_at_rad=1.5707963",
                                 "output.fields=true", "geometry.edge_um=250"])
    assert cfg.geometry.polygon == 6 and isinstance(cfg.geometry.polygon, int)
    assert cfg.model.kind == "reduced"
    assert cfg.load.block_at_rad == pytest.approx(1.5707963)
    assert cfg.output.fields is True
    assert isinstance(cfg.geometry.edge_um, float) and cfg.geometry.edge_um == 250.0


def test_resolved_config_round_trips_through_dict():
    cfg = load_config(overrides=["geometry.polygon=5"])
    assert from_dict(cfg.to_dict()) == cfg


@pytest.mark.parametrize("override, words", [
    ("geometry.polygon=2", ["geometry.polygon", "2", ">= 3"]),
    ("geometry.polygon=9", ["geometry.polygon", "9", "<= 8"]),
    ("geometry.polygon=4.5", ["geometry.polygon", "4.5", "integer"]),
    ("geometry.edge_um=0", ["geometry.edge_um", "0", "> 0"]),
    ("geometry.edge_um=-3", ["geometry.edge_um", "-3", "> 0"]),
    ("geometry.length_mm=0", ["geometry.length_mm", "> 0"]),
    ("geometry.strip_fraction=1.2", ["geometry.strip_fraction", "1.2", "<= 1"]),
    ("geometry.strip_aspect=0", ["geometry.strip_aspect", "> 0"]),
    ("load.ph=15", ["load.ph", "15", "<= 14"]),
    ("load.ph=-1", ["load.ph", "-1", ">= 0"]),
    ("load.T_start_K=0", ["load.T_start_K", ">= 273.15", "liquid water"]),
    ("load.T_end_K=-5", ["load.T_end_K", ">= 273.15"]),
    ("load.T_start_K=1e-300", ["load.T_start_K", "1e-300", ">= 273.15"]),     # ran for minutes before
    ("load.T_end_K=400", ["load.T_end_K", "400", "<= 373.15", "liquid water"]),
    ("load.T_reference_K=250", ["load.T_reference_K", "250", ">= 273.15"]),
    ("model.kind=fem2d", ["model.kind", "fem2d", "full3d"]),
    ("material.mixing=hong", ["material.mixing", "hong", "truncated"]),
    ("material.elastomer_shear_ratio=0", ["material.elastomer_shear_ratio", "> 0"]),
    ("geometry.edge_um=\"big\"", ["geometry.edge_um", "big", "number"]),
    ("output.fields=3", ["output.fields", "true or false"]),
    ("geometry.colour=1", ["unknown key", "geometry.colour"]),
    ("wibble.x=1", ["unknown section", "wibble"]),
    ("geometry.offset_um=150", ["geometry.offset_um", "150", "<="]),
    ("mesh.grading=0.5", ["mesh.grading", "0.5", ">= 1"]),
    ("design.section_grading=25", ["design.section_grading", "25", "<= 20"]),
    ("mesh.grading_power=5", ["mesh.grading_power", "5", "<= 4"]),
    ("mesh.axial_grading=0.5", ["mesh.axial_grading", "0.5", ">= 1"]),
])
def test_bad_values_are_rejected_with_key_value_and_range(override, words):
    with pytest.raises(ConfigError) as err:
        load_config(overrides=[override])
    msg = str(err.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)


def test_malformed_override_and_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="section.key=value"):
        load_config(overrides=["polygon=4"])
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[geometry\npolygon = 4\n")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_config(bad)


def test_unknown_key_in_file(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[geometry]\npolygon = 4\nedge = 3\n")
    with pytest.raises(ConfigError, match=r"unknown key geometry\.edge "):
        load_config(f)


def test_parse_range():
    assert parse_range("290:330:81") == (290.0, 330.0, 81)
    for bad in ("290:330", "a:b:c", "0:300:3", "290:330:0", "-1:300:3"):
        with pytest.raises(ConfigError):
            parse_range(bad)


def test_apply_overrides_does_not_mutate_input():
    data = {"geometry": {"polygon": 4}}
    apply_overrides(data, ["geometry.polygon=5"])
    assert data == {"geometry": {"polygon": 4}}
