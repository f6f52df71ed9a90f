"""Where along a 3-D rod the twist is made, and whether the rod bends (issue 4).

    python benchmarks/twist_profile.py [--polygon 4] [--length 10] [--axial 1] [--T-end 320]
                                       [--set KEY=VALUE ...] [--every 2]

Heats the default config's actuator (L = length x a, `mesh.axial_refinement` = axial, any further
--set overrides) with `full3d.simulate` to T_end and prints, for every `every`-th node layer: the
layer's area-weighted rotation (unwrapped along z), the local twist rate (central difference of the
rotations of the neighbouring layers, per reference length), and the lateral offset of the layer's
area-weighted centroid from the axis (the rod bends once its section has no rotational symmetry
left).  Compare the plateau with the reduced model's tau (`reduced_vs_full3d.py`).

--relax-middle Z/A [Z/A ...]: the 3-D state of the node layer nearest each Z/a, as a state of the reduced
model on the same section mesh (the layer's nodes moved rigidly onto the reduced pins, the local twist
rate and stretch from the neighbouring layers), its reduced residual, and the reduced equilibrium Newton
reaches from it, with the twist and the helical kinematics: is the 3-D middle a reduced state?
"""
from __future__ import annotations

import argparse
import time

import numpy as np

import jax.numpy as jnp

import twistopt  # noqa: F401
from twistopt.config import load_config
from twistopt.models import full3d as F, observables as obs


def layer_as_reduced_state(am, q, X, x, nsec, j, Z):
    """The reduced free vector of node layer j of a 3-D state (X, x [nn, 3] m): positions relative to the
    layer's centre node, turned about z so that the +x gauge node keeps its reference y (the reduced
    pins), tau and lambda_z from the central differences of the neighbouring layers."""
    m = am.model
    Xl, xl = X.reshape(-1, nsec, 3), x.reshape(-1, nsec, 3)
    Xs = np.asarray(q.X)
    if not np.allclose(Xl[j, :, :2], Xs, rtol=0, atol=1e-12 * np.abs(Xs).max()):
        raise SystemExit("the 3-D layer's nodes are not the reduced section's (mesh numbering)")
    centre, gauge = int(m.pinned[0]) // 3, int(m.pinned[3]) // 3
    lo, hi = j - 1, j + 1
    rot = np.asarray(obs.unwrap_angles(obs.layer_rotations(X, x, nsec)))
    tau = (rot[hi] - rot[lo]) / (Z[hi] - Z[lo])
    lam = (xl[hi, centre, 2] - xl[lo, centre, 2]) / (Z[hi] - Z[lo])
    p = xl[j] - xl[j, centre]
    g = p[gauge]
    phi = np.arctan2(g[1], g[0]) - np.arcsin(Xs[gauge, 1] / np.hypot(g[0], g[1]))
    c, s_ = np.cos(-phi), np.sin(-phi)
    p = p @ np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]]).T
    ell = float(q.scales.ell)
    zf = np.zeros(m.ndof)
    zf[:3 * m.nnodes] = ((p - np.concatenate([Xs, np.zeros((m.nnodes, 1))], axis=1)) / ell).reshape(-1)
    zf[m.ndof - 2], zf[m.ndof - 1] = tau * ell, lam - 1.0
    return zf[m.free], tau, lam


