"""The compiled reduced ramp (models.reduced_batch) against the host ramp (reduced.solve_ramp),
and the Gauss-point section tangent against the dense element Hessian."""
import numpy as np
import pytest
import jax.numpy as jnp

from twistopt.mesh import actuator
from twistopt.models import reduced as R
from twistopt.models import reduced_diagnostics as RD
from twistopt.models import reduced_batch as B

# Through the square's twisting bifurcation (~308.1 K), its collapse snap (~308.6 K) and the
# second saddle at 312 K: every branch of the compiled algorithm is exercised.
T_GRID = np.arange(290.0, 314.0 + 1e-9, 1.0)
SQUARE = actuator.make_design(200e-6, 1.0, 0.5, 0.0, 1e-3)


@pytest.fixture(scope="module")
def square():
    am = R.make_reduced_model(actuator.build_section_topology(4, 1), sample_design=SQUARE)
    return am, B.make_ramp(am, T_GRID)


@pytest.mark.parametrize("n, offset", [(4, 0.0), (3, 20e-6)])
def test_gauss_point_tangent_equals_the_element_hessian(n, offset):
    d = actuator.make_design(200e-6, 0.7, 0.4, offset, 1e-3)
    am = R.make_reduced_model(actuator.build_section_topology(n, 1, has_offset=offset > 0, has_free_face=True),
                              sample_design=d)
    m = am.model
    q = R.at_temperature(R.section_load(am, d, R.MaterialVector(), 290.0, 2.0), 309.0)
    x = jnp.asarray(np.random.default_rng(n).normal(size=m.nfree)) * 2e-3     # strained, twisted
    fast = m.fns["tangent_data"](x, q, m.args)
    dense = m.fns["hessian_data"](x, q, m.args)
    assert float(jnp.max(jnp.abs(fast - dense))) <= 1e-12 * float(jnp.max(jnp.abs(dense)))
    # the fused pass: its residual (closed-form Gauss-point stresses) is the energy's gradient
    r, data = m.fns["residual_and_tangent"](x, q, m.args)
    g = m.fns["residual"](x, q, m.args)
    assert float(jnp.max(jnp.abs(r - g))) <= 1e-12 * float(jnp.max(jnp.abs(g)))
    # the same formulas in two compiled programs: XLA may fuse them differently (round-off only)
    assert float(jnp.max(jnp.abs(data - fast))) <= 1e-14 * float(jnp.max(jnp.abs(fast)))


def test_compiled_ramp_follows_the_host_ramp(square):
    am, f = square
    host = R.solve_ramp(am, SQUARE, temperatures=T_GRID)
    jit = B.ramp_one(am, SQUARE, temperatures=T_GRID, ramp=f)
    assert jit.converged.all() and host.converged.all()
    assert abs(host.theta[-1]) > 1.0                      # past the bifurcation: a real twist
    # Equal to 1e-8 rad except at a nearly critical state: two states with residuals r1, r2 may
    # differ by up to (|r1| + |r2|) / lambda_min(K).  At 312 K, below the second saddle,
    # lambda_min = 1.05e-4 and the host's state (|r| = 9.8e-12) was 2.6e-8 rad from the
    # compiled one, which was within 1e-15 of the equilibrium polished to |r| = 3e-13
    # (/tmp/s20/t312b.py, 2026-12-17); elsewhere lambda_min = 0.001-0.007.
    m, A = am.model, am.model.args
    rows, cols = jnp.asarray(np.repeat(np.arange(m.nfree), np.diff(m.indptr))), jnp.asarray(m.indices)
    q0 = R.section_load(am, SQUARE, R.MaterialVector(), T_GRID[0], 2.0)
    lam_min = np.array([np.linalg.eigvalsh(np.asarray(B._dense_tangent(
        m.fns["residual_and_tangent"](jnp.asarray(x), R.at_temperature(q0, T), A)[1], rows, cols, m.nfree)))[0]
        for x, T in zip(jit.x, T_GRID)])
    theta_per_unknown = float(R.twist_angle(am, 1.0, SQUARE)) / float(q0.scales.ell)   # d theta / d z_tau
    assert host.residual.shape == jit.residual.shape and np.all(host.residual <= B.RTOL)
    tol = np.maximum(1e-8, (host.residual + np.asarray(jit.residual)) / lam_min * theta_per_unknown)
    assert np.all(np.abs(jit.theta - host.theta) <= tol), (np.abs(jit.theta - host.theta), tol)
    assert tol.max() < 1e-6, tol          # the bound stays tight (1e-8 to 7e-7 rad measured)
    np.testing.assert_allclose(jit.lambda_z, host.lambda_z, rtol=0, atol=1e-10)
    scale = np.max(np.abs(host.strip_moment))
    # past 309 K the state breaks the 4-fold symmetry and round-off (e.g. the BLAS thread count)
    # picks one of its quarter-turn images: the strips agree up to one cyclic shift; to 1e-8 of
    # the largest moment, loosened by the same conditioning factor as theta
    mtol = 1e-8 * scale * tol / 1e-8
    err = [np.max(np.abs(np.roll(jit.strip_moment, s, axis=1) - host.strip_moment) / mtol[:, None])
           for s in range(4)]
    assert min(err) <= 1.0, err
    assert np.all(np.abs(jit.core_moment - host.core_moment) <= mtol)
    assert int(jit.snaps.sum()) == len(host.snaps) >= 1
    assert np.all(np.isfinite(jit.x))
    # the compiled ramp's states measure the section's symmetry as the host's: kept to 308 K,
    # broken from 309 K on (the measure is invariant under the quarter-turn images)
    np.testing.assert_allclose(jit.asymmetry, host.asymmetry, rtol=0, atol=1e-6)
    assert RD.symmetry_break(jit.T, jit.asymmetry)[0] == RD.symmetry_break(host.T, host.asymmetry)[0] == 309.0
    # the state is a usable warm start for the implicit gradients: Newton converges at once
    q = R.section_load(am, SQUARE, R.MaterialVector(), T_GRID[-1], 2.0)
    assert R.solve_at(am, q, jit.x[-1]).iterations <= 1


