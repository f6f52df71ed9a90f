"""Free swelling (MODEL.md) against the independent numpy/scipy reference in
`reference_swelling.py`: stretches to 1e-6 relative, transition temperatures to 1e-4 K;
the chi-placement pin; monotonicity, pH trend, hysteresis; implicit gradients vs central
FD; failures and bad input."""
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import twistopt  # noqa: F401  (float64)
from twistopt import swelling
from twistopt.materials import gel

from reference_swelling import Ref

P = gel.GelParams()
MIXINGS = ("exact", "truncated")
PH5 = np.array([2.0, 5.0, 7.0, 9.0, 11.0])


def test_residual_is_scaled_energy_derivative():
    """g = v/(3 lam^2 kT) dW(lam I)/dlam, W by the package's own energy (autodiff)."""
    @partial(jax.jit, static_argnums=3)
    def both(lam, T, pH, mixing):
        dW = jax.grad(lambda l: gel.dry_energy(l * jnp.eye(3), T, pH, P, mixing))(lam)
        return (dW * P.v / (3 * lam**2 * gel.BOLTZMANN * T),
                swelling.free_swelling_residual(lam, T, pH, P, mixing))

    for mixing in MIXINGS:
        for lam, T, pH in [(1.3, 310.0, 2.0), (2.5, 295.0, 7.0), (6.0, 280.0, 11.0)]:
            expected, g = both(lam, T, pH, mixing)
            assert float(g) == pytest.approx(float(expected), rel=1e-10)


def test_curve_temperature_is_a_root_and_matches_reference():
    lam = jnp.array([1.1, 1.5, 2.0, 3.0, 8.0])
    for mixing in MIXINGS:
        T = swelling.curve_temperature(lam, 7.0, P, mixing)
        g = swelling.free_swelling_residual(lam, T, 7.0, P, mixing)
        assert float(jnp.max(jnp.abs(g))) < 1e-13
        ref = Ref(7.0, mixing)
        np.testing.assert_allclose(T, [ref.T_of(float(x)) for x in lam], rtol=1e-12)


@pytest.mark.parametrize("mixing", MIXINGS)
def test_reference_stretch_vs_independent_reference(mixing):
    lam0 = np.array([float(swelling.reference_stretch(290.0, ph, P, mixing)) for ph in PH5])
    ref = np.array([Ref(ph, mixing).stretch(290.0) for ph in PH5])
    np.testing.assert_allclose(lam0, ref, rtol=1e-6)
    assert np.all(np.diff(lam0) > 0), "higher pH must swell more at 290 K"


def test_vectorised_over_temperature_and_ph():
    T = np.array([285.0, 300.0, 315.0])
    lam = np.asarray(swelling.swelling_curve(T[:, None], PH5[None, ::2], P, "exact"))
    assert lam.shape == (3, 3)
    for j, ph in enumerate(PH5[::2]):
        np.testing.assert_allclose(lam[:, j], swelling.swelling_curve(T, ph, P, "exact"),
                                   rtol=1e-13)


@pytest.mark.parametrize("mixing,pH", [("exact", 2.0), ("truncated", 2.0), ("exact", 7.0),
                                       ("truncated", 7.0)])
def test_transitions_vs_independent_reference(mixing, pH):
    got = swelling.transitions(pH, P, mixing)
    ref = Ref(pH, mixing).transitions()
    assert got.kind == ref["kind"]
    if ref["kind"] == "discontinuous":
        for key in ("heating_jump_K", "cooling_jump_K", "equal_energy_K"):
            assert abs(getattr(got, key) - ref[key]) < 1e-4, key
        assert got.steepest_K is None
        assert got.heating_jump_lam[0] == pytest.approx(ref["lam_heating_jump"], rel=1e-6)
        assert got.cooling_jump_lam[0] == pytest.approx(ref["lam_cooling_jump"], rel=1e-6)
    else:
        assert abs(got.steepest_K - ref["steepest_K"]) < 1e-4
        assert got.heating_jump_K is None and got.equal_energy_K is None


