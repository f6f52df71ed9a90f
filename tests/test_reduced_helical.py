"""The reduced model's helical kinematics (`Settings(kinematics="helical")`): a free rod's uniform
state F~ = [p_X, p_Y, K x p + v], K = (k_x, k_y, tau), v = (v_x, v_y, lam).

Independent routes: the helical energy written out with jnp.cross (reference_helix.py); jax.grad / jax.hessian of
the element energy against the closed-form residual and tangent; the section resultants (autodiff of
the Gauss-point stresses) against the curvature and shear rows of the residual; rigid motions of the
rod, which must leave its energy and its gauge-free observables unchanged."""
import numpy as np
import jax
import jax.numpy as jnp
import pytest

import twistopt  # noqa: F401
from twistopt.mesh import actuator
from twistopt.models import reduced as R, reduced_section as rs
from twistopt.models import reduced_diagnostics as RD
from reference_helix import helical_energy

A0, PH = 200e-6, 2.0


def _models(n, d, **settings):
    topo = actuator.build_section_topology(n, 1, has_offset=bool(d.offset > 0), has_free_face=True)
    twist = R.make_reduced_model(topo, R.Settings(**settings), sample_design=d)
    helical = R.make_reduced_model(topo, R.Settings(kinematics="helical", **settings), sample_design=d)
    return twist, helical


def _random_helical_state(m, seed, scale=3e-3):
    x = np.random.default_rng(seed).normal(size=m.nfree) * scale
    free = np.asarray(m.free)
    for dof, val in zip(m.helical_dofs, (0.3, -0.2, 0.05, -0.04)):   # k_x a, k_y a, v_x, v_y
        x[np.searchsorted(free, dof)] = val
    x[np.searchsorted(free, m.ndof - 2)] = 0.5                        # tau a
    return jnp.asarray(x)


def _rod(am, x, q):
    """(u [nn, 3] m, K, v) of a free vector, in the model's section frame."""
    m = am.model
    z = np.asarray(m.fns["full_vector"](jnp.asarray(x), q, m.args))
    hx = m.fns["helix"](jnp.asarray(x), q, m.args)
    ell = float(q.scales.ell)
    K = np.array([*np.asarray(hx["curvature"]), z[m.ndof - 2] / ell])
    v = np.array([*np.asarray(hx["shear"]), 1.0 + z[m.ndof - 1]])
    return ell * z[:3 * m.nnodes].reshape(m.nnodes, 3), K, v


@pytest.mark.parametrize("n, offset, reg", [(4, 0.0, 0.0), (3, 20e-6, 20e-6)])
def test_closed_form_residual_tangent_and_moments_equal_autodiff(n, offset, reg):
    d = actuator.make_design(A0, 0.7, 0.4, offset, 1e-3)
    _, am = _models(n, d, gradient_length=reg)
    m = am.model
    assert m.helical and m.ndof == (4 if reg else 3) * m.nnodes + 6
    q = R.at_temperature(R.section_load(am, d, R.MaterialVector(), 290.0, PH), 312.0)
    x = _random_helical_state(m, n)
    assert float(R.gel_jacobians(am, x, q)[0].min()) > 0.5      # a strained state, no inverted point
    r, data = m.fns["residual_and_tangent"](x, q, m.args)
    dense = m.fns["hessian_data"](x, q, m.args)
    g = m.fns["residual"](x, q, m.args)
    assert float(jnp.max(jnp.abs(data - dense))) <= 1e-12 * float(jnp.max(jnp.abs(dense)))
    assert float(jnp.max(jnp.abs(r - g))) <= 1e-12 * float(jnp.max(jnp.abs(g)))
    # the curvature and shear rows of the residual are the section resultants' bending moment and
    # shear (autodiff of the Gauss-point stresses), in the dimensionless scaling E / (NkT a^2)
    ell, sig = float(q.scales.ell), float(q.scales.sigma)
    rows = np.asarray(g)[np.searchsorted(np.asarray(m.free), m.helical_dofs)]
    res = R.section_resultants(am, x, q)
    np.testing.assert_allclose(rows[:2] * sig * ell ** 3, res.moment[:2], rtol=1e-11)
    np.testing.assert_allclose(rows[2:] * sig * ell ** 2, res.force[:2], rtol=1e-11)
    # the element torque about the rod's axis (traction route) equals the directional energy derivative
    _, _, _, me, _, _ = m.fns["observables"](x, q, m.args)
    de = m.fns["element_tau_derivative"](x, q, m.args)
    assert float(jnp.max(jnp.abs(me - de))) <= 1e-11 * float(jnp.max(jnp.abs(de)))


