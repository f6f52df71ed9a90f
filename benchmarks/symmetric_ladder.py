"""The 3-D ramp on imposed k-fold symmetric states (model.symmetry): the mesh ladder of one branch,
and the same physics as the unconstrained rod at a fraction of its unknowns.

    python benchmarks/symmetric_ladder.py [--levels 2 3 4] [--k 4] [--T 320] [--compare LEVEL]
        [--out DIR] [--md FILE]

The problem of `error_vs_time.py` (the paper's square, mu_e/NkT = 1, pH 2), ramp 290 -> T on each
level's default mesh.  Past the transition the unconstrained ramps of levels 1-4 end in states of
different symmetry (docs/measurements.md, 2026-12-24), so no mesh ladder runs through them.  Here
every level keeps the imposed k-fold symmetry to T (`release_symmetry=False`): one branch, whose
twist at T is extrapolated over the levels (Richardson in h = 1/level from the three finest), and
each row records where that branch is unstable in the whole rod (the first T whose full tangent has
negative eigenvalues, and their number at T): a level whose symmetric states stay stable to T holds
the whole rod's path there.

--compare LEVEL also runs that level unconstrained and with the symmetry released at the first
whole-rod instability (`release_symmetry=True`, the default of `model.symmetry`), each from the
reference state: their run times and end states (the released ramp should follow the unconstrained
one to its bifurcation, leave it as the unconstrained ramp does, and go on in the symmetry the
path keeps: "symmetry changes" lists where the imposed symmetry changed, and to what).

Rows are kept in DIR (one json per run), so a rerun reuses them; times are wall time with
compilation, one process.
"""
from __future__ import annotations

import os
os.environ.setdefault("TWISTOPT_COMPILATION_CACHE", "off")   # reported times include compilation

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

import twistopt  # noqa: F401  (float64)
from error_vs_time import _spec                 # the same pinned problem (mu_e/NkT = 1) as the other ladders
from twistopt.convergence import richardson
from twistopt.io.files import write_json_atomic


#: The smallest observed rate of the three finest levels whose extrapolation serves as a reference.
MIN_RATE = 0.5


