"""The 3-D mesh ladder before the limit point only: 290 -> T_end (default 306 K) on refinement levels.

    python benchmarks/pre_transition_ladder.py [--levels 1 2 3] [--T-end 306] [--out DIR]

The paper's square (a = 200 um, b = c = a/2, L = 1 mm, pH 2, truncated mixing, mu_e/NkT = 1), the
solver settings of `twistopt simulate`.  Up to ~306 K the path is smooth (NUMERICS.md 1: the limit
point is near 307.4 K), so the twist there is a mesh-convergence observable that the snaps past it
do not scramble; `error_vs_time.py` runs the whole 290 -> 320 K ramp.  Writes DIR/LEVEL.json
(history, DOFs, wall time incl. compilation) and prints the Richardson table of twist at 300 K and
at T_end.
"""
from __future__ import annotations

import os
os.environ.setdefault("TWISTOPT_COMPILATION_CACHE", "off")   # reported times include compilation

import argparse
import json
import time
from pathlib import Path

import numpy as np

import twistopt  # noqa: F401  (float64)
from twistopt.convergence import richardson


def run(level, T_end):
    from error_vs_time import _spec        # the same pinned problem (mu_e/NkT = 1) as the whole-ramp ladder
    from twistopt.config import Solver
    from twistopt.mesh.actuator import mesh_resolution
    from twistopt.models.full3d import build_full3d, run_ramp

    spec = _spec(quick=False)
    s = Solver()
    t0 = time.perf_counter()
    model = build_full3d(spec, resolution=mesh_resolution(level))
    r = run_ramp(model, 290.0, T_end, step=s.step_K, max_step=s.max_step_K, min_step=s.min_step_K, rtol=s.rtol,
                 max_newton=s.max_newton)
    T = [h["T"] for h in r.history]
    tw = [h["twist"] for h in r.history]
    sm = [h["strip_moment"] for h in r.history]
    return dict(level=level, dofs=model.dofs, elements=model.elements, seconds=time.perf_counter() - t0,
                newton=r.newton_iterations, snaps=len(r.snaps), T=T, twist=tw, strip_moment=sm,
                load_average=os.getloadavg()[0])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--T-end", type=float, default=306.0)
    ap.add_argument("--out", default="benchmarks/out/pre_transition")
    ap.add_argument("--md", default=None, help="also write the tables as markdown to this file")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, md = [], []
    for lv in a.levels:
        f = out / f"{lv}.json"
        if f.exists():
            rows.append(json.loads(f.read_text()))
        else:
            rows.append(run(lv, a.T_end))
            f.write_text(json.dumps(rows[-1]))
        r = rows[-1]
        print(f"level {lv}: {r['dofs']} DOFs, {r['seconds']:.1f} s, {r['newton']} Newton, {r['snaps']} snaps, "
              f"twist(300 K) = {np.interp(300.0, r['T'], r['twist']):.6e}, twist({a.T_end:g} K) = {r['twist'][-1]:.6e}",
              flush=True)
    md += [f"Mesh ladder before the limit point (`benchmarks/pre_transition_ladder.py --levels "
           f"{' '.join(str(r['level']) for r in rows)} --T-end {a.T_end:g}`): the paper's square, mu_e/NkT = 1, "
           f"290 -> {a.T_end:g} K, solver settings of `twistopt simulate`; wall time includes compilation; "
           f"1-min load average at the end of each run in the last column.", "",
           f"| level | DOFs | elements | time [s] | Newton | twist 300 K [rad] | twist {a.T_end:g} K [rad] | "
           f"strip moment {a.T_end:g} K [N m] | load |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['level']} | {r['dofs']} | {r['elements']} | {r['seconds']:.1f} | {r['newton']} | "
                  f"{np.interp(300.0, r['T'], r['twist']):.6e} | {r['twist'][-1]:.6e} | {r['strip_moment'][-1]:.4e} | "
                  f"{r['load_average']:.1f} |")
    md.append("")
    if len(rows) >= 3:
        h = [1.0 / r["level"] for r in rows]
        for name, q in (("twist at 300 K", [np.interp(300.0, r["T"], r["twist"]) for r in rows]),
                        (f"twist at {a.T_end:g} K", [r["twist"][-1] for r in rows]),
                        (f"strip moment at {a.T_end:g} K", [r["strip_moment"][-1] for r in rows])):
            R = richardson(q, h)
            errs = ", ".join(f"l{r['level']} {abs(v - R['value']) / abs(R['value']):.1%}" for r, v in zip(rows, q))
            line = (f"{name}: extrapolated {R['value']:.6e} +- {R['error_bar']:.1e}, rate {R['rate']:.2f}"
                    f"{' (ASSUMED)' if R['rate_assumed'] else ' (observed)'}; errors {errs}")
            print(line)
            md.append(f"- {line}")
    if a.md:
        Path(a.md).write_text("\n".join(md) + "\n")


if __name__ == "__main__":
    main()
