"""The 3-D actuator: symmetry, scale invariance, section equilibrium, free-swelling block.

Small meshes and short ramps (before the transition) keep this fast; the mesh-converged
runs live in benchmarks/.
"""
import dataclasses

import numpy as np
import pytest

from twistopt.config import load_config
from twistopt.materials.gel import GelParams
from twistopt.mesh.actuator import MeshResolution
from twistopt.models.full3d import build_full3d, run_ramp, spec_from_config
from twistopt.models.verification import swelling_block
from twistopt import swelling

TINY = MeshResolution(m_free=2, m_strip=2, m_gap=2, m_thick=2, nz=4)


def _run(overrides, T_end=300.0):
    spec = spec_from_config(load_config(overrides=overrides))
    model = build_full3d(spec, resolution=TINY)
    return model, run_ramp(model, 290.0, T_end, step=2.5, max_step=5.0)


@pytest.fixture(scope="module")
def paper_square():
    return _run([])


def test_ramp_twists_and_section_is_in_equilibrium(paper_square):
    model, res = paper_square
    h = res.history[-1]
    assert res.converged and h["T"] == pytest.approx(300.0)
    assert abs(h["twist"]) > 1e-3
    # free twisting: strips and core carry equal and opposite moments across the section
    assert abs(h["section_moment"]) <= 1e-8 * abs(h["core_moment"])
    assert h["strip_moment"] * h["core_moment"] < 0
    # all strips carry the same moment (n-fold symmetry)
    assert np.ptp(h["strip_moments"]) <= 1e-6 * abs(h["strip_moment"])
    # ... and the end face's centroid stays on the axis (a symmetric rod does not bend), while a
    # rigid lateral shift of the state moves it by exactly that shift
    assert h["end_deflection"] <= 1e-9 * model.spec.edge
    from twistopt.models.full3d import observe
    shift = np.zeros_like(np.asarray(res.u))
    shift[:, :2] = [3e-6, -4e-6]
    moved = observe(model, res.u + shift, model.materials(300.0), h["twist"])
    assert moved["end_deflection"] == pytest.approx(5e-6, rel=1e-9)
    assert moved["twist"] == pytest.approx(h["twist"], abs=1e-12)
    assert h["core_volume_ratio"] < 1.0  # the gel shrinks on heating
    # the Newton work record holds every solve: at least the recorded steps' iterations
    w = res.work
    assert w["attempts"] >= len(res.history) - 1 and w["iterations"] >= res.newton_iterations > 0
    assert w["iterations"] - w["failed_iterations"] == res.newton_iterations
    # and the timings cover every solve of the ramp, within its wall time
    assert 0 < sum(res.timings.values()) <= res.runtime_s and res.timings["factor"] > 0


def test_mirror_image_twists_the_other_way(paper_square):
    _, res = paper_square
    _, mirror = _run(["geometry.chirality=-1"])
    a, b = res.history[-1], mirror.history[-1]
    assert b["twist"] == pytest.approx(-a["twist"], rel=1e-7)
    assert b["strip_moment"] == pytest.approx(-a["strip_moment"], rel=1e-7)


def test_scale_invariance(paper_square):
    _, res = paper_square
    _, half = _run(["geometry.edge_um=100", "geometry.length_mm=0.5"])
    a, b = res.history[-1], half.history[-1]
    assert b["twist"] == pytest.approx(a["twist"], rel=1e-7)
    assert b["strip_moment"] == pytest.approx(a["strip_moment"] / 8.0, rel=1e-7)
    assert b["twist_rate"] == pytest.approx(2.0 * a["twist_rate"], rel=1e-7)


@pytest.mark.parametrize("mixing", ["exact", "truncated"])
def test_free_swelling_block_follows_scalar_curve(mixing):
    """STUDIES.md item 2, across the transition (discontinuous with exact mixing)."""
    p = GelParams()
    res = swelling_block(p, mixing, 2.0, 320.0)
    ref = np.asarray(swelling.swelling_curve(res.temperatures, 2.0, p, mixing, branch="heating")) / res.lam0
    np.testing.assert_allclose(res.stretch_ratio, ref, rtol=1e-7)
    assert res.max_deviation.max() < 1e-6          # homogeneous to round-off of the Newton tolerance
    assert ref.min() < 0.5 and ref.max() == pytest.approx(1.0)  # the ramp really crossed the transition


