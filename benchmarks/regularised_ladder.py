"""Section-mesh ladder of the reduced model with and without the gradient-regularised gel
(NUMERICS.md 2: loss of convexity past ~308 K and mesh-dependent localisation).

    python benchmarks/regularised_ladder.py [--polygon 4] [--levels 1 2 3 4 5]
                                           [--lengths 0 10 20 40] [--penalty 20] [--mu 1]

For each gradient length l [um] (0: the local gel) and section level it heats the paper's
design (a = 200 um, b/c = 1, c/a = 0.5, pH 2) from 290 to 320 K every 1 K with
`reduced.solve_ramp` and prints the twist rate tau at 300, 306, 315, 318 and 320 K, the
swollen share of the gel area at 320 K (Gauss points with J > 0.3; collapsed gel has
J ~ 0.1), the first temperature whose state has broken the section's n-fold symmetry
(`reduced_diagnostics.section_asymmetry` > 1e-6; "-": kept to 320 K), the snaps, the Newton iterations
and the wall time (compilation included).
Per l it prints the spread of tau(320 K) over the two finest levels.
"""
from __future__ import annotations

import os
os.environ.setdefault("TWISTOPT_COMPILATION_CACHE", "off")

import argparse
import time

import numpy as np

import twistopt  # noqa: F401
from twistopt.mesh import actuator
from twistopt.models import reduced as R
from twistopt.models import reduced_diagnostics as RD

REPORT_T = (300.0, 306.0, 315.0, 318.0, 320.0)


def run(polygon, level, length_um, penalty, mu):
    design = actuator.make_design(200e-6, 1.0, 0.5, 0.0, 1e-3)
    settings = R.Settings(gradient_length=length_um * 1e-6, gradient_penalty=penalty)
    t0 = time.perf_counter()
    am = R.make_reduced_model(actuator.build_section_topology(polygon, level), settings, sample_design=design)
    T = np.arange(290.0, 320.0 + 1e-9, 1.0)
    res = R.solve_ramp(am, design, R.MaterialVector(mu_ratio=mu), 2.0, T, on_failure="stop")
    wall = time.perf_counter() - t0
    tau = {t: (float(res.tau[np.argmin(abs(res.T - t))]) if res.T[-1] >= t - 1e-9 else float("nan"))
           for t in REPORT_T}
    swollen = float("nan")
    if res.converged.all():
        q = R.section_load(am, design, R.MaterialVector(mu_ratio=mu), T[-1], 2.0)
        J, dA = R.gel_jacobians(am, res.x, q)
        J, dA = np.asarray(J), np.asarray(dA)
        swollen = float(np.sum(dA * (J > 0.3)) / np.sum(dA))
    broken = RD.symmetry_break(res.T, res.asymmetry)
    return dict(level=level, dofs=am.model.nfree, wall=wall, its=int(np.sum(res.newton_iterations)),
                snaps=len(res.snaps), tau=tau, swollen=swollen, ok=bool(res.converged.all()),
                message=res.message, broken="-" if broken is None else f"{broken[0]:g}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--polygon", type=int, default=4)
    ap.add_argument("--levels", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--lengths", type=float, nargs="+", default=[0.0, 10.0, 20.0, 40.0], help="l [um]")
    ap.add_argument("--penalty", type=float, default=R.GRADIENT_PENALTY, help="H / NkT")
    ap.add_argument("--mu", type=float, default=1.0, help="mu_e / NkT")
    a = ap.parse_args(argv)
    print(f"n = {a.polygon}, b/c 1, c/a 0.5, a = 200 um, pH 2, mu_e/NkT = {a.mu:g}, H/NkT = {a.penalty:g}; "
          "tau in rad/m\n")
    head = ("| l [um] | level | free DOFs | time [s] | Newton | snaps | "
            + " | ".join(f"tau {t:.0f} K" for t in REPORT_T) + " | swollen gel 320 K | symmetry broken at [K] |")
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for ell in a.lengths:
        rows = []
        for lev in a.levels:
            r = run(a.polygon, lev, ell, a.penalty, a.mu)
            rows.append(r)
            print(f"| {ell:g} | {lev} | {r['dofs']} | {r['wall']:.1f} | {r['its']} | {r['snaps']} | "
                  + " | ".join(f"{r['tau'][t]:.1f}" for t in REPORT_T) + f" | {r['swollen']:.3f} | {r['broken']} |"
                  + ("" if r["ok"] else f" stopped: {r['message']}"), flush=True)
        if len(rows) >= 2 and not (rows[-2]["ok"] and rows[-1]["ok"]):
            print(f"|  | l = {ell:g} um: levels {rows[-2]['level']}/{rows[-1]['level']} not compared "
                  "(a ramp stopped) |", flush=True)
        elif len(rows) >= 2:
            t1, t2 = rows[-2]["tau"][320.0], rows[-1]["tau"][320.0]
            print(f"|  | l = {ell:g} um: tau(320 K) levels {rows[-2]['level']}/{rows[-1]['level']} differ by "
                  f"{abs(t2 - t1) / max(abs(t2), 1e-300):.2%} |", flush=True)


if __name__ == "__main__":
    main()
