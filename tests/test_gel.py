"""Gel material point (MODEL.md): closed forms, autodiff stress, frame indifference, the
implicit Donnan and ionic derivatives against central finite differences, NaN safety and
bad input. References are independent: MODEL.md's closed forms, scipy brentq, FD."""
import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

import twistopt  # noqa: F401  (float64)
from twistopt.materials import gel
from twistopt import swelling

P = gel.GelParams()
MIXINGS = ("exact", "truncated")


def _rel(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(np.asarray(b))))


def _random_F(rng, lam):
    """lam (I + 0.15 R): J > 1 for lam >= 1.3, so admissible for both mixings."""
    return lam * (np.eye(3) + 0.15 * rng.standard_normal((3, 3)))


# ----------------------------------------------------------------------------- Donnan
def _donnan_scipy(J, pH, f=P.f, pKa=P.pKa, c_salt=P.c_salt, v=P.v):
    """The spec's equation in number densities, brentq on r."""
    cH0, Ka = 10.0**-pH, 10.0**-pKa
    n0 = (c_salt + cH0) * 1e3 * gel.AVOGADRO
    F = lambda r: n0 * (r - 1 / r) - f / (v * J) * Ka / (Ka + r * cH0)  # noqa: E731
    return brentq(F, 1.0, 1e6, xtol=1e-300, rtol=1e-15)


def test_donnan_root_matches_scipy():
    pH, J = np.meshgrid([0.0, 2.0, 4.3, 7.0, 11.0, 14.0], [1.0001, 1.5, 8.0, 50.0, 1e4])
    r = np.asarray(jax.jit(gel.donnan_ratio)(J, pH, P))  # broadcasting, one call
    ref = np.vectorize(_donnan_scipy)(J, pH)
    assert np.all(r >= 1.0)
    np.testing.assert_allclose(r, ref, rtol=1e-12)


def test_donnan_zero_charge_is_one():
    assert float(gel.donnan_ratio(3.0, 7.0, P._replace(f=0.0))) == 1.0


def _central(fun, x, h):
    return (fun(x + h) - fun(x - h)) / (2 * h)


def _r_of(J, pH, f, pKa, c_salt):
    return gel.donnan_ratio(J, pH, P._replace(f=f, pKa=pKa, c_salt=c_salt))


_r_jit = jax.jit(_r_of)
_r_grad = jax.jit(jax.grad(_r_of, argnums=(0, 1, 2, 3, 4)))
_r_dJ = jax.grad(_r_of)
_r_d2J_and_dJ = jax.jit(lambda *a: (jax.grad(_r_dJ)(*a), _r_dJ(*a)))


@pytest.mark.parametrize("pH", [2.0, 7.0, 11.0])
def test_donnan_implicit_derivatives_vs_fd(pH):
    x0 = np.array([6.0, pH, P.f, P.pKa, P.c_salt])
    steps = [1e-4, 1e-5, 1e-6, 1e-5, 1e-8]  # J, pH, f, pKa, c_salt
    ad = _r_grad(*x0)
    for k, h in enumerate(steps):
        e = np.zeros(5)
        e[k] = h
        fd = (float(_r_jit(*(x0 + e))) - float(_r_jit(*(x0 - e)))) / (2 * h)
        assert abs(ad[k] - fd) <= 1e-6 * abs(fd) + 1e-13, (k, ad[k], fd)
    # second derivative d2r/dJ2 (implicit through the implicit rule)
    d2, _ = _r_d2J_and_dJ(*x0)
    e = np.array([1e-4, 0, 0, 0, 0])
    fd2 = (float(_r_d2J_and_dJ(*(x0 + e))[1]) - float(_r_d2J_and_dJ(*(x0 - e))[1])) / 2e-4
    assert abs(d2 - fd2) <= 1e-6 * abs(fd2), (d2, fd2)


# ----------------------------------------------------------------------------- ionic energy
def _G_of(J, T, pH, f, pKa, c_salt):
    """Dimensionless G = W_ion / (kT/v)."""
    p = P._replace(f=f, pKa=pKa, c_salt=c_salt)
    return gel.ionic_energy(J, T, pH, p) / (gel.BOLTZMANN * T / P.v)


