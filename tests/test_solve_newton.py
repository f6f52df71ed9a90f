"""Newton and load stepping on small energies with tridiagonal Hessians."""
import numpy as np
import pytest
import jax
import jax.numpy as jnp

import twistopt  # noqa: F401
from twistopt.solve import SolveFailure, analyse, equilibrium_problem, load_path, newton

N = 12
ROWS = np.concatenate([np.arange(N), np.arange(N - 1)])
COLS = np.concatenate([np.arange(N), np.arange(1, N)])
order = np.lexsort((COLS, ROWS))
ROWS, COLS = ROWS[order], COLS[order]
INDPTR = np.concatenate([[0], np.cumsum(np.bincount(ROWS, minlength=N))]).astype(np.int32)
INDICES = COLS.astype(np.int32)
B = jnp.linspace(0.5, 2.0, N)


def make(e_point, coupling=0.3):
    def energy(x, lam=1.0):
        return jnp.sum(e_point(x, lam)) + 0.5 * coupling * jnp.sum(jnp.diff(x) ** 2)
    grad = jax.jit(jax.grad(energy))
    hess = jax.jit(jax.hessian(energy))
    E = jax.jit(energy)

    def rt(x, lam=1.0):
        return np.asarray(grad(x, lam)), np.asarray(hess(x, lam))[ROWS, COLS]
    return E, grad, rt


@pytest.fixture(params=["scipy", "auto"])
def solver(request):
    return analyse(INDPTR, INDICES, request.param)


def test_quadratic_convergence(solver):
    E, g, rt = make(lambda x, lam: jnp.cosh(x) - lam * B * x)
    res = newton(E, rt, solver, np.full(N, 2.0), rtol=1e-14)
    assert res.converged, res.message
    h = np.array(res.residual_history)
    assert h[-1] <= 1e-14 * h[0] and res.iterations <= 8
    # order of convergence p from three successive residuals before the last
    p = np.log(h[-2] / h[-3]) / np.log(h[-3] / h[-4])
    assert p > 1.8, (h, p)
    np.testing.assert_allclose(np.asarray(g(jnp.asarray(res.x))), 0, atol=1e-13)


def test_failure_is_a_value_with_history(solver):
    E, g, rt = make(lambda x, lam: jnp.cosh(x) - lam * B * x)
    res = newton(E, rt, solver, np.full(N, 3.0), max_iter=1)
    assert not res.converged
    assert "not converged after 1" in res.message
    assert len(res.residual_history) == 2 and np.all(np.isfinite(res.residual_history))
    assert np.all(np.isfinite(res.x)) and np.isfinite(res.energy)
    res = newton(lambda x: np.nan, rt, solver, np.ones(N))
    assert not res.converged and "non-finite energy" in res.message


def test_line_search_rejects_non_finite_energies(solver):
    # x - log x: the full Newton step from x = 10 lands at x < 0, where the energy is NaN
    E, g, rt = make(lambda x, lam: x - jnp.log(x))
    res = newton(E, rt, solver, np.full(N, 10.0), rtol=1e-12)
    assert res.converged, res.message
    np.testing.assert_allclose(res.x, 1.0, rtol=1e-10)


def test_indefinite_tangent_shift_fallback(solver):
    E, g, rt = make(lambda x, lam: x**4 / 4 - x**2 / 2 - 0.01 * B * x, coupling=0.05)
    x0 = np.full(N, 0.1)                      # K = 3x^2 - 1 + coupling: indefinite here
    res = newton(E, rt, solver, x0, rtol=1e-12)
    assert res.converged, res.message
    assert res.shifted_steps >= 1             # the plain Newton step is an ascent direction
    assert res.energy < float(E(jnp.asarray(x0)))
    res = newton(E, rt, solver, x0, indefinite="none")
    assert not res.converged and "descent" in res.message
    if solver.backend == "pardiso":
        # "shift" may end on a saddle (it only asks for descent); "positive" uses the
        # inertia to insist on a positive definite step matrix and reaches a minimum.
        assert newton(E, rt, solver, x0, max_iter=1).negative_eigenvalues > 0
        res = newton(E, rt, solver, x0, rtol=1e-12, indefinite="positive")
        assert res.converged, res.message
        assert np.all(np.abs(res.x) > 0.9)
        assert solver.factor(rt(jnp.asarray(res.x))[1]).negative_eigenvalues == 0


