"""Reduced model on the actuator section: mirror, scale invariance, moment balance, n = 3..6,
and implicit gradients against central finite differences (prescribed tau, smooth branch)."""
import numpy as np
import jax
import jax.numpy as jnp
import pytest

import twistopt  # noqa: F401
from twistopt.mesh import actuator
from twistopt.models import reduced as R
from twistopt.models import reduced_diagnostics as RD
from twistopt.models import reduced_gradient as RG

T, PH, A0 = 300.0, 2.0, 200e-6


def _solve(am, design, tau):
    q = R.section_load(am, design, R.MaterialVector(), T, PH, tau)
    res = R.solve_at(am, q)
    return R.observe(am, res.x, q), res


@pytest.fixture(scope="module")
def square():
    return R.make_reduced_model(actuator.build_section_topology(4, 1), prescribe_tau=True)


def test_mirror_and_scale_invariance(square):
    d = actuator.make_design(A0, 1.0, 0.5, 0.0, 1e-3)
    s1, _ = _solve(square, d, 0.3 / A0)
    mirror = R.make_reduced_model(actuator.build_section_topology(4, 1, chirality=-1), prescribe_tau=True)
    s2, _ = _solve(mirror, d, -0.3 / A0)
    # the mirror image twisted the other way carries the opposite moments
    assert np.allclose(np.asarray(s2.strip_moment), -np.asarray(s1.strip_moment), rtol=1e-7)
    assert abs(float(s2.lambda_z) - float(s1.lambda_z)) < 1e-10
    # scale: same tau a -> same lambda_z, moments ~ a^3
    sc = 2.5
    d2 = actuator.make_design(sc * A0, 1.0, 0.5, 0.0, sc * 1e-3)
    s3, _ = _solve(square, d2, 0.3 / (sc * A0))
    assert abs(float(s3.lambda_z) - float(s1.lambda_z)) < 1e-10
    assert np.allclose(np.asarray(s3.strip_moment), sc ** 3 * np.asarray(s1.strip_moment), rtol=1e-7)
    # n-fold symmetry: all strips carry the same moment
    sm = np.asarray(s1.strip_moment)
    assert np.allclose(sm, sm[0], rtol=1e-7)


@pytest.mark.parametrize("n", [3, 4, 5, 6])
def test_all_polygons_run_and_moments_balance(n):
    """Free tau at 300 K: the untwisted state is a stable equilibrium (the reduced functional
    is invariant under (tau, u_z) -> (-tau, -u_z), so twist needs a bifurcation).  Prescribed
    tau: strips + core moments = dE/dtau (net torque), all strips equal (n-fold symmetry)."""
    am = R.make_reduced_model(actuator.build_section_topology(n, 1))
    d = actuator.make_design(A0, 1.0, 0.5, 0.0, 1e-3)
    q = R.section_load(am, d, R.MaterialVector(), T, PH)
    res = R.solve_at(am, q)
    s = R.observe(am, res.x, q)
    assert abs(float(s.tau)) * A0 < 1e-12 and 0.9 < float(s.lambda_z) < 1.0
    assert R.negative_eigenvalues(am, res.x, q) == 0
    ap = R.make_reduced_model(actuator.build_section_topology(n, 1), prescribe_tau=True)
    qp = R.section_load(ap, d, R.MaterialVector(), T, PH, 0.2 / A0)
    rp = R.solve_at(ap, qp)
    sp = R.observe(ap, rp.x, qp)
    dEdtau = float(jnp.sum(ap.model.fns["element_tau_derivative"](jnp.asarray(rp.x), qp, ap.model.args)))
    total = float(jnp.sum(sp.strip_moment) + sp.core_moment)
    assert abs(total - dEdtau) <= 1e-10 * abs(dEdtau) and abs(dEdtau) > 0
    sm = np.asarray(sp.strip_moment)
    assert np.allclose(sm, sm[0], rtol=1e-7)