def test_loop_and_vmap_batches_agree_and_respect_scale_invariance(square):
    am, f = square
    # the same shape at 1.5x the size twists the same (scale invariance); b/c = 0.7 differs
    D = np.array([np.asarray(R.as_design_vector(d)) for d in (
        SQUARE, actuator.make_design(300e-6, 1.0, 0.5, 0.0, 1.5e-3), actuator.make_design(200e-6, 0.7, 0.5, 0.0, 1e-3))])
    loop = B.ramp_batch(am, D, temperatures=T_GRID, ramp=f, method="loop")
    vmap = B.ramp_batch(am, D, temperatures=T_GRID, ramp=f, method="vmap")
    assert loop.converged.all() and vmap.converged.all() and loop.theta.shape == (3, T_GRID.size)
    # vmapped kernels round differently; states converged to ||r|| <= 1e-10 then differ by
    # ~1e-10 / (softest eigenvalue), which is small just past the 312 K saddle: 9e-8 rad seen
    np.testing.assert_allclose(vmap.theta, loop.theta, rtol=0, atol=1e-6)
    np.testing.assert_allclose(loop.theta[1], loop.theta[0], rtol=0, atol=1e-6)
    # moments scale as a^3; past 312 K the square's section leaves its 4-fold symmetry (strips
    # alternate) and the two sizes may pick states a quarter turn apart: compare sorted strips
    np.testing.assert_allclose(np.sort(loop.strip_moment[1], axis=1), 1.5 ** 3 * np.sort(loop.strip_moment[0], axis=1),
                               rtol=0, atol=1e-6 * np.max(np.abs(loop.strip_moment[1])))
    assert np.max(np.abs(loop.theta[2] - loop.theta[0])) > 1e-3
    host = R.solve_ramp(am, R.as_design(D[2]), temperatures=T_GRID)
    np.testing.assert_allclose(loop.theta[2], host.theta, rtol=0, atol=1e-6)


def test_a_ramp_that_cannot_go_on_is_reported_not_hidden(square):
    am, f = square
    # snaps with a budget of one Newton iteration cannot pass the collapse at ~308.6 K
    out = B.ramp_one(am, SQUARE, temperatures=T_GRID, ramp=f, snap_iterations=1, last_snap_iterations=1)
    ok = B.ramp_one(am, SQUARE, temperatures=T_GRID, ramp=f)
    # the last attempt (the full snap step with its own budget) passes it where the ladder fails
    rescued = B.ramp_one(am, SQUARE, temperatures=T_GRID, ramp=f, snap_iterations=1)
    assert rescued.converged.all() and rescued.snaps.sum() >= 1
    np.testing.assert_allclose(rescued.theta, ok.theta, rtol=0, atol=1e-9)
    assert rescued.newton_iterations.sum() > ok.newton_iterations.sum()     # the failed short snaps ran
    assert not out.converged.all() and out.converged[0]
    k = int(np.argmin(out.converged))
    assert 305.0 < T_GRID[k] < 311.0
    np.testing.assert_allclose(out.theta[:k], ok.theta[:k], rtol=0, atol=1e-12)   # the valid prefix
    assert not out.converged[k:].any()                            # failed from there on
    for v in (out.theta, out.tau, out.strip_moment, out.x, out.residual):
        assert np.all(np.isfinite(v))                             # never NaN
    np.testing.assert_array_equal(out.x[k:], np.broadcast_to(out.x[k - 1], out.x[k:].shape))
    msg = B.failure_message(out)
    assert f"T = {T_GRID[k]:.6g} K" in msg and f"up to T = {T_GRID[k - 1]:.6g} K" in msg


