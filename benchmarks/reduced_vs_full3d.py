"""The reduced model against the full 3-D model on one design at two lengths (issue 4).

    python benchmarks/reduced_vs_full3d.py [--polygon 4] [--refinement 1] [--lengths 5 10]
                                          [--temperatures 310 315 320] [--axial 1] [--mu MU]
                                          [--aspect B/C] [--ph PH] [--json FILE]

For the design a = 200 um, b = c = a/2 (default config) it runs the 3-D model (refinement l,
clamped at z = 0) for each L/a and the reduced model on the same section mesh (level l), and
prints at each temperature: the 3-D end twist theta and middle-region twist rate tau_mid, the
reduced tau, and the clamped-end correction implied by each length,
l_c = L/a - |theta| / (|tau_red| a) (theta = tau (L - l_c a), GEOMETRY.md), plus the one implied
by the difference of two lengths, which the ends cancel out of:
(|theta(L2)| - |theta(L1)|) / ((L2 - L1) |tau_red|) should be 1 if the middle is uniform.
Signs are compared as magnitudes: the reduced twist sign is a convention (tau -> -tau symmetry).
Every 3-D run's runtime, warnings and snaps are printed too; --json writes the rows (and each
run's summary) for tables assembled across designs.
"""
from __future__ import annotations

import os
os.environ.setdefault("TWISTOPT_COMPILATION_CACHE", "off")   # reported times include compilation

import argparse
import csv
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import twistopt  # noqa: F401
from twistopt.config import load_config
from twistopt.mesh import actuator
from twistopt.models import reduced as R


def run_3d(polygon, refinement, length_mm, out, axial=1, mu=None, aspect=1.0, ph=2.0):
    cmd = [sys.executable, "-m", "twistopt", "simulate", "--out", str(out), "--set", f"geometry.polygon={polygon}",
           "--set", f"mesh.refinement={refinement}", "--set", f"geometry.length_mm={length_mm}",
           "--set", f"mesh.axial_refinement={axial}", "--set", f"geometry.strip_aspect={aspect!r}",
           "--set", f"load.ph={ph!r}"] + (
           [] if mu is None else ["--set", f"material.elastomer_shear_ratio={mu!r}"])
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    res = json.loads((out / "result.json").read_text())
    rows = []
    if (out / "history.csv").exists():            # a failed run keeps the path it walked
        with open(out / "history.csv") as f:
            rows = list(csv.DictReader(f))
    if not rows:
        rows = [dict(temperature_K=290.0, twist_rad=0.0, twist_rate_rad_per_m=0.0)]
    T = np.array([float(r["temperature_K"]) for r in rows])
    return dict(rc=p.returncode, wall=wall, result=res, T=T,
                theta=np.array([float(r["twist_rad"]) for r in rows]),
                tau_mid=np.array([float(r["twist_rate_rad_per_m"]) for r in rows]),
                stderr=p.stderr.strip().splitlines()[-1:] if p.returncode else [])


