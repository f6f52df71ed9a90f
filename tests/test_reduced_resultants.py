"""Section resultants of the reduced model: the bending moment and shear force its kinematics
(twist about z, no curvature, axis pinned at the centre) holds as reactions.

Independent route: the helical rod F~ = [p_X, p_Y, K x p + v], K = (k_x, k_y, tau),
v = (v_x, v_y, lam), is written out in reference_helix.py and differentiated by central finite differences:
dE/dK = the moment and dE/dv = the force of the section tractions, for any state."""
import numpy as np
import jax.numpy as jnp
import pytest

import twistopt  # noqa: F401
from twistopt.mesh import actuator
from twistopt.models import reduced as R
from twistopt.models import reduced_diagnostics as RD
from reference_helix import helical_energy

A0, PH = 200e-6, 2.0


def _state(am, x, q):
    """(u [nn, 3] m, tau, lam) of a free vector x."""
    u, tau, lam, _, _, _ = am.model.fns["observables"](jnp.asarray(x), q, am.model.args)
    return u, float(tau), float(lam)


@pytest.fixture(scope="module")
def square():
    return R.make_reduced_model(actuator.build_section_topology(4, 1))


def test_resultants_are_the_energy_derivatives_of_curvature_and_shear(square):
    """Any state (here a random one at 300 K, twisted): the resultants equal dE/dK and dE/dv by
    central differences of the helical energy, to the differences' truncation error."""
    d = actuator.make_design(A0, 1.2, 0.5, 0.0, 1e-3)
    q = R.section_load(square, d, R.MaterialVector(), 300.0, PH)
    rng = np.random.default_rng(3)
    x = 0.02 * rng.standard_normal(square.model.nfree)
    x[-2:] = [0.4, -0.05]                                        # tau a = 0.4, lam - 1 = -0.05
    u, tau, lam = _state(square, x, q)
    res = R.section_resultants(square, x, q)
    E_u = helical_energy(square, q)
    E = lambda K, v: E_u(jnp.asarray(u), K, v)   # noqa: E731
    K0, v0 = np.array([0.0, 0.0, tau]), np.array([0.0, 0.0, lam])
    hK, hv = 1e-3 / A0, 1e-6
    dK = [(float(E(jnp.asarray(K0 + hK * e), jnp.asarray(v0))) - float(E(jnp.asarray(K0 - hK * e), jnp.asarray(v0))))
          / (2 * hK) for e in np.eye(3)]
    dv = [(float(E(jnp.asarray(K0), jnp.asarray(v0 + hv * e))) - float(E(jnp.asarray(K0), jnp.asarray(v0 - hv * e))))
          / (2 * hv) for e in np.eye(3)]
    scale_m, scale_f = np.abs(dK).max(), np.abs(dv).max()
    assert scale_m > 0 and scale_f > 0
    np.testing.assert_allclose(res.moment, dK, rtol=0, atol=1e-6 * scale_m)
    np.testing.assert_allclose(res.force, dv, rtol=0, atol=1e-6 * scale_f)
    # the state is asymmetric: the bending moment and shear are not small
    assert res.bending_moment > 1e-2 * scale_m
    # the z-moment is the sum of the element moments (strips + core) of `observe`
    s = R.observe(square, x, q)
    total = float(np.sum(np.asarray(s.strip_moment)) + float(s.core_moment))
    assert abs(res.moment[2] - total) < 1e-10 * abs(total)


def test_symmetric_twisted_state_needs_no_bending_reaction():
    """The twisted equilibrium at prescribed tau keeps the square's 4-fold symmetry, so its
    in-plane resultants vanish (a free rod would not bend): the reduced kinematics is exact."""
    am = R.make_reduced_model(actuator.build_section_topology(4, 1), prescribe_tau=True)
    d = actuator.make_design(A0, 1.0, 0.5, 0.0, 1e-3)
    q = R.section_load(am, d, R.MaterialVector(), 300.0, PH, 0.3 / A0)
    x = R.solve_at(am, q).x
    res = R.section_resultants(am, x, q)
    strips = float(np.sum(np.abs(np.asarray(R.observe(am, x, q).strip_moment))))
    assert strips > 0
    assert res.bending_moment < 1e-9 * strips
    # the same state with its warping tilted about y: no rotational symmetry left, a bending reaction appears
    tilt = np.zeros((am.model.nnodes, 3))
    tilt[:, 2] = 0.05 * np.asarray(q.X)[:, 0]
    full = np.asarray(am.model.fns["full_vector"](jnp.asarray(x), q, am.model.args)).copy()
    full[:3 * am.model.nnodes] += (tilt / A0).reshape(-1)
    xb = full[np.asarray(am.model.args["free"])]
    assert R.section_resultants(am, xb, q).bending_moment > 1e-3 * strips


def test_ramp_records_the_bending_moment_of_every_state(square):
    """Before the transition the square stays untwisted and symmetric: bending 0 at every T."""
    d = actuator.make_design(A0, 1.0, 0.5, 0.0, 1e-3)
    r = R.solve_ramp(square, d, temperatures=np.arange(290.0, 296.1, 2.0))
    assert r.bending.shape == r.T.shape and r.bending[0] == 0.0
    nkt_a3 = float(R.section_load(square, d, R.MaterialVector(), 296.0, PH).scales.sigma) * A0 ** 3   # N m
    assert np.all(r.bending < 1e-10 * nkt_a3)
    assert "bending moment" not in r.message


def test_bending_note_names_the_first_and_the_worst_state():
    T = np.array([310.0, 315.0, 318.0, 320.0])
    strips = np.array([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0]]) * 1e-7
    assert RD.bending_note(T, np.array([0.0, 1e-20, 1e-20, 1e-20]), strips) is None     # round-off: no note
    note = RD.bending_note(T, np.array([0.0, 1e-20, 2e-8, 8e-8]), strips)
    assert "from T = 318 K" in note and "up to 0.4 of" in note and "(T = 320 K)" in note
    assert RD.bending_note(T, np.zeros(4), np.zeros((4, 2))) is None                    # untwisted: no scale, no note
    # an untwisted ramp (round-off torques) is measured against 1e-3 N k T a^3 instead: the solver
    # tolerance's bending (7e-12 N k T a^3 on the square's untwisted section) is no note
    assert RD.bending_note(T, np.array([0.0, 0.0, 1e-30, 1e-30]), np.full((4, 2), 1e-60), 1e-6) is None
    assert RD.bending_note(T, np.array([0.0, 0.0, 1e-18, 7e-18]), np.full((4, 2), 1e-60), 1e-6) is None
    note = RD.bending_note(T, np.array([0.0, 0.0, 1e-9, 4e-9]), np.full((4, 2), 1e-60), 1e-6)
    assert "up to 4 of" in note and "ramp stays untwisted" in note and "from T = 318 K" in note
