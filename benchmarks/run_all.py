"""Run the benchmark suite (quick or full) and generate docs/benchmarks.md.

    python benchmarks/run_all.py [--quick] [--out DIR] [--doc docs/benchmarks.md] [--reuse] [--only NAME ...]
    python benchmarks/run_all.py --only NAME ... --update      # rerun some, keep the doc's other sections

Each benchmark runs as its own process (``nice``-friendly, one at a time), its stdout
and exit code kept in DIR/NAME/{stdout.txt,run.json}.  --reuse skips a benchmark whose
run.json already exists (an interrupted suite resumes; copy a separate run there to use
it).  The document records the machine (CPU model from /proc/cpuinfo, core count) and
the load average at the start and end of the suite and of every benchmark, because on a
shared machine the load decides the times.  Quick mode = tiny meshes, short ramps; the
full settings are documented in each script and need a quiet machine.

--update (with --only) rewrites only the named benchmarks' sections and summary lines of the
existing document and keeps every other section as it stands, with its own command, exit code,
wall time, load, finish date and commit: one benchmark can be rerun after a fix without the hours
the others take.  The document's header says which sections were rerun when.
"""
from __future__ import annotations

import os
os.environ.setdefault("TWISTOPT_COMPILATION_CACHE", "off")   # reported times include compilation

import argparse
import datetime
import json
import platform
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import NamedTuple, Optional

from twistopt.commands.simulate import source_commit  # noqa: E402  (after the cache setting)

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable


def suite(quick: bool, error_models=None):
    """(name, argv (OUT = the benchmark's folder), title, markdown file written by it or None).
    error_models: error_vs_time's --models (default both; the full 3-D ladder takes hours)."""
    q = ["--quick"] if quick else []
    em = ["--models", *error_models] if error_models else []
    return [
        # full: the 3-D mesh ladder l = 1, 2, 3 at the default max_step 2 K, the step ladder (1, 0.5 K) on
        # level 1; --reuse resumes from OUT/rows.jsonl (level 3 alone is most of an hour)
        ("error_vs_time", ["benchmarks/error_vs_time.py", *q, *em, "--out", "OUT",
                           *([] if quick else ["--levels", "1", "2", "3", "--steps", "0.5", "1", "2", "--step-level",
                                               "1", "--reuse"])], "Run time against error", "error_vs_time.md"),
        # the pre-transition twist at 300.5 K: single meshes and three-level extrapolations, uniform
        # against mesh.grading = 3 and mesh.grading_power = 2, and uniform meshes with the ramp as one
        # temperature step, and uniform meshes by mesh sequencing (each level settled from the last;
        # full: uniform and nested l = 1..4, graded, power and one-step l = 2..4; the uniform and nested
        # ladders again on the 4-fold symmetric states, l = 1..4; quick: l = 1..3 each)
        ("time_to_accuracy", ["benchmarks/time_to_accuracy.py", "--run", "OUT", "--T", "300.5", "--md",
                              "OUT/time_to_accuracy.md",
                              *(["--levels-uniform", "1", "2", "3", "--levels-graded", "1", "2", "3",
                                 "--levels-power", "1", "2", "3", "--levels-onestep", "1", "2", "3",
                                 "--levels-nested", "1", "2", "3", "--levels-symmetric", "1", "2", "3"]
                                if quick else [])],
         "Run time against error before the transition: uniform, graded and power-graded meshes, one-step and "
         "nested ramps, 4-fold symmetric states",
         "time_to_accuracy.md"),
        # past the transition: the twist against the axial layers, uniform and graded towards both ends
        # (full: level 2 at 320 K, nz 40..320, mesh.axial_grading 1 and 8; quick: level 1 at 300 K)
        ("axial_ladder", ["benchmarks/axial_ladder.py", "--out", "OUT", "--md", "OUT/axial_ladder.md",
                          *(["--level", "1", "--T", "300", "--nz", "10", "20", "40", "--gradings", "1", "4"] if quick
                            else ["--level", "2", "--T", "320", "--nz", "40", "80", "160", "320", "--gradings", "1", "8"])],
         "Run time against error past the transition: axial layers, uniform and graded", "axial_ladder.md"),
        # the 3-D ramp on imposed 4-fold symmetric states: the ladder of that branch, and (--compare) one
        # level unconstrained, released and kept (full: levels 2-4 to 320 K; quick: level 1 to 300 K)
        ("symmetric_ladder", ["benchmarks/symmetric_ladder.py", "--out", "OUT", "--md", "OUT/symmetric_ladder.md",
                              *(["--levels", "1", "--T", "300", "--compare", "1"] if quick
                                else ["--levels", "2", "3", "4", "--T", "320", "--compare", "2"])],
         "The 3-D model on imposed symmetric states: one branch's mesh ladder, and the unconstrained rod's path",
         "symmetric_ladder.md"),
        # the whole rod's stability check at a symmetric state: one factorisation against the Fourier blocks
        # (full: levels 2-4, k = 4 and 2; quick: level 1)
        ("stability_check", ["benchmarks/stability_check.py", "--md", "OUT/stability_check.md",
                             *(["--levels", "1", "--repeat", "2"] if quick else ["--levels", "2", "3", "4"])],
         "The whole rod's stability check at a symmetric state: one factorisation against the Fourier blocks",
         "stability_check.md"),
        # the symmetric states' assembly from one element per orbit, against the whole rod's projected
        # (full: levels 2-3 kept 4-fold to 320 K, each assembly in its own process; quick: level 1 to 305 K)
        ("sector_assembly", ["benchmarks/sector_assembly.py", "--md", "OUT/sector_assembly.md",
                             *(["--levels", "1", "--T", "305"] if quick else ["--levels", "2", "3"])],
         "The symmetric states' assembly: one element per orbit of the turn against the whole rod's, projected",
         "sector_assembly.md"),
        ("scaling", ["benchmarks/scaling.py", *q, "--out", "OUT"], "Scaling against DOFs", "scaling.md"),
        ("peer_skfem", ["benchmarks/peer_skfem.py", *q, "--json", "OUT/peer_skfem.json"],
         "Peer comparison: scikit-fem (hand-written tangent, spsolve) vs twistopt", None),
        ("newton_work", ["benchmarks/newton_work.py", *(["--T-end", "309"] if quick else ["--trust-exact", "3"])],
         "Where a 3-D ramp's Newton iterations go", None),
        ("stress", ["-m", "twistopt", "stress", *q, "--out", "OUT"], "Numerical stress test", None),
        # every input drawn at once (the fixed sweep moves one at a time); case i depends on (seed, i) only
        *[(f"stress_random_{seed}", ["-m", "twistopt", "stress", "--random", "3" if quick else "12", "--seed",
                                     str(seed), *q, "--out", "OUT"],
           f"Numerical stress test, random designs (seed {seed})", None) for seed in (1, 2)],
        ("peer_race", ["benchmarks/peer_race.py", "--sizes", *(["8"] if quick else ["8", "16", "24", "32"])],
         "Peer race (twisted cube, others' script)", None),
        ("assembly_throughput", ["benchmarks/assembly_throughput.py", "--sizes",
                                 *(["4", "8"] if quick else ["8", "16", "24"]), "--repeat", "3" if quick else "7"],
         "Assembly throughput (others' script)", None),
        ("gel_tangent", ["benchmarks/gel_tangent.py", "--levels", *(["1"] if quick else ["1", "2", "3"]), "--repeat",
                         "5" if quick else "15"], "3-D assembly: closed-form material tangents vs jax.hessian", None),
        ("reduced_speed", ["benchmarks/reduced_speed.py", "--md", "OUT/reduced_speed.md",
                           *(["--polygons", "4", "--batches", "1", "8", "--vmap-max", "1"] if quick else
                             ["--polygons", "4", "3", "6", "--batches", "1", "8", "64", "--vmap-max", "64", "--full3d"])],
         "Reduced model: host ramp vs compiled ramp, batches", "reduced_speed.md"),
    ]


