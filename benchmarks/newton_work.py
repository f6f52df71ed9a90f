"""Where a 3-D ramp's Newton iterations go (issue 7: where the time goes).

    python benchmarks/newton_work.py [--level 1] [--T-end 320] [--snap-policy positive|curvature]
                                     [--predictor quadratic|tangent] [--trust-exact N] [--json FILE]
                                     [--no-extrapolation]

The benchmark problem of `error_vs_time.py` (the square, mu_e/NkT = 1, mesh_resolution(level),
290 K -> T_end, the default step controls).  Every Newton minimisation of the ramp -- load-step
attempts (`solve.stepping`), snaps (`solve.continuation`) and the pushes off saddles
(`full3d.leave_saddle`) -- is recorded with its iterations and residual history, and the table
splits the ramp's work between them.  Variants, each on the same problem:
  --snap-policy curvature: the snaps and saddle pushes take negative-curvature steps from the
      start (Newton policy "curvature", first step 1e-3 a) instead of only as the last attempt;
  --predictor tangent: load steps start from the tangent predictor only (one start per attempt);
  --no-extrapolation: the snaps and saddle pushes without their path extrapolation
      (`full3d.cylindrical_path`, on by default since the twenty-second session);
  --trust-exact N: the first N snap / saddle minimisations are solved again with scipy's exact
      trust region (dense tangent; level 1 only is practical) from the same start, and its
      iterations and end state are compared with the ramp's line-search Newton.
Also printed: whether a threshold on |r_k| / |r_0| after k iterations would have told the failing
step attempts from those that converge later.
"""
from __future__ import annotations

import argparse
import collections
import functools
import json
import sys
import time

import numpy as np

import twistopt  # noqa: F401  (float64)
from twistopt.solve import continuation, stepping

NEWTON = sys.modules["twistopt.solve.newton"]     # the module (the package exports the function)


def recorded(log, tag, newton, snap_policy, curvature_step, trust_exact):
    """newton wrapped: records every call under `tag`; optionally changes the snap policy and
    re-solves the first `trust_exact` snap / saddle minimisations with scipy's trust region."""
    def call(*args, **kw):
        if tag != "step" and snap_policy == "curvature" and kw.get("indefinite") == "positive":
            kw = dict(kw, indefinite="curvature", curvature_step=curvature_step)
        res = newton(*args, **kw)
        entry = dict(tag=tag, iterations=int(res.iterations), converged=bool(res.converged),
                     extrapolations=int(res.extrapolations),
                     residuals=[float(h) for h in res.residual_history], message=res.message[:100])
        if tag != "step" and trust_exact and sum("trust_exact" in e for e in log) < trust_exact:
            entry["trust_exact"] = _trust_exact(*args[:4], res)
        log.append(entry)
        return res
    return call


def _trust_exact(energy, residual_and_tangent, solver, x0, res):
    import scipy.optimize as so
    from twistopt.solve.linear import symmetric_matrix

    x0 = np.asarray(x0)
    t0 = time.perf_counter()
    o = so.minimize(lambda x: float(energy(x)), x0, jac=lambda x: np.asarray(residual_and_tangent(x)[0]),
                    hess=lambda x: symmetric_matrix(solver.indptr, solver.indices,
                                                    np.asarray(residual_and_tangent(x)[1])).toarray(),
                    method="trust-exact", options=dict(gtol=1e-10, maxiter=3000))
    return dict(iterations=int(o.nit), seconds=time.perf_counter() - t0, energy=float(o.fun),
                ramp_energy=float(res.energy), max_dx_to_ramp=float(np.max(np.abs(o.x - np.asarray(res.x)))),
                max_move=float(np.max(np.abs(np.asarray(res.x) - x0))), message=str(o.message))


