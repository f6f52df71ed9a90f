"""Bad input for every registered command: one line on stderr, exit code 2, nothing written.

The list of commands is read from the parser, so a new subcommand is covered (and must
accept --out/--set like the others, or be listed in SPECIAL).
"""
import argparse

import pytest

from twistopt.cli import build_parser, main


def _commands():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sorted(sub.choices)


#: how to call each command with its required arguments and an output folder
SPECIAL = {"study": lambda out: ["study", "size", "--out", out]}
#: extra arguments a command needs to get past its own checks (sweep needs a grid)
EXTRA = {"sweep": ["--set", "sweep.strip_aspect=[0.5, 1.0]"]}
NEEDS_OUT = {"simulate", "optimise", "optimize", "sweep", "calibrate", "stress"}

BAD = [  # (--set value, words the one-line message must contain)
    ("geometry.polgon=4", ["geometry.polgon"]),                      # unknown key
    ('geometry.polygon="four"', ["geometry.polygon", "four"]),       # wrong type
    ("geometry.edge_um=0", ["geometry.edge_um", "0"]),               # zero size
    ("geometry.length_mm=-1.0", ["geometry.length_mm", "-1"]),       # negative size
    ("geometry.strip_fraction=1.5", ["geometry.strip_fraction", "1.5"]),  # c/a > 1
    ("geometry.polygon=2", ["geometry.polygon", "2"]),               # n < 3
    ("load.ph=-1.0", ["load.ph", "-1"]),                             # pH < 0
    ("load.ph=14.5", ["load.ph", "14.5"]),                           # pH > 14
    ("load.T_start_K=0.0", ["load.T_start_K", "0"]),                 # T <= 0
    ("load.T_end_K=-10.0", ["load.T_end_K", "-10"]),                 # T <= 0
    ("model.kind=fem2d", ["model.kind", "fem2d"]),                   # unknown model kind
    ("mesh.refinement=0", ["mesh.refinement", "0"]),                 # zero mesh size
]


def _argv(command, out):
    if command in SPECIAL:
        return SPECIAL[command](str(out))
    base = [command]
    if command in NEEDS_OUT:
        base += ["--out", str(out)]
    return base + EXTRA.get(command, [])


def _assert_one_line_2(code, capsys, words):
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert code == 2, (code, err)
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)


def test_every_command_is_covered():
    known = set(NEEDS_OUT) | set(SPECIAL) | {"swell"}
    missing = set(_commands()) - known
    assert not missing, f"add these commands to tests/test_bad_input.py: {missing}"


@pytest.mark.parametrize("command", _commands())
@pytest.mark.parametrize("setting, words", BAD, ids=[b[0] for b in BAD])
def test_bad_config_value(command, setting, words, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(_argv(command, out) + ["--set", setting])
    _assert_one_line_2(code, capsys, words)
    assert not out.exists() or not any(out.rglob("*")), f"{command} left files behind: {list(out.rglob('*'))}"


@pytest.mark.parametrize("command", _commands())
def test_unknown_key_in_config_file(command, tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[geometry]\npolygon = 4\nwidth_um = 3.0\n")
    out = tmp_path / "out"
    argv = _argv(command, out)
    if command == "study":
        argv += ["--base", str(cfg)]
    else:
        argv.insert(1, str(cfg))
    code = main(argv)
    _assert_one_line_2(code, capsys, ["geometry.width_um"])
    assert not out.exists()


@pytest.mark.parametrize("command", sorted(NEEDS_OUT & set(_commands())))
def test_unwritable_output_folder(command, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code = main(_argv(command, blocker / "sub"))
    _assert_one_line_2(code, capsys, ["--out"])
    assert blocker.read_text() == "x"


@pytest.mark.parametrize("command", sorted(NEEDS_OUT & set(_commands())))
def test_an_output_folder_that_is_a_file(command, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    _assert_one_line_2(main(_argv(command, blocker)), capsys, ["--out", "is a file, not a folder"])
    assert blocker.read_text() == "x"


def test_swell_unwritable_output_folder(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    _assert_one_line_2(main(["swell", "--out", str(blocker / "sub")]), capsys, ["--out"])


def test_stress_only_matching_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    _assert_one_line_2(main(["stress", "--out", str(out), "--only", "no-such-case"]), capsys,
                       ["--only", "no-such-case"])
    assert not out.exists()