def test_path_warnings_flag_twist_reversal_and_coexistence():
    from twistopt.models.full3d import path_warnings

    calm = [dict(T=290.0 + i, twist=0.01 * i, gel_J_min=0.9, gel_J_max=1.0) for i in range(5)]
    assert path_warnings(calm) == []
    flipped = calm + [dict(T=296.0, twist=-0.2, gel_J_min=0.2, gel_J_max=0.9)]
    msgs = path_warnings(flipped)
    assert len(msgs) == 2
    assert "reversed" in msgs[0] and "296.0000" in msgs[0]
    assert "coexist" in msgs[1] and "4.50" in msgs[1]
    saddle = calm + [dict(T=295.0, twist=0.05, gel_J_min=0.9, gel_J_max=1.0, negative_eigenvalues=2)]
    assert path_warnings(calm[:-1] + [dict(calm[-1], negative_eigenvalues=0)]) == []
    (msg,) = path_warnings(saddle)
    assert "final state (T = 295 K) is a saddle" in msg and "2 negative" in msg


def test_a_failed_ramp_carries_the_path_it_walked(paper_square, monkeypatch):
    # a failure of the stepping after three converged steps reaches the caller with the
    # start state and those three steps, as a finished ramp's history would hold them
    from twistopt.models import full3d
    from twistopt.solve import SolveFailure, continuation

    real = continuation.ramp

    class Halt(Exception):
        pass

    def fail_after_three(problem, solver, x0, lam0, lam1, *, callback=None, **kwargs):
        seen = []

        def record(lam, x, res):
            callback(lam, x, res)
            seen.append(lam)
            if len(seen) == 3:
                raise Halt
        try:
            return real(problem, solver, x0, lam0, lam1, callback=record, **kwargs)
        except Halt:
            raise SolveFailure("test failure", load=seen[-1], step=0.1, residual_history=[], tried=[]) from None

    model, res = paper_square
    monkeypatch.setattr(continuation, "ramp", fail_after_three)
    with pytest.raises(SolveFailure) as info:
        full3d.run_ramp(model, 290.0, 300.0, step=2.5, max_step=5.0)
    path = info.value.path
    assert len(path) == 4 and [h["T"] for h in path] == [h["T"] for h in res.history[:4]]
    assert [h["twist"] for h in path] == pytest.approx([h["twist"] for h in res.history[:4]], rel=1e-9, abs=1e-15)


def test_fused_residual_and_tangent_equal_autodiff_of_the_energy():
    """The Newton pass (closed-form Gauss-point stresses and tangents, one pass) against
    jax.grad of the energy and against a system whose groups carry no closed forms
    (jax.grad / jax.hessian of the point energies) at a strained, twisted state."""
    import jax.numpy as jnp
    from twistopt.fem import build_system
    spec = spec_from_config(load_config(overrides=[]))
    model = build_full3d(spec, resolution=TINY)
    s = model.system
    plain = build_system([dataclasses.replace(g, stress_and_tangent=None, tangent=None, stress_and_tangent_terms=None) for g in s.groups],
                         s.partition, model.X)
    rng = np.random.default_rng(3)
    u_f = jnp.asarray(rng.normal(size=s.partition.n_free)) * 2e-6
    u_p = jnp.zeros(s.partition.n_prescribed)
    mats = model.mats(model.materials(309.0))
    r, K = s.residual_and_tangent(u_f, u_p, model.X, mats)
    g = s.residual(u_f, u_p, model.X, mats)
    K_ref = plain.tangent(u_f, u_p, model.X, mats)
    assert float(jnp.max(jnp.abs(r - g))) <= 1e-12 * float(jnp.max(jnp.abs(g)))
    assert float(jnp.max(jnp.abs(K - K_ref))) <= 1e-11 * float(jnp.max(jnp.abs(K_ref)))