def test_load_path_tangent_predictor_is_exact_for_a_linear_problem():
    A = 3.0 * np.eye(N) + np.diag(np.full(N - 1, -1.0), 1) + np.diag(np.full(N - 1, -1.0), -1)
    Aj = jnp.asarray(A)

    def energy(x, q):
        return 0.5 * x @ Aj @ x - q * B @ x
    residual = jax.jit(jax.grad(energy))
    data = A[ROWS, COLS]
    prob = equilibrium_problem(jax.jit(energy), residual,
                               lambda x, q: (residual(x, q), data), lambda lam: jnp.float64(lam))
    seen = []
    out = load_path(prob, analyse(INDPTR, INDICES), np.zeros(N), 0.0, 1.0, step=0.25,
                    callback=lambda lam, x, res: seen.append(lam))
    assert seen == pytest.approx([0.25, 0.625, 1.0])   # grows x1.5 after easy steps
    assert all(s.iterations == 0 for s in out.steps)
    np.testing.assert_allclose(out.x, np.linalg.solve(A, np.asarray(B)), rtol=1e-12)


def test_load_path_raises_solve_failure_with_history():
    E, g, rt = make(lambda x, lam: jnp.cosh(x) - lam * B * x)
    prob = equilibrium_problem(lambda x, q: E(x, q), lambda x, q: g(x, q),
                               lambda x, q: rt(x, q), lambda lam: jnp.float64(lam))
    with pytest.raises(SolveFailure) as info:
        load_path(prob, analyse(INDPTR, INDICES), np.zeros(N), 0.0, 5.0, step=2.0, min_step=0.6,
                  newton_options=dict(max_iter=1, rtol=1e-14))
    err = info.value
    assert err.load == 0.0 and err.step < 2.0
    assert len(err.tried) >= 2 and "not converged" in err.tried[0]
    assert all(len(h) == 2 for h in err.residual_history)
    # the unpredicted start is a fallback only when asked for (or when it is the only start)
    assert not any(t.startswith("none predictor") for t in err.tried)
    for kw in (dict(retry_unpredicted=True), dict(predictor="none")):
        with pytest.raises(SolveFailure) as info:
            load_path(prob, analyse(INDPTR, INDICES), np.zeros(N), 0.0, 5.0, step=2.0, min_step=0.6,
                      newton_options=dict(max_iter=1, rtol=1e-14), **kw)
        assert any(t.startswith("none predictor") for t in info.value.tried)
    with pytest.raises(ValueError, match="predictor"):
        load_path(prob, analyse(INDPTR, INDICES), np.zeros(N), 0.0, 1.0, step=0.5, predictor="cubic")


def test_load_path_work_record_counts_failed_attempts():
    # steps of 5 fail within 4 iterations and are cut: the record holds those attempts too
    E, g, rt = make(lambda x, lam: jnp.cosh(x) - lam * B * x)
    prob = equilibrium_problem(lambda x, q: E(x, q), lambda x, q: g(x, q),
                               lambda x, q: rt(x, q), lambda lam: jnp.float64(lam))
    work, timings = {}, {"factor": 1.0}
    out = load_path(prob, analyse(INDPTR, INDICES), np.zeros(N), 0.0, 5.0, step=5.0, min_step=1e-3,
                    newton_options=dict(max_iter=4, rtol=1e-10), work=work, timings=timings)
    assert out.timings is timings and timings["factor"] > 1.0      # added to in place
    converged = sum(s.iterations for s in out.steps)
    assert work["failed_attempts"] >= 1 and work["failed_iterations"] == 4 * work["failed_attempts"]
    assert work["iterations"] == converged + work["failed_iterations"]
    assert work["attempts"] == len(out.steps) + work["failed_attempts"]


def test_round_off_floor_is_accepted_only_when_stagnated(solver):
    # r = x - b + floor(x): a residual with a deterministic noise floor of ~1e-9, as the
    # assembled residual of a large mesh has; Newton cannot go below it.
    eps = 1e-9
    b = np.asarray(B)

    def energy(x):
        return 1.0 + 0.5 * float(np.sum((x - b) ** 2))     # O(1) energy: its own round-off

    def rt(x):
        noise = eps * np.sin(1e12 * x)
        return x - b + noise, np.where(ROWS == COLS, 1.0, 0.0)

    tol = 0.5 * eps                       # just below the floor: unreachable
    res = newton(energy, rt, solver, np.zeros(N), rtol=tol, force_scale=1.0, max_iter=20, stagnation=1.0)
    assert not res.converged and "not converged after 20" in res.message
    res = newton(energy, rt, solver, np.zeros(N), rtol=tol, force_scale=1.0, max_iter=20)
    assert res.converged and "round-off floor" in res.message, res.message
    assert res.residual_history[-1] <= 10 * tol
    np.testing.assert_allclose(res.x, b, atol=10 * eps)
    # far above the floor nothing changes: a plain converged solve
    res = newton(energy, rt, solver, np.zeros(N), rtol=1e-6, force_scale=1.0)
    assert res.converged and "round-off" not in res.message


