"""benchmarks/run_all.py --update: one section of docs/benchmarks.md rerun, the others kept verbatim."""
import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def run_all():
    spec = importlib.util.spec_from_file_location("run_all", ROOT / "benchmarks" / "run_all.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _rec(name, seconds, load, source):
    return dict(name=name, command=f"benchmarks/{name}.py --x", rc=0, seconds=seconds, load_start=load,
                load_end=load + 0.5, source=source, finished="2026-12-21 09:00 UTC")


def _stress_folder(folder: Path, ok: int, failed_case: str):
    folder.mkdir(parents=True)
    cases = [dict(name="case-ok", outcome="ok", message="")] * ok + [
        dict(name=failed_case, outcome="failed", message=f"{failed_case} did not converge")]
    (folder / "stress.json").write_text(json.dumps(dict(quick=False, complete=True, cases=cases,
                                                        counts=dict(ok=ok, failed=1, BAD=0))))
    (folder / "stdout.txt").write_text(f"outcomes: ok {ok}, failed 1, BAD 0\n")


def _peer_folder(folder: Path):
    folder.mkdir(parents=True)
    (folder / "peer_skfem.json").write_text(json.dumps([dict(
        problem="torsion", free_dofs=10, rel_diff=1e-14, max_u_diff_rel=2e-13, skfem_s=8.0, twistopt_warm_s=0.1,
        ratio_skfem_over_twistopt_warm=80.0, twistopt_build_s=1.0, twistopt_first_s=1.0,
        ratio_skfem_over_twistopt_first=4.0)]))
    (folder / "stdout.txt").write_text("peer table\n")


def _document(run_all, tmp_path, names_and_folders, kept=None, kept_summary=None, quick=False):
    titles = {n: t for n, _, t, _ in run_all.suite(quick)}
    mds = {n: md for n, _, _, md in run_all.suite(quick)}
    recs = {n: rec for n, (rec, _) in names_and_folders.items()}
    folders = {n: f for n, (_, f) in names_and_folders.items()}
    meta = dict(machine=run_all.machine(), load_start=0.1, load_end=0.2, argv=["--only", *recs], date="2026-12-21")
    return run_all.document(recs, folders, {n: titles[n] for n in recs}, {n: mds[n] for n in recs}, meta, quick,
                            kept, kept_summary), titles


def _section(text, title):
    lines = text.splitlines()
    i = lines.index(f"## {title}")
    j = next((k for k in range(i + 1, len(lines)) if lines[k].startswith("## ")), len(lines))
    return lines[i:j]


def test_update_replaces_one_section_and_its_summary_and_keeps_the_others(run_all, tmp_path):
    _stress_folder(tmp_path / "old" / "stress", ok=51, failed_case="red-mu1000")
    _peer_folder(tmp_path / "old" / "peer_skfem")
    old, titles = _document(run_all, tmp_path, {
        "peer_skfem": (_rec("peer_skfem", 212, 2.9, "a" * 40), tmp_path / "old" / "peer_skfem"),
        "stress": (_rec("stress", 2214, 2.5, "b" * 40), tmp_path / "old" / "stress")})
    assert "red-mu1000" in old

    kept, kept_summary = run_all.read_document(old, titles)
    assert sorted(kept) == ["peer_skfem", "stress"] and sorted(kept_summary) == ["peer_skfem", "stress"]
    assert kept["stress"].code == "bbbbbbb" and kept["peer_skfem"].load_start == 2.9

    # rerun the stress test only: the peer section and its summary lines stay byte for byte
    _stress_folder(tmp_path / "new" / "stress", ok=52, failed_case="3d-mesh-m0")
    kept.pop("stress")
    new, _ = _document(run_all, tmp_path, {"stress": (_rec("stress", 1955, 0.5, "c" * 40),
                                                       tmp_path / "new" / "stress")}, kept, kept_summary)
    assert _section(new, titles["peer_skfem"]) == _section(old, titles["peer_skfem"])
    peer_lines = [l for l in old.splitlines() if l.startswith("- peer (")]
    assert peer_lines and all(l in new.splitlines() for l in peer_lines)
    assert "red-mu1000" not in new and "ok 51" not in new
    assert "- stress test (full, complete: True): ok 52, failed 1, BAD 0" in new
    assert "  - 3d-mesh-m0: failed: 3d-mesh-m0 did not converge" in new
    assert "1955 s wall" in "\n".join(_section(new, titles["stress"]))
    assert "it reran stress and kept the other sections" in new
    assert "aaaaaaa (1)" in new and "ccccccc (1)" in new and "bbbbbbb" not in new
    # the sections keep the suite's order (peer before stress), not the order of the rerun
    assert new.index(f"## {titles['peer_skfem']}") < new.index(f"## {titles['stress']}")


def test_update_refuses_without_only_and_a_document_of_another_mode(run_all, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        run_all.main(["--update", "--doc", str(tmp_path / "missing.md")])
    assert e.value.code == 2 and "--update needs --only" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        run_all.main(["--update", "--only", "stress", "--doc", str(tmp_path / "missing.md")])
    assert e.value.code == 2 and "cannot read the document" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        run_all.main(["--only", "stres"])
    assert e.value.code == 2 and "unknown benchmark(s) stres" in capsys.readouterr().err
    _stress_folder(tmp_path / "q" / "stress", ok=3, failed_case="x")
    quick_doc, _ = _document(run_all, tmp_path, {"stress": (_rec("stress", 9, 0.1, None), tmp_path / "q" / "stress")},
                             quick=True)
    (tmp_path / "quick.md").write_text(quick_doc)
    with pytest.raises(SystemExit) as e:
        run_all.main(["--update", "--only", "stress", "--doc", str(tmp_path / "quick.md")])
    assert e.value.code == 2 and "is a quick run and this one is full" in capsys.readouterr().err


def test_a_document_section_without_its_command_line_is_refused(run_all):
    titles = {n: t for n, _, t, _ in run_all.suite(False)}
    with pytest.raises(ValueError, match="has no command line"):
        run_all.read_document(f"# Benchmarks\n\n## {titles['stress']}\n\nsome text\n", titles)