def test_energy_is_the_written_out_helix_and_invariant_under_rigid_motions():
    d = actuator.make_design(A0, 1.2, 0.5, 0.0, 1e-3)
    _, am = _models(4, d)
    q = R.at_temperature(R.section_load(am, d, R.MaterialVector(), 290.0, PH), 305.0)
    x = _random_helical_state(am.model, 7)
    u, K, v = _rod(am, x, q)
    E = helical_energy(am, q)
    model_E = float(am.model.fns["energy"](x, q, am.model.args)) * float(q.scales.sigma) * A0 ** 2
    e0 = float(E(jnp.asarray(u), jnp.asarray(K), jnp.asarray(v)))
    assert abs(model_E - e0) <= 1e-12 * abs(e0)
    # a rotation Q (p -> Q p, K -> Q K, v -> Q v) and a translation (p -> p + c, v -> v - K x c)
    X3 = np.concatenate([np.asarray(q.X), np.zeros((am.model.nnodes, 1))], axis=1)
    w = np.array([0.3, -0.2, 0.7])
    W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    Q = np.asarray(jax.scipy.linalg.expm(jnp.asarray(W)))
    c = np.array([3e-5, -2e-5, 1e-5])
    P = (X3 + u) @ Q.T + c
    K2, v2 = Q @ K, Q @ v - np.cross(Q @ K, c)
    e1 = float(E(jnp.asarray(P - X3), jnp.asarray(K2), jnp.asarray(v2)))
    assert abs(e1 - e0) <= 1e-12 * abs(e0)


def test_a_twist_state_moved_onto_the_helical_pins_keeps_its_energy_and_observables():
    """`helical_state` moves any state of the twist kinematics rigidly onto the helical model's pins:
    the energy, the helix the centroid traces and the centroid line's twist, stretch and torque
    (computed here from the twist representation: K = tau e_z, v = lam e_z) are unchanged."""
    d = actuator.make_design(A0, 1.0, 0.5, 0.0, 1e-3)
    am, ah = _models(5, d)
    q = R.at_temperature(R.section_load(am, d, R.MaterialVector(), 290.0, PH), 310.0)
    qh = R.at_temperature(R.section_load(ah, d, R.MaterialVector(), 290.0, PH), 310.0)
    x = np.random.default_rng(2).normal(size=am.model.nfree) * 2e-2
    x[-2:] = [0.4, -0.1]
    xh = R.helical_state(am, x, q, ah)
    assert np.all(np.asarray(ah.model.fns["full_vector"](jnp.asarray(xh), qh, ah.model.args))[ah.model.pinned] == 0.0)
    E = float(am.model.fns["energy"](jnp.asarray(x), q, am.model.args))
    Eh = float(ah.model.fns["energy"](jnp.asarray(xh), qh, ah.model.args))
    assert abs(Eh - E) <= 1e-12 * abs(E)
    s, sh = R.observe(am, x, q), R.observe(ah, xh, qh)
    _, K, _ = _rod(ah, xh, qh)
    assert np.hypot(*K[:2]) > 1e-2 * abs(K[2])                  # the random warping tilts the section
    # the centroid line of the twist representation, recomputed here
    dNdX, dA = rs.quad_geometry(q.X, am.model.args["cells"])
    X3 = jnp.concatenate([q.X, jnp.zeros((am.model.nnodes, 1))], axis=1) + jnp.asarray(s.u)
    pq = jnp.einsum("qa,eai->eqi", jnp.asarray(rs._N_GAUSS), X3[am.model.args["cells"]])
    pc = np.asarray(jnp.einsum("eq,eqi->i", dA, pq) / jnp.sum(dA))
    tau, lam = float(s.tau), float(s.lambda_z)
    vc = np.array([-tau * pc[1], tau * pc[0], lam])
    t = vc / np.linalg.norm(vc)
    assert abs(float(sh.tau) - tau * t[2]) <= 1e-12 * abs(tau)
    assert abs(float(sh.lambda_z) - np.linalg.norm(vc)) <= 1e-12
    assert abs(float(sh.bending_curvature) - abs(tau) * np.hypot(t[0], t[1])) <= 1e-9 * abs(tau)
    res = s.resultants                                            # total force and moment about the centre
    torque = float(np.dot(np.asarray(res.moment) - np.cross(pc, np.asarray(res.force)), t))
    total = float(np.sum(np.asarray(sh.strip_moment)) + float(sh.core_moment))
    assert abs(total - torque) <= 1e-9 * np.abs(np.asarray(res.moment)).max()
    # the centroid's helix: about the z axis for the twist kinematics, the same helix after the move
    assert abs(float(s.centreline_radius) - np.hypot(*pc[:2])) <= 1e-12 * A0
    assert float(s.centreline_radius) > 1e-3 * A0
    assert abs(float(sh.centreline_radius) - float(s.centreline_radius)) <= 1e-9 * float(s.centreline_radius)
    # already on the helical pins: moved by the identity
    np.testing.assert_allclose(R.helical_state(ah, xh, qh, ah), xh, rtol=0, atol=1e-12)


