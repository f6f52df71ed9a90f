"""Why a reduced ramp cannot leave a saddle: the state, its softest mode, and Newton from pushes.

    python benchmarks/saddle_diagnosis.py [--set SECTION.KEY=VALUE ...] [--amplitudes 0.3 1 3] [--budget 1500]

Runs the reduced ramp of the config (default: the stress test's red-mu1000, mu_e/NkT = 1000 on the
default refinement-2 section) up to the first state it has to leave (`reduced.leave_unstable_state`),
stops there and prints: the lowest eigenvalue and max |K_ii| of the tangent, the twist component of the
softest mode, the energy change along it (its curvature from residual and energy differences), and
Newton (pure minimisation, as the ramp's) from pushes of the given amplitudes with the given budget.
Measured 2026-12-21: eigenvalue -1.324e-5 against max |K_ii| 1.0e6, a mode without twist, quartic
along the mode; pushes 0.3 / 1 / 3 converged in 218 / 830 / 269 iterations (docs/measurements.md).
"""
from __future__ import annotations

import argparse

import numpy as np

import twistopt  # noqa: F401  (float64)
import twistopt.models.reduced as R
from twistopt.config import load_config
from twistopt.models.full3d import spec_from_config
from twistopt.models.scene import simulate_reduced
from twistopt.solve.linear import lowest_eigenpair


class _Stop(Exception):
    pass


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--amplitudes", nargs="+", type=float, default=[0.3, 1.0, 3.0])
    ap.add_argument("--budget", type=int, default=1500)
    a = ap.parse_args(argv)
    over = ["model.kind=reduced"] + (a.overrides or ["material.elastomer_shear_ratio=1000"])
    cfg = load_config(None, over)
    seen = {}

    def grab(am, x, q, opts, work=None):
        seen.update(am=am, x=np.asarray(x), q=q, opts=opts)
        raise _Stop

    real, R.leave_unstable_state = R.leave_unstable_state, grab
    s = cfg.solver
    try:
        simulate_reduced(spec_from_config(cfg), cfg.load.T_start_K, cfg.load.T_end_K, step=s.step_K,
                         min_step=s.min_step_K, max_step=s.max_step_K, linear=s.linear)
        print("the ramp met no state to leave")
        return 0
    except _Stop:
        pass
    finally:
        R.leave_unstable_state = real
    am, x, q, opts = seen["am"], seen["x"], seen["q"], seen["opts"]
    m = am.model
    energy = lambda z: float(m.fns["energy_with_floor"](z, q, m.args))            # noqa: E731
    rt = lambda z: tuple(map(np.asarray, m.fns["residual_and_tangent"](z, q, m.args)))  # noqa: E731
    K = R._tangent_matrix(am, x, q)
    w, v = lowest_eigenpair(K, dense_max=4000)
    itau = int(np.searchsorted(m.free, m.ndof - 2))
    print(f"T = {float(q.material.gel.T):.6g} K, {m.nfree} free DOFs, E = {energy(x):.6e}, "
          f"|r| = {np.linalg.norm(rt(x)[0]):.3e}")
    print(f"lowest eigenvalue {w:.4e}, max |K_ii| {abs(K.diagonal()).max():.4e}, "
          f"twist component of the mode {v[itau]:.3e}")
    for h in (1e-4, 1e-3, 1e-2):
        d2E = (energy(x + h * v) - 2 * energy(x) + energy(x - h * v)) / h**2
        d2r = v @ (rt(x + h * v)[0] - rt(x - h * v)[0]) / (2 * h)
        print(f"  along the mode, h = {h:g}: energy 2nd difference {d2E:.4e}, v.dr {d2r:.4e} (v.K.v {v @ (K @ v):.4e})")
    push, _ = R.saddle_push(am, v)
    o = {**opts, "force_scale": 1.0, "indefinite": "positive", "max_iter": a.budget}
    print("| push (x amp) | converged | iterations | shifted | negative eigenvalues | |r| | tau |")
    print("|---|---|---|---|---|---|---|")
    for scale in a.amplitudes:
        res = R.newton(energy, rt, m.solver, x + scale * push, **o)
        print(f"| {scale:g} | {res.converged} | {res.iterations} | {res.shifted_steps} | {res.negative_eigenvalues} | "
              f"{res.residual_history[-1]:.2e} | {res.x[itau]:.3e} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