def _double_well(coupling=0.05):
    return make(lambda x, lam: x**4 / 4 - x**2 / 2 - lam * 0.1 * B * x, coupling=coupling)


def test_curvature_steps_leave_a_saddle_that_shifted_steps_creep_away_from():
    """Near the saddle x = 0 of a chain of double wells the gradient vanishes, and the shifted
    step moves along the unstable modes only by g.v / (lambda + sigma): "positive" creeps
    (x grows by ~10 % per iteration); "curvature" steps along the negative-curvature
    direction and reaches a minimum (no negative pivot) in a few iterations."""
    solver = analyse(INDPTR, INDICES, "auto")
    if solver.backend != "pardiso":
        pytest.skip("needs the inertia of the factor (PARDISO)")
    E, g, rt = _double_well()
    x0 = np.full(N, 1e-9)
    lam_q = 0.0
    energy, tangent = (lambda x: E(x, lam_q)), (lambda x: rt(x, lam_q))
    creep = newton(energy, tangent, solver, x0, rtol=1e-10, force_scale=1.0, max_iter=40, indefinite="positive")
    assert not creep.converged and np.max(np.abs(creep.x)) < 1e-3, (creep.message, np.max(np.abs(creep.x)))
    res = newton(energy, tangent, solver, x0, rtol=1e-10, force_scale=1.0, max_iter=40, indefinite="curvature",
                 curvature_step=0.1)
    assert res.converged, res.message
    assert res.curvature_steps >= 1 and res.iterations <= 20, (res.curvature_steps, res.iterations)
    assert np.all(np.abs(np.abs(res.x) - 1.0) < 0.2)
    assert solver.factor(tangent(jnp.asarray(res.x))[1]).negative_eigenvalues == 0
    assert res.energy < float(energy(jnp.asarray(x0)))
    with pytest.raises(ValueError, match="curvature_step"):
        newton(energy, tangent, solver, x0, indefinite="curvature")


def test_ramp_takes_the_curvature_snap_only_when_every_plain_snap_failed():
    """A tilted double-well chain heated past its limit points (the left well of node i vanishes
    near lam = 2 / (3 sqrt 3) / (0.1 B_i), for all but node 0 below lam = 5): steps of at most 4
    Newton iterations stall there, and with a 1-iteration snap budget every plain snap fails; the
    last attempt (negative-curvature steps, its own budget) lands in the right wells. Without a
    curvature step the ramp fails as before, and a failed last attempt is listed in the error."""
    from twistopt.solve import continuation

    E, g, rt = _double_well()
    prob = equilibrium_problem(lambda x, q: E(x, q), lambda x, q: g(x, q), lambda x, q: rt(x, q),
                               lambda lam: jnp.float64(lam))
    solver = analyse(INDPTR, INDICES, "auto")
    x0 = -np.ones(N)
    opts = dict(step=0.5, min_step=0.05, max_step=0.5, force_scale=1.0, rtol=1e-10, max_newton=4,
                snap_step=0.5, snap_iterations=1)
    with pytest.raises(SolveFailure) as info:
        continuation.ramp(prob, solver, x0, 0.0, 5.0, polish_iterations=0, **opts)
    assert "negative-curvature" not in str(info.value)
    work = {}
    out = continuation.ramp(prob, solver, x0, 0.0, 5.0, curvature_step=0.1, curvature_iterations=100, work=work,
                            **opts)
    assert out.load == 5.0 and len(out.snaps) >= 1
    assert out.x[0] < -0.5 and np.all(out.x[1:] > 0.5)
    assert work["iterations"] > 0
    np.testing.assert_allclose(np.asarray(g(jnp.asarray(out.x), 5.0)), 0.0, atol=1e-9)
    with pytest.raises(SolveFailure) as info:
        continuation.ramp(prob, solver, x0, 0.0, 5.0, curvature_step=0.1, curvature_iterations=1,
                          polish_iterations=0, **opts)
    assert "energy minimisation with negative-curvature steps" in str(info.value)


