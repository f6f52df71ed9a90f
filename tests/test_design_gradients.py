"""Implicit gradients of the reduced model on the twisted branch (320 K, past the bifurcation)
against central finite differences of independent Newton re-solves, for the design
(a, b/c, c/a, offset, L) and the material (mu_e/NkT, Nv, f, pKa); and the reduced evaluator's
z-gradients (chain rule through the design space) against finite differences."""
import jax.numpy as jnp
import numpy as np
import pytest

import twistopt  # noqa: F401
from twistopt.design.gradients import state_sensitivities
from twistopt.design.objectives import ReducedEvaluator, twisted_state
from twistopt.design.space import DesignSpace
from twistopt.mesh import actuator
from twistopt.models import reduced as R

T, PH = 320.0, 2.0
# offset = 0 (no gap in the mesh): with a gap of 0.1 a the reduced section does not twist by
# 320 K (the untwisted state stays stable), so the offset derivative of the twist is
# identically 0 there; the offset derivative is tested on the 3-D model (tests/test_gradient_full3d.py).
D0 = np.array([200e-6, 1.0, 0.5, 0.0, 1e-3])
M0 = np.array([1.0, 0.01, 0.05, 4.3])


@pytest.fixture(scope="module")
def state():
    am = R.make_reduced_model(actuator.build_section_topology(4, 1))
    x = twisted_state(am, D0, M0, T, PH)
    return am, x, state_sensitivities(am, D0, M0, T, PH, x)


def _observe(am, d, m, warm):
    q = R.section_load(am, R.as_design(jnp.asarray(d)), R.as_material(jnp.asarray(m)), T, PH)
    res = R.solve_at(am, q, warm, rtol=1e-12)
    s = R.observe(am, res.x, q)
    return dict(twist=float(R.twist_angle(am, s.tau, jnp.asarray(d))), twist_rate=float(s.tau),
                strip_moment=float(s.strip_moment[0]))


def test_state_is_twisted_and_stable(state):
    am, x, s = state
    assert abs(s.values["twist"]) > 0.5                       # well past the bifurcation
    assert s.values["twist"] * am.topology.chirality > 0       # sign convention: the chirality's
    q = R.section_load(am, R.as_design(jnp.asarray(D0)), R.as_material(jnp.asarray(M0)), T, PH)
    assert R.negative_eigenvalues(am, x, q) == 0


@pytest.mark.parametrize("which", ["d", "m"])
def test_gradients_match_central_differences(state, which):
    am, x, s = state
    vec = D0 if which == "d" else M0
    for i in range(vec.size):
        if which == "d" and i == 3:
            continue                       # offset: a topology switch at 0 (see above)
        # Richardson-extrapolated central differences (steps h and h/2, h = 1e-3 |v_i|): the
        # O(h^2) truncation cancels, and the step stays large against the re-solves' noise
        # (with h = 1e-4 |v_i| alone that noise reached 1e-4 of the strip moment's derivative)
        fds = []
        for h in (1e-3 * abs(vec[i]), 0.5e-3 * abs(vec[i])):
            e = np.zeros(vec.size)
            e[i] = h
            args = [(D0 + e, M0), (D0 - e, M0)] if which == "d" else [(D0, M0 + e), (D0, M0 - e)]
            p, mn = (_observe(am, *a, x) for a in args)
            fds.append({k: (p[k] - mn[k]) / (2 * h) for k in p})
        for k in ("twist", "twist_rate", "strip_moment"):
            fd = (4.0 * fds[1][k] - fds[0][k]) / 3.0
            g = (s.design if which == "d" else s.material)[k][i]
            if which == "d" and i == 4 and k != "twist":
                # closed form: the uniform state does not depend on L (theta = tau L)
                assert g == 0.0 and abs(fd) <= 1e-9 * abs(s.values[k]) / D0[4], (k, g, fd)
                continue
            # 1e-4: strip 0's moment at 320 K rides on a soft mode (the section's strips
            # alternate there), so the re-solves' round-off moves its FD by up to ~2e-5
            # (seen: 2e-6 and 2.3e-5 for f with equal gradients but a different tangent kernel)
            assert abs(g - fd) <= 1e-4 * abs(fd) and fd != 0.0, (which, i, k, g, fd)
    if which == "d":
        assert s.design["twist"][4] == pytest.approx(s.values["twist_rate"], rel=1e-12)


def test_evaluator_z_gradient_matches_finite_differences():
    space = DesignSpace(strip_aspect=(0.5, 1.5), strip_fraction=(0.3, 0.6), length_ratio=(3.0, 8.0), core_area=4e-8)
    ev = ReducedEvaluator(4, space)
    z = np.array([0.5, 0.6, 0.4])
    e = ev.evaluate(z)
    warm = ev.warm.copy()
    h = 1e-5
    for i in range(z.size):
        dz = np.zeros(z.size)
        dz[i] = h
        ev.warm = warm
        ep = ev.evaluate(z + dz, update_warm=False)
        em = ev.evaluate(z - dz, update_warm=False)
        for val, grad in (("objective", e.objective_grad), ("moment_magnitude", e.moment_grad)):
            fd = (getattr(ep, val) - getattr(em, val)) / (2 * h)
            assert abs(grad[i] - fd) <= 1e-4 * abs(fd), (i, val, grad[i], fd)
    assert e.objective > 0 and e.moment_magnitude > 0
    np.testing.assert_allclose(e.design[4] / e.design[0], 3.0 + 5.0 * z[2], rtol=1e-14)


def test_design_continuation_reaches_the_neighbours_equilibrium(state):
    # carrying the twisted state of D0 to a design 15 % away by continuation in the design:
    # an equilibrium there (Newton straight from D0's state inverts elements), stable, on the
    # same branch, and the path back returns D0's state (a smooth, reversible branch)
    am, x, s = state
    d1 = D0 * np.array([1.0, 0.85, 0.85, 1.0, 1.0])
    xc = R.design_path(am, x, D0, d1, M0, T, PH)
    q1 = R.section_load(am, R.as_design(jnp.asarray(d1)), R.as_material(jnp.asarray(M0)), T, PH)
    assert float(np.linalg.norm(np.asarray(am.model.fns["residual"](jnp.asarray(xc), q1, am.model.args)))) < 1e-9
    with pytest.raises(RuntimeError, match="non-finite energy"):
        R.solve_at(am, q1, x)
    back = R.design_path(am, xc, d1, D0, M0, T, PH, step=0.1)
    np.testing.assert_allclose(back, x, atol=1e-7 * np.abs(x).max())
    tau_c = float(R.observe(am, xc, q1).tau)
    assert tau_c * float(s.values["twist_rate"]) > 0 and R.negative_eigenvalues(am, xc, q1) == 0
