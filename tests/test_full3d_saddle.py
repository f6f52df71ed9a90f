"""full3d.leave_saddle on a problem with a known saddle: it pushes both ways along the softest
mode and returns the lower of the two minima (an independent closed form)."""
from types import SimpleNamespace

import numpy as np
import jax
import jax.numpy as jnp
import pytest

from twistopt.models import full3d
from twistopt.solve import analyse, equilibrium_problem


def _problem(c):
    """E = x0^2 / 2 + x1^2 / 2 + x2^2 - x3^2 / 2 + x3^4 / 4 + c x3^3 / 3 (load-independent): a
    saddle at 0; minima at x3 = (-c +- sqrt(c^2 + 4)) / 2, the deeper one on the side of -c."""
    def energy(x, q):
        x = jnp.asarray(x)
        return 0.5 * x[0] ** 2 + 0.5 * x[1] ** 2 + x[2] ** 2 - 0.5 * x[3] ** 2 + x[3] ** 4 / 4 + c * x[3] ** 3 / 3

    upper = np.triu_indices(4)

    def residual_and_tangent(x, q):
        x = jnp.asarray(x)
        return jax.grad(energy)(x, q), jax.hessian(energy)(x, q)[upper]

    indptr = np.array([0, 4, 7, 9, 10])
    return equilibrium_problem(energy, lambda x, q: jax.grad(energy)(jnp.asarray(x), q), residual_and_tangent,
                               load=lambda T: T), analyse(indptr, upper[1].astype(np.int32), "scipy")


@pytest.mark.parametrize("c", [0.3, -0.3])
def test_leave_saddle_finds_the_lower_minimum(c):
    problem, solver = _problem(c)
    spec = SimpleNamespace(edge=1.0, shear_scale=lambda: 1.0)
    model = SimpleNamespace(solver=solver, spec=spec)
    res = full3d.leave_saddle(model, problem, np.zeros(4), 300.0, rtol=1e-10, max_iter=100)
    assert res is not None and res.converged
    roots = [(-c + s * np.sqrt(c * c + 4)) / 2 for s in (1, -1)]
    E = [r ** 4 / 4 + c * r ** 3 / 3 - r ** 2 / 2 for r in roots]
    assert res.x[3] == pytest.approx(roots[int(np.argmin(E))], abs=1e-9)
    np.testing.assert_allclose(res.x[:3], 0.0, atol=1e-12)


def test_leave_saddle_returns_none_at_a_minimum():
    problem, solver = _problem(0.3)
    model = SimpleNamespace(solver=solver, spec=SimpleNamespace(edge=1.0, shear_scale=lambda: 1.0))
    x_min = np.array([0.0, 0.0, 0.0, (-0.3 + np.sqrt(0.09 + 4)) / 2])
    assert full3d.leave_saddle(model, problem, x_min, 300.0, rtol=1e-10, max_iter=100) is None


def test_leave_saddle_falls_back_to_negative_curvature_steps():
    """With a budget too small for the pushed minimisations (1 iteration) no side is found, unless
    the last attempt may take negative-curvature steps (its own budget): then it ends in a minimum."""
    problem, _ = _problem(0.3)
    solver = analyse(np.array([0, 4, 7, 9, 10]), np.triu_indices(4)[1].astype(np.int32), "auto")
    if solver.backend != "pardiso":
        pytest.skip("needs the inertia of the factor (PARDISO)")
    model = SimpleNamespace(solver=solver, spec=SimpleNamespace(edge=1.0, shear_scale=lambda: 1.0))
    assert full3d.leave_saddle(model, problem, np.zeros(4), 300.0, rtol=1e-10, max_iter=1) is None
    work = {}
    res = full3d.leave_saddle(model, problem, np.zeros(4), 300.0, rtol=1e-10, max_iter=1, curvature_iterations=50,
                              work=work)
    assert res is not None and res.converged and res.negative_eigenvalues == 0
    roots = [(-0.3 + s * np.sqrt(0.09 + 4)) / 2 for s in (1, -1)]
    assert min(abs(res.x[3] - r) for r in roots) < 1e-9
    np.testing.assert_allclose(res.x[:3], 0.0, atol=1e-12)


def test_confirm_inertia_checks_the_state_itself():
    """Newton's inertia belongs to its last factor (the iterate before x): negative pivots it
    reports are re-counted at x -- 0 at a minimum, 1 at the saddle; nothing is done without them."""
    from twistopt.solve.newton import NewtonResult

    problem, _ = _problem(0.3)
    solver = analyse(np.array([0, 4, 7, 9, 10]), np.triu_indices(4)[1].astype(np.int32), "auto")
    if solver.backend != "pardiso":
        pytest.skip("needs the inertia of the factor (PARDISO)")
    model = SimpleNamespace(solver=solver)
    x_min = np.array([0.0, 0.0, 0.0, (-0.3 + np.sqrt(0.09 + 4)) / 2])
    reported = NewtonResult(x_min, True, 3, [1.0, 0.0], 0.0, 2, "converged")
    assert full3d.confirm_inertia(model, problem, 300.0, x_min, reported).negative_eigenvalues == 0
    assert full3d.confirm_inertia(model, problem, 300.0, np.zeros(4), reported).negative_eigenvalues == 1
    clean = reported._replace(negative_eigenvalues=0)
    assert full3d.confirm_inertia(model, problem, 300.0, np.zeros(4), clean) is clean
