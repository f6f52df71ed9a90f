"""Implicit gradients of an FE equilibrium (material and node coordinates) vs central FD."""
import numpy as np
import pytest
import jax
import jax.numpy as jnp

import twistopt  # noqa: F401
from twistopt.fem import DofPartition, ElementGroup, build_system
from twistopt.models.cube import box_mesh, neo_hookean
from twistopt.solve import analyse, equilibrium_map, implicit_gradient, newton


@pytest.fixture(scope="module")
def block():
    X, conn = box_mesh(2, 2, 2)
    bottom, top = np.isclose(X[:, 2], 0.0), np.isclose(X[:, 2], 1.0)
    mask = np.zeros(X.shape, bool)
    mask[bottom] = True
    mask[top] = True
    part = DofPartition(mask)
    s = build_system([ElementGroup(conn, "pointwise", neo_hookean)], part, X)
    u = np.zeros(X.shape)
    u[top] = [0.08, -0.05, 0.15]                      # shear and stretch the top
    u_p = jnp.asarray(u.ravel()[part.prescribed])
    solver = analyse(s.ff.indptr, s.ff.indices)
    p0 = {"mats": ({"mu": jnp.float64(1.3), "lam": jnp.float64(4.0)},), "X": jnp.asarray(X)}

    def residual(x, p):
        return s.residual(x, u_p, p["X"], p["mats"])

    def solve(p, x0=None):
        res = newton(lambda x: s.energy(x, u_p, p["X"], p["mats"]),
                     lambda x: s.residual_and_tangent(x, u_p, p["X"], p["mats"]), solver,
                     np.zeros(part.n_free) if x0 is None else x0, rtol=1e-14, atol=1e-15)
        assert res.converged, res.message
        return res.x

    def objective(x, p):   # z-reaction on the top face plus a displacement measure
        r = s.full_residual(s.displacement(x, u_p), p["X"], p["mats"])
        return jnp.sum(r[top, 2]) + jnp.sum(x ** 2)

    def factor(x, p):
        return solver.factor(np.asarray(s.residual_and_tangent(x, u_p, p["X"], p["mats"])[1]))
    return dict(s=s, p0=p0, residual=residual, solve=solve, objective=objective,
                factor=factor, X=X)


def fd(block, p, path, h):
    def J(sign):
        q = jax.tree_util.tree_map(lambda a: a, p)
        q = path(q, sign * h)
        return float(block["objective"](jnp.asarray(block["solve"](q, x_star)), q))
    x_star = block["solve"](p)
    return (J(1) - J(-1)) / (2 * h)


def test_implicit_gradient_material_and_shape_vs_fd(block):
    p = block["p0"]
    x = jnp.asarray(block["solve"](p))
    J, g = implicit_gradient(block["objective"], block["residual"], x, p, block["factor"](x, p))
    assert np.isfinite(float(J))
    for key in ("mu", "lam"):
        def path(q, d, key=key):
            m = dict(q["mats"][0])
            m[key] = m[key] + d
            return {"mats": (m,), "X": q["X"]}
        ref = fd(block, p, path, 1e-5)
        assert float(g["mats"][0][key]) == pytest.approx(ref, rel=1e-6, abs=1e-9)
    # a shape derivative: move the centre node (13) in y
    def path_x(q, d):
        return {"mats": q["mats"], "X": q["X"].at[13, 1].add(d)}
    ref = fd(block, p, path_x, 1e-5)
    assert abs(ref) > 1e-4
    assert float(g["X"][13, 1]) == pytest.approx(ref, rel=1e-6)


def test_equilibrium_map_custom_vjp_matches_plain_form(block):
    p = block["p0"]
    x_of = equilibrium_map(block["solve"], block["residual"], block["factor"])
    grad = jax.grad(lambda q: block["objective"](x_of(q), q))(p)
    x = jnp.asarray(block["solve"](p))
    _, g = implicit_gradient(block["objective"], block["residual"], x, p, block["factor"](x, p))
    np.testing.assert_allclose(grad["X"], g["X"], rtol=1e-10, atol=1e-12)
    assert float(grad["mats"][0]["mu"]) == pytest.approx(float(g["mats"][0]["mu"]), rel=1e-10)