def machine() -> dict:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        mem = next(l for l in Path("/proc/meminfo").read_text().splitlines() if l.startswith("MemTotal"))
        mem = mem.split(":", 1)[1].strip()
    except (OSError, StopIteration):
        mem = "unknown"
    return dict(cpu=cpu, cores=os.cpu_count(), memory=mem, platform=platform.platform(),
                python=platform.python_version())


def run_one(name, argv, folder: Path, reuse: bool) -> dict:
    rec_path = folder / "run.json"
    if reuse and rec_path.exists():
        return json.loads(rec_path.read_text())
    folder.mkdir(parents=True, exist_ok=True)
    cmd = [PY] + [str(folder) + a[3:] if a.startswith("OUT") else a for a in argv]
    load0 = os.getloadavg()[0]
    # the code the benchmark imports is the code at its start: a commit made while it runs is not it
    source = source_commit(ROOT / "src" / "twistopt")
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    rec = dict(name=name, command=" ".join(cmd[1:]), rc=proc.returncode, seconds=time.perf_counter() - t0,
               load_start=load0, load_end=os.getloadavg()[0], source=source,
               finished=datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"))
    (folder / "stdout.txt").write_text(proc.stdout + ("\n--- stderr (tail) ---\n" + proc.stderr[-3000:]
                                                      if proc.returncode else ""))
    rec_path.write_text(json.dumps(rec, indent=1))
    print(f"{name}: rc {rec['rc']}, {rec['seconds']:.0f} s, load {load0:.1f} -> {rec['load_end']:.1f}", flush=True)
    return rec


def _section(title, rec, folder: Path, md_name):
    lines = [f"## {title}", "",
             f"`{rec['command']}` -- exit code {rec['rc']}, {rec['seconds']:.0f} s wall, load average "
             f"{rec['load_start']:.1f} -> {rec['load_end']:.1f}"
             + (f", finished {rec['finished']}" if rec.get("finished") else "")
             + f", code {_commit(rec.get('source'))}", ""]
    md = folder / md_name if md_name else None
    if md is not None and md.exists():
        lines += [md.read_text().strip(), ""]
        pngs = sorted(p.name for p in folder.glob("*.png"))
        if pngs:
            lines += ["Plots (in the run folder, not committed): " + ", ".join(pngs), ""]
    else:
        text = (folder / "stdout.txt").read_text() if (folder / "stdout.txt").exists() else ""
        if "| --- |" in text or "|---|" in text:
            lines += [text.strip(), ""]
        else:
            lines += ["```", text.strip()[-12000:], "```", ""]
    return lines


def _commit(source) -> str:
    """A run.json's source commit, short (records written before it was kept: 'unrecorded')."""
    if not source:
        return "unrecorded"
    return source[:7] + ("+dirty" if source.endswith("+dirty") else "")


def _and(names) -> str:
    """'a', 'a and b', 'a, b and c'."""
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _counts(items) -> list:
    out = {}
    for x in items:
        out[x] = out.get(x, 0) + 1
    return sorted(out.items(), key=lambda kv: -kv[1])


def document(recs, folders, titles, mds, meta, quick, kept=None, kept_summary=None) -> str:
    """The markdown document.  recs: {benchmark: run.json} run (or reused) now; kept / kept_summary:
    {benchmark: KeptSection} / {benchmark: summary lines} taken from an earlier document (--update)."""
    kept, kept_summary = kept or {}, kept_summary or {}
    m = meta["machine"]
    order = [n for n, *_ in suite(quick, meta.get("error_models")) if n in recs or n in kept]
    loads_of = {n: ((recs[n]["load_start"], recs[n]["load_end"]) if n in recs else
                    (kept[n].load_start, kept[n].load_end)) for n in order}
    codes = [_commit(recs[n].get("source")) if n in recs else kept[n].code for n in order]
    lines = ["# Benchmarks", "",
             f"Generated by `benchmarks/run_all.py{''.join(' ' + a for a in meta.get('argv', []))}` on {meta['date']}"
             + (f": it reran {_and([n for n in order if n in recs])} and kept the other sections of the previous "
                "document as they stood (each section gives its own command, date and commit)" if kept else "")
             + ". Runs with full settings that are too long for the suite (mesh ladders through the transition, "
             "reduced against 3-D, the reduced model's section ladder) are recorded with their commands in "
             "`docs/measurements.md`.", ""]
    loads = [v for pair in loads_of.values() for v in pair]
    if quick:
        lines += [QUICK_MARK + " The times are noisy on this shared 2-core "
                  f"machine (1-min load average {min(loads):.1f}-{max(loads):.1f} during the run, the suite's own "
                  "process included); the error tables use meshes far too coarse for the asymptotic regime, so the "
                  "fitted rates and the 1 % / 0.1 % settings are illustrations of the method, not results. Re-run "
                  "`python benchmarks/run_all.py` (full settings) on a quiet machine.", ""]
    if not quick and max(loads) > 1.5:
        lines += [f"**The machine was not quiet for all of this run** (1-min load average up to {max(loads):.1f} on "
                  f"{os.cpu_count()} cores; each section gives its own): times are upper bounds.", ""]
    if meta.get("error_models") and set(meta["error_models"]) != {"full3d", "reduced"}:
        lines += [f"`error_vs_time` ran for {', '.join(meta['error_models'])} only (`--error-models`): the 3-D mesh "
                  "ladder 1-3 through the transition takes hours on this machine; its last run is in "
                  "`docs/measurements.md`.", ""]
    lines += ["## Machine", "",
              f"- CPU: {m['cpu']}", f"- cores: {m['cores']}", f"- memory: {m['memory']}",
              f"- platform: {m['platform']}, Python {m['python']}",
              "- code (git commit of src/twistopt per benchmark, `run.json` source): "
              + ", ".join(f"{c} ({n})" for c, n in _counts(codes)),
              f"- load average (1 min) at the start of the first benchmark: {loads_of[order[0]][0]:.2f}; at the end "
              f"of the last: {loads_of[order[-1]][1]:.2f} (each benchmark's own start/end load is in its section); "
              f"when this document was written: {meta['load_start']:.2f} -> {meta['load_end']:.2f}"
              + (" (some benchmarks reused from an earlier run with --reuse)" if meta.get("reused") else ""), ""]
    missing = [n for n, *_ in suite(quick, meta.get("error_models")) if n not in order]
    if missing:
        lines += ["**Not in this document** (left out with --only): " + ", ".join(missing) + ".", ""]
    fresh = summary(folders)
    lines += [SUMMARY_TITLE, ""]
    for n in SUMMARY_ORDER:
        lines += fresh.get(n, []) if n in recs else kept_summary.get(n, []) if n in kept else []
    lines += [""]
    for n in order:
        lines += _section(titles[n], recs[n], folders[n], mds[n]) if n in recs else kept[n].lines
    return "\n".join(lines) + "\n"


def _load(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


SUMMARY_TITLE = "## Summary (read from this run's JSON files)"
SUMMARY_ORDER = ("peer_skfem", "error_vs_time", "scaling", "stress")   # summary() writes these, in this order
QUICK_MARK = "**This is a QUICK run (tiny meshes, short ramps).**"


def summary(folders) -> dict:
    """Headline numbers read back from the benchmarks' JSON files, {benchmark: lines} (absent ones skipped)."""
    out = {}
    peer = _load(folders["peer_skfem"] / "peer_skfem.json") if "peer_skfem" in folders else None
    if peer:
        out["peer_skfem"] = [
            f"- peer ({r['problem']}, {r['free_dofs']} free DOFs): scikit-fem and twistopt agree to "
            f"{r['rel_diff']:.1e} relative (displacements {r['max_u_diff_rel']:.1e}); scikit-fem Newton "
            f"{r['skfem_s']:.2f} s vs twistopt warm {r['twistopt_warm_s']:.3f} s "
            f"({r['ratio_skfem_over_twistopt_warm']:.0f}x) and first call incl. compile "
            f"{r['twistopt_build_s'] + r['twistopt_first_s']:.2f} s "
            f"({r['ratio_skfem_over_twistopt_first']:.2f}x)" for r in peer]
    evt = _load(folders["error_vs_time"] / "error_vs_time.json") if "error_vs_time" in folders else None
    if evt:
        out["error_vs_time"] = lines = []
        for model, m in evt["models"].items():
            for k, a in m["analysis"].items():
                if a.get("degenerate") or a.get("missing") or a.get("branches"):
                    lines.append(f"- {model} {k}: {a['note']}")
                else:
                    lines.append(f"- {model} {k}: Richardson value {a['value']:.4e} +- {a['error_bar']:.1e}, rate "
                                 f"{a['rate']:.2f}{' (assumed)' if a['rate_assumed'] else ' (observed)'}")
    sc = _load(folders["scaling"] / "scaling.json") if "scaling" in folders else None
    if sc:
        out["scaling"] = lines = [f"- scaling exponents ({mesh}): " + ", ".join(f"{k} {v:.2f}" for k, v in e.items())
                                  for mesh, e in sc["exponents"].items()]
        p = sc.get("ramp_profile")
        if p:
            for i, c in enumerate(p["calls"]):
                pred = c["timings"].get("predictor", 0.0)
                lines.append(f"- ramp profile, {'first' if i == 0 else 'second'} call ({p['dofs']} DOFs): "
                             f"{c['wall_s']:.2f} s wall, predictor {pred:.2f} s ({100 * pred / c['wall_s']:.0f} %), "
                             f"factorisation {c['timings'].get('factor', 0.0):.2f} s")
    st = _load(folders["stress"] / "stress.json") if "stress" in folders else None
    if st:
        out["stress"] = lines = [f"- stress test ({'quick' if st.get('quick') else 'full'}, complete: {st['complete']}): "
                                 + ", ".join(f"{k} {v}" for k, v in st["counts"].items())]
        lines += [f"  - {c['name']}: {c['outcome']}: {c['message'][:300]}" for c in st["cases"] if c["outcome"] != "ok"]
    return out


def summary_owner(line: str, previous: Optional[str]) -> Optional[str]:
    """Which benchmark wrote a summary line of a generated document (indented lines: the one above's)."""
    if line.startswith("  - "):
        return previous
    for prefix, name in (("- peer (", "peer_skfem"), ("- full3d ", "error_vs_time"), ("- reduced ", "error_vs_time"),
                         ("- scaling exponents", "scaling"), ("- ramp profile", "scaling"), ("- stress test", "stress")):
        if line.startswith(prefix):
            return name
    return None


_HEADER = re.compile(r"^`(?P<command>.*)` -- exit code (?P<rc>-?\d+), (?P<seconds>[\d.]+) s wall, load average "
                     r"(?P<load_start>[\d.]+) -> (?P<load_end>[\d.]+)(, finished (?P<finished>[^,]+))?, "
                     r"code (?P<code>\S+)$")


class KeptSection(NamedTuple):
    """A section of an earlier document, kept verbatim by --update."""
    lines: list          # from its "## title" line to the line before the next section
    code: str            # its commit as the document printed it ("unrecorded" where it had none)
    load_start: float
    load_end: float


def read_document(text: str, titles: dict) -> tuple:
    """An earlier generated document -> ({benchmark: KeptSection}, {benchmark: summary lines}).
    titles: {benchmark: section title}.  Raises ValueError on a document this script did not write."""
    by_title = {t: n for n, t in titles.items()}
    chunks, cur = [], None
    for line in text.splitlines():
        if line.startswith("## "):
            cur = [line]
            chunks.append(cur)
        elif cur is not None:
            cur.append(line)
    sections, summaries = {}, {}
    for chunk in chunks:
        title = chunk[0][3:]
        if chunk[0] == SUMMARY_TITLE:
            owner = None
            for line in chunk[1:]:
                owner = summary_owner(line, owner)
                if owner is not None:
                    summaries.setdefault(owner, []).append(line)
            continue
        if title not in by_title:
            continue
        head = next((_HEADER.match(l) for l in chunk[1:] if l.startswith("`")), None)
        if head is None:
            raise ValueError(f"section {title!r} of the document has no command line that this script writes")
        while chunk and not chunk[-1].strip():
            chunk = chunk[:-1]
        sections[by_title[title]] = KeptSection(chunk + [""], head["code"], float(head["load_start"]),
                                                float(head["load_end"]))
    return sections, summaries


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=None, help="run folder (default benchmarks/out/quick or benchmarks/out/full)")
    ap.add_argument("--doc", default=str(ROOT / "docs" / "benchmarks.md"))
    ap.add_argument("--reuse", action="store_true", help="keep benchmarks that already have a run.json")
    ap.add_argument("--only", nargs="+", default=None)
    ap.add_argument("--update", action="store_true",
                    help="with --only: rewrite only those sections of --doc, keep its others as they stand")
    ap.add_argument("--error-models", nargs="+", default=None, choices=["full3d", "reduced"],
                    help="error_vs_time's models (default both; the full 3-D ladder 1-3 takes hours)")
    a = ap.parse_args(argv)
    names = [n for n, *_ in suite(a.quick, a.error_models)]
    unknown = sorted(set(a.only or []) - set(names))
    if unknown:
        ap.error(f"--only: unknown benchmark(s) {', '.join(unknown)}; allowed: {', '.join(names)}")
    kept = kept_summary = None
    if a.update:
        if not a.only:
            ap.error("--update needs --only (the benchmarks to rerun); without it the whole document is rewritten")
        try:
            old = Path(a.doc).read_text()
            kept, kept_summary = read_document(old, {n: t for n, _, t, _ in suite(a.quick, a.error_models)})
        except (OSError, ValueError) as e:
            ap.error(f"--update: cannot read the document to update ({a.doc}): {e}")
        if (QUICK_MARK in old) != a.quick:
            ap.error(f"--update: {a.doc} is a {'quick' if QUICK_MARK in old else 'full'} run and this one is "
                     f"{'quick' if a.quick else 'full'}: their sections cannot share a document")
        kept = {n: k for n, k in kept.items() if n not in a.only}
    out = Path(a.out) if a.out else ROOT / "benchmarks" / "out" / ("quick" if a.quick else "full")
    meta = dict(error_models=a.error_models, machine=machine(), load_start=os.getloadavg()[0], argv=list(sys.argv[1:] if argv is None else argv),
                date=datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"))
    recs, folders, titles, mds = {}, {}, {}, {}
    for name, argv_, title, md in suite(a.quick, a.error_models):
        if a.only and name not in a.only:
            continue
        folders[name], titles[name], mds[name] = out / name, title, md
        meta["reused"] = meta.get("reused", False) or (a.reuse and (out / name / "run.json").exists())
        recs[name] = run_one(name, argv_, out / name, a.reuse)
    meta["load_end"] = os.getloadavg()[0]
    doc = Path(a.doc)
    doc.parent.mkdir(parents=True, exist_ok=True)
    text = document(recs, folders, titles, mds, meta, a.quick, kept, kept_summary)
    tmp = doc.with_name(doc.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(doc)    # atomic: an interrupted write never leaves half a document
    print(f"-> {doc}")
    return 0 if all(r["rc"] == 0 for r in recs.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