def test_pre_transition_twist_is_a_free_end_effect():
    """Before the limit point the uniform (prismatic) state is untwisted: the reduced functional is
    invariant under (tau, u_z) -> (-tau, -u_z), so tau = 0 there (test_reduced_actuator).  The 3-D
    rod's twist is made in a layer of about one edge a at the free end, where the gel's shrinkage
    is passed to the strips by shear: doubling L leaves the end twist unchanged while the middle
    twist rate (L/4 .. 3L/4) falls by an order of magnitude.  Measured at 300 K, refinement 1
    (its L/a-scaled layers): L/a = 5 and 10 give +0.040090 / +0.040208 rad (0.3 % apart), the
    middle rate falls 13x (19.3 -> 1.52 rad/m; 8 % of the end twist over L = 10 a)."""
    twist, rate = {}, {}
    for length in ("1.0", "2.0"):
        spec = spec_from_config(load_config(overrides=["mesh.refinement=1", f"geometry.length_mm={length}"]))
        res = run_ramp(build_full3d(spec), 290.0, 300.0, step=2.5, max_step=5.0)
        assert res.converged
        twist[length], rate[length] = res.history[-1]["twist"], res.history[-1]["twist_rate"]
    assert twist["1.0"] > 0.02
    assert twist["2.0"] == pytest.approx(twist["1.0"], rel=0.02)
    assert abs(rate["2.0"]) < 0.2 * abs(rate["1.0"])
    # a uniform twist at the middle rate would give under 15 % of the end twist at L = 10 a
    assert abs(rate["2.0"]) * 2e-3 < 0.15 * abs(twist["2.0"])


def test_axial_grading_refines_both_ends_of_the_3d_mesh_only():
    """mesh.axial_grading = r: geometric layers over each half, r times thinner at the clamped
    and at the free face than at mid-length; the section and the layer count are unchanged."""
    from twistopt.models.full3d import actuator_topology, section_topology

    uniform = spec_from_config(load_config(overrides=["mesh.refinement=1"]))
    graded = spec_from_config(load_config(overrides=["mesh.refinement=1", "mesh.axial_grading=6"]))
    assert graded.axial_grading == 6.0
    top_u, top_g = actuator_topology(uniform), actuator_topology(graded)
    assert top_g.nz == top_u.nz and top_g.section.nnodes == top_u.section.nnodes
    np.testing.assert_allclose(np.diff(top_u.z_fraction), 1.0 / top_u.nz, rtol=1e-12)
    dz, half = np.diff(top_g.z_fraction), top_g.nz // 2
    assert top_g.z_fraction[half] == 0.5
    for part in (dz[:half], dz[half:][::-1]):             # each half, from its end face inwards
        assert part.max() / part.min() == pytest.approx(6.0, rel=1e-12)
        assert np.all(np.diff(part) > 0)
    np.testing.assert_array_equal(section_topology(graded).quads, section_topology(uniform).quads)


def test_a_twist_only_ramp_skips_the_moments_and_walks_the_same_path(paper_square):
    """moments=False (a twist-only scene) changes no observable but the moments; a ramp that starts
    away from the reference walks there first (without moments) and continues the same path."""
    model, res = paper_square
    quiet = run_ramp(model, 290.0, 300.0, step=2.5, max_step=5.0, moments=False)
    assert [h["T"] for h in quiet.history] == [h["T"] for h in res.history]
    for a, b in zip(quiet.history, res.history):
        assert a["strip_moment"] is None and a["core_moment"] is None and a["strip_moments"].size == 0
        for key in ("twist", "twist_rate", "axial_stretch", "core_volume_ratio", "max_hencky", "gel_J_min"):
            assert a[key] == b[key]
    late = run_ramp(model, 295.0, 300.0, step=2.5, max_step=5.0)
    full = {h["T"]: h for h in res.history}
    assert late.history[0]["T"] == 295.0 and late.history[-1]["T"] == 300.0
    assert late.history[-1]["twist"] == pytest.approx(full[300.0]["twist"], rel=1e-6)
    assert late.history[-1]["strip_moment"] == pytest.approx(full[300.0]["strip_moment"], rel=1e-6)


def test_a_refinement_1_path_past_the_transition_carries_the_coarse_mesh_note():
    from twistopt.config import load_config
    from twistopt.mesh.actuator import mesh_resolution
    from twistopt.models.full3d import COARSE_MESH_BRANCH_K, coarse_mesh_note, spec_from_config

    coarse = spec_from_config(load_config(None, ["mesh.refinement=1"]))
    fine = spec_from_config(load_config(None, ["mesh.refinement=2"]))
    before = [dict(T=290.0), dict(T=COARSE_MESH_BRANCH_K)]
    past = before + [dict(T=COARSE_MESH_BRANCH_K + 0.5)]
    assert coarse_mesh_note(coarse, before) is None
    assert coarse_mesh_note(fine, past) is None
    assert coarse_mesh_note(coarse, past, resolution=mesh_resolution(2)) is None
    note = coarse_mesh_note(coarse, past)
    assert "mesh.refinement = 1" in note and "307" in note and "refinement = 2" in note


