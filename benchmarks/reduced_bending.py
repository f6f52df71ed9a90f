"""The reduced model's twist kinematics against the helical one: what a free rod does where the
state broke every rotational symmetry of the section (issue 4).

    python benchmarks/reduced_bending.py [--designs 4:1 6:1 5:1 3:1 6:0.5 6:1.5] [--level 1] [--T 320]
                                         [--ph 2] [--mu MU] [--json FILE]

Each design (n:b/c) is heated to T twice with `reduced.solve_ramp`: with GEOMETRY.md's kinematics
(twist about z, no curvature: `Settings(kinematics="twist")`) and with the helical kinematics
(`"helical"`: a free rod's uniform state F~ = [p_X, p_Y, K x p + v]).  The twist state is then
moved onto the helical model's pins (`reduced.helical_state`, the same rod), its inertia under the
helical kinematics counted, left along its softest mode if it is a saddle there, and minimised.
Printed per design: the twist state's bending reaction (over the ramp's largest summed strip torque), the twist
rates of the three states (twist ramp: about z; its helical relaxation and the helical ramp: the
Kirchhoff-Cosserat twist of the section centroid's line), the radius of the helix the section's
centroid traces, the energy released.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
import jax.numpy as jnp

import twistopt  # noqa: F401
from twistopt.config import load_config
from twistopt.mesh import actuator
from twistopt.models import reduced as R

EDGE = 200e-6


def relax(ah, xh, qh):
    """(x, its, negative eigenvalues before) of the helical minimum reached from xh."""
    neg = R.negative_eigenvalues(ah, xh, qh)
    if neg:
        x, its, _ = R.leave_unstable_state(ah, xh, qh, dict(R.NEWTON_OPTIONS))
        return x, its, neg
    res = R.solve_at(ah, qh, xh, max_iter=400, indefinite="positive")
    return res.x, res.iterations, neg


def one(n, aspect, level, T, ph, mu):
    topo = actuator.build_section_topology(n, level)
    am = R.make_reduced_model(topo)
    ah = R.make_reduced_model(topo, R.Settings(kinematics="helical"))
    d = actuator.make_design(EDGE, aspect, 0.5, 0.0, 5 * EDGE)
    mat = R.MaterialVector(mu_ratio=mu)
    temps = np.append(np.arange(290.0, T, 1.0), T)
    t0 = time.perf_counter()
    rt = R.solve_ramp(am, d, mat, ph, temperatures=temps, on_failure="stop")
    t_twist = time.perf_counter() - t0
    t0 = time.perf_counter()
    rh = R.solve_ramp(ah, d, mat, ph, temperatures=temps, on_failure="stop")
    t_helical = time.perf_counter() - t0
    row = dict(n=n, aspect=aspect, level=level, T=T, ph=ph, mu=mu, twist_dofs=int(am.model.nfree),
               helical_dofs=int(ah.model.nfree), twist_ramp_s=t_twist, helical_ramp_s=t_helical,
               twist_reached=float(rt.T[-1]), helical_reached=float(rh.T[-1]))
    if rt.T[-1] != T:
        row["error"] = f"twist ramp stopped at {rt.T[-1]} K: {rt.message}"
        return row
    q, qh = R.section_load(am, d, mat, T, ph), R.section_load(ah, d, mat, T, ph)
    # the ramp's largest summed strip torque, at least 1e-6 N k T a^3 (as `reduced_diagnostics.bending_note`):
    # an untwisted state has ~0 torque
    strips = max(float(np.max(np.sum(np.abs(rt.strip_moment), axis=1))),
                 1e-6 * float(q.scales.sigma) * EDGE ** 3)
    xh = R.helical_state(am, rt.x, q, ah)
    E0 = float(am.model.fns["energy"](jnp.asarray(rt.x), q, am.model.args))
    x2, its, neg = relax(ah, xh, qh)
    s2 = R.observe(ah, x2, qh)
    E2 = float(ah.model.fns["energy"](jnp.asarray(x2), qh, ah.model.args))
    row.update(tau_twist=float(rt.tau[-1]), lam_twist=float(rt.lambda_z[-1]), asym_twist=float(rt.asymmetry[-1]),
               bending_over_torque=float(rt.bending[-1]) / strips if strips > 0 else 0.0,
               rho_twist_a=float(rt.centreline_radius[-1]) / EDGE,
               helical_negative_eigenvalues=int(neg), relax_iterations=int(its),
               tau_relaxed=float(s2.tau), lam_relaxed=float(s2.lambda_z),
               rho_relaxed_a=float(s2.centreline_radius) / EDGE,
               energy_change=(E2 - E0) / abs(E0) if E0 else 0.0,
               strip_torque_relaxed=float(np.sum(np.abs(np.asarray(s2.strip_moment)))) / strips if strips > 0 else 0.0)
    if rh.T[-1] == T:
        Eh = float(ah.model.fns["energy"](jnp.asarray(rh.x), qh, ah.model.args))
        row.update(tau_helical_ramp=float(rh.tau[-1]), lam_helical_ramp=float(rh.lambda_z[-1]),
                   rho_helical_ramp_a=float(rh.centreline_radius[-1]) / EDGE,
                   energy_helical_ramp=(Eh - E0) / abs(E0) if E0 else 0.0)
    else:
        row["helical_error"] = f"helical ramp stopped at {rh.T[-1]} K: {rh.message}"
    return row


def change(a, b):
    """b / a - 1 as a percentage, or n/a where a is ~0 (an untwisted state)."""
    return f"{b / a - 1:+.2%}" if abs(a) > 1e-3 * max(abs(b), 1e-300) and abs(a) > 1e-6 else "n/a"


def table(rows):
    head = ("| n | b/c | twist tau [rad/mm] | bending / max torque | helical eig < 0 | relaxed tau (change) "
            "| rho/a twist -> relaxed | energy | helical ramp tau (change) | rho/a | energy |")
    lines = [head, "|" + "|".join(["---"] * (head.count("|") - 1)) + "|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['n']} | {r['aspect']:g} | {r['error']} |")
            continue
        ramp = (f"{r['tau_helical_ramp'] / 1e3:.3f} ({change(r['tau_twist'], r['tau_helical_ramp'])}) | "
                f"{r['rho_helical_ramp_a']:.3f} | {r['energy_helical_ramp']:+.2e}"
                if "tau_helical_ramp" in r else f"{r['helical_error']} | | ")
        lines.append(f"| {r['n']} | {r['aspect']:g} | {r['tau_twist'] / 1e3:.3f} | {r['bending_over_torque']:.3g} | "
                     f"{r['helical_negative_eigenvalues']} | {r['tau_relaxed'] / 1e3:.3f} "
                     f"({change(r['tau_twist'], r['tau_relaxed'])}) | {r['rho_twist_a']:.3f} -> "
                     f"{r['rho_relaxed_a']:.3f} | {r['energy_change']:+.2e} | {ramp} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--designs", nargs="+", default=["4:1", "6:1", "5:1", "3:1", "6:0.5", "6:1.5"],
                    help="n:b/c pairs")
    ap.add_argument("--level", type=int, default=1)
    ap.add_argument("--T", type=float, default=320.0)
    ap.add_argument("--ph", type=float, default=2.0)
    ap.add_argument("--mu", type=float, default=None, help="mu_e/NkT (default: the config's)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    mu = load_config().material.elastomer_shear_ratio if a.mu is None else a.mu
    rows = []
    for spec in a.designs:
        n, aspect = spec.split(":")
        rows.append(one(int(n), float(aspect), a.level, a.T, a.ph, mu))
        r = rows[-1]
        print(f"n = {r['n']}, b/c {r['aspect']:g}: twist ramp {r['twist_ramp_s']:.1f} s ({r['twist_dofs']} DOFs), "
              f"helical ramp {r['helical_ramp_s']:.1f} s ({r['helical_dofs']} DOFs)", flush=True)
    print(f"\nlevel {a.level}, {a.T:g} K, pH {a.ph:g}, mu_e/NkT {mu:g}, a = 200 um, c/a 0.5; tau: the twist rate "
          f"(helical: of the section centroid's line); rho: the radius of the helix the section's centroid traces; "
          f"energy: per length, relative to the twist state's\n")
    print(table(rows))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
