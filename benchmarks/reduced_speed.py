"""Speed of the reduced (cross-section) model, host ramp against the compiled ramp (issue 4).

    python benchmarks/reduced_speed.py [--polygons 4 3 6] [--batches 1 8 64] [--vmap-max 8]
                                       [--full3d] [--md FILE]

One 290 -> 320 K ramp (outputs every 1 K, pH 2, mu_e/NkT = 1, level-1 section) of the
square a = 200 um, b = c = a/2, L = 1 mm (and of the other polygons asked for): first call
(including compilation; the persistent compilation cache is off) and warm (median of
--repeat calls), for
- host: `reduced.solve_ramp` (sparse factorisation, Python adaptive stepping),
- jit:  `reduced_batch` (the same algorithm as one XLA program, dense Cholesky), with its
  BLAS thread limit (`reduced_batch.blas_threads`: one thread for small sections) and, in the
  same process, with the BLAS library's default threads,
with theta(320 K), the largest |theta_jit - theta_host| over the ramp, the Newton iterations
and snaps.  Then designs/s for batches of random designs of the square's topology (edge
0.8-1.2 x 200 um, b/c 0.6-1.4): host loop, compiled ramp in a loop, compiled ramp vmapped
(batches up to --vmap-max).  --full3d adds one 3-D ramp (refinement 1, the same problem) for
the 3-D / reduced run-time ratio measured in this run.
"""
from __future__ import annotations

import os
os.environ.setdefault("TWISTOPT_COMPILATION_CACHE", "off")   # first-call times include compilation
import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import twistopt  # noqa: F401
from twistopt.mesh import actuator
from twistopt.models import reduced as R
from twistopt.models import reduced_batch as B

T_GRID = np.arange(290.0, 320.0 + 1e-9, 1.0)
DESIGNS = {4: actuator.make_design(200e-6, 1.0, 0.5, 0.0, 1e-3),
           3: actuator.make_design(200e-6, 0.5, 0.3, 20e-6, 1e-3),       # the optimiser's triangle
           5: actuator.make_design(200e-6, 1.0, 0.5, 0.0, 1e-3),
           6: actuator.make_design(200e-6, 1.0, 0.5, 0.0, 1e-3)}


def model_for(n, design):
    off = float(design.offset) > 0
    free = float(design.offset + design.strip_fraction * design.edge) < float(design.edge) * (1 - 1e-12)
    topo = actuator.build_section_topology(n, 1, has_offset=off, has_free_face=free)
    return R.make_reduced_model(topo, sample_design=design)


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def warm(fn, repeat):
    """(last result, median wall time of `repeat` calls)."""
    times = []
    for _ in range(repeat):
        out, t = timed(fn)
        times.append(t)
    return out, float(np.median(times))


def single(n, repeat):
    d = DESIGNS[n]
    am = model_for(n, d)
    host = lambda: R.solve_ramp(am, d, temperatures=T_GRID)  # noqa: E731
    h, h_first = timed(host)
    h, h_warm = warm(host, repeat)
    f = B.make_ramp(am, T_GRID)
    jit = lambda blas="auto": B.ramp_one(am, d, temperatures=T_GRID, ramp=f, blas=blas)  # noqa: E731
    j, j_first = timed(jit)
    j, j_warm = warm(jit, repeat)
    jd, jd_warm = warm(lambda: jit(None), repeat)
    return dict(n=n, dofs=am.model.nfree, host_first=h_first, host_warm=h_warm, jit_first=j_first,
                jit_warm=j_warm, jit_warm_default=jd_warm, blas=B.blas_threads(am),
                theta=float(j.theta[-1]), theta_host=float(h.theta[-1]),
                max_diff=float(np.max(np.abs(j.theta - h.theta))), converged=bool(j.converged.all()),
                its_jit=int(j.newton_iterations.sum()), its_jit_default=int(jd.newton_iterations.sum()),
                max_diff_default=float(np.max(np.abs(jd.theta - h.theta))),
                snaps_jit=int(j.snaps.sum()), snaps_host=len(h.snaps),
                steps_jit=int(j.steps.sum()), steps_host=int(h.steps))


def batches(sizes, vmap_max):
    d0 = DESIGNS[4]
    am = model_for(4, d0)
    f = B.make_ramp(am, T_GRID)
    B.ramp_one(am, d0, temperatures=T_GRID, ramp=f)                # compile once
    R.solve_ramp(am, d0, temperatures=T_GRID)
    rng = np.random.default_rng(0)
    rows = []
    for k in sizes:
        D = np.array([np.asarray(R.as_design_vector(actuator.make_design(200e-6 * s, ba, 0.5, 0.0, 1e-3)))
                      for s, ba in zip(rng.uniform(0.8, 1.2, k), rng.uniform(0.6, 1.4, k))])
        hs, t_host = timed(lambda: [R.solve_ramp(am, R.as_design(dd), temperatures=T_GRID, on_failure="stop")
                                    for dd in D])
        jl, t_loop = timed(lambda: B.ramp_batch(am, D, temperatures=T_GRID, ramp=f, method="loop"))
        row = dict(k=k, host=k / t_host, loop=k / t_loop, vmap=None,
                   failed_host=sum(not h.converged.all() for h in hs), failed_jit=int((~jl.converged.all(1)).sum()),
                   max_diff=max(float(np.max(np.abs(h.theta - t[:h.theta.size]))) for h, t in zip(hs, jl.theta)))
        if k <= vmap_max:
            # the batched program is compiled for each batch size: the first call of this size
            # compiles (until 2026-12-21 it was compiled on D[:1], so the "warm" time of a larger
            # batch included its compilation)
            _, row["vmap_first_s"] = timed(lambda: B.ramp_batch(am, D, temperatures=T_GRID, ramp=f, method="vmap"))
            jv, t_vmap = timed(lambda: B.ramp_batch(am, D, temperatures=T_GRID, ramp=f, method="vmap"))
            row["vmap"] = k / t_vmap
            row["vmap_diff"] = float(np.max(np.abs(jv.theta - jl.theta)))
        rows.append(row)
        print(f"  batch {k}: host {row['host']:.3f}, loop {row['loop']:.3f}, vmap "
              f"{'-' if row['vmap'] is None else format(row['vmap'], '.3f')} designs/s; failed host/jit "
              f"{row['failed_host']}/{row['failed_jit']}, max |dtheta| {row['max_diff']:.1e} rad", flush=True)
    return rows


