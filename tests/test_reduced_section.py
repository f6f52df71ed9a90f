"""Reduced cross-section model: kinematics against a 3-D hex slice, Saint-Venant torsion,
moments, homogeneous free swelling (independent references: hex8 + closed forms, swelling)."""
import numpy as np
import jax
import jax.numpy as jnp
import pytest

import twistopt  # noqa: F401  (float64)
from twistopt.fem import hex8
from twistopt.materials import elastomer
from twistopt.materials.gel import GelParams, GelState
from twistopt import swelling
from twistopt.models import reduced_assembly as ra
from twistopt.models import reduced_section as rs
from twistopt.solve.newton import newton


def grid(m, a):
    """Square [-a/2, a/2]^2, m x m quads (m even: a node at the centre)."""
    s = np.linspace(-a / 2, a / 2, m + 1)
    X = np.stack(np.meshgrid(s, s, indexing="xy"), -1).reshape(-1, 2)
    idx = np.arange((m + 1) ** 2).reshape(m + 1, m + 1)
    cells = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 4)
    return X, cells


def neo_hooke(F, mu):
    J = jnp.linalg.det(F)
    return 0.5 * mu * (jnp.sum(F * F) - 3.0) - mu * jnp.log(J) + 5.0 * mu * jnp.log(J) ** 2


def test_energy_matches_3d_hex_slice():
    """int_A W(F~) dA equals the hex8 energy of a thin slice with y = Q(tau Z) p + lam Z e_z
    imposed, per unit length, with an O(h^2) slice error."""
    a, mu, tau, lam = 1.0, 1.0, 0.7, 1.1
    X, cells = grid(4, a)
    X = X + 0.05 * np.sin(3 * X[:, ::-1])                       # distorted quads
    rng = np.random.default_rng(0)
    p = np.concatenate([X, np.zeros((len(X), 1))], 1) + 0.05 * rng.standard_normal((len(X), 3))
    dNdX, dA = rs.quad_geometry(jnp.asarray(X), cells)
    E2 = sum(rs.pointwise_energy(rs.gauss_kinematics(jnp.asarray(p[c]), dNdX[e], tau, lam)[0],
                                 dA[e], neo_hooke, mu) for e, c in enumerate(cells))
    errs = []
    for h in (0.02, 0.01):
        Q = lambda z: np.array([[np.cos(tau * z), -np.sin(tau * z), 0], [np.sin(tau * z), np.cos(tau * z), 0], [0, 0, 1]])
        nn = len(X)
        X3 = np.concatenate([np.c_[X, np.zeros(nn)], np.c_[X, np.full(nn, h)]])
        y = np.concatenate([p, p @ Q(h).T + lam * h * np.array([0, 0, 1])])
        conn = np.concatenate([cells, cells + nn], axis=1)
        dN3, dV = hex8.element_geometry(jnp.asarray(X3), conn)
        F = jnp.einsum("eai,eqaj->eqij", jnp.asarray(y)[conn], dN3)
        E3 = jnp.sum(dV * jax.vmap(jax.vmap(neo_hooke, (0, None)), (0, None))(F, mu)) / h
        errs.append(abs(float(E3 - E2)) / abs(float(E2)))
    assert errs[1] < 1e-5
    assert 3.5 < errs[0] / errs[1] < 4.5                         # second order in h


def _torsion(m, a, mu, tau_a):
    X, cells = grid(m, a)
    en = rs.SectionEnergies(None, elastomer.isochoric_energy, elastomer.volumetric_energy)
    model = ra.build_reduced_model(cells, np.ones(len(cells), int), -np.ones(len(cells), int), X,
                                   en, prescribe_tau=True)
    q = ra.Load(jnp.asarray(X), rs.SectionMaterial(None, mu, 1e3 * mu), ra.Scales(a, mu), tau_a / a)
    F, A = model.fns, model.args
    res = newton(lambda x: F["energy_with_floor"](x, q, A), lambda x: F["residual_and_tangent"](x, q, A),
                 model.solver, np.zeros(model.nfree), rtol=1e-10, force_scale=1.0)
    assert res.converged, res.message
    return model, q, res.x


