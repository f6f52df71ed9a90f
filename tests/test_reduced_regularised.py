"""The gradient-regularised gel of the reduced model (NUMERICS.md 2): the discrete operator
against autodiff and a closed form, homogeneous states against the scalar swelling equation
(the regularisation must not touch them), design gradients against finite differences."""
import numpy as np
import jax
import jax.numpy as jnp
import pytest

import twistopt  # noqa: F401
from twistopt import swelling
from twistopt.materials.gel import GelParams, GelState
from twistopt.mesh import actuator
from twistopt.models import reduced as R
from twistopt.models import reduced_gradient as RG
from twistopt.models import reduced_assembly as ra
from twistopt.models import reduced_section as rs
from twistopt.solve.newton import newton

ELL = 20e-6


def _model(n, d, **kw):
    topo = actuator.build_section_topology(n, 1, has_offset=bool(d.offset > 0), has_free_face=True)
    return R.make_reduced_model(topo, R.Settings(gradient_length=ELL), sample_design=d, **kw)


@pytest.mark.parametrize("n, offset", [(4, 0.0), (3, 20e-6)])
def test_closed_form_residual_tangent_and_moment_equal_autodiff(n, offset):
    d = actuator.make_design(200e-6, 0.7, 0.4, offset, 1e-3)
    am = _model(n, d)
    m = am.model
    assert m.ndof == 4 * m.nnodes + 2 and m.regularised
    q = R.at_temperature(R.section_load(am, d, R.MaterialVector(), 290.0, 2.0), 312.0)
    x = jnp.asarray(np.random.default_rng(n).normal(size=m.nfree)) * 2e-3     # strained, twisted
    r, data = m.fns["residual_and_tangent"](x, q, m.args)
    dense = m.fns["hessian_data"](x, q, m.args)
    g = m.fns["residual"](x, q, m.args)
    assert float(jnp.max(jnp.abs(data - dense))) <= 1e-12 * float(jnp.max(jnp.abs(dense)))
    assert float(jnp.max(jnp.abs(r - g))) <= 1e-12 * float(jnp.max(jnp.abs(g)))
    # the sbar rows are not empty: the field is coupled to the displacements
    assert float(jnp.max(jnp.abs(g[3 * m.nnodes - 4:]))) > 0.0
    # the element moment (traction route, with the penalty stress) equals dE_e/dtau
    _, _, _, me, _, _ = m.fns["observables"](x, q, m.args)
    de = m.fns["element_tau_derivative"](x, q, m.args)
    assert float(jnp.max(jnp.abs(me - de))) <= 1e-12 * float(jnp.max(jnp.abs(de)))


def test_gradient_energy_of_a_linear_field_is_exact():
    """sbar = 1 + g X on a distorted mesh: sum_e int k c/2 |grad sbar|^2 = k c/2 g^2 x area
    (bilinear quads interpolate a linear field exactly); the penalty vanishes where 1/J = sbar."""
    s = np.linspace(-1e-4, 1e-4, 5)
    X = np.stack(np.meshgrid(s, s, indexing="xy"), -1).reshape(-1, 2)
    X = X + 1e-5 * np.sin(4e4 * X[:, ::-1])
    idx = np.arange(25).reshape(5, 5)
    cells = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 4)
    dNdX, dA = rs.quad_geometry(jnp.asarray(X), cells)
    gel = GelState(300.0, 2.0, 2.0, GelParams())
    mat = rs.SectionMaterial(gel, 0.0, 0.0, 3.0, 7.0)
    g = 1234.0
    sbar = 1.0 + g * X[:, 0]
    E = 0.0
    for e, c in enumerate(cells):
        s_q = jnp.asarray(rs._N_GAUSS) @ sbar[c]
        grad = jnp.einsum("a,qaj->qj", jnp.asarray(sbar[c]), dNdX[e])
        E += float(jnp.sum(dA[e] * jax.vmap(rs.regularisation_density, (0, 0, 0, None))(1.0 / s_q, s_q, grad, mat)))
    area = float(jnp.sum(dA))
    ref = 0.5 * 7.0 / 2.0 ** 6 * g ** 2 * area
    assert abs(E - ref) <= 1e-12 * ref


