"""How far the reduced model's state is from the exact uniform state of a free rod (issue 4).

    python benchmarks/reduced_bending.py [--polygon 6] [--level 1] [--aspect 1.0] [--T 320] [--mu MU]

GEOMETRY.md's reduced kinematics y = Q(tau Z) p + lam Z e_z twists the rod about z and allows no
bending.  It is exact where the state keeps a rotational symmetry of the section (the bending
moment and shear force then vanish by symmetry).  A free prismatic rod's uniform states are the
helices y = R(Z) p + r(Z), R' = R K^, r' = R v, i.e.
    F~ = [p_X, p_Y, K x p + v],  K = (k_x, k_y, tau),  v = (v_x, v_y, lam),
so this script heats the design with `reduced.solve_ramp` to T, prints the state's section
resultants (`reduced.section_resultants`: the bending moment and shear the kinematics holds as
reactions) and then minimises the helical energy from that state (dense Newton, autodiff
Hessian, the tilt of the section fixed by pinning u_z of the nodes farthest along +x and +y;
a state that is a saddle of the helical energy is left along its softest mode first):
the change of the twist rate, the curvature a free rod takes, the energy released.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import jax
import jax.numpy as jnp

import twistopt  # noqa: F401
from twistopt.config import load_config
from twistopt.mesh import actuator
from twistopt.models import reduced as R, reduced_section as rs


def helical_energy(am, q):
    """E(zz) / (NkT a^2) for zz = [z (the model's full dimensionless vector), k_x a, k_y a, v_x, v_y]."""
    M, A = am.model, am.model.args
    nn, ndof = M.nnodes, M.ndof
    ell, sig = float(q.scales.ell), float(q.scales.sigma)
    dNdX, dA = rs.quad_geometry(q.X, A["cells"])
    X3 = jnp.concatenate([q.X, jnp.zeros((nn, 1))], axis=1)
    NG = jnp.asarray(rs._N_GAUSS)
    e_of_F = {g: rs.element_energy_of_F(M.energies, g == "elastomer") for g in ("gel", "elastomer")}

    def energy(zz):
        z, g = zz[:ndof], zz[ndof:]
        K = jnp.stack([g[0] / ell, g[1] / ell, z[ndof - 2] / ell])
        v = jnp.stack([g[2], g[3], 1.0 + z[ndof - 1]])
        x3 = X3 + ell * z[:3 * nn].reshape(nn, 3)
        E = 0.0
        for name in ("gel", "elastomer"):
            ids = A[name]

            def one(x_e, dN, da, name=name):
                grad = jnp.einsum("ai,qaj->qij", x_e, dN)
                p = NG @ x_e
                third = jnp.cross(jnp.broadcast_to(K, p.shape), p) + v
                return e_of_F[name](jnp.concatenate([grad, third[:, :, None]], axis=2), da, q.material)
            E = E + jnp.sum(jax.vmap(one)(x3[A["cells"][ids]], dNdX[ids], dA[ids]))
        return E / (sig * ell ** 2)
    return energy


def newton_min(f, x0, tol=1e-10, max_iter=80):
    """Dense Newton with a backtracking line search and an eigenvalue shift where indefinite."""
    g_f, H_f, E_f = jax.jit(jax.grad(f)), jax.jit(jax.hessian(f)), jax.jit(f)
    x = np.asarray(x0, float).copy()
    for it in range(max_iter):
        g = np.asarray(g_f(x))
        if np.linalg.norm(g) < tol:
            return x, it, np.linalg.norm(g), np.linalg.eigvalsh(np.asarray(H_f(x)))[0]
        H = np.asarray(H_f(x))
        w0 = np.linalg.eigvalsh(H)[0]
        dx = -np.linalg.solve(H if w0 > 0 else H + (1.1 * abs(w0) + 1e-8) * np.eye(x.size), g)
        E0, a = float(E_f(x)), 1.0
        while a > 1e-8 and not float(E_f(x + a * dx)) <= E0 + 1e-14 * abs(E0):
            a *= 0.5
        x = x + a * dx
    g = np.asarray(g_f(x))
    raise RuntimeError(f"helical Newton not converged after {max_iter} iterations: |g| = {np.linalg.norm(g):.2e}")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--polygon", type=int, default=6)
    ap.add_argument("--level", type=int, default=1)
    ap.add_argument("--aspect", type=float, default=1.0)
    ap.add_argument("--T", type=float, default=320.0)
    ap.add_argument("--ph", type=float, default=2.0)
    ap.add_argument("--mu", type=float, default=None, help="mu_e/NkT (default: the config's)")
    a = ap.parse_args(argv)
    edge = 200e-6
    mu = load_config().material.elastomer_shear_ratio if a.mu is None else a.mu
    am = R.make_reduced_model(actuator.build_section_topology(a.polygon, a.level))
    design = actuator.make_design(edge, a.aspect, 0.5, 0.0, 5 * edge)
    mat = R.MaterialVector(mu_ratio=mu)
    t0 = time.perf_counter()
    temps = np.append(np.arange(290.0, a.T, 1.0), a.T)
    red = R.solve_ramp(am, design, mat, a.ph, temperatures=temps, on_failure="stop")
    if red.T[-1] != a.T:
        raise SystemExit(f"the reduced ramp stopped at {red.T[-1]} K: {red.message}")
    q = R.section_load(am, design, mat, a.T, a.ph)
    res = R.section_resultants(am, red.x, q)
    strips = float(np.sum(np.abs(red.strip_moment[-1])))
    print(f"n = {a.polygon}, level {a.level} ({am.model.nfree} free DOFs), b/c {a.aspect:g}, pH {a.ph:g}, "
          f"mu_e/NkT {mu:g}, T {a.T:g} K; ramp {time.perf_counter() - t0:.1f} s: {red.message}")
    print(f"reduced state: tau {red.tau[-1]:+.2f} rad/m, lam {red.lambda_z[-1]:.5f}, asymmetry "
          f"{red.asymmetry[-1]:.2e}; strips' summed |torque| {strips:.4e} N m; bending moment (M_x, M_y) "
          f"({res.moment[0]:+.3e}, {res.moment[1]:+.3e}) N m = {res.bending_moment / strips:.3g} of it; "
          f"shear (V_x, V_y) ({res.force[0]:+.3e}, {res.force[1]:+.3e}) N; M_z {res.moment[2]:+.2e}, N {res.force[2]:+.2e}")
    M, A = am.model, am.model.args
    ndof, nn = M.ndof, M.nnodes
    X = np.asarray(q.X)
    free_u = np.asarray(A["free"])
    tilt = [3 * int(np.argmax(X[:, 0] - 1e-9 * np.abs(X[:, 1]))) + 2, 3 * int(np.argmax(X[:, 1] - 1e-9 * np.abs(X[:, 0]))) + 2]
    free = np.concatenate([np.setdiff1d(free_u, tilt), ndof + np.arange(4)])
    zz0 = np.zeros(ndof + 4)
    zz0[free_u] = np.asarray(red.x)
    E = helical_energy(am, q)
    t1 = time.perf_counter()
    f = lambda xf: E(jnp.asarray(zz0).at[free].set(xf))   # noqa: E731
    E0 = float(f(zz0[free]))
    w, V = np.linalg.eigh(np.asarray(jax.jit(jax.hessian(f))(zz0[free])))
    start = zz0[free]
    print(f"the reduced state under the helical kinematics: lowest Hessian eigenvalue {w[0]:+.3e}"
          + (" -- a saddle: a free rod leaves it by bending; left along that mode" if w[0] < 0 else " (stable)"))
    if w[0] < 0:                      # step along the softest mode until the energy has dropped
        for amp in (1e-3, 1e-2, 1e-1):
            trial = start + amp * V[:, 0]
            if float(f(trial)) < E0:
                start = trial
                break
    xf, its, gnorm, wmin = newton_min(f, start)
    zz = zz0.copy()
    zz[free] = xf
    ell = edge
    tau, kx, ky = zz[ndof - 2] / ell, zz[ndof] / ell, zz[ndof + 1] / ell
    Kn = np.sqrt(kx ** 2 + ky ** 2 + tau ** 2)
    print(f"helical minimum ({time.perf_counter() - t1:.1f} s, {its} Newton its, |g| {gnorm:.1e}, lowest Hessian "
          f"eigenvalue {wmin:+.2e}): tau {tau:+.2f} rad/m ({tau / red.tau[-1] - 1:+.3%}), |K| {Kn:.2f} rad/m "
          f"({Kn / abs(red.tau[-1]) - 1:+.3%}), curvature (k_x, k_y) ({kx:+.2f}, {ky:+.2f}) rad/m, "
          f"|k_perp|/|tau| {np.hypot(kx, ky) / abs(tau):.4f}, shear (v_x, v_y) ({zz[ndof + 2]:+.5f}, {zz[ndof + 3]:+.5f}), "
          f"lam {1 + zz[ndof - 1]:.5f}; energy per length {E0:.9f} -> {float(f(xf)):.9f} NkT a^2 "
          f"({(float(f(xf)) - E0) / abs(E0):+.3%})")


if __name__ == "__main__":
    main()