def separability(log, k):
    """(worst |r_k|/|r_0| of step attempts that converged after iteration k, failing attempts,
    failing attempts below that worst ratio): can a threshold at iteration k tell them apart?"""
    steps = [e for e in log if e["tag"] == "step"]
    ok = [e["residuals"][k] / e["residuals"][0] for e in steps if e["converged"] and len(e["residuals"]) > k + 1]
    bad = [e["residuals"][k] / e["residuals"][0] for e in steps if not e["converged"] and len(e["residuals"]) > k]
    worst = max(ok) if ok else float("nan")
    return worst, len(bad), sum(b <= worst for b in bad)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--level", type=int, default=1)
    ap.add_argument("--T-end", type=float, default=320.0)
    ap.add_argument("--snap-policy", choices=["positive", "curvature"], default="positive")
    ap.add_argument("--predictor", choices=["quadratic", "tangent"], default="quadratic")
    ap.add_argument("--trust-exact", type=int, default=0, metavar="N")
    ap.add_argument("--json", help="write the per-minimisation record here")
    ap.add_argument("--no-extrapolation", action="store_true",
                    help="snaps and saddle pushes without path extrapolation")
    a = ap.parse_args(argv)

    import twistopt.models.full3d as F
    from twistopt.config import Solver, load_config
    from twistopt.mesh.actuator import mesh_resolution

    spec = F.spec_from_config(load_config(None, ["mesh.refinement=1", "material.elastomer_shear_ratio=1.0"]))
    model = F.build_full3d(spec, resolution=mesh_resolution(a.level))
    log: list = []
    base = NEWTON.newton
    wrap = functools.partial(recorded, log, newton=base, snap_policy=a.snap_policy,
                             curvature_step=1e-3 * spec.edge, trust_exact=a.trust_exact)
    saved = stepping.newton, continuation.newton, NEWTON.newton, continuation.load_path
    stepping.newton, continuation.newton, NEWTON.newton = wrap("step"), wrap("snap"), wrap("saddle")
    if a.predictor != "quadratic":
        continuation.load_path = functools.partial(stepping.load_path, predictor=a.predictor)
    s = Solver()
    try:
        t0 = time.perf_counter()
        r = F.run_ramp(model, 290.0, a.T_end, step=min(s.step_K, 2.0), max_step=2.0, min_step=s.min_step_K,
                       rtol=s.rtol, max_newton=s.max_newton, extrapolate_snaps=not a.no_extrapolation)
        seconds = time.perf_counter() - t0
    finally:
        stepping.newton, continuation.newton, NEWTON.newton, continuation.load_path = saved

    total = sum(e["iterations"] for e in log)
    groups = collections.OrderedDict()
    for e in log:
        key = {"step": "load steps, converged" if e["converged"] else "load steps, failed",
               "snap": "snaps", "saddle": "saddle pushes"}[e["tag"]]
        g = groups.setdefault(key, [0, 0])
        g[0] += 1
        g[1] += e["iterations"]
    extra = sum(e["trust_exact"]["seconds"] for e in log if "trust_exact" in e)
    print(f"level {a.level} ({model.dofs} DOFs), 290 -> {a.T_end:g} K, snap policy {a.snap_policy}, predictor "
          f"{a.predictor}, path extrapolation {'off' if a.no_extrapolation else 'on'} "
          f"({sum(e['extrapolations'] for e in log)} jumps): {seconds - extra:.1f} s (+ {extra:.1f} s of trust-exact comparisons), {r.newton_iterations} Newton iterations recorded on the path, "
          f"{total} in all; {r.message}; twist at the end {r.history[-1]['twist']:+.6f} rad")
    print("\n| minimisations | count | Newton iterations | share |\n|---|---|---|---|")
    for key, (count, its) in groups.items():
        print(f"| {key} | {count} | {its} | {100 * its / max(total, 1):.0f} % |")
    limit = collections.Counter(e["message"].split(":")[0][:45] for e in log if e["tag"] == "step" and not e["converged"])
    print("\nfailed step attempts by outcome: " + "; ".join(f"{m} x {c}" for m, c in limit.items()))
    print("\n| k | worst r_k/r_0 of attempts converging later | failing attempts | failing below it |\n|---|---|---|---|")
    for k in (4, 6, 8):
        worst, n_bad, below = separability(log, k)
        print(f"| {k} | {worst:.2e} | {n_bad} | {below} |")
    te = [e for e in log if "trust_exact" in e]
    if te:
        print("\n| minimisation | line-search Newton iterations | trust-exact iterations | E ramp | E trust | "
              "max abs(x_trust - x_ramp) [m] | max move [m] |\n|---|---|---|---|---|---|---|")
        for e in te:
            t = e["trust_exact"]
            print(f"| {e['tag']} | {e['iterations']} | {t['iterations']} | {t['ramp_energy']:.12e} | {t['energy']:.12e} "
                  f"| {t['max_dx_to_ramp']:.1e} | {t['max_move']:.1e} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(dict(args=vars(a), seconds=seconds, log=log), f)
    return log


if __name__ == "__main__":
    main()