def test_implicit_gradients_match_finite_differences(square):
    """d(strip moment, lambda_z)/d(design, material) at prescribed tau a = 0.3 (smooth branch)."""
    am = R.make_reduced_model(actuator.build_section_topology(4, 1), prescribe_tau=True)
    d0 = jnp.array([A0, 1.0, 0.5, 0.0, 1e-3])
    m0 = jnp.array([1.0, 0.01, 0.05, 4.3])
    _, warm = _solve(am, R.as_design(d0), 0.3 / A0)

    def out(d, m, key):
        # tau fixed at 0.3 / a0 (a constant): the moment then depends on the design
        x = RG.equilibrium_prescribed(am, d, m, T, PH, warm.x, 0.3 / A0, rtol=1e-12)
        s = R.observe(am, x, R.section_load(am, d, m, T, PH, 0.3 / A0))
        return s.strip_moment[0] if key == "m" else s.lambda_z

    for key in ("m",):
        gd, gm = jax.grad(out, argnums=(0, 1))(d0, m0, key)
        for vec, g, which in ((d0, gd, 0), (m0, gm, 1)):
            for i in range(vec.size):
                if which == 0 and i == 3:
                    continue                     # offset: this topology has no gap (offset = 0 fixed)
                h = 1e-3 * max(abs(float(vec[i])), 1e-3)
                e = jnp.zeros(vec.size).at[i].set(h)
                args_p = (d0 + e, m0) if which == 0 else (d0, m0 + e)
                args_m = (d0 - e, m0) if which == 0 else (d0, m0 - e)
                fd = (float(out(*args_p, key)) - float(out(*args_m, key))) / (2 * h)
                ref = max(abs(fd), 1e-6 * abs(float(out(d0, m0, key))) / max(abs(float(vec[i])), 1e-3))
                assert abs(float(g[i]) - fd) <= 1e-4 * ref, (key, which, i, float(g[i]), fd)


def test_ramp_snaps_past_the_collapse_whatever_the_step_floor():
    """The untwisted square has a limit point near 308.6 K.  The ramp snaps past it (energy
    minimisation at T + 0.25 K) after cutting its step to the floor; a 0.01 K floor (the
    config's; it used to end the ramp there) and a 1e-4 K floor must land on the same
    states, and the end state must be a stable equilibrium."""
    am = R.make_reduced_model(actuator.build_section_topology(4, 1))
    d = actuator.make_design(A0, 1.0, 0.5, 0.0, 1e-3)
    temps = np.array([290.0, 300.0, 306.0, 308.0, 309.0, 312.0, 316.0, 320.0])
    snap = R.solve_ramp(am, d, temperatures=temps, min_step=1e-2)
    crawl = R.solve_ramp(am, d, temperatures=temps, min_step=1e-4)   # walks closer to the fold
    assert snap.converged.all() and crawl.converged.all()
    assert len(snap.snaps) >= 1 and all(s["T_after"] > s["T_before"] for s in snap.snaps)
    assert np.allclose(np.abs(snap.theta), np.abs(crawl.theta), rtol=1e-6, atol=1e-8)
    assert np.allclose(snap.lambda_z, crawl.lambda_z, rtol=1e-8)
    assert abs(snap.theta[-1]) > 1.0                           # twisted at 320 K
    # on this mesh the collapse lands on a state without the section's 4-fold symmetry, and says so
    assert np.all(snap.asymmetry[:3] < 1e-9) and snap.asymmetry[-1] > 0.1
    assert "broke the section's 4-fold symmetry" in snap.message
    q = R.section_load(am, d, R.MaterialVector(), 320.0, 2.0)
    r = np.asarray(am.model.fns["residual"](jnp.asarray(snap.x), q, am.model.args))
    assert np.linalg.norm(r) < 1e-9
    assert R.negative_eigenvalues(am, snap.x, q) == 0        # a stable state
    # the work record counts every solve: the recorded steps' iterations, and the failed attempts
    # that cut the step to the floor before each snap (which newton_iterations leaves out)
    for res in (snap, crawl):
        w = res.work
        assert w["iterations"] - w["failed_iterations"] >= res.newton_iterations.sum() > 0
        assert w["failed_attempts"] >= len(res.snaps) and w["failed_iterations"] > 0
    assert crawl.work["attempts"] > snap.work["attempts"]     # the lower floor costs more solves


def test_when_every_plain_snap_fails_a_snap_with_negative_curvature_steps_is_tried(monkeypatch):
    """The square's collapse near 308.6 K with plain snaps that cannot converge (2 Newton
    iterations each): the ramp still passes it, by the last snap attempt (negative-curvature
    steps, its own budget), and lands on the state of the normal ramp."""
    am = R.make_reduced_model(actuator.build_section_topology(4, 1))
    d = actuator.make_design(A0, 1.0, 0.5, 0.0, 1e-3)
    temps = np.array([290.0, 300.0, 306.0, 308.0, 309.0])
    from twistopt.solve import continuation

    normal = R.solve_ramp(am, d, temperatures=temps)
    snaps = []
    real = continuation.newton

    def recorded(*args, **kw):
        res = real(*args, **kw)
        snaps.append((kw.get("indefinite"), kw.get("max_iter"), res.converged))
        return res
    monkeypatch.setattr(continuation, "newton", recorded)       # the snaps' minimisations
    monkeypatch.setattr(R, "SNAP_ITERATIONS", 2)
    starved = R.solve_ramp(am, d, temperatures=temps)
    assert normal.converged.all() and starved.converged.all() and len(starved.snaps) == len(normal.snaps) >= 1
    assert ("positive", 2, False) in snaps and ("curvature", R.CURVATURE_ITERATIONS, True) in snaps
    np.testing.assert_allclose(starved.lambda_z, normal.lambda_z, rtol=1e-7)
    np.testing.assert_allclose(np.abs(starved.theta), np.abs(normal.theta), rtol=1e-6, atol=1e-9)


