"""Cyclic symmetry (fem.cyclic, model.symmetry): the 3-D model solved on k-fold symmetric states.

References: the dense product P^T K P of the whole rod's assembled tangent, central differences
of the reduced residual, the whole rod's own residual at the symmetric equilibrium (symmetric
criticality: it must vanish), and the unconstrained ramp, which keeps the n-fold symmetry
before the transition."""
import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from twistopt.config import ConfigError, load_config
from twistopt.fem.cyclic import cyclic_reduction, fourier_blocks, node_turn_map, state_symmetry, turn
from twistopt.mesh.actuator import MeshResolution, node_coordinates
from twistopt.models import full3d_gradient as G
from twistopt.models.full3d import (actuator_topology, build_full3d, path_warnings, run_ramp, spec_from_config,
                                    unconstrained, whole_rod_softest_mode, whole_rod_stability, with_symmetry)
from twistopt.solve.linear import symmetric_matrix

TINY = MeshResolution(m_free=2, m_strip=2, m_gap=2, m_thick=2, nz=4)


def _model(k, overrides=()):
    spec = spec_from_config(load_config(overrides=[f"model.symmetry={k}", *overrides]))
    return build_full3d(spec, resolution=TINY)


@pytest.mark.parametrize("n", [3, 4, 6])
def test_the_actuator_mesh_maps_onto_itself_for_every_divisor_of_n(n):
    spec = spec_from_config(load_config(overrides=[f"geometry.polygon={n}", "geometry.offset_um=20"]))
    top = actuator_topology(spec, TINY)
    X = np.asarray(node_coordinates(top, spec.design))
    for k in (d for d in range(2, n + 1) if n % d == 0):
        perm = node_turn_map(X, k)
        assert np.unique(perm).size == perm.size
        np.testing.assert_allclose(X[perm], X @ turn(k).T, atol=1e-12 * spec.edge)
    bad = 5 if n != 5 else 4
    with pytest.raises(ValueError, match=f"symmetry = {bad}"):
        node_turn_map(X, bad)


@pytest.mark.parametrize("n, k", [(4, 2), (4, 4), (3, 3), (6, 6)])
def test_reduced_residual_and_tangent_are_the_projections_of_the_whole_rods(n, k):
    m = _model(k, [f"geometry.polygon={n}"])
    red, base = m.system.reduction, m.system.base
    assert red.m < m.system.base.partition.n_free / k + 3 * TINY.nz + 3     # k x fewer unknowns (axis nodes aside)
    rng = np.random.default_rng(1)
    z = 1e-6 * rng.normal(size=red.m)
    q = m.mats(m.materials(300.0))
    u_p = jnp.zeros(m.system.partition.n_prescribed)
    r, data = m.system.residual_and_tangent(z, u_p, m.X, q)
    rb, db = base.residual_and_tangent(jnp.asarray(red.expand(z)), u_p, m.X, q)
    K = symmetric_matrix(base.ff.indptr, base.ff.indices, np.asarray(db))
    Kz = symmetric_matrix(m.system.ff.indptr, m.system.ff.indices, data).toarray()
    ref = (red.P.T @ K @ red.P).toarray()
    assert np.abs(Kz - ref).max() <= 1e-12 * np.abs(ref).max()
    np.testing.assert_allclose(r, red.P.T @ np.asarray(rb), rtol=0, atol=1e-12 * np.abs(rb).max())
    dz = 1e-9 * rng.normal(size=red.m)
    fd = (np.asarray(m.system.residual(z + dz, u_p, m.X, q)) - np.asarray(m.system.residual(z - dz, u_p, m.X, q))) / 2
    assert np.linalg.norm(fd - Kz @ dz) <= 1e-6 * np.linalg.norm(Kz @ dz)
    # expand/restrict: a symmetric state is recovered exactly, a random one is not symmetric
    np.testing.assert_allclose(red.restrict(red.expand(z)), z, rtol=0, atol=1e-13 * np.abs(z).max())
    assert red.asymmetry(red.expand(z)) < 1e-14
    assert red.asymmetry(rng.normal(size=red.P.shape[0])) > 0.5