def test_saint_venant_torsion_with_and_without_warping():
    a, mu, tau_a = 2e-4, 4e5, 1e-3
    model, q, x = _torsion(12, a, mu, tau_a)
    _, tau, _, m_e, owner, _ = model.fns["observables"](jnp.asarray(x), q, model.args)
    k = float(owner[-1]) / (mu * a ** 4 * float(tau))
    assert abs(k - 0.1406) / 0.1406 < 0.01
    # no warping: p = X, torque = dE/dtau = mu a^4 tau / 6 (polar moment; exact on this mesh)
    X, cells = grid(12, a)
    dNdX, dA = rs.quad_geometry(jnp.asarray(X), cells)
    x3 = jnp.asarray(np.c_[X, np.zeros(len(X))])
    kern = rs.element_energy(model.energies, True)
    mat = q.material
    E = lambda t: sum(kern(x3[c], dNdX[e], dA[e], t, 1.0, mat) for e, c in enumerate(cells))
    k0 = float(jax.grad(E)(tau_a / a)) / (mu * a ** 4 * tau_a / a)
    assert abs(k0 - 1.0 / 6.0) < 1e-3 / 6.0
    assert k0 - k > 0.02                                         # warping matters: ~0.026


def test_element_moment_traction_equals_energy_derivative():
    """int (p x P e_z).e_z dA per element (autodiff P) = dE_e/dtau, an independent route."""
    model, q, x = _torsion(6, 1e-4, 1e5, 0.05)
    _, _, _, m_e, owner, _ = model.fns["observables"](jnp.asarray(x), q, model.args)
    d = model.fns["element_tau_derivative"](jnp.asarray(x), q, model.args)
    assert float(jnp.max(jnp.abs(m_e - d))) <= 1e-12 * float(jnp.max(jnp.abs(d)))


@pytest.mark.parametrize("T", [300.0, 304.0])
def test_pure_gel_free_swelling_is_homogeneous(T):
    """No strips: tau = 0, lambda_z = in-plane stretch = lambda(T)/lambda0 (swelling module)."""
    a, mixing = 1e-4, "truncated"
    X, cells = grid(4, a)
    p = GelParams()
    lam0 = swelling.reference_stretch(290.0, 2.0, p, mixing)
    lamT = float(swelling.swelling_curve(T, 2.0, p, mixing))
    en = rs.default_energies(mixing)
    model = ra.build_reduced_model(cells, np.zeros(len(cells), int), -np.ones(len(cells), int), X, en)
    NkT = p.Nv * 1.380649e-23 * 290.0 / p.v
    q = ra.Load(jnp.asarray(X), rs.SectionMaterial(GelState(T, 2.0, lam0, p), 0.0, 0.0),
                ra.Scales(a, NkT), 0.0)
    F, A = model.fns, model.args
    res = newton(lambda x: F["energy_with_floor"](x, q, A), lambda x: F["residual_and_tangent"](x, q, A),
                 model.solver, np.zeros(model.nfree), rtol=1e-10, force_scale=1.0)
    assert res.converged, res.message
    u, tau, lam, _, _, _ = F["observables"](jnp.asarray(res.x), q, A)
    ratio = lamT / float(lam0)
    assert abs(float(tau)) * a < 1e-12
    assert abs(float(lam) - ratio) < 1e-8
    xy = np.asarray(X + u[:, :2])
    assert np.allclose(xy, ratio * X, atol=1e-8 * a)


def test_bad_input():
    X, cells = grid(2, 1.0)
    en = rs.SectionEnergies(None, None, None)
    with pytest.raises(ValueError, match="counter-clockwise"):
        ra.build_reduced_model(cells[:, ::-1], np.ones(4, int), -np.ones(4, int), X, en)
    with pytest.raises(ValueError, match="symmetry centre"):
        ra.build_reduced_model(cells, np.ones(4, int), -np.ones(4, int), X + 0.1, en)
    with pytest.raises(ValueError, match="phase"):
        ra.build_reduced_model(cells, np.full(4, 2), -np.ones(4, int), X, en)