def test_symmetric_twisted_state_is_helical_equilibrium_but_for_its_torque():
    """The square twisted at a prescribed rate keeps its 4-fold symmetry: under the helical
    kinematics its residual is the torque about the rod's axis and nothing else (no bending moment,
    no shear force, no nodal force).  The helical pins tilt the section frame (they zero u_z at two
    nodes whose warping is not zero), so the torque shows in the curvature rows too, along K."""
    d = actuator.make_design(A0, 1.0, 0.5, 0.0, 1e-3)
    topo = actuator.build_section_topology(4, 1)
    ap = R.make_reduced_model(topo, prescribe_tau=True)
    ah = R.make_reduced_model(topo, R.Settings(kinematics="helical"))
    q = R.section_load(ap, d, R.MaterialVector(), 300.0, PH, 0.3 / A0)
    x = R.solve_at(ap, q).x
    xh = R.helical_state(ap, x, q, ah)
    qh = R.section_load(ah, d, R.MaterialVector(), 300.0, PH)
    m = ah.model
    g = np.asarray(m.fns["residual"](jnp.asarray(xh), qh, m.args))
    free = np.asarray(m.free)
    ik = np.searchsorted(free, [m.ndof - 6, m.ndof - 5, m.ndof - 2])          # k_x, k_y, tau rows
    iv = np.searchsorted(free, [m.ndof - 4, m.ndof - 3, m.ndof - 1])          # v_x, v_y, lam rows
    s = R.observe(ap, x, q)
    torque = float(np.sum(np.asarray(s.strip_moment)) + float(s.core_moment))
    ell, sig = float(qh.scales.ell), float(qh.scales.sigma)
    moment = g[ik] * sig * ell ** 3                                           # dE/dK [N m]
    _, K, _ = _rod(ah, xh, qh)
    assert np.hypot(*K[:2]) > 1e-3 * abs(K[2])                                # the frame is tilted
    np.testing.assert_allclose(moment, torque * K / np.linalg.norm(K), rtol=0, atol=1e-9 * abs(torque))
    rest = np.delete(g, np.concatenate([ik]))
    assert np.abs(rest).max() <= 1e-9 * np.abs(g[ik]).max()
    assert np.abs(g[iv]).max() <= 1e-9 * np.abs(g[ik]).max()
    # the torque about the axis, as observe reports it, is the prescribed state's torque
    sh = R.observe(ah, xh, qh)
    assert abs(float(np.sum(np.asarray(sh.strip_moment)) + float(sh.core_moment)) - torque) <= 1e-9 * abs(torque)
    assert abs(float(sh.tau) - 0.3 / A0) <= 1e-12 * 0.3 / A0


def test_ramp_before_the_transition_matches_the_twist_kinematics():
    """Before the transition the square stays untwisted and symmetric: both kinematics give the
    same stretch, no twist, the centroid on the axis."""
    d = actuator.make_design(A0, 1.0, 0.5, 0.0, 1e-3)
    am, ah = _models(4, d)
    T = np.arange(290.0, 296.1, 2.0)
    rt, rh = R.solve_ramp(am, d, temperatures=T), R.solve_ramp(ah, d, temperatures=T)
    assert rh.converged.all() and rh.lambda_z[-1] < 0.99
    np.testing.assert_allclose(rh.lambda_z, rt.lambda_z, rtol=1e-9)
    assert np.abs(rh.tau).max() < 1e-6 and np.abs(rh.centreline_radius).max() < 1e-9 * A0
    assert np.abs(rt.centreline_radius).max() < 1e-9 * A0