def full3d():
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "twistopt", "simulate", "--out", tmp, "--set", "mesh.refinement=1",
               "--set", "material.elastomer_shear_ratio=1.0"]
        _, wall = timed(lambda: subprocess.run(cmd, capture_output=True, text=True))
        res = json.loads((Path(tmp) / "result.json").read_text())
    theta = res.get("twist_rad")
    return dict(wall=wall, runtime=res.get("runtime_s"), theta=theta[-1] if isinstance(theta, list) else theta,
                dofs=res.get("dofs"), converged=res.get("converged"))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--polygons", type=int, nargs="+", default=[4, 3, 6])
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8, 64])
    ap.add_argument("--vmap-max", type=int, default=8, help="largest batch also run vmapped")
    ap.add_argument("--full3d", action="store_true", help="also time one 3-D ramp (refinement 1)")
    ap.add_argument("--md", type=Path, default=None, help="write the tables as markdown here")
    ap.add_argument("--repeat", type=int, default=3, help="warm calls per timing (the median is reported)")
    a = ap.parse_args(argv)
    for n in a.polygons:
        if n not in DESIGNS:
            ap.error(f"--polygons: {n} not in {sorted(DESIGNS)}")
    if a.repeat < 1:
        ap.error(f"--repeat: {a.repeat} must be >= 1")
    lines = ["One ramp 290 -> 320 K (outputs every 1 K), level-1 section, pH 2, mu_e/NkT = 1; warm = median "
             f"of {a.repeat} calls; jit = the compiled ramp with its BLAS thread limit (BLAS column; '-' = the "
             "library's default), jit default = the same ramp with the default BLAS threads:", "",
             "| n | free DOFs | host first s | host warm s | jit first s | jit warm s | BLAS | jit default warm s | "
             "host / jit warm | theta(320 K) rad | max abs(theta_jit - theta_host) rad (default BLAS) | "
             "Newton its jit (default BLAS) | steps jit/host | snaps jit/host |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    singles = []
    for n in a.polygons:
        s = single(n, a.repeat)
        singles.append(s)
        lines.append(f"| {n} | {s['dofs']} | {s['host_first']:.1f} | {s['host_warm']:.2f} | {s['jit_first']:.1f} | "
                     f"{s['jit_warm']:.2f} | {s['blas'] or '-'} | {s['jit_warm_default']:.2f} | "
                     f"{s['host_warm'] / s['jit_warm']:.2f} | {s['theta']:+.6f} | "
                     f"{s['max_diff']:.1e} ({s['max_diff_default']:.1e}) | {s['its_jit']} ({s['its_jit_default']}) | "
                     f"{s['steps_jit']}/{s['steps_host']} | {s['snaps_jit']}/{s['snaps_host']} |")
        print(lines[-1], flush=True)
    rows = batches(a.batches, a.vmap_max)
    lines += ["", "Batches of random square designs (edge 0.8-1.2 x 200 um, b/c 0.6-1.4), warm, designs/s:", "",
              "| designs | host loop | compiled, loop | compiled, vmap | vmap first call s (compiles) | failed host/jit "
              "| max abs(dtheta) host-loop rad | max abs(dtheta) vmap-loop rad |",
              "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        vm = r["vmap"] is not None
        lines.append(f"| {r['k']} | {r['host']:.3f} | {r['loop']:.3f} | "
                     f"{format(r['vmap'], '.3f') if vm else '-'} | {format(r['vmap_first_s'], '.1f') if vm else '-'} | "
                     f"{r['failed_host']}/{r['failed_jit']} | {r['max_diff']:.1e} | "
                     f"{format(r['vmap_diff'], '.1e') if vm else '-'} |")
    if a.full3d:
        f3 = full3d()
        sq = next((s for s in singles if s["n"] == 4), None)
        lines += ["", f"3-D model, same square, refinement 1 ({f3['dofs']} DOFs): {f3['wall']:.1f} s wall "
                      f"({f3['runtime']:.1f} s in the solver), theta(320 K) = {f3['theta']:+.6f} rad, converged "
                      f"{f3['converged']}" + ("" if sq is None else
                                             f"; 3-D / compiled reduced (warm) = {f3['runtime'] / sq['jit_warm']:.0f}x, "
                                             f"/ host reduced (warm) = {f3['runtime'] / sq['host_warm']:.0f}x")]
    text = "\n".join(lines)
    print("\n" + text)
    if a.md is not None:
        tmp = a.md.with_suffix(a.md.suffix + ".tmp")
        tmp.write_text(text + "\n")
        tmp.replace(a.md)


if __name__ == "__main__":
    main()
