"""Peer comparison in one run: the same hyperelastic problems in scikit-fem and in twistopt.

    python benchmarks/peer_skfem.py [--quick] [--json OUT.json]

Both sides use identical meshes (one skfem ``MeshHex.init_tensor`` box, reordered into
twistopt's VTK node order), Q1 hexahedra with 2x2x2 Gauss points, the same compressible
neo-Hookean energy psi = mu/2 (I1 - 3) - mu ln J + lam/2 (ln J)^2 and the same
prescribed DOFs.  The scikit-fem side is written here in the style of skfem's ex36:
``BilinearForm``/``LinearForm`` with a HAND-DERIVED first Piola stress and tangent

    P = mu (F - F^-T) + lam ln J F^-T,
    A_iJkL = mu d_ik d_JL + (mu - lam ln J) Finv_Li Finv_Jk + lam Finv_Ji Finv_Lk,

and a plain Newton with scipy's ``spsolve``; twistopt gets its tangent by autodiff
(fem.build_system) and solves with its own Newton (solve.newton, PARDISO when present).
So the comparison checks twistopt's autodiff tangent/residual against an independent
hand-written implementation, and times the two.

Problems:
  (a) square rod [0, 1] x [0, 1] x [0, L], z = 0 clamped, the face z = L rotated rigidly
      by a small angle theta about the rod axis (u_z = 0 there); observable: the reaction
      moment M_z on that face (and its Saint-Venant value k mu a^4 theta / L, k = 0.1406,
      as a sanity line only -- it is exact only as L/a -> inf and lam/mu -> inf).
  (b) a compressible neo-Hookean block under a prescribed stretch: z = 0 clamped, the
      face z = 1 moved by (lambda - 1) along z (x, y held), a non-homogeneous state.  The
      gel energy is NOT used on the skfem side (its ionic term needs a Donnan solve per
      Gauss point, impractical to hand-write there); this is the stated substitute.
Both Newtons stop at ||r|| <= 1e-8 ||r0||; with quadratic convergence the last step takes
the error from ~1e-6 to round-off, so the answers are compared at round-off level.
Reported: both answers, their relative difference (must be ~1e-8 or better), the max
nodal displacement difference, Newton iterations, and run times (twistopt first call
includes JIT compilation; "warm" is a second solve on the already built system).
"""
from __future__ import annotations

import os
os.environ.setdefault("TWISTOPT_COMPILATION_CACHE", "off")   # reported times include compilation

import argparse
import json
import time

import numpy as np
import scipy.sparse.linalg as spla

import twistopt  # noqa: F401  (float64)

SAINT_VENANT_SQUARE = 0.1406
VTK_CORNERS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                        [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]])


# ----------------------------------------------------------------------------- mesh

def skfem_box(nx, ny, nz, size):
    from skfem import MeshHex

    axes = [np.linspace(0.0, s, m + 1) for s, m in zip(size, (nx, ny, nz))]
    return MeshHex.init_tensor(*axes)


def vtk_cells(mesh) -> np.ndarray:
    """skfem hex connectivity [8, ne] -> VTK order [ne, 8] (axis-aligned boxes)."""
    p, t = mesh.p.T, mesh.t.T
    lo, hi = p[t].min(axis=1), p[t].max(axis=1)                 # [ne, 3]
    rel = np.rint((p[t] - lo[:, None]) / (hi - lo)[:, None]).astype(int)   # [ne, 8, 3] in {0,1}
    code = rel[..., 0] + 2 * rel[..., 1] + 4 * rel[..., 2]
    want = VTK_CORNERS[:, 0] + 2 * VTK_CORNERS[:, 1] + 4 * VTK_CORNERS[:, 2]
    order = np.argsort(code, axis=1)[:, np.argsort(np.argsort(want))]
    out = np.take_along_axis(t, order, axis=1)
    assert np.all(np.take_along_axis(code, order, axis=1) == want[None, :])
    return out.astype(np.int32)


# ----------------------------------------------------------------------------- problems