_G_jit = jax.jit(_G_of)
_G_grad = jax.jit(jax.grad(_G_of, argnums=(0, 3, 4, 5)))
_G_d2J = jax.jit(jax.grad(jax.grad(_G_of)))
_pi_jit = jax.jit(lambda J, T, pH: gel.ionic_pressure(J, T, pH, P))


@pytest.mark.parametrize("pH", [2.0, 7.0, 11.0])
def test_ionic_energy_derivative_is_minus_pressure_and_fd(pH):
    T, J0 = 300.0, 4.0
    x0 = np.array([J0, T, pH, P.f, P.pKa, P.c_salt])
    dG = float(_G_grad(*x0)[0])
    assert dG == pytest.approx(-float(_pi_jit(J0, T, pH)) / (gel.BOLTZMANN * T / P.v), rel=1e-13)
    e = np.zeros(6)
    e[0] = 1e-4
    fd = (float(_G_jit(*(x0 + e))) - float(_G_jit(*(x0 - e)))) / 2e-4
    assert abs(dG - fd) <= 1e-6 * abs(fd)
    d2 = float(_G_d2J(*x0))
    fd2 = (float(_G_grad(*(x0 + e))[0]) - float(_G_grad(*(x0 - e))[0])) / 2e-4
    assert abs(d2 - fd2) <= 1e-6 * abs(fd2)


def test_ionic_energy_parameter_derivatives_vs_fd():
    x0 = np.array([4.0, 300.0, 7.0, P.f, P.pKa, P.c_salt])
    ad = _G_grad(*x0)
    for k, (i, h) in enumerate([(3, 1e-6), (4, 1e-5), (5, 1e-8)]):  # f, pKa, c_salt
        e = np.zeros(6)
        e[i] = h
        fd = (float(_G_jit(*(x0 + e))) - float(_G_jit(*(x0 - e)))) / (2 * h)
        assert abs(ad[k + 1] - fd) <= 1e-6 * abs(fd), (i, ad[k + 1], fd)


def test_ionic_energy_matches_spec_sum_of_concentrations():
    """G from the spec's sum of concentrations, with scipy's r."""
    J, pH, T = 5.0, 9.0, 300.0
    r = _donnan_scipy(J, pH)
    cH0, Ka = 10.0**-pH, 10.0**-P.pKa
    alpha = Ka / (Ka + r * cH0)
    n = 1e3 * gel.AVOGADRO * P.v  # mol/L -> v x number density
    c0 = P.c_salt + cH0
    G = P.f * math.log(1 - alpha) - J * n * (r * cH0 + r * P.c_salt + c0 / r) + (J - 1) * n * 2 * c0
    got = float(gel.ionic_energy(J, T, pH, P)) / (gel.BOLTZMANN * T / P.v)
    assert got == pytest.approx(G, rel=1e-11)


# ----------------------------------------------------------------------------- mixing
@pytest.mark.parametrize("mixing", MIXINGS)
def test_chemical_potential_is_derivative_of_mixing_energy(mixing):
    T = 303.0
    for J in [1.2, 2.0, 9.0]:
        dW = jax.grad(lambda j: gel.mixing_energy(j, T, P, mixing))(J)
        mu = gel.mixing_chemical_potential(1.0 / J, T, P, mixing)
        assert float(dW * P.v / (gel.BOLTZMANN * T)) == pytest.approx(float(mu), rel=1e-12, abs=1e-15)


def test_truncated_is_series_of_exact_for_dilute_gel():
    # ln(1 - x) + x + x^2/2 + x^3/3 = O(x^4): the two forms agree to O(phi^4) in mu
    T, J = 300.0, 40.0
    e = gel.mixing_chemical_potential(1 / J, T, P, "exact")
    t = gel.mixing_chemical_potential(1 / J, T, P, "truncated")
    assert abs(float(e - t)) < (1 / J) ** 4


def test_chi():
    assert float(gel.chi(300.0, 0.5, P)) == pytest.approx(
        (-12.947 + 0.04496 * 300) + (17.92 - 0.0569 * 300) * 0.5, rel=1e-14)