def run(level: int, k: int, release: bool, T: float, out: Path) -> dict:
    """One ramp 290 -> T on `level`'s default mesh with model.symmetry = k -> its row (reused if saved)."""
    from twistopt.config import Solver
    from twistopt.mesh.actuator import mesh_resolution
    from twistopt.models.full3d import build_full3d, run_ramp, symmetry_order, unconstrained

    path = out / f"l{level}_k{k}_{'released' if release else 'kept'}_T{T:g}.json"
    if path.exists():
        return json.loads(path.read_text())
    s = Solver()
    t0 = time.perf_counter()
    model = build_full3d(dataclasses.replace(_spec(False), symmetry=k, release_symmetry=release),
                         resolution=mesh_resolution(level))
    r = run_ramp(model, 290.0, T, step=s.step_K, min_step=s.min_step_K, max_step=s.max_step_K, rtol=s.rtol,
                 max_newton=s.max_newton)
    seconds = time.perf_counter() - t0
    h = r.history
    twist = np.array([x["twist"] for x in h])
    i = int(np.argmax(np.abs(twist)))
    whole = [(x["T"], x.get("whole_rod_negative_eigenvalues")) for x in h]
    row = dict(level=level, k=k, release=release, T=T, unknowns=model.dofs, whole_rod_dofs=unconstrained(model).dofs,
               seconds=seconds, steps=len(h) - 1, newton=r.work["iterations"], snaps=len(r.snaps),
               twist=float(twist[-1]), max_twist=float(twist[i]), T_max=float(h[i]["T"]),
               strip_moments=[float(m) for m in h[-1]["strip_moments"]],
               symmetry_kept=symmetry_order(h[-1]["strip_moments"]), end_deflection=float(h[-1]["end_deflection"]),
               first_unstable_T=next((T_ for T_, n in whole if n), None), end_negative=whole[-1][1],
               released=r.released, symmetry_changes=[list(c) for c in r.symmetry_changes], message=r.message)
    write_json_atomic(path, row)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, nargs="+", default=[2, 3, 4])
    ap.add_argument("--k", type=int, default=4, help="the imposed rotational symmetry (divides n = 4)")
    ap.add_argument("--T", type=float, default=320.0)
    ap.add_argument("--compare", type=int, default=None, help="also run this level unconstrained and released")
    ap.add_argument("--out", default="benchmarks/out/symmetric_ladder")
    ap.add_argument("--md", default=None, help="also write the tables as markdown to this file")
    a = ap.parse_args(argv)
    if a.levels != sorted(set(a.levels)):
        raise SystemExit(f"--levels {a.levels}: distinct, increasing")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for level in a.levels:
        rows.append(run(level, a.k, False, a.T, out))
        r = rows[-1]
        print(f"level {level}: {r['unknowns']} unknowns ({r['whole_rod_dofs']} DOFs), {r['seconds']:.1f} s, twist "
              f"{r['twist']:.6f} rad, first unstable in the whole rod at {r['first_unstable_T']}", flush=True)
    ext = richardson([r["twist"] for r in rows], [1.0 / r["level"] for r in rows]) if len(rows) >= 3 else None
    # errors only against an extrapolation from the asymptotic range (the section's singular strip corners
    # give rate ~1 at best; below 0.5 the levels are not converging at a rate, and no error is honest)
    ref = ext["value"] if ext and not ext["rate_assumed"] and ext["rate"] >= MIN_RATE else None
    md = [f"Imposed {a.k}-fold symmetry kept to {a.T:g} K (`benchmarks/symmetric_ladder.py --levels "
          f"{' '.join(map(str, a.levels))} --k {a.k} --T {a.T:g}`): the paper's square, mu_e/NkT = 1, pH 2, ramp "
          f"290 -> {a.T:g} K on each level's default mesh; wall time with compilation; 'whole rod': the first T "
          "whose state has negative eigenvalues of the whole rod's tangent (a symmetry-breaking mode), and their "
          f"number at {a.T:g} K" + (f"; errors against the extrapolation {ref:.6f} rad." if ref is not None else
                                    "; no errors: the levels are not in the asymptotic range (below)." if ext else "."),
          "", "| level | unknowns | whole-rod DOFs | time [s] | Newton | snaps | twist [rad] | error | max twist [rad] "
          "| whole rod unstable from [K] | negative at T |", "|" + "---|" * 11]
    for r in rows:
        err = f"{abs(r['twist'] - ref) / abs(ref):.2%}" if ref is not None else "-"
        unst = "stable" if r["first_unstable_T"] is None else f"{r['first_unstable_T']:.3f}"
        md.append(f"| {r['level']} | {r['unknowns']} | {r['whole_rod_dofs']} | {r['seconds']:.1f} | {r['newton']} | "
                  f"{r['snaps']} | {r['twist']:.6f} | {err} | {r['max_twist']:.6f} | {unst} | {r['end_negative']} |")
    if ext:
        md += ["", f"- twist at {a.T:g} K extrapolated from levels {', '.join(str(r['level']) for r in rows[-3:])}: "
                   f"{ext['value']:.6f} +- {ext['error_bar']:.1e} rad, rate {ext['rate']:.2f}"
                   f"{' (ASSUMED)' if ext['rate_assumed'] else ' (observed)'}"
                   + ("" if ref is not None else f": below {MIN_RATE:g} or assumed, not a converging ladder")]
    if a.compare is not None:
        cmp_rows = [run(a.compare, 1, True, a.T, out), run(a.compare, a.k, True, a.T, out),
                    run(a.compare, a.k, False, a.T, out)]
        md += ["", f"Level {a.compare}, 290 -> {a.T:g} K from the reference state: unconstrained, {a.k}-fold "
                   "symmetry released at the first whole-rod instability, and kept.", "",
               "| symmetry | unknowns | time [s] | Newton | snaps | symmetry changes [K: fold] | twist [rad] | max twist [rad] | "
               "strip moments at T [1e-9 N m] | symmetry kept | end deflection [um] |", "|" + "---|" * 11]
        for r in cmp_rows:
            how = "none" if r["k"] == 1 else (f"{r['k']}, released" if r["release"] else f"{r['k']}, kept")
            changes = r.get("symmetry_changes", [[r["released"], 1]] if r["released"] is not None else [])
            rel = ", ".join(f"{T_:.3f}: {g}" for T_, g in changes) or "-"
            unknowns = str(r["unknowns"]) if not changes else f"{r['unknowns']} ({r['whole_rod_dofs']} whole)"
            md.append(f"| {how} | {unknowns} | {r['seconds']:.1f} | {r['newton']} | {r['snaps']} | {rel} | "
                      f"{r['twist']:.6f} | {r['max_twist']:.6f} | "
                      f"{' / '.join(f'{1e9 * m:+.3f}' for m in r['strip_moments'])} | {r['symmetry_kept']}-fold | "
                      f"{1e6 * r['end_deflection']:.3g} |")
    print("\n".join(md))
    if a.md:
        Path(a.md).write_text("\n".join(md) + "\n")


if __name__ == "__main__":
    main()