def test_a_push_that_runs_out_of_budget_is_retried_from_the_saddle(square):
    """The host ramp's ladder of pushes (reduced.SEED_LADDER): with the first three pushes cut
    to 2 Newton iterations, the square still leaves its saddles through the last push and reaches
    the twisted state of the full budgets; without that last push it fails at the 312 K saddle,
    where the twist grows, and says so (the stress case red-mu1000 failed this way before the
    ladder: its 400-iteration pushes stalled)."""
    am, f = square
    ok = B.ramp_one(am, SQUARE, temperatures=T_GRID, ramp=f)
    short = ((1.0, 2), (0.1, 2), (0.01, 2))
    retried = B.ramp_one(am, SQUARE, temperatures=T_GRID,
                         ramp=B.make_ramp(am, T_GRID, seed_ladder=short + ((0.3, 400),)))
    assert retried.converged.all() and abs(ok.theta[-1]) > 1.0
    np.testing.assert_allclose(retried.theta, ok.theta, rtol=0, atol=1e-6)
    assert retried.newton_iterations.sum() > ok.newton_iterations.sum()      # the cut pushes were run
    stalled = B.ramp_one(am, SQUARE, temperatures=T_GRID, ramp=B.make_ramp(am, T_GRID, seed_ladder=short))
    k = int(np.argmin(stalled.converged))
    assert not stalled.converged.all() and 309.0 <= T_GRID[k] <= 313.0
    assert f"T = {T_GRID[k]:.6g} K" in B.failure_message(stalled)
    with pytest.raises(ValueError, match="seed_ladder must be"):
        B.build_ramp(am, T_GRID, seed_ladder=((1.0, 0),))


def test_twist_only_scene_skips_the_moments(square):
    am, f = square
    full = B.ramp_one(am, SQUARE, temperatures=T_GRID, ramp=f)
    lean = B.ramp_one(am, SQUARE, temperatures=T_GRID, moments=False)
    np.testing.assert_allclose(lean.theta, full.theta, rtol=0, atol=1e-12)
    assert np.all(lean.strip_moment == 0.0) and np.any(full.strip_moment != 0.0)


@pytest.mark.parametrize("bad, msg", [(dict(step=0.0), "step must be"), (dict(min_step=2.0), "min_step <= step"),
                                      (dict(step_iterations=0), "step_iterations must be"),
                                      (dict(last_snap_iterations=0.5), "last_snap_iterations must be"),
                                      (dict(snap_step=float("nan")), "snap_step must be")])
def test_bad_controls_are_refused_in_one_line(bad, msg):
    with pytest.raises(ValueError, match=msg):
        B.controls(**bad)


def test_bad_grids_and_batches_are_refused(square):
    am, f = square
    with pytest.raises(ValueError, match="starting at T0"):
        B.make_ramp(am, [300.0, 310.0])
    with pytest.raises(ValueError, match="strictly increasing or strictly decreasing"):
        B.make_ramp(am, [290.0, 300.0, 295.0])
    with pytest.raises(ValueError, match=r"designs must have shape \[k, 5\]"):
        B.ramp_batch(am, np.zeros((2, 4)), temperatures=T_GRID, ramp=f)
    with pytest.raises(ValueError, match="method must be"):
        B.ramp_batch(am, np.zeros((1, 5)), temperatures=T_GRID, ramp=f, method="pmap")


def test_rescaling_refuses_designs_of_another_dimensionless_scene(square):
    am, _ = square
    base = np.asarray(R.as_design_vector(SQUARE))
    same = base * np.array([2.0, 1.0, 1.0, 1.0, 3.0])                 # a and L scaled, ratios kept
    assert B.scene_key(am, same) == B.scene_key(am, SQUARE)
    for other in (base * np.array([1.0, 0.8, 1.0, 1.0, 1.0]),          # b/c
                  base + np.array([0.0, 0.0, 0.0, 10e-6, 0.0])):        # offset at the same a
        assert B.scene_key(am, other) != B.scene_key(am, SQUARE)
        with pytest.raises(ValueError, match="not one dimensionless scene"):
            B.rescaled(None, am, SQUARE, other)
