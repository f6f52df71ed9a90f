"""Run time needed for a twist within 1 % (0.1 %) of the extrapolated value, from mesh ladders.

    python benchmarks/time_to_accuracy.py --family NAME=DIR [--family NAME=DIR ...] --T T
        [--reference NAME] [--md FILE]
    python benchmarks/time_to_accuracy.py --run OUT [--levels-uniform 1 2 3 4] [--levels-graded 2 3 4]
        [--grading 3] [--levels-power 2 3 4] [--power 2] [--levels-onestep 2 3 4] [--levels-nested 1 2 3 4]
        [--symmetry 4] [--levels-symmetric 1 2 3 4] [--T 300.5] [--md FILE]

--run OUT first runs (or reuses) the four ladders `pre_transition_ladder.py` would, ending at T:
uniform meshes in OUT/uniform, `mesh.grading` = G in OUT/graded, `mesh.grading_power` = P in
OUT/power, the uniform meshes again with the ramp as one temperature step (`--one-step`:
the step control; before the limit point the end state is unique) in OUT/onestep, and the uniform
meshes by mesh sequencing (`--nested`: each level after the first settles at T from the previous
level's state; its run time is cumulative, so a nested triple costs its finest level's time, not
the sum) in OUT/nested, and the uniform meshes solved on the K-fold symmetric states (`--symmetry
K`, `model.symmetry`; before the transition every state keeps the square's 4-fold symmetry, and
each state's stability in the whole rod is checked and timed), ramped in OUT/uniform_kK and
nested in OUT/nested_kK (--symmetry 1: neither); it takes the
power-graded family as the reference (its meshes are one family, so its extrapolation is the
one Richardson's assumptions fit best).

Each DIR holds one mesh family's `pre_transition_ladder.py` runs (its LEVEL json files) that
ended at T_end = T, so the twist compared is the converged state at T itself, not an
interpolation between steps.  The reference is the Richardson extrapolation (observed rate) of
the three finest levels of the family --reference (default: the family with the most DOFs);
the other families' own extrapolations are printed beside it as the independent check.
Rows: every single mesh (its run time, its error), and every three consecutive levels of a
family extrapolated together (the sum of their run times, the error of the extrapolated value).
Run times are those the ladder recorded (wall time including compilation, one run each; a
nested level's includes the coarser levels it started from).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import twistopt  # noqa: F401  (float64)
from twistopt.convergence import richardson


def load_family(folder: Path, T: float) -> list[dict]:
    rows = [json.loads(f.read_text()) for f in sorted(folder.glob("l*.json"))]
    rows = [r for r in rows if abs(r["T"][-1] - T) < 1e-9]
    if not rows:
        raise SystemExit(f"--family {folder}: no ladder run ends at T = {T:g} K")
    return sorted(rows, key=lambda r: r["level"])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", action="append", default=[], help="NAME=DIR of one mesh family's runs")
    ap.add_argument("--T", type=float, default=300.5, help="the ladder runs' T_end [K]")
    ap.add_argument("--reference", default=None, help="family whose three finest levels give the reference")
    ap.add_argument("--run", default=None, metavar="OUT", help="run the uniform and graded ladders into OUT first")
    ap.add_argument("--levels-uniform", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--levels-graded", type=int, nargs="+", default=[2, 3, 4])
    ap.add_argument("--grading", type=float, default=3.0)
    ap.add_argument("--levels-power", type=int, nargs="+", default=[2, 3, 4])
    ap.add_argument("--power", type=float, default=2.0, help="mesh.grading_power of the power family")
    ap.add_argument("--levels-onestep", type=int, nargs="+", default=[2, 3, 4],
                    help="uniform meshes with the ramp as one temperature step (a step-control family)")
    ap.add_argument("--levels-nested", type=int, nargs="+", default=[1, 2, 3, 4],
                    help="uniform meshes, each level after the first settled from the previous one (mesh sequencing)")
    ap.add_argument("--symmetry", type=int, default=4,
                    help="model.symmetry of the symmetric families (uniform and nested; 1: none)")
    ap.add_argument("--levels-symmetric", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--md", default=None)
    a = ap.parse_args(argv)
    if a.run:
        import pre_transition_ladder as ladder
        out = Path(a.run)
        ladder.main(["--levels", *map(str, a.levels_uniform), "--T-end", f"{a.T:g}", "--out", str(out / "uniform")])
        ladder.main(["--levels", *map(str, a.levels_graded), "--T-end", f"{a.T:g}", "--grading", f"{a.grading:g}",
                     "--out", str(out / "graded")])
        ladder.main(["--levels", *map(str, a.levels_power), "--T-end", f"{a.T:g}", "--grading-power",
                     f"{a.power:g}", "--out", str(out / "power")])
        ladder.main(["--levels", *map(str, a.levels_onestep), "--T-end", f"{a.T:g}", "--one-step",
                     "--out", str(out / "onestep")])
        ladder.main(["--levels", *map(str, a.levels_nested), "--T-end", f"{a.T:g}", "--nested",
                     "--out", str(out / "nested")])
        a.family += [f"uniform={out / 'uniform'}", f"graded {a.grading:g}={out / 'graded'}",
                     f"power {a.power:g}={out / 'power'}", f"uniform, one step={out / 'onestep'}",
                     f"uniform, nested={out / 'nested'}"]
        if a.symmetry > 1:
            k = a.symmetry
            levels = [str(lv) for lv in a.levels_symmetric]
            ladder.main(["--levels", *levels, "--T-end", f"{a.T:g}", "--symmetry", str(k),
                         "--out", str(out / f"uniform_k{k}")])
            ladder.main(["--levels", *levels, "--T-end", f"{a.T:g}", "--symmetry", str(k), "--nested",
                         "--out", str(out / f"nested_k{k}")])
            a.family += [f"uniform, {k}-fold={out / f'uniform_k{k}'}", f"uniform, nested, {k}-fold={out / f'nested_k{k}'}"]
        a.reference = a.reference or f"power {a.power:g}"
    if not a.family:
        raise SystemExit("give --family NAME=DIR (one or more) or --run OUT")
    fams = {}
    for spec in a.family:
        name, _, folder = spec.partition("=")
        fams[name] = load_family(Path(folder), a.T)
    ref_name = a.reference or max(fams, key=lambda k: fams[k][-1]["dofs"])
    if len(fams[ref_name]) < 3:
        raise SystemExit(f"--reference {ref_name}: needs three levels, has {len(fams[ref_name])}")

    def extrapolate(rows):
        return richardson([r["twist"][-1] for r in rows], [1.0 / r["level"] for r in rows])

    R = extrapolate(fams[ref_name][-3:])
    ref = R["value"]
    md = [f"Twist at {a.T:g} K (each run ends there): reference {ref:.6e} rad = Richardson extrapolation of "
          f"family '{ref_name}', levels {', '.join(str(r['level']) for r in fams[ref_name][-3:])} "
          f"(rate {R['rate']:.2f}{', ASSUMED' if R['rate_assumed'] else ', observed'}).", ""]
    md += ["| family | levels | DOFs (finest) | run time [s] | twist [rad] | error vs reference | rate |",
           "|---|---|---|---|---|---|---|"]
    entries = []             # dict(family, levels, kind: mesh | extrapolated | reference, dofs, seconds, value, rate)
    for name, rows in fams.items():
        for r in rows:
            entries.append(dict(family=name, levels=f"{r['level']}", kind="mesh", dofs=r["dofs"],
                                seconds=r["seconds"], value=r["twist"][-1], rate=""))
        for i in range(len(rows) - 2):
            trip = rows[i:i + 3]
            E = extrapolate(trip)
            is_ref = name == ref_name and i == len(rows) - 3
            entries.append(dict(family=name, levels="extrapolated " + "/".join(str(r["level"]) for r in trip)
                                + (" (the reference)" if is_ref else ""),
                                kind="reference" if is_ref else "extrapolated", dofs=trip[-1]["dofs"],
                                # a nested level's time already holds the coarser levels it started from
                                seconds=(trip[-1]["seconds"] if trip[-1].get("cumulative")
                                         else sum(r["seconds"] for r in trip)), value=E["value"],
                                rate=f"{E['rate']:.2f}{' assumed' if E['rate_assumed'] else ''}"))
    entries.sort(key=lambda e: e["seconds"])
    for e in entries:
        md.append(f"| {e['family']} | {e['levels']} | {e['dofs']} | {e['seconds']:.1f} | {e['value']:.6e} | "
                  f"{abs(e['value'] - ref) / abs(ref):.2%} | {e['rate']} |")
    md.append("")
    for tol in (0.01, 0.001):
        ok = [e for e in entries if abs(e["value"] - ref) <= tol * abs(ref) and e["kind"] != "reference"]
        single = [e for e in ok if e["kind"] == "mesh"]
        best = f"{ok[0]['family']} {ok[0]['levels']} in {ok[0]['seconds']:.1f} s" if ok else "none"
        best_single = (f"{single[0]['family']} level {single[0]['levels']} in {single[0]['seconds']:.1f} s"
                       if single else "none")
        md.append(f"- within {tol:.1%} of the reference (the reference itself left out): cheapest {best}; "
                  f"cheapest single mesh: {best_single}")
    for name, rows in fams.items():     # a symmetric family's answer is the whole rod's only where its states are stable
        if any(r.get("symmetry", 1) > 1 for r in rows):
            neg = [r.get("whole_rod_negative_eigenvalues") for r in rows]
            changes = [c for r in rows for c in r.get("symmetry_changes", [])]
            md.append(f"- {name}: whole-rod negative eigenvalues at {a.T:g} K by level "
                      f"{', '.join(f'{r['level']}: {v}' for r, v in zip(rows, neg))}; symmetry changes on the way: "
                      f"{changes if changes else 'none'}; its DOFs are the unknowns of the symmetric states (the whole "
                      f"rod has {rows[0]['symmetry']} times as many)")
    text = "\n".join(md)
    print(text)
    if a.md:
        Path(a.md).write_text(text + "\n")


if __name__ == "__main__":
    main()