def test_bad_input():
    topo = actuator.build_section_topology(4, 1)
    with pytest.raises(ValueError, match="kinematics must be one of"):
        R.make_reduced_model(topo, R.Settings(kinematics="bent"))
    with pytest.raises(ValueError, match="helical with prescribe_tau"):
        R.make_reduced_model(topo, R.Settings(kinematics="helical"), prescribe_tau=True)
    with pytest.raises(ValueError, match="target model must have kinematics"):
        am = R.make_reduced_model(topo)
        q = R.section_load(am, actuator.make_design(A0, 1.0, 0.5, 0.0, 1e-3), R.MaterialVector(), 300.0, PH)
        R.helical_state(am, np.zeros(am.model.nfree), q, am)


def test_wobble_note_names_the_first_and_the_widest_state():
    T = np.array([310.0, 315.0, 320.0])
    assert RD.wobble_note(T, np.array([0.0, 0.1, 0.2])) is None
    note = RD.wobble_note(T, np.array([0.0, 0.3, 1.2]))
    assert "from T = 315 K" in note and "up to 1.2 a (T = 320 K)" in note


def test_simulate_runs_the_helical_kinematics_and_reports_it(tmp_path):
    import csv
    import json

    from twistopt.cli import main
    code = main(["simulate", "--set", "model.kind=reduced", "--set", "model.reduced_kinematics=helical",
                 "--set", "mesh.refinement=1", "--set", "load.T_end_K=296", "--set", "output.plot=false", "--out", str(tmp_path)])
    assert code == 0
    saved = json.loads((tmp_path / "result.json").read_text())
    assert saved["reduced_kinematics"] == "helical" and saved["converged"] is True
    assert saved["config"]["model"]["reduced_kinematics"] == "helical"
    assert len(saved["centreline_radius_m"]) == len(saved["bending_curvature_per_m"]) == len(saved["temperature_K"])
    with open(tmp_path / "history.csv") as f:
        rows = list(csv.DictReader(f))
    assert "centreline_radius_m" in rows[0] and "bending_curvature_per_m" in rows[0]
    assert float(rows[-1]["axial_stretch"]) < 1.0


def test_a_left_handed_rod_has_negative_twist_and_positive_stretch():
    """The twist's sign is the rod's handedness about its own centroid line (the line's tangent points
    where the rod goes): the mirror image z -> -z of a state turns its twist, not its stretch."""
    d = actuator.make_design(A0, 1.0, 0.5, 0.0, 1e-3)
    _, am = _models(4, d)
    q = R.at_temperature(R.section_load(am, d, R.MaterialVector(), 290.0, PH), 305.0)
    m = am.model
    x = np.asarray(_random_helical_state(m, 5))
    s = R.observe(am, x, q)
    # the mirror y -> M y(X, Y, -Z), M = diag(1, 1, -1): F~ -> M F~ M, so p -> M p, and with
    # M (a x b) = -(M a x M b): K -> M K, v -> -M v, i.e. u_z, tau, v_x, v_y change sign, k_x, k_y do not
    free = np.asarray(m.free)
    zf = np.asarray(m.fns["full_vector"](jnp.asarray(x), q, m.args)).copy()
    zf[2:3 * m.nnodes:3] *= -1.0
    zf[m.helical_dofs[2:]] *= -1.0
    zf[m.ndof - 2] *= -1.0
    xm = zf[free]
    sm = R.observe(am, xm, q)
    E = float(m.fns["energy"](jnp.asarray(x), q, m.args))
    assert abs(float(m.fns["energy"](jnp.asarray(xm), q, m.args)) - E) <= 1e-12 * abs(E)
    assert float(s.tau) > 0 and float(sm.tau) < 0
    assert abs(float(sm.tau) + float(s.tau)) <= 1e-12 * float(s.tau)
    assert abs(float(sm.lambda_z) - float(s.lambda_z)) <= 1e-12 and float(sm.lambda_z) > 0
