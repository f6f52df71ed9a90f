"""Speed of the reduced (cross-section) model: one 290 -> 320 K ramp (first call incl.
compilation, then warm) for the square actuator a = 200 um, b = c = a/2, L = 1 mm, pH 2 at
several section refinements, and designs/s for batches of 1, 8, 64 designs (Python loop
sharing the symbolic factorisation; vmap cannot pass through the host solver).

    python benchmarks/reduced_speed.py [--levels 1 2 3] [--batches 1 8 64] [--dT 1.0]
"""
import os
os.environ.setdefault("TWISTOPT_COMPILATION_CACHE", "off")   # reported times include compilation
import argparse
import time

import numpy as np

import twistopt  # noqa: F401
from twistopt.mesh import actuator
from twistopt.models import reduced as R


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--levels", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8, 64])
    ap.add_argument("--dT", type=float, default=1.0)
    a = ap.parse_args(argv)
    T = np.arange(290.0, 320.0 + 1e-9, a.dT)
    d = actuator.make_design(200e-6, 1.0, 0.5, 0.0, 1e-3)
    print("level  cells  free_dofs  first_s  warm_s  theta_320K_rad  newton_its  message")
    for lev in a.levels:
        am = R.make_reduced_model(actuator.build_section_topology(4, lev))
        t0 = time.perf_counter()
        R.solve_ramp(am, d, temperatures=T, on_failure="stop")
        t1 = time.perf_counter()
        res = R.solve_ramp(am, d, temperatures=T, on_failure="stop")
        t2 = time.perf_counter()
        print(f"{lev:5d}  {am.topology.ncells:5d}  {am.model.nfree:9d}  {t1 - t0:7.1f}  {t2 - t1:6.1f}  "
              f"{res.theta[-1]:14.4f}  {int(res.newton_iterations.sum()):10d}  {res.message[:60]}")
    am = R.make_reduced_model(actuator.build_section_topology(4, a.levels[0]))
    rng = np.random.default_rng(0)
    for k in a.batches:
        designs = [actuator.make_design(200e-6 * s, 1.0, f, 0.0, 1e-3)
                   for s, f in zip(rng.uniform(0.8, 1.2, k), rng.uniform(0.4, 0.6, k))]
        t0 = time.perf_counter()
        R.evaluate_designs(am, designs, temperatures=T, on_failure="stop")
        dt = time.perf_counter() - t0
        print(f"batch {k:3d} (level {a.levels[0]}): {dt:8.1f} s, {k / dt:.4f} designs/s")


if __name__ == "__main__":
    main()