# ----------------------------------------------------------------------------- stress
_cauchy = jax.jit(gel.cauchy_stress, static_argnames="mixing")
_cauchy_cf = jax.jit(gel.cauchy_stress_closed_form, static_argnames="mixing")
_energy = jax.jit(gel.reference_energy, static_argnames="mixing")
_piola = jax.jit(gel.first_piola, static_argnames="mixing")

@pytest.mark.parametrize("mixing", MIXINGS)
@pytest.mark.parametrize("T,pH", [(290.0, 2.0), (305.0, 7.0), (320.0, 11.0)])
def test_autodiff_cauchy_matches_closed_form(mixing, T, pH):
    rng = np.random.default_rng(int(T + 10 * pH))
    for _ in range(3):
        F = _random_F(rng, 1.6)
        state = gel.GelState(T, pH, 1.0, P)
        ad = _cauchy(F, state, mixing)
        cf = _cauchy_cf(F, T, pH, P, mixing)
        assert _rel(ad, cf) < 1e-11


@pytest.mark.parametrize("mixing", MIXINGS)
def test_reference_state_is_stress_free(mixing):
    for pH in [2.0, 7.0]:
        lam0 = swelling.reference_stretch(290.0, pH, P, mixing)
        state = gel.GelState(290.0, pH, lam0, P)
        NkT = P.Nv * gel.BOLTZMANN * 290.0 / P.v
        sig = _cauchy(jnp.eye(3), state, mixing)
        Pk = _piola(jnp.eye(3), state, mixing)
        assert float(jnp.max(jnp.abs(sig))) / NkT < 1e-10
        assert float(jnp.max(jnp.abs(Pk))) / NkT < 1e-10
        # and not stress free at another temperature (the test can fail)
        hot = _cauchy(jnp.eye(3), state._replace(T=300.0), mixing)
        assert float(jnp.max(jnp.abs(hot))) / NkT > 1e-3


@pytest.mark.parametrize("mixing", MIXINGS)
def test_frame_indifference(mixing):
    rng = np.random.default_rng(7)
    state = gel.GelState(302.0, 5.0, 2.0, P)
    for seed in range(3):
        Fp = np.eye(3) + 0.1 * rng.standard_normal((3, 3))
        Q = Rotation.random(random_state=seed).as_matrix()
        W = _energy(Fp, state, mixing)
        WQ = _energy(Q @ Fp, state, mixing)
        assert float(WQ) == pytest.approx(float(W), rel=1e-13)
        s = _cauchy(Fp, state, mixing)
        sQ = _cauchy(Q @ Fp, state, mixing)
        assert _rel(sQ, Q @ s @ Q.T) < 1e-11


def test_reference_energy_hessian_vs_fd_of_piola():
    """The FE core takes jax.hessian of the energy: check it against FD of the stress."""
    state = gel.GelState(300.0, 7.0, 2.5, P)
    rng = np.random.default_rng(3)
    Fp = np.eye(3) + 0.05 * rng.standard_normal((3, 3))
    H = np.asarray(jax.jit(jax.hessian(gel.reference_energy), static_argnums=2)(Fp, state, "truncated"))
    dF = rng.standard_normal((3, 3))
    h = 1e-6
    fd = (np.asarray(_piola(Fp + h * dF, state, "truncated"))
          - np.asarray(_piola(Fp - h * dF, state, "truncated"))) / (2 * h)
    assert _rel(np.einsum("ijkl,kl->ij", H, dF), fd) < 1e-6


@pytest.mark.parametrize("mixing", MIXINGS)
@pytest.mark.parametrize("T, pH", [(300.0, 2.0), (310.0, 9.0), (320.0, 5.0)])
def test_structured_tangent_equals_the_autodiff_hessian(mixing, T, pH):
    """reference_tangent (NkT I(x)I + h'' cof(x)cof + h' d2J/dF2) is the FE core's gel tangent:
    it must equal jax.hessian of the energy it claims to differentiate."""
    lam0 = 2.5
    state = gel.GelState(T, pH, lam0, P)
    rng = np.random.default_rng(int(T + 10 * pH))
    for scale in (1.0, 0.6, 1.3):          # swollen, collapsed (J_dry ~ 3.4), more swollen
        Fp = scale * np.eye(3) + 0.05 * rng.standard_normal((3, 3))
        H = np.asarray(jax.hessian(gel.reference_energy)(Fp, state, mixing))
        G = np.asarray(jax.grad(gel.reference_energy)(Fp, state, mixing))
        A = np.asarray(gel.reference_tangent(Fp, state, mixing))
        Ps, As = (np.asarray(a) for a in gel.reference_stress_and_tangent(Fp, state, mixing))
        assert np.all(np.isfinite(H)) and _rel(A, H) < 1e-11, (scale, _rel(A, H))
        assert _rel(As, H) < 1e-11 and _rel(Ps, G) < 1e-12, (scale, _rel(As, H), _rel(Ps, G))


