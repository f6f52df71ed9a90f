"""Elastomer (MODEL.md "Elastomer"): stress free at I, frame indifference, incompressible
simple shear and uniaxial closed forms (deviatoric Cauchy stress mu dev(b)), the
volumetric part vanishing for isochoric F, NaN safety and bad input."""
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import twistopt  # noqa: F401  (float64)
from twistopt.materials import elastomer as el

MU = 4.0e5
KAPPA = el.default_bulk_ratio * MU
_sigma = jax.jit(el.cauchy_stress)
_iso_stress = jax.jit(lambda F, mu: jax.grad(el.isochoric_energy)(F, mu) @ F.T / jnp.linalg.det(F))


def _dev(A):
    return A - np.trace(A) / 3.0 * np.eye(3)


def test_stress_free_at_identity():
    assert float(el.energy(np.eye(3), MU, KAPPA)) == 0.0
    assert float(jnp.max(jnp.abs(_sigma(np.eye(3), MU, KAPPA)))) < 1e-9 * MU


@pytest.mark.parametrize("gamma", [0.1, 0.7, 2.0])
def test_simple_shear_closed_form(gamma):
    F = np.eye(3)
    F[0, 1] = gamma
    s = np.asarray(_sigma(F, MU, KAPPA))
    b = F @ F.T
    # J = 1: no volumetric stress; sigma = mu dev(b), shear mu gamma, normal difference mu gamma^2
    np.testing.assert_allclose(s, MU * _dev(b), rtol=0, atol=1e-9 * MU)
    assert s[0, 1] == pytest.approx(MU * gamma, rel=1e-12)
    assert s[0, 0] - s[1, 1] == pytest.approx(MU * gamma**2, rel=1e-12)


@pytest.mark.parametrize("lam", [0.5, 1.3, 3.0])
def test_incompressible_uniaxial_closed_form(lam):
    F = np.diag([lam, lam**-0.5, lam**-0.5])
    s = np.asarray(_sigma(F, MU, KAPPA))
    # free lateral faces of an incompressible bar: sigma_11 - sigma_22 = mu (lam^2 - 1/lam)
    assert s[0, 0] - s[1, 1] == pytest.approx(MU * (lam**2 - 1 / lam), rel=1e-12)
    np.testing.assert_allclose(_dev(s), MU * _dev(F @ F.T), rtol=0, atol=1e-9 * MU)


def test_isochoric_part_is_deviatoric_and_dilation_invariant():
    rng = np.random.default_rng(0)
    for _ in range(3):
        F = np.eye(3) + 0.3 * rng.standard_normal((3, 3))
        if np.linalg.det(F) <= 0:
            F[:, 0] *= -1
        s = np.asarray(_iso_stress(F, MU))
        assert abs(np.trace(s)) < 1e-9 * MU
        # W_iso(c F) = W_iso(F): a pure dilation costs only volumetric energy
        assert float(el.isochoric_energy(1.7 * F, MU)) == pytest.approx(
            float(el.isochoric_energy(F, MU)), rel=1e-12)
    assert float(el.isochoric_energy(2.0 * np.eye(3), MU)) == pytest.approx(0.0, abs=1e-9 * MU)


def test_volumetric_part_vanishes_for_isochoric_F_and_is_convex_near_one():
    rng = np.random.default_rng(1)
    A = np.eye(3) + 0.4 * rng.standard_normal((3, 3))
    A /= np.cbrt(np.linalg.det(A))
    assert float(el.volumetric_energy(np.linalg.det(A), KAPPA)) < 1e-20 * KAPPA
    dU = jax.grad(el.volumetric_energy)
    assert float(dU(1.0, KAPPA)) == 0.0
    assert float(jax.grad(dU)(1.0, KAPPA)) == pytest.approx(KAPPA, rel=1e-14)  # U''(1) = kappa
    # volumetric Cauchy stress = U'(J) = kappa ln J / J (closed form)
    F = 1.1 * np.eye(3)
    J = 1.1**3
    s = np.asarray(_sigma(F, MU, KAPPA))
    np.testing.assert_allclose(s, KAPPA * np.log(J) / J * np.eye(3), rtol=1e-12)


def test_frame_indifference():
    rng = np.random.default_rng(2)
    for seed in range(3):
        F = np.eye(3) + 0.2 * rng.standard_normal((3, 3))
        Q = Rotation.random(random_state=seed).as_matrix()
        assert float(el.energy(Q @ F, MU, KAPPA)) == pytest.approx(float(el.energy(F, MU, KAPPA)),
                                                                    rel=1e-12)
        s, sQ = np.asarray(_sigma(F, MU, KAPPA)), np.asarray(_sigma(Q @ F, MU, KAPPA))
        np.testing.assert_allclose(sQ, Q @ s @ Q.T, rtol=0, atol=1e-9 * np.abs(s).max())


@partial(jax.jit)
def _e_g(F):
    return el.energy(F, MU, KAPPA), jax.grad(el.energy)(F, MU, KAPPA)


@pytest.mark.parametrize("J_bad", [0.0, -0.5])
def test_inverted_element_is_inf_with_finite_gradient(J_bad):
    W, dW = _e_g(np.diag([J_bad, 1.0, 1.0]))
    assert np.isposinf(float(W)) and np.all(np.isfinite(dW))
    assert np.isposinf(float(el.volumetric_energy(J_bad, KAPPA)))


def test_make_params_validates():
    p = el.make_elastomer_params(MU)
    assert p.kappa == pytest.approx(1e3 * MU)
    with pytest.raises(ValueError, match="mu = "):
        el.make_elastomer_params(-1.0)
    with pytest.raises(ValueError, match="bulk_ratio = .*allowed"):
        el.make_elastomer_params(MU, bulk_ratio=10.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_closed_form_isochoric_tangent_equals_the_autodiff_hessian(seed):
    """isochoric_tangent is the FE core's elastomer tangent: it must equal jax.hessian of
    the energy (a large, non-symmetric F with J far from 1)."""
    rng = np.random.default_rng(seed)
    F = np.diag([1.4, 0.7, 1.1]) + 0.2 * rng.standard_normal((3, 3))
    assert np.linalg.det(F) > 0.1
    H = np.asarray(jax.hessian(el.isochoric_energy)(F, 2.5e5))
    A = np.asarray(el.isochoric_tangent(F, 2.5e5))
    assert np.max(np.abs(A - H)) <= 1e-12 * np.max(np.abs(H))
    G = np.asarray(jax.grad(el.isochoric_energy)(F, 2.5e5))
    P = np.asarray(el.isochoric_stress_and_tangent(F, 2.5e5)[0])
    assert np.max(np.abs(P - G)) <= 1e-13 * np.max(np.abs(G))


def test_det3_hessian_equals_the_autodiff_hessian():
    from twistopt.tensor import det3, det3_hessian
    F = np.random.default_rng(5).standard_normal((4, 3, 3))
    H = np.asarray(jax.vmap(jax.hessian(det3))(F))
    np.testing.assert_allclose(np.asarray(det3_hessian(F)), H, rtol=0, atol=1e-14 * np.max(np.abs(H)))