def test_chi_placement_pin():
    """MODEL.md: chi multiplying (J-1)/J puts the transition near 305-307 K at pH 2; chi in
    Hong's -chi/J place (independent reference only) moves it to about 286 K."""
    ex = swelling.transitions(2.0, P, "exact")
    assert ex.kind == "discontinuous"
    assert 305.0 <= ex.equal_energy_K <= 306.0 and 305.0 <= ex.heating_jump_K <= 306.0
    ex7 = swelling.transitions(7.0, P, "exact")
    assert 0.5 < ex7.heating_jump_K - ex.heating_jump_K < 6.0  # higher pH: a few K later
    assert 304.0 <= ex.cooling_jump_K < ex.heating_jump_K
    tr = swelling.transitions(2.0, P, "truncated")
    assert tr.kind == "continuous" and 306.0 <= tr.steepest_K <= 307.0
    hong = [e for e in Ref(2.0, "hong").extrema() if e[2] == 1]
    T_hong = max(hong)[1]
    assert 285.0 <= T_hong <= 287.0
    assert ex.heating_jump_K - T_hong > 15.0


@pytest.mark.parametrize("mixing", MIXINGS)
def test_monotone_away_from_transition_and_vs_reference(mixing):
    T = np.concatenate([np.linspace(275.0, 303.0, 20), np.linspace(309.0, 330.0, 21)])
    lam = np.asarray(swelling.swelling_curve(T, 2.0, P, mixing, branch="heating"))
    assert np.all(np.diff(lam[:20]) < 0) and np.all(np.diff(lam[20:]) < 0)
    ref = Ref(2.0, mixing)
    idx = [0, 10, 19, 20, 40]
    np.testing.assert_allclose(lam[idx], [ref.stretch(T[i]) for i in idx], rtol=1e-6)


