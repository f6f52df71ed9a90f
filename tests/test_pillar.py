"""Gel shell bonded on a rigid pillar (STUDIES.md item 3): hex slice vs the 1-D reference.

The reference (studies.pillar_reference) is plain numpy/scipy with hand-derived stresses;
it is first checked against twistopt's autodiff gel energy and against itself (its Hessian vs
central FD of its stress), then used to verify the FE slice. The FE compares at 300 and
305 K, below the loss of ellipticity of the radial problem (~307.5 K at pH 2): the slice's
error must fall with refinement at close to the O(h^2) of trilinear hexahedra.
"""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from twistopt import swelling
from twistopt.materials.gel import GelParams, dry_energy
from twistopt.studies.pillar import annulus_slice, pillar_ramp
from twistopt.studies.pillar_reference import Gel1D, GelConstants, free_stretch, pillar_reference

STOPS = [300.0, 305.0]


@pytest.mark.parametrize("ph", [2.0, 7.4])
def test_reference_stress_matches_autodiff_energy(ph):
    lam = np.array([1.3, 2.9, 3.1])
    gel = Gel1D(GelConstants(), "truncated", 303.0, ph)
    S, H = gel.derivatives(lam)
    grad = jax.grad(lambda l: dry_energy(jnp.diag(l), 303.0, ph, GelParams(), "truncated"))(jnp.asarray(lam))
    np.testing.assert_allclose(S, np.asarray(grad), rtol=1e-9, atol=1e-9 * np.abs(S).max())
    h = 1e-6
    fd = np.stack([(gel.derivatives(lam + h * e)[0] - gel.derivatives(lam - h * e)[0]) / (2 * h)
                   for e in np.eye(3)], 1)
    np.testing.assert_allclose(H, fd, rtol=1e-6, atol=1e-7 * np.abs(H).max())


@pytest.mark.parametrize("ph", [2.0, 7.4])
def test_reference_state_is_the_free_swollen_one(ph):
    lam0 = free_stretch(GelConstants(), "truncated", 290.0, ph)
    assert lam0 == pytest.approx(float(swelling.reference_stretch(290.0, ph, GelParams(), "truncated")), rel=1e-10)
    ref = pillar_reference([290.0], ph)
    assert ref.outer_ratio[0] == pytest.approx(1.0, abs=1e-10)
    assert abs(ref.hoop_pillar[0]) < 1e-6 * Gel1D(GelConstants(), "truncated", 290.0, ph).NkT


def test_reference_refuses_the_non_elliptic_range():
    ref = pillar_reference([305.0, 310.0], 2.0)
    assert list(ref.temperatures) == [305.0]
    assert ref.lost_ellipticity_K == 310.0 and "not elliptic" in ref.message


def test_annulus_slice_and_bad_input():
    X, cells, P = annulus_slice(1.0, 2.0, 3, 4, 0.1)
    assert cells.shape == (12, 8) and X.shape == (4 * 5 * 2, 3)
    r = np.linalg.norm(X[:, :2], axis=1)
    assert r.min() == pytest.approx(1.0) and r.max() == pytest.approx(2.0)
    with pytest.raises(ValueError, match="nr"):
        annulus_slice(1.0, 2.0, 0, 4, 0.1)
    with pytest.raises(ValueError, match="R_i"):
        annulus_slice(2.0, 1.0, 2, 4, 0.1)


@pytest.fixture(scope="module")
def ph2_runs():
    ref = pillar_reference(STOPS, 2.0)
    fe = {n: pillar_ramp(GelParams(), 2.0, STOPS[-1], nr=n, ntheta=n, stops=STOPS, step=5.0, max_step=5.0)
          for n in (2, 4)}
    return ref, fe


def _at(fe, T):
    k = int(np.argmin(np.abs(fe.temperatures - T)))
    assert fe.temperatures[k] == pytest.approx(T)
    return fe.outer_ratio[k], fe.hoop_pillar[k]


def test_pillar_slice_converges_to_the_reference(ph2_runs):
    ref, fe = ph2_runs
    for i, T in enumerate(STOPS):
        (o2, h2), (o4, h4) = _at(fe[2], T), _at(fe[4], T)
        e_o2, e_o4 = abs(o2 - ref.outer_ratio[i]), abs(o4 - ref.outer_ratio[i])
        e_h2, e_h4 = (abs(h / ref.hoop_pillar[i] - 1.0) for h in (h2, h4))
        # outer radius: nodal value of trilinear elements, O(h^2): halving h gives ~1/4
        assert e_o4 < e_o2 / 3.0
        assert e_o4 < 1e-3          # 4 x 4 slice: ~5e-4 observed at 305 K, the shell shrinks by 22 %
        # hoop stress: ring-centre stresses extrapolated to R_i; observed rate ~1.3-1.5
        assert e_h4 < e_h2 / 2.0
        assert e_h4 < 0.12
        assert h4 > 0               # the bonded pillar holds the shrinking gel in hoop tension


def test_pillar_at_ph_7_4_against_reference():
    ref = pillar_reference([300.0], 7.4)
    fe = pillar_ramp(GelParams(), 7.4, 300.0, nr=4, ntheta=4, step=5.0, max_step=5.0)
    o, h = _at(fe, 300.0)
    assert abs(o - ref.outer_ratio[0]) < 1e-3
    assert abs(h / ref.hoop_pillar[0] - 1.0) < 0.12
    # pH 7.4 swells more at 290 K and shrinks less by 300 K than pH 2 (MODEL.md: the transition moves up)
    assert ref.outer_ratio[0] > pillar_reference([300.0], 2.0).outer_ratio[0]