def test_ramp_polishes_the_nearest_snap_attempt_when_every_minimisation_failed():
    """The same stalled ramp with no curvature step: the 1-iteration snaps all fail, and Newton with
    descent-only shifts from the attempt nearest equilibrium converges; the ramp reaches its end on
    equilibria (r = 0) and the error of a ramp without the polish names no polish."""
    from twistopt.solve import continuation

    E, g, rt = _double_well()
    prob = equilibrium_problem(lambda x, q: E(x, q), lambda x, q: g(x, q), lambda x, q: rt(x, q),
                               lambda lam: jnp.float64(lam))
    solver = analyse(INDPTR, INDICES, "auto")
    opts = dict(step=0.5, min_step=0.05, max_step=0.5, force_scale=1.0, rtol=1e-10, max_newton=4,
                snap_step=0.5, snap_iterations=1)
    seen = []
    out = continuation.ramp(prob, solver, -np.ones(N), 0.0, 5.0, callback=lambda lam, x, res: seen.append(
        float(np.linalg.norm(np.asarray(g(jnp.asarray(x), lam))))), **opts)
    assert out.load == 5.0 and len(out.snaps) >= 1
    assert max(seen) <= 1e-9
    np.testing.assert_allclose(np.asarray(g(jnp.asarray(out.x), 5.0)), 0.0, atol=1e-9)
    with pytest.raises(SolveFailure) as info:
        continuation.ramp(prob, solver, -np.ones(N), 0.0, 5.0, polish_iterations=0, **opts)
    assert "descent-only" not in str(info.value)
    with pytest.raises(SolveFailure) as info:           # a polish that does not converge is listed
        continuation.ramp(prob, solver, -np.ones(N), 0.0, 5.0, polish_iterations=1, **opts)
    assert "Newton with descent-only shifts from the nearest attempt" in str(info.value)
    assert "not converged after 1 iterations" in str(info.value).split("descent-only")[-1]


def _soft_mode(x_c):
    """E(x, t, z) = (x - lam)^2 / 2 + (x - lam + x_c) t^2 / 2 + t^4 / 4 + 1e9 z^2 / 2: at lam = 1 the
    equilibrium (1, 0, 0) has t-curvature x_c (a soft stable mode for x_c > 0, a saddle for x_c < 0),
    and every iterate that comes from x < 1 - x_c sees negative curvature in t; the stiff z sets the
    diagonal shift floor (1e-6 max |K_ii| = 1e3), so shifted steps shorten x - lam by only 1e-3."""
    rows, cols = np.array([0, 0, 0, 1, 1, 2]), np.array([0, 1, 2, 1, 2, 2])

    def energy(v, lam):
        x, t, z = v
        return 0.5 * (x - lam) ** 2 + 0.5 * (x - lam + x_c) * t ** 2 + 0.25 * t ** 4 + 0.5e9 * z ** 2
    grad, hess, E = jax.jit(jax.grad(energy)), jax.jit(jax.hessian(energy)), jax.jit(energy)
    prob = equilibrium_problem(lambda v, q: E(v, q), lambda v, q: grad(v, q),
                               lambda v, q: (np.asarray(grad(v, q)), np.asarray(hess(v, q))[rows, cols]),
                               lambda lam: jnp.float64(lam))
    return prob, analyse(np.array([0, 3, 5, 6], np.int32), cols.astype(np.int32), "auto")


def test_polish_converges_where_pure_minimisation_creeps_and_refuses_a_saddle():
    from twistopt.solve import continuation

    prob, solver = _soft_mode(1e-6)
    if solver.backend != "pardiso":
        pytest.skip("needs the inertia of the factor (PARDISO)")
    q = prob.load(1.0)
    tangent = lambda v: prob.residual_and_tangent(v, q)                   # noqa: E731
    creep = newton(lambda v: prob.energy(v, q), tangent, solver, np.zeros(3), rtol=1e-10, force_scale=1.0,
                   max_iter=200, indefinite="positive")
    assert not creep.converged and creep.residual_history[-1] > 0.5       # x moved 1e-3 of the way per step
    attempts = [(1.0, creep)]
    res, lam, note = continuation._polish(prob, solver, attempts, rtol=1e-10, force_scale=1.0, max_iter=50)
    assert res.converged and lam == 1.0 and res.negative_eigenvalues == 0, note
    np.testing.assert_allclose(res.x, [1.0, 0.0, 0.0], atol=1e-12)
    prob, solver = _soft_mode(-1e-3)
    q = prob.load(1.0)
    for saddles in (False, True):
        res, _, note = continuation._polish(prob, solver, attempts, rtol=1e-10, force_scale=1.0, max_iter=50,
                                            saddles=saddles)
        assert res.converged is saddles and res.negative_eigenvalues == 1, note
        assert saddles or "but a saddle" in note, note


