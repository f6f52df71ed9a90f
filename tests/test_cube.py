"""The peer-race cube (models/cube.py): reaction moment against the peers' value, dM/dmu vs FD."""
import math

import jax
import pytest

import twistopt  # noqa: F401
from twistopt.models.cube import build_cube, moment_gradient, solve_cube
from twistopt.solve import newton

M_PEERS_N8 = 0.6258013213350427     # six peer codes agreed (task brief)


@pytest.fixture(scope="module")
def cube8():
    cube = build_cube(8)
    return cube, solve_cube(cube)


def test_moment_n8_matches_peers_to_10_digits(cube8):
    cube, sol = cube8
    assert sol.path.load == pytest.approx(math.pi / 2, rel=1e-14)
    assert len(sol.path.steps) == 10
    assert sol.M == pytest.approx(M_PEERS_N8, rel=1e-10)


def test_moment_gradient_n8_matches_central_fd(cube8):
    cube, sol = cube8
    M, g = moment_gradient(cube, sol)
    assert float(M) == pytest.approx(sol.M, rel=1e-14)
    dM = float(g[0]["mu"])
    mats = sol.mats

    def M_at(mu):
        # re-solve the final equilibrium from x* (same branch) with tight tolerances
        m = ({"mu": mu, "lam": mats[0]["lam"]},)
        q = {"u_p": sol.u_p, "mats": m}
        res = newton(lambda x: cube.problem.energy(x, q),
                     lambda x: cube.problem.residual_and_tangent(x, q), cube.solver, sol.x,
                     residual=lambda x: cube.problem.residual(x, q), rtol=1e-13, atol=1e-14)
        assert res.converged, res.message
        return float(cube.moment(res.x, sol.u_p, m))
    h = 1e-4
    mu0 = float(mats[0]["mu"])
    ref = (M_at(mu0 + h) - M_at(mu0 - h)) / (2 * h)
    assert dM == pytest.approx(ref, rel=1e-6)
    # the explicit part alone (u* frozen) is not the answer: the implicit term matters
    explicit = float(jax.grad(lambda m: cube.moment(sol.x, sol.u_p, m))(mats)[0]["mu"])
    assert abs(dM - explicit) > 1e-2 * abs(dM)