def test_a_saddle_that_cannot_be_left_stops_the_ramp_with_its_reason(monkeypatch):
    """If no minimisation away from a saddle converges, solve_ramp(on_failure="stop") returns
    the converged prefix and says why (it used to escape as a bare RuntimeError); "raise" raises
    a SolveFailure naming the temperature and the amplitudes tried."""
    from twistopt.solve import stepping
    real = R.newton

    def failing_minimisation(*args, **kw):
        res = real(*args, **kw)
        return res._replace(converged=False) if kw.get("indefinite") == "positive" else res
    monkeypatch.setattr(R, "newton", failing_minimisation)
    am = R.make_reduced_model(actuator.build_section_topology(4, 1))
    d = actuator.make_design(A0, 1.0, 0.5, 0.0, 1e-3)
    temps = np.array([290.0, 300.0, 306.0, 310.0, 314.0])     # the twisting saddle: ~308-312 K
    res = R.solve_ramp(am, d, temperatures=temps, on_failure="stop")
    assert "leaving the unstable state" in res.message and "amplitude" in res.message
    assert res.converged[:3].all() and not res.converged.all()
    with pytest.raises(stepping.SolveFailure, match="leaving the unstable state at T = "):
        R.solve_ramp(am, d, temperatures=temps)


@pytest.mark.parametrize("n, offset", [(3, 20e-6), (6, 0.0)])
def test_symmetry_frame_and_asymmetry_measure(n, offset):
    """symmetry_frame's rotation map maps every node onto the node at R X (a permutation); section_asymmetry is 0
    for an equivariant field u(R X) = R u(X), with or without a rigid motion added (it measures
    the deformation), and O(0.1) for a deformation without the symmetry."""
    d = actuator.make_design(A0, 0.7, 0.4, offset, 1e-3)
    am = R.make_reduced_model(actuator.build_section_topology(n, 2, has_offset=offset > 0, has_free_face=True),
                              sample_design=d)
    X = np.asarray(actuator.section_coordinates(am.topology, d))
    j, X_frame = RD.symmetry_frame(am, d)
    assert np.array_equal(X_frame, X)
    c, s = np.cos(2 * np.pi / n), np.sin(2 * np.pi / n)
    assert np.unique(j).size == j.size
    assert np.allclose(X[j], X @ np.array([[c, -s], [s, c]]).T, atol=1e-12 * A0)
    r2 = np.sum(X ** 2, axis=1)
    u = np.c_[0.1 * X[:, 0] - 0.3 * X[:, 1], 0.1 * X[:, 1] + 0.3 * X[:, 0], 1e3 * r2]
    assert RD.section_asymmetry(am, u, j, X) < 1e-12
    t = np.max(np.abs(u))
    # the same state moved rigidly (0.7 rad about the axis and a translation): still symmetric
    x = np.c_[X, np.zeros(len(X))] + u
    cr, sr = np.cos(0.7), np.sin(0.7)
    moved = np.c_[cr * x[:, 0] - sr * x[:, 1] + t, sr * x[:, 0] + cr * x[:, 1] - 0.5 * t, x[:, 2] + 0.3 * t]
    assert RD.section_asymmetry(am, moved - np.c_[X, np.zeros(len(X))], j, X) < 1e-12
    # a stretch along x alone: d = u(RX) - R u(X) is a pure strain, no rigid motion removes it
    stretch = np.c_[t * X[:, 0] / A0, np.zeros(len(X)), np.zeros(len(X))]
    assert RD.section_asymmetry(am, u + stretch, j, X) > 0.1


def test_reduced_simulate_writes_the_newton_work(tmp_path):
    """`twistopt simulate` with the reduced model reports every Newton solve, as the 3-D one does."""
    import json

    from twistopt.cli import main
    code = main(["simulate", "--set", "model.kind=reduced", "--set", "mesh.refinement=1", "--set", "load.T_end_K=300",
                 "--set", "output.plot=false", "--out", str(tmp_path)])
    assert code == 0
    saved = json.loads((tmp_path / "result.json").read_text())
    w = saved["newton_work"]
    assert saved["model"] == "reduced" and saved["converged"] is True
    assert w["attempts"] >= 1 and w["iterations"] - w["failed_iterations"] >= saved["newton_iterations"] > 0
    assert not any("l_c" in x for x in saved["warnings"])      # before the twist onset: no accuracy note