# -- path extrapolation (option `extrapolate`) ---------------------------------------------------
# Two unknowns, a stiff circular valley (radius 1, wall stiffness k) with its minimum at angle 2.5 rad:
# from angle 0 each full Newton step leaves the circle along its tangent and the wall shortens it, so
# plain Newton walks the valley in short steps of almost constant direction -- what the 3-D snaps do.
VALLEY_INDPTR = np.array([0, 2, 3], np.int32)
VALLEY_INDICES = np.array([0, 1, 1], np.int32)


def _valley(k=1e6, th0=2.5):
    def energy(z):
        r = jnp.sqrt(z[0] ** 2 + z[1] ** 2)
        return 0.5 * k * (r - 1.0) ** 2 + (jnp.arctan2(z[1], z[0]) - th0) ** 2
    g, h, E = jax.jit(jax.grad(energy)), jax.jit(jax.hessian(energy)), jax.jit(energy)
    return E, lambda z: (np.asarray(g(z)), np.asarray(h(z))[[0, 0, 1], [0, 1, 1]])


@pytest.mark.parametrize("backend", ["scipy", "auto"])
def test_path_extrapolation_shortens_a_walk_along_a_curved_valley_to_the_same_minimum(backend):
    from twistopt.solve.newton import quadratic_path

    E, rt = _valley()
    solver = analyse(VALLEY_INDPTR, VALLEY_INDICES, backend)
    x0 = np.array([1.0, 0.0])
    plain = newton(E, rt, solver, x0, rtol=1e-10, max_iter=3000, indefinite="positive")
    fast = newton(E, rt, solver, x0, rtol=1e-10, max_iter=3000, indefinite="positive",
                  extrapolate=quadratic_path, extrapolate_every=5)
    assert plain.converged and fast.converged, (plain.message, fast.message)
    assert plain.iterations > 100 and plain.extrapolations == 0          # the creep is there without it
    # iterations include the Newton corrections of every extrapolated state tried (measured: 192 plain,
    # 66 with scipy's factors and 110 with PARDISO's, whose round-off takes other jumps)
    assert fast.extrapolations >= 1 and fast.iterations < 0.75 * plain.iterations, (fast.iterations, plain.iterations)
    np.testing.assert_allclose(fast.x, [np.cos(2.5), np.sin(2.5)], atol=1e-7)
    np.testing.assert_allclose(fast.x, plain.x, atol=1e-7)
    assert fast.energy <= plain.energy + 1e-14


def test_path_extrapolation_that_gives_no_finite_state_changes_nothing():
    E, rt = _valley()
    solver = analyse(VALLEY_INDPTR, VALLEY_INDICES, "scipy")
    x0 = np.array([1.0, 0.0])
    plain = newton(E, rt, solver, x0, rtol=1e-10, max_iter=3000, indefinite="positive")
    nan = newton(E, rt, solver, x0, rtol=1e-10, max_iter=3000, indefinite="positive",
                 extrapolate=lambda a, b, c, s: np.full_like(c, np.nan), extrapolate_every=5)
    assert nan.converged and nan.extrapolations == 0 and nan.iterations == plain.iterations
    np.testing.assert_array_equal(nan.x, plain.x)
    with pytest.raises(ValueError, match="extrapolate_every"):
        newton(E, rt, solver, x0, extrapolate=lambda a, b, c, s: c, extrapolate_every=0)
    # an extrapolation that never helps (it restarts from the previous span) costs its corrections
    # but leaves the walk itself as it was: same iterates, same end, not starved of its budget
    vain = newton(E, rt, solver, x0, rtol=1e-10, max_iter=plain.iterations, indefinite="positive",
                  extrapolate=lambda a, b, c, s: b, extrapolate_every=5)
    assert vain.converged and vain.extrapolations == 0 and vain.iterations > plain.iterations
    assert vain.residual_history == plain.residual_history
    np.testing.assert_array_equal(vain.x, plain.x)
