"""Coexisting 320 K states of the square's reduced section: the local gel's own ramp against the
state reached by minimising the local energy from the gradient-regularised ramp's end state.

    python benchmarks/section_states.py [--levels 3 4 5] [--length 20] [--T 320]

For each section level it heats the paper's square (a = 200 um, b/c 1, c/a 0.5, pH 2,
mu_e/NkT = 1) from 290 K every 1 K with the local gel and with the regularised gel (l um), then
minimises the LOCAL energy at T from the regularised end state (Newton in pure-minimisation mode).
It prints, for both local states, the twist rate, the energy (E / (NkT a^2), per unit length),
`reduced_diagnostics.section_asymmetry` (0: 4-fold symmetric) and the count of negative tangent eigenvalues
(0: a stable equilibrium).  A lower-energy stable state than the ramp's own shows that the ramp
sits on a metastable branch.
"""
from __future__ import annotations

import argparse

import numpy as np
import jax.numpy as jnp

import twistopt  # noqa: F401
from twistopt.mesh import actuator
from twistopt.models import reduced as R
from twistopt.models import reduced_diagnostics as RD
from twistopt.solve.newton import newton


def states(level, length_um, T_end):
    d = actuator.make_design(200e-6, 1.0, 0.5, 0.0, 1e-3)
    mv = R.MaterialVector(mu_ratio=1.0)
    T = np.arange(290.0, T_end + 1e-9, 1.0)
    topo = actuator.build_section_topology(4, level)
    loc = R.make_reduced_model(topo, sample_design=d)
    reg = R.make_reduced_model(topo, R.Settings(gradient_length=length_um * 1e-6), sample_design=d)
    rot, X = RD.symmetry_frame(loc, d)
    ql, qr = R.section_load(loc, d, mv, T[-1], 2.0), R.section_load(reg, d, mv, T[-1], 2.0)
    own = R.solve_ramp(loc, d, mv, 2.0, T)
    regularised = R.solve_ramp(reg, d, mv, 2.0, T)
    z = np.asarray(reg.model.fns["full_vector"](jnp.asarray(regularised.x), qr, reg.model.args))
    nn, m = loc.model.nnodes, loc.model
    x0 = np.concatenate([z[:3 * nn], z[-2:]])[m.free]          # drop the regularised field
    res = newton(lambda x: m.fns["energy_with_floor"](x, ql, m.args),
                 lambda x: m.fns["residual_and_tangent"](x, ql, m.args),
                 m.solver, x0, rtol=1e-10, force_scale=1.0, max_iter=400, indefinite="positive")
    rows = []
    for name, x, ok in (("local ramp", own.x, True), (f"from the l = {length_um:g} um state", res.x, res.converged)):
        s = R.observe(loc, x, ql)
        rows.append(dict(level=level, dofs=m.nfree, name=name, tau=float(s.tau),
                         E=float(m.fns["energy"](jnp.asarray(x), ql, m.args)),
                         asym=RD.section_asymmetry(loc, s.u, rot, X), neg=R.negative_eigenvalues(loc, x, ql), ok=ok))
    return rows, float(R.observe(reg, regularised.x, qr).tau)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, nargs="+", default=[3, 4, 5])
    ap.add_argument("--length", type=float, default=20.0, help="l [um] of the regularised ramp")
    ap.add_argument("--T", type=float, default=320.0)
    a = ap.parse_args(argv)
    print(f"square, pH 2, mu_e/NkT = 1, T = {a.T:g} K; local-gel states; tau in rad/m\n")
    print("| level | free DOFs | state | converged | tau | E / (NkT a^2) | asymmetry | negative eigenvalues | regularised ramp's tau |")
    print("|---|---|---|---|---|---|---|---|---|")
    for lev in a.levels:
        rows, tau_reg = states(lev, a.length, a.T)
        for r in rows:
            print(f"| {r['level']} | {r['dofs']} | {r['name']} | {r['ok']} | {r['tau']:.1f} | {r['E']:.9f} | "
                  f"{r['asym']:.2g} | {r['neg']} | {tau_reg:.1f} |", flush=True)


if __name__ == "__main__":
    main()