def at(run, key, T):
    """run[key] at temperature T: linear between the adaptive steps (the state after a snap
    when T is a snap's end point)."""
    return float(np.interp(T, run["T"], run[key]))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--polygon", type=int, default=4)
    ap.add_argument("--refinement", type=int, default=1)
    ap.add_argument("--lengths", type=float, nargs="+", default=[5.0, 10.0], help="L/a values")
    ap.add_argument("--temperatures", type=float, nargs="+", default=[310.0, 315.0, 320.0])
    ap.add_argument("--mu", type=float, default=None, help="mu_e/NkT for both models (default: the config's)")
    ap.add_argument("--axial", type=int, default=1,
                    help="3-D mesh.axial_refinement (extra layers; the reduced model is exact along z)")
    ap.add_argument("--aspect", type=float, default=1.0, help="strip b/c (c/a stays 0.5)")
    ap.add_argument("--ph", type=float, default=2.0)
    ap.add_argument("--json", type=Path, default=None, help="write the rows and run summaries here")
    a = ap.parse_args(argv)
    edge = 200e-6
    T_out = np.array(sorted(a.temperatures))
    am = R.make_reduced_model(actuator.build_section_topology(a.polygon, a.refinement))
    t0 = time.perf_counter()
    mu = load_config().material.elastomer_shear_ratio if a.mu is None else a.mu   # the same in both models
    red = R.solve_ramp(am, actuator.make_design(edge, a.aspect, 0.5, 0.0, 5 * edge), R.MaterialVector(mu_ratio=mu),
                       pH=a.ph, temperatures=np.concatenate([[290.0], T_out]), on_failure="stop")
    t_red = time.perf_counter() - t0
    tau_red = dict(zip(red.T[1:], red.tau[1:]))
    print(f"mu_e/NkT = {mu:g}; reduced (level {a.refinement}, {am.model.nfree} free DOFs): {t_red:.1f} s incl. compilation; {red.message}",
          flush=True)
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for la in a.lengths:
            r = run_3d(a.polygon, a.refinement, la * edge * 1e3, Path(tmp) / f"L{la:g}", a.axial, mu, a.aspect, a.ph)
            runs[la] = r
            res = r["result"]
            print(f"3-D L/a = {la:g} (axial x{a.axial}): {res.get('dofs')} DOFs, {r['wall']:.1f} s, exit {r['rc']}, "
                  f"converged {res.get('converged')}, reached {r['T'][-1]:.4f} K; warnings: {res.get('warnings')}; "
                  f"snaps: {len(res.get('snaps') or [])}; {res.get('message', '')[:300] if r['rc'] else ''}",
                  flush=True)
    rows = []
    print()
    print("T_K    L/a   theta_3d_rad  tau_mid_3d_rad/m  tau_red_rad/m  tau_mid/tau_red  l_c/a")
    for T in T_out:
        if T not in tau_red:
            continue
        tr = abs(tau_red[T])
        if tr < 1.0:          # [rad/m]: the reduced state is untwisted (below its bifurcation)
            print(f"{T:6.1f}  reduced state untwisted (|tau| = {tr:.2e} rad/m): no ratio, no l_c")
            tr = 0.0
        for la, r in runs.items():
            if not r["T"][0] <= T <= r["T"][-1]:
                continue
            th, tm = at(r, "theta", T), at(r, "tau_mid", T)
            lc = la - abs(th) / (tr * edge) if tr > 0 else float("nan")
            print(f"{T:6.1f} {la:5.1f} {th:+13.5f} {tm:+17.2f} {tau_red[T]:+14.4g} "
                  f"{abs(tm) / tr if tr else float('nan'):16.4f} {lc:+7.3f}")
            rows.append(dict(T_K=float(T), L_over_a=la, theta_3d_rad=th, tau_mid_3d=tm, tau_red=float(tau_red[T]),
                             ratio=abs(tm) / tr if tr else None, l_c=lc if tr else None))
        if len(runs) >= 2:
            (l1, r1), (l2, r2) = list(runs.items())[:2]
            if r1["T"][-1] >= T and r2["T"][-1] >= T and tr > 0:
                ratio = (abs(at(r2, "theta", T)) - abs(at(r1, "theta", T))) / ((l2 - l1) * edge * tr)
                print(f"{T:6.1f}  d|theta|/dL over L/a {l1:g}..{l2:g} relative to |tau_red|: {ratio:.4f}")
    if a.json is not None:
        summary = {f"{la:g}": dict(dofs=r["result"].get("dofs"), wall_s=r["wall"], rc=r["rc"],
                                   reached_K=float(r["T"][-1]), warnings=r["result"].get("warnings"),
                                   snaps=len(r["result"].get("snaps") or [])) for la, r in runs.items()}
        a.json.write_text(json.dumps(dict(args=dict(polygon=a.polygon, refinement=a.refinement, axial=a.axial,
                                                    aspect=a.aspect, ph=a.ph, mu=mu),
                                          reduced=dict(nfree=am.model.nfree, wall_s=t_red, message=red.message),
                                          runs=summary, rows=rows), indent=1))


if __name__ == "__main__":
    main()