def test_reduced_accuracy_note_names_what_was_measured():
    from twistopt.models import scene

    assert scene.reduced_accuracy_note(5, 305.9) is None
    for n in range(3, 9):
        note = scene.reduced_accuracy_note(n, 320.0)
        assert f"n = {n}:" in note and "l_c = 0" in note
        assert ("not measured" in note) == (n in (3, 7, 8))


def test_a_stiff_elastomer_saddle_without_twist_is_left(tmp_path):
    """mu_e/NkT = 1000 on the refinement-2 section: at 309 K the softest mode of the symmetric
    state has no twist and an eigenvalue of -1.3e-5 against max |K_ii| = 1e6; the three short
    pushes stalled beside the saddle (the stress test's red-mu1000 failed there).  The longer
    middle push leaves it for a stable state and the ramp goes on."""
    import json

    from twistopt.cli import main
    code = main(["simulate", "--set", "model.kind=reduced", "--set", "mesh.refinement=2",
                 "--set", "material.elastomer_shear_ratio=1000", "--set", "load.T_end_K=310",
                 "--set", "output.plot=false", "--out", str(tmp_path)])
    assert code == 0
    saved = json.loads((tmp_path / "result.json").read_text())
    assert saved["converged"] is True and saved["temperature_K"][-1] == 310.0
    assert "left an unstable state at T = 309 K" in saved["message"]
    assert np.all(np.isfinite(saved["twist_rad"]))


def test_the_gauge_of_a_reduced_model_belongs_to_its_topology_not_to_its_sample_design():
    """Two n = 6 designs of one section topology whose own coordinates pick different gauge nodes
    (rigid-motion pins): a model built on either pins the same DOFs, so a design's result cannot
    depend on which design of a sweep built the shared model (stress --random seed 1: design 4
    failed after design 1 had built the model and passed alone)."""
    from twistopt.models.full3d import section_topology, spec_from_config
    from twistopt.models.reduced_assembly import _pinned_dofs
    from twistopt.config import load_config

    def spec(**geo):
        return spec_from_config(load_config(None, ["geometry.polygon=6", "mesh.refinement=2"]
                                            + [f"geometry.{k}={v}" for k, v in geo.items()]))

    a = spec(edge_um=79.858, strip_aspect=1.14363, strip_fraction=0.556106, offset_um=2.34082)
    b = spec(edge_um=237.761, strip_aspect=2.06797, strip_fraction=0.887888, offset_um=23.8059)
    topo = section_topology(a)
    assert section_topology(b).key == topo.key
    own = [_pinned_dofs(np.asarray(actuator.section_coordinates(topo, s.design))) for s in (a, b)]
    assert not np.array_equal(*own)                 # the designs' own coordinates disagree on the gauge
    pins = [R.make_reduced_model(topo, sample_design=s.design).model.pinned for s in (a, b)]
    np.testing.assert_array_equal(pins[0], pins[1])
    np.testing.assert_array_equal(pins[0], R.make_reduced_model(topo).model.pinned)


@pytest.mark.slow
def test_a_snap_whose_minimisations_all_creep_is_polished_and_its_saddle_left(monkeypatch):
    """The random design rand2-4 (`twistopt stress --random 12 --seed 2`: n = 8, pH 11.9, exact
    mixing, refinement-2 section) stalls at 309.43 K; every snap minimisation, the curvature one
    included, ends short of equilibrium (|r| = 2.6e-5 after 3,000 iterations), and the ramp
    stopped there.  The polish (Newton with descent-only shifts from the nearest attempt)
    converges to a saddle, which the ramp leaves along its softest mode, and it goes on twisted;
    the snap is counted although it landed on a saddle."""
    from twistopt import stress
    from twistopt.config import load_config
    from twistopt.models.full3d import section_topology, spec_from_config
    from twistopt.solve import continuation

    case = next(c for c in stress.random_cases(5, seed=2, quick=False) if c.name == "rand2-4-red")
    spec = spec_from_config(load_config(None, list(case.overrides)))
    polished = []
    polish = continuation._polish
    monkeypatch.setattr(continuation, "_polish", lambda *a, **k: polished.append(polish(*a, **k)) or polished[-1])
    am = R.make_reduced_model(section_topology(spec), R.settings_from_spec(spec), sample_design=spec.design)
    material = R.MaterialVector(spec.elastomer_shear_ratio, spec.params.Nv, spec.params.f, spec.params.pKa)
    res = R.solve_ramp(am, spec.design, material, spec.ph, np.arange(290.0, 310.0 + 1e-9, 1.0),
                       on_failure="stop")
    assert bool(np.all(res.converged)) and res.T[-1] == 310.0, res.message
    assert polished and polished[0][0].converged and polished[0][0].negative_eigenvalues == 1
    assert len(res.snaps) == 1 and "1 snap(s) past limit points" in res.message
    assert "left an unstable state" in res.message
    assert abs(res.theta[-1]) > 1.0 and np.all(np.isfinite(res.theta))