def problem_data(kind: str, quick: bool):
    """(mesh, prescribed mask [nnodes, 3], prescribed values [nnodes, 3], observable name)."""
    if kind == "torsion":
        n, L = (4, 8) if quick else (8, 32)
        mesh = skfem_box(n, n, L, (1.0, 1.0, 4.0))
        X = mesh.p.T
        theta = 1e-3
        top, bot = np.isclose(X[:, 2], 4.0), np.isclose(X[:, 2], 0.0)
        c = X[:, :2] - 0.5
        val = np.zeros_like(X)
        val[top, 0] = (np.cos(theta) - 1) * c[top, 0] - np.sin(theta) * c[top, 1]
        val[top, 1] = np.sin(theta) * c[top, 0] + (np.cos(theta) - 1) * c[top, 1]
        mask = np.zeros(X.shape, bool)
        mask[top | bot] = True
        return mesh, mask, val, dict(theta=theta, length=4.0, top=top, centre=(0.5, 0.5), guess=np.zeros_like(X))
    n = 4 if quick else 12
    mesh = skfem_box(n, n, n, (1.0, 1.0, 1.0))
    X = mesh.p.T
    top, bot = np.isclose(X[:, 2], 1.0), np.isclose(X[:, 2], 0.0)
    val = np.zeros_like(X)
    val[top, 2] = 0.2                      # lambda = 1.2
    mask = np.zeros(X.shape, bool)
    mask[top | bot] = True
    # Both Newtons start from the affine stretch u_z = 0.2 z: from u = 0 inside, the top layer
    # alone carries the stretch (3.4x on the 12^3 block) and skfem's plain Newton, which has
    # no line search, inverts elements in its first step.
    guess = np.zeros_like(X)
    guess[:, 2] = 0.2 * X[:, 2]
    return mesh, mask, val, dict(stretch=1.2, top=top, guess=guess)


def observable(kind, X, u, reaction, info):
    """Torsion: M_z about the axis (current positions); stretch: axial force F_z on z = top."""
    top = info["top"]
    if kind == "torsion":
        x = X[top] + u[top]
        cx, cy = info["centre"]
        return float(np.sum((x[:, 0] - cx) * reaction[top, 1] - (x[:, 1] - cy) * reaction[top, 0]))
    return float(np.sum(reaction[top, 2]))


# ----------------------------------------------------------------------------- scikit-fem side

def skfem_solve(mesh, mask, val, mu, lam, guess, rtol=1e-8, max_iter=30):
    from skfem import Basis, BilinearForm, ElementHex1, ElementVector, LinearForm, asm
    from skfem.helpers import grad

    basis = Basis(mesh, ElementVector(ElementHex1()), intorder=3)   # 2x2x2 Gauss, as twistopt
    nd = basis.nodal_dofs                                            # [3, nnodes]

    def kin(w):
        F = grad(w["prev"]) + np.eye(3)[:, :, None, None]
        Fi = np.linalg.inv(np.moveaxis(F, (0, 1), (-2, -1)))
        Fi = np.moveaxis(Fi, (-2, -1), (0, 1))                      # Finv [3, 3, ne, nq]
        lnJ = np.log(np.linalg.det(np.moveaxis(F, (0, 1), (-2, -1))))
        return F, Fi, lnJ

    @LinearForm
    def residual(v, w):
        F, Fi, lnJ = kin(w)
        FiT = np.swapaxes(Fi, 0, 1)
        P = mu * (F - FiT) + lam * lnJ * FiT
        return np.einsum("ij...,ij...->...", P, grad(v))

    @BilinearForm
    def tangent(u, v, w):
        F, Fi, lnJ = kin(w)
        gu, gv = grad(u), grad(v)
        # A_iJkL gv_iJ gu_kL, term by term (never forming the 81-entry tensor per point)
        t1 = mu * np.einsum("ij...,ij...->...", gv, gu)
        t2 = (mu - lam * lnJ) * np.einsum("Li...,Jk...,iJ...,kL...->...", Fi, Fi, gv, gu)
        t3 = lam * np.einsum("Ji...,iJ...->...", Fi, gv) * np.einsum("Lk...,kL...->...", Fi, gu)
        return t1 + t2 + t3

    D = nd.T[mask]
    free = np.setdiff1d(np.arange(basis.N), D)
    x = np.zeros(basis.N)
    x[nd.T] = guess
    x[nd.T[mask]] = val[mask]
    t0 = time.perf_counter()
    hist = []
    scale = None
    for it in range(max_iter + 1):
        prev = basis.interpolate(x)
        r = asm(residual, basis, prev=prev)
        rn = float(np.linalg.norm(r[free]))
        hist.append(rn)
        scale = scale or max(rn, 1e-300)
        if rn <= rtol * scale:
            break
        K = asm(tangent, basis, prev=prev)
        x[free] -= spla.spsolve(K[free][:, free].tocsc(), r[free])
    else:
        raise RuntimeError(f"skfem Newton did not converge in {max_iter} iterations: {hist}")
    seconds = time.perf_counter() - t0
    u = x[nd].T                                                      # [nnodes, 3]
    reaction = r[nd].T
    return u, reaction, len(hist) - 1, seconds, hist


# ----------------------------------------------------------------------------- twistopt side

def twistopt_build(X, cells, mask):
    from twistopt.fem import DofPartition, ElementGroup, build_system
    from twistopt.models.cube import neo_hookean
    from twistopt.solve import analyse

    system = build_system([ElementGroup(cells, "pointwise", neo_hookean, name="nh")], DofPartition(mask), X)
    solver = analyse(system.ff.indptr, system.ff.indices, "auto")
    return system, solver


