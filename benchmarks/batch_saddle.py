"""The reduced model's host ramp against its compiled ramp on a scene that has to leave a saddle.

    python benchmarks/batch_saddle.py [--refinement 2] [--mu-ratio 1000] [--T-end 310]

The square a = 200 um, b = c = a/2, L = 1 mm, pH 2, heated from 290 K in 1 K outputs: with a stiff
elastomer (mu_e/NkT = 1000) the refinement-2 section's symmetric state is a saddle at 309 K whose softest
mode has no twist, and the 400-iteration pushes stall beside it (`reduced.SEED_LADDER`).  Prints, for both
ramps, whether they converged, the last outputs, the Newton iterations per output and the wall time (the
compiled ramp's includes its compilation).
"""
import argparse
import time

import numpy as np

from twistopt.mesh import actuator
from twistopt.models import reduced as R
from twistopt.models import reduced_batch as B


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--refinement", type=int, default=2)
    ap.add_argument("--mu-ratio", type=float, default=1000.0)
    ap.add_argument("--T-end", type=float, default=310.0)
    args = ap.parse_args()
    T = np.arange(290.0, args.T_end + 1e-9, 1.0)
    d = actuator.make_design(200e-6, 1.0, 0.5, 0.0, 1e-3)
    am = R.make_reduced_model(actuator.build_section_topology(4, args.refinement), sample_design=d)
    mat = R.MaterialVector(mu_ratio=args.mu_ratio)
    print(f"square, section level {args.refinement} ({am.model.nfree} free DOFs), mu_e/NkT = {args.mu_ratio:g}, "
          f"pH 2, 290 -> {args.T_end:g} K")
    t = time.perf_counter()
    host = R.solve_ramp(am, d, mat, 2.0, T)
    t_host = time.perf_counter() - t
    t = time.perf_counter()
    jit = B.ramp_one(am, d, mat, 2.0, T)
    t_jit = time.perf_counter() - t
    np.set_printoptions(linewidth=160, precision=8)
    for name, res, wall in (("host", host, t_host), ("compiled", jit, t_jit)):
        print(f"\n{name}: converged {bool(np.all(res.converged))}, wall {wall:.1f} s"
              + (" (incl. compilation)" if name == "compiled" else ""))
        print("  theta [rad], last 3:", np.asarray(res.theta)[-3:])
        print("  lambda_z, last 3:   ", np.asarray(res.lambda_z)[-3:])
        print("  Newton per output:  ", np.asarray(res.newton_iterations))
    if not np.all(jit.converged):
        print(B.failure_message(B.BatchRamp(*(None if v is None else np.asarray(v)[None] for v in jit))))
    print("\nhost message:", host.message)


if __name__ == "__main__":
    main()