def test_a_mesh_too_large_for_memory_is_refused_before_it_is_built():
    """L/a = 1e9 (a = 1 pm) asked for 4e9 cells and died allocating 30 GiB; now one line that
    names the size and the way out, before any array of the mesh exists."""
    from twistopt.models.full3d import MAX_FULL3D_DOFS, actuator_topology

    with pytest.raises(ValueError, match=r"L/a = 1e\+09\), above the allowed 500,000 .*model.kind = 'reduced'"):
        actuator_topology(spec_from_config(load_config(overrides=["geometry.edge_um=1e-6"])))
    with pytest.raises(ValueError, match=r"966,483 DOFs \(2,000 layers for L/a = 500\)"):
        actuator_topology(spec_from_config(load_config(overrides=["geometry.length_mm=100"])))
    top = actuator_topology(spec_from_config(load_config(overrides=["geometry.length_mm=50"])))  # L/a 250
    assert 3 * top.section.nnodes * (top.section.resolution.nz + 1) <= MAX_FULL3D_DOFS


def test_cylindrical_path_extrapolates_a_growing_twist_exactly():
    """Three states twisted by k z, 2 k z and 3 k z about the rod's axis: the path extrapolation of the
    3-D snaps (`cylindrical_path`) gives the state twisted by (3 + s) k z to round-off, where a
    straight-line (parabolic) extrapolation of the same states leaves the circles."""
    from twistopt.models.full3d import cylindrical_path
    from twistopt.solve.newton import quadratic_path

    spec = spec_from_config(load_config(overrides=[]))
    model = build_full3d(spec, resolution=TINY)
    X = np.asarray(model.X)
    free = np.asarray(model.system.partition.free)
    k = 0.4 / float(X[:, 2].max())                    # 0.4 rad per span at the free end

    def twisted(rate):
        c, s = np.cos(rate * X[:, 2]), np.sin(rate * X[:, 2])
        y = np.stack([c * X[:, 0] - s * X[:, 1], s * X[:, 0] + c * X[:, 1], X[:, 2]], axis=1)
        return (y - X).ravel()[free]
    extrapolate = cylindrical_path(model)
    xa, xb, xc = twisted(k), twisted(2 * k), twisted(3 * k)
    np.testing.assert_allclose(extrapolate(xa, xb, xc, 0.0), xc, atol=1e-15)
    for s in (1.0, 4.0):
        exact = twisted((3 + s) * k)
        scale = np.max(np.abs(exact))
        assert np.max(np.abs(extrapolate(xa, xb, xc, s) - exact)) <= 1e-12 * scale
        assert np.max(np.abs(quadratic_path(xa, xb, xc, s) - exact)) >= 1e-3 * scale


def test_nested_start_from_a_coarse_mesh_settles_on_the_fine_ramp(paper_square):
    """Mesh sequencing: the coarse equilibrium at 300 K, prolonged onto a finer mesh of the same
    rod and settled there, is the equilibrium the fine mesh's own ramp reaches."""
    from twistopt.models.full3d import prolong
    coarse, res = paper_square
    fine = build_full3d(coarse.spec, resolution=MeshResolution(m_free=3, m_strip=3, m_gap=0, m_thick=3, nz=6))
    direct = run_ramp(fine, 290.0, 300.0, step=2.5, max_step=5.0)
    x0 = prolong(coarse, res.u, fine)
    nested = run_ramp(fine, 300.0, 300.0, x0=x0, settle_start=True, twist0=res.history[-1]["twist"])
    assert nested.converged and direct.converged
    assert nested.history[-1]["twist"] == pytest.approx(direct.history[-1]["twist"], rel=1e-6)
    assert nested.history[-1]["twist"] != pytest.approx(res.history[-1]["twist"], rel=1e-4)  # a different mesh
    assert nested.newton_iterations < direct.newton_iterations

    other = build_full3d(dataclasses.replace(coarse.spec, edge=1.2 * coarse.spec.edge), resolution=TINY)
    with pytest.raises(ValueError, match="not the same rod"):
        prolong(coarse, res.u, other)
    with pytest.raises(ValueError, match="u_coarse must have"):
        prolong(coarse, np.asarray(res.u)[:-1], fine)
    blocked = build_full3d(coarse.spec, resolution=TINY, blocked=True)
    with pytest.raises(ValueError, match="blocked"):
        prolong(coarse, res.u, blocked)