def test_structured_tangent_is_zero_where_inadmissible():
    state = gel.GelState(300.0, 2.0, 1.0, P)
    assert np.all(np.asarray(gel.reference_tangent(np.diag([0.9, 1.0, 1.0]), state, "exact")) == 0.0)
    P_, A_ = gel.reference_stress_and_tangent(np.diag([0.9, 1.0, 1.0]), state, "exact")
    assert np.all(np.asarray(P_) == 0.0) and np.all(np.asarray(A_) == 0.0)


# ----------------------------------------------------------------------------- NaN safety
@partial(jax.jit, static_argnums=4)
def _W_dW_H(F, T, pH, p, mixing):
    return (gel.dry_energy(F, T, pH, p, mixing), jax.grad(gel.dry_energy)(F, T, pH, p, mixing),
            jax.hessian(gel.dry_energy)(F, T, pH, p, mixing))


@pytest.mark.parametrize("mixing,J_bad", [("exact", 0.9), ("exact", 1.0), ("truncated", -0.5),
                                          ("exact", -2.0)])
def test_inadmissible_states_are_inf_with_finite_gradient(mixing, J_bad):
    F = np.diag([J_bad, 1.0, 1.0])
    W, dW, H = _W_dW_H(F, 300.0, 2.0, P, mixing)
    assert np.isposinf(float(W))
    assert np.all(np.isfinite(dW)) and np.all(np.isfinite(H))


def test_truncated_admits_J_below_one():
    W, dW, H = _W_dW_H(np.eye(3) * 0.95, 300.0, 2.0, P, "truncated")
    assert np.isfinite(float(W)) and np.all(np.isfinite(dW)) and np.all(np.isfinite(H))
    assert float(jnp.max(jnp.abs(dW))) > 0.0


# ----------------------------------------------------------------------------- bad input
def test_bad_mixing_raises():
    with pytest.raises(ValueError, match="mixing"):
        gel.dry_energy(np.eye(3) * 2, 300.0, 2.0, P, "hong")
    with pytest.raises(ValueError, match="mixing"):
        gel.mixing_chemical_potential(0.5, 300.0, P, "Exact")


@pytest.mark.parametrize("name,value", [("Nv", 0.0), ("Nv", -1.0), ("v", 0.0), ("f", -0.1),
                                        ("f", 1.5), ("c_salt", 0.0), ("pKa", -1.0),
                                        ("pKa", 14.5), ("A0", float("nan")), ("B1", float("inf"))])
def test_bad_params_raise_naming_parameter(name, value):
    with pytest.raises(ValueError, match=rf"{name} = .*allowed"):
        gel.make_gel_params(**{name: value})
    with pytest.raises(ValueError, match=name):
        P._replace(**{name: value}).validate()


def test_unknown_param_raises():
    with pytest.raises(ValueError, match="unknown"):
        gel.make_gel_params(chi0=1.0)


def test_good_params_pass():
    assert gel.make_gel_params(f=0.0, pKa=14.0) == P._replace(f=0.0, pKa=14.0)


@pytest.mark.parametrize("T", [0.0, -5.0, float("nan")])
def test_bad_temperature_raises(T):
    with pytest.raises(ValueError, match="T = .*K"):
        gel.check_temperature(T)


@pytest.mark.parametrize("pH", [-0.1, 14.1])
def test_bad_ph_raises(pH):
    with pytest.raises(ValueError, match=r"pH = .*\[0, 14\]"):
        gel.check_ph(pH)