def relax_layers(spec, T, X, x, nsec, Z, targets, edge):
    """Print, per target Z/a, the 3-D layer as a reduced state and the reduced equilibria reached from it."""
    from twistopt.models import reduced as R

    topo = F.section_topology(spec)
    design = spec.design
    settings = R.settings_from_spec(spec)
    am = R.make_reduced_model(topo, settings._replace(kinematics="twist"), sample_design=design)
    ah = R.make_reduced_model(topo, settings._replace(kinematics="helical"), sample_design=design)
    mat = R.MaterialVector(spec.elastomer_shear_ratio, spec.params.Nv, spec.params.f, spec.params.pKa)
    q, qh = R.section_load(am, design, mat, T, spec.ph), R.section_load(ah, design, mat, T, spec.ph)
    ramp = R.solve_ramp(am, design, mat, spec.ph, np.append(np.arange(spec.T_reference, T, 1.0), T),
                        on_failure="stop")
    E_ramp = float(am.model.fns["energy"](jnp.asarray(ramp.x), q, am.model.args)) if ramp.T[-1] == T else np.nan
    print(f"\nreduced ramp to {T:g} K ({am.model.nfree} DOFs): tau {ramp.tau[-1]:+.2f} rad/m, lam "
          f"{ramp.lambda_z[-1]:.5f}, energy {E_ramp:.8f} NkT a^2 per length (reached {ramp.T[-1]:g} K)")
    print("  Z/a  | 3-D tau [rad/m]  lam   | |r| of the layer | twist: tau, lam, energy, its | helical: tau, lam, rho/a, energy, its")
    for target in targets:
        j = int(np.clip(np.argmin(np.abs(Z / edge - target)), 1, len(Z) - 2))
        x0, tau3, lam3 = layer_as_reduced_state(am, q, X, x, nsec, j, Z)
        r0 = float(np.linalg.norm(np.asarray(am.model.fns["residual"](jnp.asarray(x0), q, am.model.args))))
        cols = []
        try:
            res = R.solve_at(am, q, x0, max_iter=400, indefinite="positive")
            s = R.observe(am, res.x, q)
            E = float(am.model.fns["energy"](jnp.asarray(res.x), q, am.model.args))
            cols.append(f"{float(s.tau):+.2f}, {float(s.lambda_z):.5f}, {E:.8f}, {res.iterations}")
        except RuntimeError as err:
            cols.append(f"failed: {str(err)[:80]}")
        try:
            xh = R.helical_state(am, x0, q, ah)
            res = R.solve_at(ah, qh, xh, max_iter=400, indefinite="positive")
            s = R.observe(ah, res.x, qh)
            E = float(ah.model.fns["energy"](jnp.asarray(res.x), qh, ah.model.args))
            cols.append(f"{float(s.tau):+.2f}, {float(s.lambda_z):.5f}, {float(s.centreline_radius) / edge:.4f}, "
                        f"{E:.8f}, {res.iterations}")
        except RuntimeError as err:
            cols.append(f"failed: {str(err)[:80]}")
        print(f"  {Z[j] / edge:5.2f} | {tau3:+.2f} {lam3:.5f} | {r0:.3e} | {cols[0]} | {cols[1]}")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--polygon", type=int, default=4)
    ap.add_argument("--length", type=float, default=10.0, help="L/a")
    ap.add_argument("--axial", type=int, default=1, help="mesh.axial_refinement")
    ap.add_argument("--T-end", type=float, default=320.0)
    ap.add_argument("--set", action="append", default=[], help="further config overrides KEY=VALUE")
    ap.add_argument("--every", type=int, default=2, help="print every k-th node layer")
    ap.add_argument("--relax-middle", type=float, nargs="+", default=None, metavar="Z/A",
                    help="start the reduced model from the 3-D layers nearest these Z/a")
    ap.add_argument("--save", default=None, help="write the 3-D state (X, x, nsec, T) to this .npz")
    ap.add_argument("--load", default=None, help="take the 3-D state from a --save file (same arguments) "
                                                 "instead of running it; only --relax-middle is then done")
    a = ap.parse_args(argv)
    base = load_config(overrides=[f"geometry.polygon={a.polygon}"] + a.set)
    edge = base.geometry.edge_um * 1e-6
    cfg = load_config(overrides=[f"geometry.polygon={a.polygon}", f"geometry.length_mm={a.length * edge * 1e3!r}",
                                 f"mesh.axial_refinement={a.axial}"] + a.set)
    spec = F.spec_from_config(cfg)
    if a.load:
        saved = np.load(a.load)
        X, x, nsec = saved["X"], saved["x"], int(saved["nsec"])
        Z = X.reshape(-1, nsec, 3)[:, 0, 2]
        print(f"3-D state from {a.load} (T = {float(saved['T']):g} K, {X.shape[0]} nodes)")
        relax_layers(spec, float(saved["T"]), X, x, nsec, Z, a.relax_middle or [a.length / 2], edge)
        return
    t0 = time.perf_counter()
    res = F.simulate(spec, cfg.load.T_start_K, a.T_end)
    model = res["model"]
    X = np.asarray(model.X)
    x = X + np.asarray(res["u"])
    top = model.topology
    nsec = int(top.section.weights.shape[0])
    nl = X.shape[0] // nsec
    area = np.asarray(obs.section_node_areas(X[np.asarray(top.free_end)], top.section.quads))
    w = area / area.sum()
    Z = X.reshape(nl, nsec, 3)[:, 0, 2]
    centroid = np.einsum("i,lij->lj", w, x.reshape(nl, nsec, 3))
    angle = np.asarray(obs.unwrap_angles(obs.layer_rotations(X, x, nsec, area)))
    h = res["history"][-1]
    print(f"n = {a.polygon}, L/a = {a.length:g}, axial x{a.axial}, {model.dofs} DOFs, {time.perf_counter() - t0:.1f} s: "
          f"{res['message']}")
    print(f"warnings: {res['warnings']}")
    print(f"T {h['T']:.3f} K: end twist {h['twist']:+.5f} rad, middle-half rate {h['twist_rate']:+.2f} rad/m, "
          f"end deflection {h['end_deflection'] / edge:.4f} a, strip moments {np.array2string(np.asarray(h['strip_moments']), precision=4)} N m")
    print("   Z/a   rotation[rad]  rate[rad/mm]  offset/a   (x/a, y/a)      z_current/a")
    for j in range(0, nl, a.every):
        lo, hi = max(j - 1, 0), min(j + 1, nl - 1)
        rate = (angle[hi] - angle[lo]) / (Z[hi] - Z[lo]) * 1e-3
        c = centroid[j] / edge
        print(f"{Z[j] / edge:6.2f} {angle[j]:+14.4f} {rate:+13.3f} {np.hypot(c[0], c[1]):9.4f}  ({c[0]:+.4f}, {c[1]:+.4f}) "
              f"{c[2]:10.4f}")
    if a.save:
        np.savez(a.save, X=X, x=x, nsec=nsec, T=h["T"])
    if a.relax_middle:
        relax_layers(spec, float(h["T"]), X, x, nsec, Z, a.relax_middle, edge)


if __name__ == "__main__":
    main()
