"""result.json's software record names the code: the git commit of the package's source tree."""
import subprocess

from twistopt.commands.simulate import software, source_commit


def _git(cwd, *args):
    return subprocess.run(["git", "-C", str(cwd), "-c", "user.name=t", "-c", "user.email=t@t", *args],
                          capture_output=True, text=True, check=True).stdout.strip()


def test_source_commit_names_the_commit_and_a_dirty_tree(tmp_path):
    pkg = tmp_path / "repo" / "pkg"
    pkg.mkdir(parents=True)
    (pkg / "m.py").write_text("x = 1\n")
    _git(tmp_path / "repo", "init", "-q")
    _git(tmp_path / "repo", "add", ".")
    _git(tmp_path / "repo", "commit", "-q", "-m", "one")
    head = _git(tmp_path / "repo", "rev-parse", "HEAD")
    assert len(head) == 40 and source_commit(pkg) == head
    (tmp_path / "repo" / "other.txt").write_text("untracked, outside the package\n")
    assert source_commit(pkg) == head
    (pkg / "m.py").write_text("x = 2\n")
    assert source_commit(pkg) == head + "+dirty"


def test_outside_a_checkout_there_is_no_commit(tmp_path):
    assert source_commit(tmp_path) is None
    assert source_commit(tmp_path / "missing") is None
    assert "source" in software()


def test_the_software_record_is_taken_once_at_launch(monkeypatch):
    """Results written later in a run name the code as launched, even if the tree changed since."""
    from twistopt.commands import simulate

    trees = iter(["a" * 40, "b" * 40 + "+dirty"])
    monkeypatch.setattr(simulate, "source_commit", lambda package_dir: next(trees))
    simulate._software_at_first_call.cache_clear()
    try:
        first = software()
        first["source"] = "changed by a caller"
        assert software()["source"] == "a" * 40          # the same record, and callers get copies
    finally:
        simulate._software_at_first_call.cache_clear()


def _openblas_threads(prelude: str, env: dict) -> list[int]:
    import json as _json
    import os
    import subprocess
    import sys

    code = (prelude + "import twistopt, json, threadpoolctl, scipy.sparse.linalg\n"
            "print(json.dumps([i['num_threads'] for i in threadpoolctl.threadpool_info() "
            "if i['internal_api'] == 'openblas']))")
    full = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    full.update(env, TWISTOPT_COMPILATION_CACHE="off")
    out = subprocess.run([sys.executable, "-c", code], env=full, capture_output=True, text=True, check=True)
    return _json.loads(out.stdout.strip().splitlines()[-1])


def test_openblas_runs_on_one_thread_unless_the_user_chose():
    """twistopt pins OpenBLAS to one thread (its threads spin against XLA's and PARDISO's and make
    the reduced model's results depend on the core count), whether numpy was imported first or
    not; a user's OPENBLAS_NUM_THREADS is kept."""
    import os

    assert set(_openblas_threads("", {})) == {1}
    assert set(_openblas_threads("import numpy, scipy.linalg\n", {})) == {1}
    if (os.cpu_count() or 1) >= 2:
        assert set(_openblas_threads("", {"OPENBLAS_NUM_THREADS": "2"})) == {2}