@pytest.mark.parametrize("n, k, blocked, overrides", [(4, 4, False, []), (4, 2, True, []), (3, 3, True, []),
                                                       (6, 3, False, []), (5, 5, False, ["geometry.offset_um=20"])])
def test_sector_assembly_is_the_whole_rods_projection(n, k, blocked, overrides):
    """The symmetric system assembled from one element per orbit of the turn (`fem.sector`): its
    energy, residual and tangent equal the whole rod's energy, P^T r and dense P^T K P at symmetric
    states, and its representatives' element matrices turned onto their orbits the whole rod's K_ff, also with a symmetric prescribed end (the blocked end turned by 0.1 rad and pulled), on
    a quarter / half / third / sixth / fifth of the elements."""
    spec = spec_from_config(load_config(overrides=[f"model.symmetry={k}", f"geometry.polygon={n}", *overrides]))
    m = build_full3d(spec, resolution=TINY, blocked=blocked)
    ss, red, base = m.system, m.system.reduction, m.system.base
    assert ss.sector is not None
    assert sum(int(s.weight.sum()) for s in ss.sector.sectors) == sum(g.n_elements for g in base.groups)
    assert sum(s.conn.shape[0] for s in ss.sector.sectors) <= sum(g.n_elements for g in base.groups) // k + 2 * n
    X = np.asarray(m.X)
    u_full = np.zeros_like(X)
    if blocked:
        fe = np.asarray(m.topology.free_end)
        c, s_ = np.cos(0.1), np.sin(0.1)
        xy = X[fe, :2] @ np.array([[c, s_], [-s_, c]])
        u_full[fe, :2] = xy - X[fe, :2]
        u_full[fe, 2] = -0.05 * spec.edge
    u_p = jnp.asarray(base.prescribed_values(u_full))
    rng = np.random.default_rng(3)
    z = 1e-6 * rng.normal(size=red.m)
    q = m.mats(m.materials(303.0))
    u_f = jnp.asarray(red.expand(z))
    rb, db = base.residual_and_tangent(u_f, u_p, m.X, q)
    K = symmetric_matrix(base.ff.indptr, base.ff.indices, np.asarray(db))
    ref = (red.P.T @ K @ red.P).toarray()
    r, data = ss.residual_and_tangent(z, u_p, m.X, q)
    Kz = symmetric_matrix(ss.ff.indptr, ss.ff.indices, data).toarray()
    assert np.abs(Kz - ref).max() <= 1e-13 * np.abs(ref).max()
    np.testing.assert_allclose(r, red.P.T @ np.asarray(rb), rtol=0, atol=1e-12 * np.abs(rb).max())
    np.testing.assert_allclose(ss.residual(z, u_p, m.X, q), r, rtol=0, atol=1e-14 * np.abs(rb).max())
    np.testing.assert_allclose(ss.tangent(z, u_p, m.X, q), data, rtol=0, atol=1e-14 * np.abs(data).max())
    # the whole rod's K_ff (the stability check's) from the representatives turned onto their orbits
    np.testing.assert_allclose(ss.whole_tangent(z, u_p, m.X, q), np.asarray(db), rtol=0,
                               atol=1e-13 * np.abs(np.asarray(db)).max())
    e_whole = float(base.energy(u_f, u_p, m.X, q))
    assert abs(float(ss.energy(z, u_p, m.X, q)) - e_whole) <= 1e-13 * abs(e_whole)


def test_sector_assembly_refuses_a_group_that_does_not_map_onto_itself():
    from twistopt.fem.sector import build_sector
    m = _model(4)
    groups = m.system.base.groups
    broken = (dataclasses.replace(groups[0], conn=groups[0].conn[1:]),) + groups[1:]
    with pytest.raises(ValueError, match="symmetry = 4: element .* is not an element of its group"):
        build_sector(broken, np.asarray(m.X), m.system.base.partition, m.system.reduction, m.system.base.ff)


def _whole_rod_tangent_at(m, z, T):
    q = m.mats(m.materials(T))
    u_p = jnp.zeros(m.system.partition.n_prescribed)
    base = m.system.base
    _, db = base.residual_and_tangent(jnp.asarray(m.system.reduction.expand(z)), u_p, m.X, q)
    return q, u_p, np.asarray(db), symmetric_matrix(base.ff.indptr, base.ff.indices, np.asarray(db))