@pytest.mark.parametrize("T", [300.0, 315.0])
def test_homogeneous_free_swelling_is_untouched(T):
    """A pure-gel section (no strips) swells homogeneously: lambda = lambda(T)/lambda0 from the
    scalar swelling equation, sbar = 1/J at every node, on both sides of the transition."""
    a, p = 1e-4, GelParams()
    s = np.linspace(-a / 2, a / 2, 5)
    X = np.stack(np.meshgrid(s, s, indexing="xy"), -1).reshape(-1, 2)
    idx = np.arange(25).reshape(5, 5)
    cells = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 4)
    lam0 = swelling.reference_stretch(290.0, 2.0, p, "truncated")
    lamT = float(swelling.swelling_curve(T, 2.0, p, "truncated"))
    model = ra.build_reduced_model(cells, np.zeros(16, int), -np.ones(16, int), X, rs.default_energies(),
                                   regularised=True)
    NkT = p.Nv * 1.380649e-23 * 290.0 / p.v
    q = ra.Load(jnp.asarray(X), rs.SectionMaterial(GelState(T, 2.0, lam0, p), 0.0, 0.0, 20 * NkT, NkT * ELL ** 2),
                ra.Scales(a, NkT), 0.0)
    F, A = model.fns, model.args
    res = newton(lambda x: F["energy_with_floor"](x, q, A), lambda x: F["residual_and_tangent"](x, q, A),
                 model.solver, np.zeros(model.nfree), rtol=1e-10, force_scale=1.0, max_iter=80)
    assert res.converged, res.message
    u, tau, lam, _, _, _ = F["observables"](jnp.asarray(res.x), q, A)
    ratio = lamT / float(lam0)
    assert abs(float(tau)) * a < 1e-12
    assert abs(float(lam) - ratio) < 1e-8
    assert np.allclose(np.asarray(X + u[:, :2]), ratio * X, atol=1e-8 * a)
    z = np.asarray(F["full_vector"](jnp.asarray(res.x), q, A))
    assert np.allclose(1.0 + z[3 * 25:4 * 25], 1.0 / ratio ** 3, rtol=1e-8)


def test_implicit_gradients_match_finite_differences():
    """d(strip moment)/d(design, material) of the regularised model at prescribed tau a = 0.3,
    306 K, against Richardson-extrapolated central differences.  The re-solves' round-off
    moves the differences by ~1e-5 relative (d/df: 2e-6 .. 3e-5 over h = 1e-5 .. 1e-4 |f|, with
    and without the regularisation alike), hence 1e-4, the local model's tolerance."""
    d0 = jnp.array([200e-6, 1.0, 0.5, 0.0, 1e-3])
    m0 = jnp.array([1.0, 0.01, 0.05, 4.3])
    T, tau = 306.0, 0.3 / 200e-6
    am = R.make_reduced_model(actuator.build_section_topology(4, 1), R.Settings(gradient_length=ELL),
                              prescribe_tau=True)
    warm = R.solve_at(am, R.section_load(am, R.as_design(d0), R.MaterialVector(), T, 2.0, tau))
    assert warm.converged, warm.message

    def out(d, m):
        x = RG.equilibrium_prescribed(am, d, m, T, 2.0, warm.x, tau, rtol=1e-12)
        return R.observe(am, x, R.section_load(am, d, m, T, 2.0, tau)).strip_moment[0]

    gd, gm = jax.grad(out, argnums=(0, 1))(d0, m0)
    for vec, g, which in ((d0, gd, 0), (m0, gm, 1)):
        for i in range(vec.size):
            if which == 0 and i == 3:
                continue                                   # no gap in this topology
            def cd(h):
                e = jnp.zeros(vec.size).at[i].set(h)
                p = (d0 + e, m0) if which == 0 else (d0, m0 + e)
                mm = (d0 - e, m0) if which == 0 else (d0, m0 - e)
                return (float(out(*p)) - float(out(*mm))) / (2 * h)
            h = 1e-3 * max(abs(float(vec[i])), 1e-3)
            fd = (4 * cd(h / 2) - cd(h)) / 3
            ref = max(abs(fd), 1e-6 * abs(float(out(d0, m0))) / max(abs(float(vec[i])), 1e-3))
            assert abs(float(g[i]) - fd) <= 1e-4 * ref, (which, i, float(g[i]), fd)
