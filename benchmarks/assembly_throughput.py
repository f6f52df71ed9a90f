"""Throughput of the tangent assembly of a neo-Hookean hex block (a table, not a test).

    python benchmarks/assembly_throughput.py [--sizes 8 16 24] [--repeat 7]

For each n (n^3 hex8 elements, bottom face clamped) it times, best of
--repeat warm calls: the per-point material tangents (jax.hessian of W,
vmapped), the element matrices (material tangent + contraction), the full
K_ff assembly (element matrices + segment_sum into the CSR data), the
residual, and -- as the baseline the design replaced -- a dense per-element
jax.hessian of the element energy (n <= 16 only).  Both formulations.
"""
from __future__ import annotations

import os
os.environ.setdefault("TWISTOPT_COMPILATION_CACHE", "off")   # reported times include compilation

import argparse
import time

import numpy as np
import jax
import jax.numpy as jnp

import twistopt  # noqa: F401  (float64)
from twistopt.fem import DofPartition, ElementGroup, build_system, kernels
from twistopt.fem.kinematics import det3
from twistopt.models.cube import box_mesh, neo_hookean


def _iso(F, mat):
    J = det3(F)
    return 0.5 * mat["mu"] * (J ** (-2.0 / 3.0) * jnp.sum(F * F) - 3.0)


def _vol(theta, mat):
    return 0.5 * mat["kappa"] * (theta - 1.0) ** 2


def best(fn, *args, repeat=7):
    jax.block_until_ready(fn(*args))
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t)
    return min(ts)


def run(n, repeat):
    X, conn = box_mesh(n, n, n)
    mask = np.zeros(X.shape, bool)
    mask[np.isclose(X[:, 2], 0.0)] = True
    part = DofPartition(mask)
    Xj = jnp.asarray(X)
    rng = np.random.default_rng(0)
    u = 0.02 * rng.standard_normal(X.shape)
    u_f, u_p = jnp.asarray(u.ravel()[part.free]), jnp.zeros(part.n_prescribed)
    ne = conn.shape[0]
    rows = []
    for form in ("pointwise", "mean_dilatation"):
        if form == "pointwise":
            g = ElementGroup(conn, form, neo_hookean)
            mat = {"mu": 1.0, "lam": 10.0}
        else:
            g = ElementGroup(conn, form, _iso, _vol)
            mat = {"mu": 1.0, "kappa": 1e3}
        sys_ = build_system([g], part, X)
        c = jnp.asarray(conn)
        uu = jnp.asarray(u)
        mtan = jax.jit(lambda uu, X, c: kernels._points(jax.hessian(g.energy))(
            kernels.deformation_gradients(uu, X, c)[0], mat))
        t_mat = best(mtan, uu, Xj, c, repeat=repeat)
        t_el = best(sys_.element_matrices, u_f, u_p, Xj, (mat,), repeat=repeat)
        t_ff = best(lambda *a: sys_.residual_and_tangent(*a)[1], u_f, u_p, Xj, (mat,), repeat=repeat)
        t_r = best(sys_.residual, u_f, u_p, Xj, (mat,), repeat=repeat)
        t_naive = float("nan")
        if n <= 16 and form == "pointwise":
            def e_elem(ue, Xe):
                return kernels.group_energy(g, ue, Xe, mat, jnp.arange(8)[None, :])
            naive = jax.jit(jax.vmap(jax.hessian(e_elem)))
            t_naive = best(naive, uu[c], Xj[c], repeat=max(2, repeat // 3))
        rows.append((n, form, ne, ne / t_mat, ne / t_el, ne / t_ff, ne / t_r, ne / t_naive,
                     t_ff))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[8, 16, 24])
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args(argv)
    print(f"{'n':>3} {'formulation':>16} {'elements':>9} | elements/s: {'A=d2W/dF2':>10} "
          f"{'K_e':>10} {'K_ff asm':>10} {'residual':>10} {'naive hess':>10} | K_ff asm [s]")
    for n in a.sizes:
        for r in run(n, a.repeat):
            print(f"{r[0]:3d} {r[1]:>16} {r[2]:9d} | {'':12}{r[3]:10.0f} {r[4]:10.0f} {r[5]:10.0f} "
                  f"{r[6]:10.0f} {r[7]:10.0f} | {r[8]:.4f}")


if __name__ == "__main__":
    main()
