"""Nearly incompressible elements: beam bending without locking, Saint-Venant torsion."""
import numpy as np
import pytest
import jax.numpy as jnp

import twistopt  # noqa: F401
from twistopt.fem import DofPartition, ElementGroup, build_system
from twistopt.fem.kinematics import det3
from twistopt.models.cube import box_mesh
from twistopt.solve import analyse, newton


def w_iso(F, mat):
    return 0.5 * mat["mu"] * (det3(F) ** (-2.0 / 3.0) * jnp.sum(F * F) - 3.0)


def u_vol(theta, mat):
    return 0.5 * mat["kappa"] * (theta - 1.0) ** 2


def w_pointwise(F, mat):
    return w_iso(F, mat) + u_vol(det3(F), mat)


def group(conn, form):
    if form == "mean_dilatation":
        return ElementGroup(conn, form, w_iso, u_vol)
    return ElementGroup(conn, form, w_pointwise)


def solve_linearish(s, part, X, mat, u_p, f_ext, rtol):
    """Newton on E(u) - f.u (f_ext [n_free] N); returns the full displacement [nnodes, 3]."""
    Xj, mats = jnp.asarray(X), (mat,)
    solver = analyse(s.ff.indptr, s.ff.indices)

    def rt(x):
        r, k = s.residual_and_tangent(x, u_p, Xj, mats)
        return np.asarray(r) - f_ext, k
    res = newton(lambda x: float(s.energy(x, u_p, Xj, mats)) - f_ext @ x, rt, solver,
                 np.zeros(part.n_free), residual=lambda x: np.asarray(s.residual(x, u_p, Xj, mats)) - f_ext,
                 rtol=rtol, force_scale=max(np.linalg.norm(f_ext), 1e-300) if f_ext.any() else None)
    assert res.converged, res.message
    return np.asarray(s.displacement(res.x, u_p))


@pytest.fixture(scope="module")
def beam():
    """10 x 1 x 1 beam, 40 x 2 x 2 hex8, clamped at x = 0; one system per formulation
    (kappa is a dynamic material value, so both kappas share the compiled code)."""
    L = 10.0
    X, conn = box_mesh(40, 2, 2, (L, 1.0, 1.0))
    mask = np.zeros(X.shape, bool)
    mask[np.isclose(X[:, 0], 0.0)] = True
    part = DofPartition(mask)
    systems = {form: build_system([group(conn, form)], part, X)
               for form in ("mean_dilatation", "pointwise")}
    return L, X, part, systems


@pytest.mark.parametrize("kappa", [1e3, 1e4])
def test_incompressible_beam_bends_without_locking(beam, kappa):
    L, X, part, systems = beam
    P, mu = 1e-6, 1.0
    tip = np.isclose(X[:, 0], L)
    f = np.zeros(X.shape)
    f[tip, 2] = P / tip.sum()
    # Timoshenko: E = 3 mu (incompressible), I = 1/12, shear G A k_s = mu * 1 * 5/6
    ref = P * L**3 / (3 * 3 * mu / 12) + P * L / (5 / 6 * mu)
    defl = {}
    for form, s in systems.items():
        u = solve_linearish(s, part, X, {"mu": mu, "kappa": kappa}, jnp.zeros(part.n_prescribed),
                            f.ravel()[part.free], rtol=1e-4)
        defl[form] = u[tip, 2].mean() / ref
    assert abs(defl["mean_dilatation"] - 1.0) < 0.03, defl
    assert defl["pointwise"] < 0.6, defl           # the same kappa locks pointwise


def test_square_torsion_matches_saint_venant():
    a, L, theta, mu = 1.0, 1.0, 1e-3, 1.0
    n = 10
    X, conn = box_mesh(n, n, 2, (a, a, L))
    X = X - np.array([a / 2, a / 2, 0.0])
    bottom, top = np.isclose(X[:, 2], 0.0), np.isclose(X[:, 2], L)
    # in-plane rigid rotation of both end sections, warping (u_z) free except one node
    mask = np.zeros(X.shape, bool)
    mask[bottom | top, :2] = True
    mask[np.flatnonzero(bottom)[0], 2] = True
    part = DofPartition(mask)
    u = np.zeros(X.shape)
    c, s_ = np.cos(theta), np.sin(theta)
    u[top, 0] = c * X[top, 0] - s_ * X[top, 1] - X[top, 0]
    u[top, 1] = s_ * X[top, 0] + c * X[top, 1] - X[top, 1]
    u_p = jnp.asarray(u.ravel()[part.prescribed])
    mat = {"mu": mu, "kappa": 1e3 * mu}
    s = build_system([group(conn, "mean_dilatation")], part, X)
    uu = solve_linearish(s, part, X, mat, u_p, np.zeros(part.n_free), rtol=1e-8)
    r = np.asarray(s.full_residual(jnp.asarray(uu), jnp.asarray(X), (mat,)))
    x = X + uu
    torque = np.sum(x[top, 0] * r[top, 1] - x[top, 1] * r[top, 0])
    ref = 0.1406 * mu * a**4 * theta / L
    assert abs(torque / ref - 1.0) < 0.03, torque / ref