def test_hysteresis_loop_exact_mixing():
    tr = swelling.transitions(2.0, P, "exact")
    assert tr.cooling_jump_K < tr.equal_energy_K < tr.heating_jump_K
    T = np.linspace(300.0, 310.0, 41)
    heat = np.asarray(swelling.swelling_curve(T, 2.0, P, "exact", branch="heating"))
    cool = np.asarray(swelling.swelling_curve(T, 2.0, P, "exact", branch="cooling"))
    inside = (T > tr.cooling_jump_K) & (T < tr.heating_jump_K)
    assert inside.sum() >= 3
    assert np.all(heat[inside] > 1.3 * cool[inside])  # swollen vs collapsed
    np.testing.assert_allclose(heat[~inside], cool[~inside], rtol=1e-12)
    assert tr.heating_jump_lam[0] > tr.heating_jump_lam[1]  # heating jump collapses
    assert tr.cooling_jump_lam[0] < tr.cooling_jump_lam[1]  # cooling jump swells
    # heating stays swollen right up to the fold and collapses just past it
    eps = 1e-6
    before = float(swelling.reference_stretch(tr.heating_jump_K - eps, 2.0, P, "exact"))
    after = float(swelling.reference_stretch(tr.heating_jump_K + eps, 2.0, P, "exact"))
    assert before == pytest.approx(tr.heating_jump_lam[0], rel=1e-2)
    assert after == pytest.approx(tr.heating_jump_lam[1], rel=1e-4)
    # both branches inside the loop against the reference
    ref = Ref(2.0, "exact")
    i = int(np.flatnonzero(inside)[len(np.flatnonzero(inside)) // 2])
    assert heat[i] == pytest.approx(ref.stretch(T[i], "heating"), rel=1e-6)
    assert cool[i] == pytest.approx(ref.stretch(T[i], "cooling"), rel=1e-6)


# ----------------------------------------------------------------------------- gradients
NAMES = ("Nv", "f", "pKa", "c_salt", "A0", "B0", "A1", "B1")


def _stretch_of(x, T, pH, mixing):
    p = P._replace(**dict(zip(NAMES, x)))
    return swelling.solve_free_swelling(T, pH, p, mixing, "heating").lam


# FD steps: each moves the swelling curve by ~0.01 K or ~1 %, so the O(h^4) error of the
# five-point stencil and the root's round-off (~1e-15, divided by h) both stay < 1e-8.
STEPS = dict(Nv=1e-4, f=5e-4, pKa=1e-2, c_salt=1e-5, A0=1e-3, B0=3e-6, A1=1e-3, B1=3e-6)


def _fd(fun, x0, k, h):
    """Five-point central difference along coordinate k."""
    e = np.zeros_like(x0)
    e[k] = h
    f = lambda t: float(fun(x0 + t * e))  # noqa: E731
    return (8 * (f(1) - f(-1)) - (f(2) - f(-2))) / (12 * h)


@pytest.mark.parametrize("mixing,T,pH", [("exact", 290.0, 2.0), ("truncated", 300.0, 5.0),
                                         ("exact", 312.0, 7.0)])
def test_stretch_gradients_vs_fd(mixing, T, pH):
    """lam0 at 290 K, and smooth-branch stretches (swollen at 300 K, collapsed at 312 K)."""
    x0 = np.array([getattr(P, n) for n in NAMES])
    ad = np.asarray(jax.jacfwd(_stretch_of)(x0, T, pH, mixing))
    for k, name in enumerate(NAMES):
        fd = _fd(lambda x: _stretch_of(x, T, pH, mixing), x0, k, STEPS[name])
        assert abs(ad[k] - fd) <= 1e-6 * abs(fd), (name, ad[k], fd)
    # and w.r.t. temperature: d lam/dT
    dT = jax.grad(lambda t: _stretch_of(x0, t, pH, mixing))(T)
    fd = _fd(lambda t: _stretch_of(x0, t[0], pH, mixing), np.array([T]), 0, 0.05)
    assert abs(dT - fd) <= 1e-6 * abs(fd)


def test_heating_jump_derivative_by_envelope_vs_fd():
    """The documented route to dT_jump/dtheta: curve_temperature at the fixed fold stretch
    (T'(lam) = 0 there), against FD of the transition analysis itself."""
    def T_heat(x):
        return swelling.transitions(2.0, P._replace(f=float(x[0])), "exact").heating_jump_K

    lam_fold = swelling.transitions(2.0, P, "exact").heating_jump_lam[0]
    ad = float(jax.grad(lambda f: swelling.curve_temperature(
        lam_fold, 2.0, P._replace(f=f), "exact"))(P.f))
    fd = _fd(T_heat, np.array([P.f]), 0, STEPS["f"])
    assert abs(ad - fd) <= 1e-5 * abs(fd)


def test_second_call_does_not_recompile():
    jitted = (swelling._curve_jit, swelling._roots_on_curve)
    swelling.reference_stretch(290.0, 2.0, P, "truncated")
    n = [f._cache_size() for f in jitted]
    swelling.reference_stretch(291.0, 3.0, P._replace(Nv=0.012, f=0.04), "truncated")
    assert [f._cache_size() for f in jitted] == n


# ----------------------------------------------------------------------------- failures
def test_no_root_in_domain_raises_runtime_error():
    with pytest.raises(RuntimeError, match="no free-swelling root.*T = 290"):
        swelling.reference_stretch(290.0, 2.0, P, "exact", lam_max=2.0)
    sol = swelling.solve_free_swelling(290.0, 2.0, P, "exact", lam_max=2.0)
    assert not bool(sol.ok)


@pytest.mark.parametrize("call", [
    lambda: swelling.reference_stretch(290.0, 2.0, P, "hong"),
    lambda: swelling.swelling_curve([290.0], 2.0, P, "exact", branch="up"),
    lambda: swelling.reference_stretch(0.0, 2.0, P, "exact"),
    lambda: swelling.swelling_curve([300.0, -1.0], 2.0, P, "exact"),
    lambda: swelling.reference_stretch(290.0, 14.5, P, "exact"),
    lambda: swelling.swelling_curve(290.0, [2.0, -1.0], P, "exact"),
    lambda: swelling.transitions(15.0, P, "exact"),
    lambda: swelling.transitions(2.0, P, "flory"),
    lambda: swelling.reference_stretch(290.0, 2.0, P._replace(Nv=-0.01), "exact"),
    lambda: swelling.transitions(2.0, P._replace(c_salt=0.0), "exact"),
])
def test_bad_input_raises_value_error(call):
    with pytest.raises(ValueError, match="allowed"):
        call()