def twistopt_solve(system, solver, X, mask, val, mu, lam, guess, rtol=1e-8):
    import jax.numpy as jnp

    from twistopt.solve import newton

    part = system.partition
    Xj = jnp.asarray(X)
    u_p = jnp.asarray(val.reshape(-1)[part.prescribed])
    mats = ({"mu": jnp.float64(mu), "lam": jnp.float64(lam)},)
    t0 = time.perf_counter()
    x0 = np.asarray(guess, float).reshape(-1)[part.free]
    r0 = float(np.linalg.norm(np.asarray(system.residual(jnp.asarray(x0), u_p, Xj, mats))))
    res = newton(lambda z: system.energy(jnp.asarray(z), u_p, Xj, mats),
                 lambda z: system.residual_and_tangent(jnp.asarray(z), u_p, Xj, mats), solver, x0,
                 rtol=rtol, force_scale=r0, max_iter=30)
    if not res.converged:
        raise RuntimeError(f"twistopt Newton did not converge: {res.message}")
    u = np.asarray(system.displacement(jnp.asarray(res.x), u_p))
    reaction = np.asarray(system.full_residual(jnp.asarray(u), Xj, mats))
    return u, reaction, res.iterations, time.perf_counter() - t0, res.residual_history


def compare(kind: str, quick: bool, mu=1.0, lam=None) -> dict:
    lam = (1e3 if kind == "torsion" else 10.0) * mu if lam is None else lam
    mesh, mask, val, info = problem_data(kind, quick)
    X = np.ascontiguousarray(mesh.p.T)
    cells = vtk_cells(mesh)
    u_s, r_s, it_s, t_s, h_s = skfem_solve(mesh, mask, val, mu, lam, info["guess"])
    t0 = time.perf_counter()
    system, solver = twistopt_build(X, cells, mask)
    t_build = time.perf_counter() - t0
    u_t, r_t, it_t, t_first, _ = twistopt_solve(system, solver, X, mask, val, mu, lam, info["guess"])
    _, _, _, t_warm, h_t = twistopt_solve(system, solver, X, mask, val, mu, lam, info["guess"])
    q_s, q_t = observable(kind, X, u_s, r_s, info), observable(kind, X, u_t, r_t, info)
    out = dict(problem=kind, nodes=int(X.shape[0]), elements=int(cells.shape[0]),
               free_dofs=int(system.partition.n_free), mu=mu, lam=lam,
               skfem_value=q_s, twistopt_value=q_t, rel_diff=abs(q_t - q_s) / abs(q_s),
               max_u_diff_rel=float(np.max(np.abs(u_t - u_s)) / np.max(np.abs(u_s))),
               skfem_newton=it_s, twistopt_newton=it_t, skfem_s=t_s, twistopt_build_s=t_build,
               twistopt_first_s=t_first, twistopt_warm_s=t_warm, ratio_skfem_over_twistopt_warm=t_s / t_warm,
               ratio_skfem_over_twistopt_first=t_s / (t_build + t_first),
               skfem_residuals=h_s, twistopt_residuals=h_t)
    if kind == "torsion":
        out["saint_venant"] = SAINT_VENANT_SQUARE * mu * info["theta"] / info["length"]
    return out


def format_table(rows) -> str:
    lines = ["| problem | free DOFs | skfem value | twistopt value | rel. diff | max |du| rel | Newton (skfem/twistopt) "
             "| skfem [s] | twistopt first (build+solve) [s] | twistopt warm [s] | skfem / twistopt warm |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['problem']} | {r['free_dofs']} | {r['skfem_value']:.12e} | {r['twistopt_value']:.12e} "
                     f"| {r['rel_diff']:.1e} | {r['max_u_diff_rel']:.1e} | {r['skfem_newton']}/{r['twistopt_newton']} "
                     f"| {r['skfem_s']:.2f} | {r['twistopt_build_s'] + r['twistopt_first_s']:.2f} "
                     f"| {r['twistopt_warm_s']:.2f} | {r['ratio_skfem_over_twistopt_warm']:.1f}x |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny meshes (default: 8x8x32 rod, 12^3 block)")
    ap.add_argument("--json", default=None, help="write the raw numbers here")
    a = ap.parse_args(argv)
    print(f"load average at start: {os.getloadavg()[0]:.1f} ({os.cpu_count()} cores)")
    rows = [compare("torsion", a.quick), compare("stretch", a.quick)]
    print(format_table(rows))
    for r in rows:
        if r["problem"] == "torsion":
            print(f"torsion: M = {r['twistopt_value']:.6e}; Saint-Venant k mu a^4 theta/L = {r['saint_venant']:.6e} "
                  f"(ratio {r['twistopt_value'] / r['saint_venant']:.3f}; end effects and a coarse mesh)")
    bad = [r["problem"] for r in rows if not r["rel_diff"] < 1e-8]
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    if bad:
        raise SystemExit(f"peer disagreement above 1e-8 relative in: {', '.join(bad)}")
    return rows


if __name__ == "__main__":
    main()