@pytest.mark.parametrize("n, k", [(4, 4), (4, 2), (3, 3), (6, 6), (6, 3)])
def test_fourier_blocks_split_the_whole_rods_spectrum(n, k):
    """At a k-fold symmetric state the whole rod's tangent is block diagonal in the turn's invariant
    subspaces: reference, its dense spectrum (the blocks' eigenvalues together) and its own inertia."""
    m = _model(k, [f"geometry.polygon={n}"])
    blocks = fourier_blocks(m.X, m.system.base.partition.mask, k)
    assert [b.m for b in blocks] == list(range(k // 2 + 1))
    B = np.hstack([b.B.toarray() for b in blocks])
    assert B.shape == (m.system.base.partition.n_free,) * 2
    assert np.abs(B.T @ B - np.eye(B.shape[1])).max() < 1e-13
    # W_0 is the symmetric states' space (the reduction's P, up to the columns' order)
    P = m.system.reduction.P.toarray()
    assert np.abs(blocks[0].B.toarray() @ (blocks[0].B.T @ P) - P).max() < 1e-13
    z = 1e-6 * np.random.default_rng(1).normal(size=m.system.reduction.m)
    _, _, _, K = _whole_rod_tangent_at(m, z, 300.0)
    KB = B.T @ K.toarray() @ B
    split = np.cumsum([0] + [b.B.shape[1] for b in blocks])
    scale = np.abs(KB).max()
    for i in range(len(blocks)):
        for j in range(len(blocks)):
            if i != j:
                assert np.abs(KB[split[i]:split[i + 1], split[j]:split[j + 1]]).max() < 1e-13 * scale
    w = np.linalg.eigvalsh(K.toarray())
    wb = np.sort(np.concatenate([np.linalg.eigvalsh(KB[split[i]:split[i + 1], split[i]:split[i + 1]])
                                 for i in range(len(blocks))]))
    assert np.abs(w - wb).max() < 1e-12 * np.abs(w).max()


@pytest.mark.parametrize("n", [4, 6, 3])
def test_whole_rod_stability_from_the_blocks_is_the_whole_rods_inertia_and_names_the_mode(n):
    """A perturbed reference state at 300 K has an indefinite tangent (tens of negative eigenvalues):
    the blocks' counts add up to the whole factorisation's and the dense spectrum's, and the softest
    mode found in them is the whole rod's lowest eigenpair and keeps its block's symmetry."""
    m = _model(n, [f"geometry.polygon={n}"])
    assert len(m.whole_rod_blocks) == n // 2 + 1
    z = 1e-6 * np.random.default_rng(0).normal(size=m.system.reduction.m)
    q, u_p, db, K = _whole_rod_tangent_at(m, z, 300.0)
    w = np.linalg.eigvalsh(K.toarray())
    st = whole_rod_stability(m, z, u_p, q)
    assert st.negative == int((w < 0).sum()) == m.whole_rod_solver.factor(db).negative_eigenvalues > 0
    assert [b[0] for b in st.by_block] == list(range(n // 2 + 1))
    assert [b[1] for b in st.by_block] == [int(np.gcd(b[0], n)) if b[0] else n for b in st.by_block]
    assert sum(b[2] for b in st.by_block) == st.negative
    lowest, v, wavenumber = whole_rod_softest_mode(m, z, u_p, q, st)
    assert abs(lowest - w[0]) < 1e-10 * abs(w[0])
    assert abs(v @ (K @ v) - w[0]) < 1e-10 * abs(w[0]) and abs(np.linalg.norm(v) - 1) < 1e-12
    u = np.asarray(m.system.base.displacement(jnp.asarray(v), u_p))
    assert state_symmetry(u, np.asarray(m.X), n) == int(np.gcd(wavenumber, n))
    # an unconstrained model has none; a model on a subgroup gets that subgroup's blocks
    assert whole_rod_stability(unconstrained(m), m.system.reduction.expand(z), u_p, q) is None
    if n == 4:
        m2 = with_symmetry(m, 2)
        st2 = whole_rod_stability(m2, m2.system.reduction.restrict(m.system.reduction.expand(z)), u_p, q)
        assert [b[0] for b in st2.by_block] == [0, 1] and st2.negative == st.negative


def _equal_up_to_a_turn(a, b, rtol):
    """The strips' values a and b agree after some turn of the pinwheel (a cyclic shift of the strips)."""
    a, b = np.asarray(a), np.asarray(b)
    return any(np.allclose(np.roll(a, j), b, rtol=rtol, atol=0) for j in range(a.size))


@pytest.fixture(scope="module")
def ramps():
    out = {}
    for k in (1, 4):
        m = _model(k)
        out[k] = m, run_ramp(m, 290.0, 300.0, step=2.5, max_step=5.0, rtol=1e-10)
    return out


def test_the_symmetric_equilibrium_is_the_whole_rods_before_the_transition(ramps):
    (m1, r1), (m4, r4) = ramps[1], ramps[4]
    assert m4.dofs < m1.dofs / 3.5
    h1, h4 = r1.history[-1], r4.history[-1]
    assert h4["twist"] == pytest.approx(h1["twist"], rel=1e-7)
    np.testing.assert_allclose(h4["strip_moments"], h1["strip_moments"], rtol=1e-6)
    np.testing.assert_allclose(r4.u, r1.u, rtol=0, atol=1e-7 * np.abs(r1.u).max())
    # P's orthonormal columns: the same Newton steps and tests, so the same step control
    assert [h["T"] for h in r4.history] == [h["T"] for h in r1.history]
    assert [h["newton_iterations"] for h in r4.history] == [h["newton_iterations"] for h in r1.history]
    # symmetric criticality: the whole rod's own residual vanishes at the symmetric equilibrium
    q = m4.mats(m4.materials(300.0))
    r = np.asarray(m4.system.full_residual(jnp.asarray(r4.u), m4.X, q)).ravel()[m1.system.partition.free]
    force = m4.spec.shear_scale() * m4.spec.edge ** 2
    assert np.linalg.norm(r) <= 1e-9 * force
    # ... and it is stable in the whole rod on every recorded step
    assert [h["whole_rod_negative_eigenvalues"] for h in r4.history] == [0] * len(r4.history)
    assert all("whole_rod_negative_eigenvalues" not in h for h in r1.history)


def test_a_symmetric_models_gradient_is_the_whole_rods(ramps):
    (m1, r1), (m4, r4) = ramps[1], ramps[4]
    assert unconstrained(m1) is m1
    whole = unconstrained(m4)
    assert whole.dofs == m1.dofs and whole.spec.symmetry == 1
    h = r4.history[-1]
    s4 = G.sensitivities(m4, r4.u, 300.0, h["twist"], names=("twist",))
    s1 = G.sensitivities(m1, r1.u, 300.0, r1.history[-1]["twist"], names=("twist",))
    np.testing.assert_allclose(s4.design["twist"], s1.design["twist"], rtol=1e-5, atol=1e-9 * np.abs(s1.design["twist"]).max())


def test_unstable_symmetric_states_are_reported():
    hist = [dict(T=300.0, twist=0.1, whole_rod_negative_eigenvalues=0),
            dict(T=310.0, twist=0.2, whole_rod_negative_eigenvalues=2),
            dict(T=320.0, twist=0.3, whole_rod_negative_eigenvalues=1)]
    w = [x for x in path_warnings(hist) if "imposed rotational symmetry" in x]
    assert len(w) == 1 and "from T = 310 K (2 negative" in w[0] and "1 at 320 K" in w[0]
    assert not [x for x in path_warnings(hist[:1]) if "imposed" in x]
    hist[1]["whole_rod_unstable_modes"] = [[1, 1, 2]]            # the Fourier blocks say which modes
    [w] = [x for x in path_warnings(hist) if "imposed rotational symmetry" in x]
    assert "(2 negative tangent eigenvalue(s) there in 2 of wavenumber 1 (modes keeping none), 1 at 320 K)" in w
    hist[1]["whole_rod_unstable_modes"] = [[1, 1, 1], [2, 2, 1]]
    [w] = [x for x in path_warnings(hist) if "imposed rotational symmetry" in x]
    assert "1 of wavenumber 1 (modes keeping none), 1 of wavenumber 2 (modes keeping 2-fold symmetry)" in w


def test_reduction_refuses_an_orbit_with_mixed_constraints():
    m = _model(1)
    mask = np.array(m.system.partition.mask)
    X = np.asarray(m.X)
    node = int(np.flatnonzero(~mask[:, 0] & (np.hypot(X[:, 0], X[:, 1]) > 1e-9))[0])
    mask[node, 0] = True                  # one node of an orbit held in x, its turned images free
    with pytest.raises(ValueError, match="prescribed DOFs of node"):
        cyclic_reduction(X, mask, m.system.ff.indptr, m.system.ff.indices, 2)


@pytest.mark.parametrize("overrides, match", [
    (["model.symmetry=3"], "model.symmetry = 3 is out of range .*divisor of geometry.polygon = 4: 1, 2, 4"),
    (["model.symmetry=2", "model.kind=reduced"], "model.symmetry = 2 is out of range .*model.kind = 'reduced'"),
    (["model.symmetry=0"], "model.symmetry = 0 is out of range"),
])
def test_bad_symmetry_is_one_clear_line(overrides, match):
    with pytest.raises(ConfigError, match=match):
        load_config(overrides=overrides)


def test_spec_symmetry_must_divide_the_polygon():
    spec = dataclasses.replace(spec_from_config(load_config()), symmetry=3)
    with pytest.raises(ValueError, match="model.symmetry = 3"):
        build_full3d(spec, resolution=TINY)


def test_state_symmetry_names_the_largest_subgroup_a_field_keeps():
    m = _model(4)
    X = np.asarray(m.X)
    rng = np.random.default_rng(3)
    red4, red2 = m.system.reduction, with_symmetry(m, 2).system.reduction
    u_p = jnp.zeros(m.system.partition.n_prescribed)
    field = lambda red: np.asarray(m.system.base.displacement(red.expand(rng.normal(size=red.m)), u_p))  # noqa: E731
    assert state_symmetry(field(red4), X, 4) == 4
    assert state_symmetry(field(red2), X, 4) == 2
    free = np.asarray(m.system.base.displacement(rng.normal(size=m.system.base.partition.n_free), u_p))
    assert state_symmetry(free, X, 4) == 1
    assert state_symmetry(field(red4) + 1e-3 * free, X, 4) == 1      # a small asymmetry is one
    assert state_symmetry(field(red4) + 1e-12 * free, X, 4) == 4     # round-off is not


def test_with_symmetry_shares_the_whole_rod_and_checks_the_divisor():
    m4 = _model(4)
    m2, m1 = with_symmetry(m4, 2), with_symmetry(m4, 1)
    assert m2.dofs == _model(2).dofs and m2.spec.symmetry == 2 and m2.system.base is m4.system.base
    assert m2.whole_rod_solver is m4.whole_rod_solver and with_symmetry(m4, 4) is m4
    assert m1.dofs == unconstrained(m4).dofs and m1.whole_rod_solver is None
    # a path that releases and regains a symmetry reuses the systems (compiled sector, analysed solvers) built
    again2, again4 = with_symmetry(m1, 2), with_symmetry(m1, 4)
    assert again2.system is m2.system and again2.solver is m2.solver and again2.whole_rod_blocks is m2.whole_rod_blocks
    assert again4.system is m4.system and again4.solver is m4.solver
    with pytest.raises(ValueError, match="g = 3"):
        with_symmetry(m4, 3)


def test_released_symmetry_follows_the_whole_rods_path_past_the_bifurcation():
    """Past ~308.3 K the tiny square's 4-fold state is a saddle of the whole rod: the symmetric
    ramp releases it there and must then walk the unconstrained ramp's path (which leaves the
    same saddle along the same softest mode, into a state without symmetry, and reaches 2-fold
    states by 308.6 K, where the ramp imposes 2-fold symmetry again); kept, the symmetry gives
    another (unstable) branch."""
    T_end = 308.6
    runs = {}
    for k, release in ((1, True), (4, True), (4, False)):
        m = _model(k, [f"model.release_symmetry={'true' if release else 'false'}"])
        runs[k, release] = m, run_ramp(m, 290.0, T_end)
    (m1, free), (m4, rel), (_, kept) = runs[1, True], runs[4, True], runs[4, False]
    assert free.saddles and rel.released == pytest.approx(free.saddles[0], abs=1e-9)
    assert "imposed 4-fold symmetry up to T = " in rel.message and "unconstrained from there" in rel.message
    # the Fourier blocks name the unstable mode: wavenumber 2, which keeps 2-fold symmetry (the whole
    # rod's minimisation from the push leaves that too, as the unconstrained ramp's does)
    assert "(wavenumber 2, a mode that keeps 2-fold symmetry)" in rel.message
    # the state the push reached has no symmetry; the path regains 2-fold symmetry before T_end
    (T_rel, g_rel), (T_cap, g_cap) = rel.symmetry_changes
    assert (T_rel, g_rel) == (rel.released, 1) and g_cap == 2 and rel.released < T_cap < T_end
    assert "2-fold symmetry imposed again from T = " in rel.message
    assert rel.symmetry == 2 and rel.x_free.size == with_symmetry(m4, 2).dofs
    # the unconstrained ramp's state at T_cap is 2-fold too (the same path)
    h_cap = next(h for h in free.history if h["T"] == pytest.approx(T_cap, abs=1e-9))
    assert state_symmetry(np.asarray(free.u), np.asarray(m1.X), 4) == 2
    assert h_cap["strip_moments"][0] == pytest.approx(h_cap["strip_moments"][2], rel=1e-6)
    h1, h4 = free.history[-1], rel.history[-1]
    assert h4["T"] == pytest.approx(T_end) and h4["twist"] == pytest.approx(h1["twist"], rel=1e-6)
    # the same state up to a turn by 90 degrees: a mode v of wavenumber 2 turns into -v, so the pushes
    # along +v and -v reach turned copies of one state at equal energy (to round-off), and which one the
    # lower-energy rule takes depends on the sign the eigen-search returns (the whole rod's or a block's)
    assert _equal_up_to_a_turn(h4["strip_moments"], h1["strip_moments"], rtol=1e-5)
    assert np.ptp(h4["strip_moments"]) > 0.1 * np.max(np.abs(h4["strip_moments"]))   # symmetry broken
    # each state records the symmetry imposed on it; the symmetric ones are stable in the whole rod,
    # the whole rod's (between the release and the regain) have no such column
    imposed = [h["imposed_symmetry"] for h in rel.history]
    assert imposed[0] == 4 and imposed[-1] == 2 and set(imposed) == {4, 1, 2}
    # the first whole-rod state is the one left from the saddle at the release T (the saddle is not recorded)
    assert [T_ for T_, g in zip([h["T"] for h in rel.history], imposed) if g == 1][0] == rel.released
    assert all(h["whole_rod_negative_eigenvalues"] == 0 for h in rel.history if h["imposed_symmetry"] > 1)
    assert all("whole_rod_negative_eigenvalues" not in h for h in rel.history if h["imposed_symmetry"] == 1)
    assert (np.diff([h["T"] for h in rel.history]) > 0).all()                    # no state recorded twice
    # kept: 4-fold to the end, unstable in the whole rod, and said so
    assert kept.released is None and np.ptp(kept.history[-1]["strip_moments"]) < 1e-6 * abs(kept.history[-1]["strip_moment"])
    assert kept.history[-1]["whole_rod_negative_eigenvalues"] > 0
    assert any("imposed rotational symmetry" in w for w in path_warnings(kept.history))


def test_simulate_reports_the_imposed_symmetry(tmp_path):
    import csv
    import json

    from twistopt.cli import main

    out = tmp_path / "sym"
    code = main(["simulate", "--set", "mesh.refinement=1", "--set", "model.symmetry=4", "--set", "load.T_end_K=296",
                 "--set", "output.plot=false", "--out", str(out)])
    assert code == 0
    r = json.loads((out / "result.json").read_text())
    assert (r["symmetry"], r["dofs"], r["whole_rod_dofs"], r["symmetry_released_at_K"]) == (4, 370, 1470, None)
    assert r["config"]["model"]["symmetry"] == 4 and r["config"]["model"]["release_symmetry"] is True
    rows = list(csv.DictReader(open(out / "history.csv")))
    assert rows and all(row["whole_rod_negative_eigenvalues"] == "0" for row in rows)
    assert r["symmetry_changes"] == [] and all(row["imposed_symmetry"] == "4" for row in rows)


def test_a_release_on_the_walk_to_T_start_hands_on_the_whole_rod():
    m = _model(4)
    r = run_ramp(m, 308.5, 308.6)
    assert r.released is not None and r.released < 308.5
    assert r.message.startswith("on the unrecorded walk to T_start: imposed 4-fold symmetry up to T = ")
    assert r.symmetry_changes[0] == (r.released, 1) and r.history[0]["T"] == pytest.approx(308.5)
    assert r.x_free.size == with_symmetry(m, r.symmetry).dofs
    assert all(h["imposed_symmetry"] == 1 for h in r.history if h["T"] < 308.58)


def test_a_release_into_a_subgroup_goes_on_on_its_states(monkeypatch):
    """Where the state left from the whole rod's saddle keeps a g-fold symmetry (the paper's square on
    level 3 at 313.97 K: 4-fold -> 2-fold, docs/measurements.md), the ramp goes on on the g-fold
    states.  Forced here on the tiny square, whose push reaches an asymmetric state: the state the
    whole rod's push reaches is projected on the 2-fold states, and the ramp must take it there
    (and leave it again where that state is a saddle of the whole rod)."""
    from twistopt.models import full3d

    m4 = _model(4)
    red2 = with_symmetry(m4, 2).system.reduction
    real = full3d.leave_saddle

    def two_fold(model, problem, x, T, **kw):
        res = real(model, problem, x, T, **kw)
        if res is None or model.whole_rod_solver is not None or np.size(x) != red2.P.shape[0]:
            return res
        return res._replace(x=red2.expand(red2.restrict(res.x)))

    monkeypatch.setattr(full3d, "leave_saddle", two_fold)
    r = run_ramp(m4, 290.0, 308.4)
    assert r.symmetry_changes[0] == (r.released, 2)
    assert "2-fold symmetry from there, which the state it reached keeps" in r.message
    # the 2-fold state settled there is itself a saddle of the whole rod (the tiny square's path is
    # asymmetric there): released again at once, unrecorded, and the whole rod goes on
    assert r.symmetry_changes == [(r.released, 2), (r.released, 1)] and r.symmetry == 1
    assert "imposed 2-fold symmetry up to T = " in r.message
    assert [h["imposed_symmetry"] for h in r.history if h["T"] >= r.released] == [1] * sum(
        h["T"] >= r.released for h in r.history)
    assert r.history[-1]["T"] == pytest.approx(308.4)


def test_simulate_lists_every_change_of_the_imposed_symmetry(tmp_path):
    """Refinement 1 of the default square: 4-fold to ~308.27 K, the whole rod, 2-fold again from ~308.68 K
    (docs/measurements.md, twenty-sixth session): result.json and history.csv say where and what."""
    import csv
    import json

    from twistopt.cli import main

    out = tmp_path / "sym"
    code = main(["simulate", "--set", "mesh.refinement=1", "--set", "model.symmetry=4", "--set", "load.T_end_K=308.8",
                 "--set", "material.elastomer_shear_ratio=1.0", "--set", "output.plot=false", "--out", str(out)])
    assert code == 0
    r = json.loads((out / "result.json").read_text())
    changes = [(c["T_K"], c["symmetry"]) for c in r["symmetry_changes"]]
    assert [g for _, g in changes] == [1, 2] and changes[0][0] == r["symmetry_released_at_K"]
    rows = list(csv.DictReader(open(out / "history.csv")))
    for row in rows:
        T, imposed = float(row["temperature_K"]), int(row["imposed_symmetry"])
        # the state at a release's T is the one left from the saddle (the new symmetry's); the state at a
        # regain's T is the one found to keep it (the old model's record)
        assert imposed == (4 if T < changes[0][0] else 1 if T <= changes[1][0] else 2)
        assert (row["whole_rod_negative_eigenvalues"] == "") == (imposed == 1)


def test_a_ramp_continued_from_a_released_one_still_regains_the_symmetry_asked_for():
    """A ramp run in segments (the stress test's up-and-down paths, the blocked end's second stage)
    goes on from the first segment's end on `with_symmetry(model, result.symmetry)`; with
    asked_symmetry it still regains what the first segment released (the tiny square: 4-fold
    released at ~308.31 K, 2-fold again at ~308.58 K), and reaches the one ramp's state."""
    m4 = _model(4)
    whole = run_ramp(m4, 290.0, 308.8)
    first = run_ramp(m4, 290.0, 308.45)
    assert first.symmetry_changes == [(first.released, 1)] and first.symmetry == 1
    seg = with_symmetry(m4, first.symmetry)
    go_on = dict(x0=first.x_free, twist0=first.history[-1]["twist"])
    plain = run_ramp(seg, 308.45, 308.8, **go_on)
    assert plain.symmetry_changes == [] and plain.symmetry == 1
    asked = run_ramp(seg, 308.45, 308.8, asked_symmetry=4, **go_on)
    [(T_cap, g_cap)] = asked.symmetry_changes
    assert g_cap == 2 and asked.symmetry == 2 and asked.x_free.size == with_symmetry(m4, 2).dofs
    # the regain lies between the one ramp's last asymmetric state and its first 2-fold one: the
    # segment finds it at its first state past the former, and none of its states before the latter
    w_cap = whole.symmetry_changes[-1][0]
    w_before = max(h["T"] for h in whole.history if h["T"] < w_cap)
    assert T_cap > w_before and max(h["T"] for h in asked.history if h["T"] < T_cap) < w_cap
    # the state that regained it is recorded as reached (on the whole rod); any after it on the 2-fold states
    assert [h["imposed_symmetry"] for h in asked.history if h["T"] <= T_cap][-1] == 1
    assert all(h["imposed_symmetry"] == 2 for h in asked.history if h["T"] > T_cap)
    for r in (plain, asked):
        assert r.history[-1]["twist"] == pytest.approx(whole.history[-1]["twist"], rel=1e-6)
    with pytest.raises(ValueError, match="asked_symmetry = 2"):
        run_ramp(m4, 290.0, 291.0, asked_symmetry=2)


def test_the_blocked_ends_held_stage_reports_its_release_and_follows_the_whole_rod():
    """Blocked at 0.02 rad (~296.5 K), the tiny square's held 4-fold state becomes unstable in the
    whole rod at ~308.5 K and is released there into 2-fold states: the result lists that change
    (the held stage's, not only the free stage's) and ends where the unconstrained blocked rod
    does (the same 2-fold state up to a quarter turn: strip moments permuted)."""
    from twistopt.models.full3d import simulate
    out = {}
    for k in (4, 1):
        spec = spec_from_config(load_config(overrides=[f"model.symmetry={k}"]))
        out[k] = simulate(spec, 290.0, 308.6, block_at=0.02, resolution=TINY)
    sym, free = out[4], out[1]
    assert sym["blocked_at"]["T"] < 300.0 and free["symmetry_changes"] == []
    [(T_rel, g)] = sym["symmetry_changes"]
    assert g == 2 and sym["blocked_at"]["T"] < T_rel == sym["symmetry_released_at_K"] < 308.6
    assert "imposed 4-fold symmetry up to T = " in sym["message"]
    h4, h1 = sym["history"][-1], free["history"][-1]
    assert h4["imposed_symmetry"] == 2 and h4["T"] == pytest.approx(308.6) == h1["T"]
    np.testing.assert_allclose(np.sort(h4["strip_moments"]), np.sort(h1["strip_moments"]), rtol=1e-6)
    assert h4["reaction_moment"] == pytest.approx(h1["reaction_moment"], rel=1e-6)
