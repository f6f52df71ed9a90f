"""The peer race: twist a neo-Hookean unit cube to 90 degrees; time it against six peer codes.

    python benchmarks/peer_race.py [--sizes 8 16 24 32] [--solver auto|pardiso|scipy]

Per n it prints DOFs, the reaction moment M (12 digits), dM/dmu, Newton
iterations, first-call time (set-up + compile + solve), warm time (a second
solve; cpu = its process CPU time, all threads, a hint of how much
of the wall time was spent waiting on a loaded machine), gradient time (warm; the first call incl. compile in brackets),
peak resident memory, the split of the warm time into assembly (residuals
and tangents), factorisation and the rest, and the warm n=16 ratios against
the peers' times from the task brief.  It runs the generic core
(fem.build_system, solve.load_path, solve.implicit_gradient) through
twistopt.models.cube, exactly as the actuator does.
"""
from __future__ import annotations

import os
os.environ.setdefault("TWISTOPT_COMPILATION_CACHE", "off")   # reported times include compilation

import argparse
import resource
import time

import numpy as np

import twistopt  # noqa: F401
from twistopt.models.cube import build_cube, moment_gradient, solve_cube

PEERS = {"n16 M": 0.6107115148841741, "n16 dM/dmu": 0.5999559860533, "n8 M": 0.6258013213350427}
PEER_WARM_N16 = {"dolfinx": 21.4, "torch-fem": 110.0, "jax-fem": 134.0, "felupe": 158.0,
                 "FEAX": 174.0, "scikit-fem": 199.0}
PEER_GRAD_N16 = {"dolfinx-adjoint": 1.4, "jax-fem": 7.4, "FEAX": 8.5, "scikit-fem": 6.0}


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def race(n: int, backend: str) -> dict:
    t0 = time.perf_counter()
    cube = build_cube(n, backend)
    sol = solve_cube(cube)
    first = time.perf_counter() - t0
    t1, c1 = time.perf_counter(), time.process_time()
    sol = solve_cube(cube)
    warm, cpu = time.perf_counter() - t1, time.process_time() - c1
    t2 = time.perf_counter()
    M, g = moment_gradient(cube, sol)
    float(g[0]["mu"])
    grad_first = time.perf_counter() - t2
    t3 = time.perf_counter()
    M, g = moment_gradient(cube, sol)
    dM = float(g[0]["mu"])
    grad_warm = time.perf_counter() - t3
    tm = sol.path.timings
    asm = tm.get("assembly", 0.0) + tm.get("residual", 0.0)
    fac = tm.get("factor", 0.0)
    return dict(n=n, dofs=3 * (n + 1) ** 3, M=sol.M, dM=dM,
                its=sum(s.iterations for s in sol.path.steps), first=first, warm=warm, cpu=cpu,
                grad=grad_warm, grad_first=grad_first, mem=peak_mb(), asm=asm, fac=fac,
                rest=warm - asm - fac, backend=cube.solver.backend)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[8, 16])
    ap.add_argument("--solver", default="auto", choices=["auto", "pardiso", "scipy"])
    a = ap.parse_args(argv)
    print(f"{'n':>3} {'DOFs':>7} {'M':>16} {'dM/dmu':>14} {'its':>4} {'first[s]':>9} "
          f"{'warm[s]':>8} {'cpu[s]':>7} {'grad[s]':>14} {'peakMB':>7} | warm split: {'asm':>6} {'factor':>7} "
          f"{'rest':>6}  solver")
    rows = []
    print(f"load average at start: {os.getloadavg()[0]:.1f} (this machine has {os.cpu_count()} cores)")
    for n in a.sizes:
        r = race(n, a.solver)
        rows.append(r)
        print(f"{r['n']:3d} {r['dofs']:7d} {r['M']:16.12f} {r['dM']:14.10f} {r['its']:4d} "
              f"{r['first']:9.2f} {r['warm']:8.2f} {r['cpu']:7.2f} {r['grad']:6.2f} ({r['grad_first']:5.2f}) "
              f"{r['mem']:7.0f} | {'':12}{r['asm']:6.2f} {r['fac']:7.2f} {r['rest']:6.2f}  "
              f"{r['backend']}", flush=True)
    for r in rows:
        if r["n"] == 8:
            print(f"n=8 : M rel. diff. to peers {abs(r['M'] / PEERS['n8 M'] - 1):.1e}")
        if r["n"] == 16:
            print(f"n=16: M rel. diff. to peers {abs(r['M'] / PEERS['n16 M'] - 1):.1e}, "
                  f"dM/dmu rel. diff. {abs(r['dM'] / PEERS['n16 dM/dmu'] - 1):.1e}")
            print("n=16 warm time ratio (peer / ours): " + ", ".join(
                f"{k} {v / r['warm']:.1f}x" for k, v in PEER_WARM_N16.items()))
            print("n=16 gradient ratio (peer / ours): " + ", ".join(
                f"{k} {v / r['grad']:.1f}x" for k, v in PEER_GRAD_N16.items()))


if __name__ == "__main__":
    main()
