"""The actuator mesh against closed-form geometry (GEOMETRY.md) and mesh-validity checks.

References are independent of the mesh code: areas from the n-gon formula and
n b c, hex volumes from a trilinear Jacobian written here in numpy, symmetry
and layout from GEOMETRY.md, derivatives from central finite differences.
"""

import jax
import numpy as np
import pytest
from scipy.spatial import cKDTree

import twistopt  # noqa: F401  (float64)
from twistopt.mesh import (ActuatorDesign, MeshResolution, build_section_topology, build_topology,
                           make_design, mesh_resolution, node_coordinates, section_coordinates)

A, L = 2.0e-4, 1.0e-3


def design(aspect=0.7, fraction=0.6, offset=0.0, edge=A, length=L):
    return make_design(edge, aspect, fraction, offset, length)


# -- independent numpy geometry ----------------------------------------------------------------
_CORNERS = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                     [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], dtype=float)


def hex_jacobian_dets(Xe, pts):
    """det dX/dxi of trilinear hexes Xe [ne, 8, 3] at reference points pts [np, 3] -> [ne, np]."""
    f = 1.0 + pts[:, None, :] * _CORNERS[None]                                # [np, 8, 3]
    dN = np.stack([_CORNERS[None, :, 0] * f[..., 1] * f[..., 2],
                   _CORNERS[None, :, 1] * f[..., 0] * f[..., 2],
                   _CORNERS[None, :, 2] * f[..., 0] * f[..., 1]], axis=-1) / 8.0
    J = np.einsum("paj,eai->epij", dN, Xe)
    return np.linalg.det(J)


def hex_volumes(X, cells):
    g = _CORNERS / np.sqrt(3.0)          # 2x2x2 Gauss: exact for the trilinear det J
    return hex_jacobian_dets(X[cells], g).sum(axis=1)


def quad_areas(xy, quads):
    p = xy[quads]
    return 0.5 * np.sum(p[..., 0] * np.roll(p[..., 1], -1, 1) - np.roll(p[..., 0], -1, 1) * p[..., 1], axis=1)


def core_area(n, a):
    return n * a**2 / (4.0 * np.tan(np.pi / n))


VARIANTS = [  # (n, resolution, topology flags, design kwargs)
    (3, 1, {}, {}),
    (4, 2, {}, {"aspect": 1.0, "fraction": 0.5}),
    (5, MeshResolution(4, 4, 2, 2, 4, interface_ratio=2.5, z_ratio=3.0), {"has_offset": True},
     {"offset": 0.15 * A}),
    (6, 1, {"has_free_face": False}, {"fraction": 1.0}),
    (7, MeshResolution(2, 2, 2, 3, 2), {"has_offset": True, "has_free_face": False},
     {"fraction": 0.8, "offset": 0.2 * A}),
    (8, 1, {"chirality": -1}, {}),
]


@pytest.mark.parametrize("n", range(3, 9))
def test_core_and_strip_areas_match_closed_form(n):
    d = design()
    top = build_topology(n, 1, chirality=1)
    X = np.asarray(node_coordinates(top, d))
    sec = top.section
    area = quad_areas(X[:sec.nnodes, :2], sec.quads)
    b, c = 0.7 * 0.6 * A, 0.6 * A
    assert area[sec.phase == 0].sum() == pytest.approx(core_area(n, A), rel=1e-13)
    assert area[sec.phase == 1].sum() == pytest.approx(n * b * c, rel=1e-13)
    vol = hex_volumes(X, top.cells)
    assert vol[top.phase == 0].sum() == pytest.approx(core_area(n, A) * L, rel=1e-12)
    for k, cells in enumerate(top.strip_cells):
        assert vol[cells].sum() == pytest.approx(b * c * L, rel=1e-12)


@pytest.mark.parametrize("n,res,flags,dkw", VARIANTS)
def test_variant_areas(n, res, flags, dkw):
    top = build_topology(n, res, **flags)
    d = design(**dkw)
    X = np.asarray(node_coordinates(top, d))
    vol = hex_volumes(X, top.cells)
    c = d.strip_fraction * d.edge
    b = d.strip_aspect * c
    assert vol[top.phase == 0].sum() == pytest.approx(core_area(n, A) * L, rel=1e-12)
    assert vol[top.phase == 1].sum() == pytest.approx(n * float(b * c) * L, rel=1e-12)


@pytest.mark.parametrize("n,res,flags,dkw", VARIANTS)
def test_conformity_and_positive_jacobians(n, res, flags, dkw):
    top = build_topology(n, res, **flags)
    d = design(**dkw)
    X = np.asarray(node_coordinates(top, d))
    # distinct nodes
    assert not cKDTree(X).query_pairs(1e-9 * A)
    # positive Jacobian at all 8 corners of every cell
    assert hex_jacobian_dets(X[top.cells], _CORNERS).min() > 0.0
    # every face is shared by at most two cells; faces used once form the outer surface
    faces_local = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
    faces = top.cells[:, faces_local].reshape(-1, 4)
    uniq, inv, counts = np.unique(np.sort(faces, axis=1), axis=0, return_inverse=True, return_counts=True)
    assert counts.max() == 2
    boundary = faces[counts[inv.ravel()] == 1]
    p = X[boundary]                            # planar quads: area = |diagonal cross| / 2
    face_area = 0.5 * np.linalg.norm(np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1]), axis=1)
    c = float(d.strip_fraction * d.edge)
    b = float(d.strip_aspect) * c
    section_area = core_area(n, A) + n * b * c
    # lateral surface of the pinwheel: each face loses c to its strip, which adds c + 2b
    lateral = n * (A + 2.0 * b) * L
    assert face_area.sum() == pytest.approx(lateral + 2.0 * section_area, rel=1e-12)


@pytest.mark.parametrize("n", range(3, 9))
def test_n_fold_rotational_symmetry(n):
    sec = build_section_topology(n, 2)
    xy = np.asarray(section_coordinates(sec, design()))
    th = 2.0 * np.pi / n
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    dist, _ = cKDTree(xy).query(xy @ R.T)
    assert dist.max() < 1e-12 * A
    # strip k is mapped onto strip k+1
    cen = xy[sec.quads].mean(axis=1)
    for k in range(n):
        ck = cen[sec.strip_index == k] @ R.T
        dist, _ = cKDTree(cen[sec.strip_index == (k + 1) % n]).query(ck)
        assert dist.max() < 1e-12 * A
    # no mirror plane: the reflected section is not congruent (up to rotation) to itself
    mirrored = xy * np.array([-1.0, 1.0])
    best = min(cKDTree(xy).query(mirrored @ np.array([[np.cos(p), -np.sin(p)], [np.sin(p), np.cos(p)]]).T)[0].max()
               for p in np.linspace(0, 2 * np.pi, 4 * n, endpoint=False))
    assert best > 1e-3 * A


def test_square_layout_of_geometry_md():
    a, b, c = A, 0.7 * 0.6 * A, 0.6 * A
    sec = build_section_topology(4, 2)
    xy = np.asarray(section_coordinates(sec, design()))
    core_nodes = np.unique(sec.quads[sec.phase == 0])
    assert np.abs(xy[core_nodes]).max() == pytest.approx(a / 2, rel=1e-14)
    area = quad_areas(xy, sec.quads)
    for k in range(4):
        th = -k * np.pi / 2            # rotate strip k back by k*90 deg onto E1
        R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        pts = xy[np.unique(sec.quads[sec.strip_index == k])] @ R.T
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        np.testing.assert_allclose(lo, [a / 2, a / 2 - c], atol=1e-14 * a)
        np.testing.assert_allclose(hi, [a / 2 + b, a / 2], atol=1e-14 * a)
        assert area[sec.strip_index == k].sum() == pytest.approx(b * c, rel=1e-13)


def test_mirror_mesh_is_the_reflection():
    d = design(offset=0.1 * A)
    plus = build_topology(5, 1, has_offset=True)
    minus = build_topology(5, 1, has_offset=True, chirality=-1)
    Xp, Xm = np.asarray(node_coordinates(plus, d)), np.asarray(node_coordinates(minus, d))
    np.testing.assert_allclose(Xm, Xp * np.array([-1.0, 1.0, 1.0]), atol=1e-15 * A)
    assert {frozenset(c) for c in minus.cells.tolist()} == {frozenset(c) for c in plus.cells.tolist()}
    assert hex_jacobian_dets(Xm[minus.cells], _CORNERS).min() > 0.0
    np.testing.assert_array_equal(minus.phase, plus.phase)


def test_extrusion_of_the_section_and_node_sets():
    res = MeshResolution(2, 2, 2, 2, 6, z_ratio=4.0, z_free_ratio=2.5)
    top = build_topology(4, res)
    sec = build_section_topology(4, res)
    assert top.section == sec and hash(top.section) == hash(sec)
    d = design()
    X = np.asarray(node_coordinates(top, d))
    xy = np.asarray(section_coordinates(sec, d))
    for j in range(top.nz + 1):
        np.testing.assert_array_equal(X[top.layer_nodes(j), :2], xy)
    np.testing.assert_allclose(X[top.clamped, 2], 0.0, atol=0)
    np.testing.assert_allclose(X[top.free_end, 2], L, rtol=1e-15)
    np.testing.assert_allclose(X[top.mid_section, 2], L / 2, rtol=1e-15)
    dz = np.diff(top.z_fraction)
    assert dz[: top.nz // 2].max() / dz[: top.nz // 2].min() == pytest.approx(4.0, rel=1e-12)
    assert np.all(np.diff(dz[: top.nz // 2]) > 0)         # finest at the clamp
    upper = dz[top.nz // 2:]
    assert upper.max() / upper.min() == pytest.approx(2.5, rel=1e-12)
    assert np.all(np.diff(upper) < 0)                       # finest at the free face
    np.testing.assert_array_equal(top.cells[:sec.ncells, :4], sec.quads)
    np.testing.assert_array_equal(top.cells[:, 4:], top.cells[:, :4] + sec.nnodes)
    assert top.layer.max() == top.nz - 1 and np.all(np.bincount(top.layer) == sec.ncells)
    assert sum(len(c) for c in top.strip_cells) == np.count_nonzero(top.phase == 1)


def test_no_free_face_variant_shares_vertex_nodes():
    sec = build_section_topology(4, 1, has_free_face=False)
    xy = np.asarray(section_coordinates(sec, design(fraction=1.0)))
    # strip k starts at vertex V_k where strip k-1 ends: one node, shared by 2 strips and the core
    shared = set(sec.strip_loops[0].tolist()) & set(sec.strip_loops[3].tolist())
    assert len(shared) == 1
    v = xy[shared.pop()]
    np.testing.assert_allclose(np.abs(v), [A / 2, A / 2], rtol=1e-14)


def test_coordinates_jit_and_jacobian_matches_central_differences():
    top = build_topology(3, MeshResolution(2, 2, 2, 2, 2, interface_ratio=2.0), has_offset=True)
    d0 = design(offset=0.1 * A)
    traces = []

    @jax.jit
    def f(d):
        traces.append(1)
        return node_coordinates(top, d)

    np.testing.assert_allclose(f(d0), node_coordinates(top, d0), rtol=0, atol=1e-15 * A)
    f(d0._replace(edge=d0.edge * 1.1))
    assert len(traces) == 1                       # a design change does not recompile
    J = jax.jacfwd(f)(d0)
    for name in ActuatorDesign._fields:
        v = float(getattr(d0, name))
        eps = 1e-6 * v
        up = np.asarray(f(d0._replace(**{name: v + eps})))
        dn = np.asarray(f(d0._replace(**{name: v - eps})))
        fd = (up - dn) / (2 * eps)
        # coordinates are smooth (linear in a, b, c, offset, L): central FD is exact to round-off
        np.testing.assert_allclose(np.asarray(getattr(J, name)), fd, rtol=0, atol=1e-8 * A / v)


def test_scale_invariance():
    top = build_topology(6, 1, has_offset=True)
    d = design(offset=0.05 * A)
    s = 3.7
    ds = d._replace(edge=d.edge * s, offset=d.offset * s, length=d.length * s)
    np.testing.assert_allclose(node_coordinates(top, ds), s * node_coordinates(top, d), rtol=0, atol=1e-14 * s * A)   # round-off relative to the size


def test_topology_is_hashable_static_key():
    a, b = build_topology(4, 1), build_topology(4, 1)
    assert a == b and hash(a) == hash(b)
    assert a != build_topology(4, 1, chirality=-1) and a != build_topology(4, 2)
    g = jax.jit(lambda t, d: node_coordinates(t, d).sum(), static_argnums=0)
    assert float(g(a, design())) == pytest.approx(float(g(b, design())))


def test_mesh_resolution_table():
    for lv in (1, 2, 3):
        r = mesh_resolution(lv)
        assert (r.m_free, r.m_strip, r.m_thick, r.nz) == (2 * lv, 2 * lv, 2 * lv, 10 * lv)
        ro = mesh_resolution(lv, has_offset=True)
        assert ro.m_free == ro.m_strip + ro.m_gap          # block corners at P_k
    t1, t2 = build_topology(4, 1), build_topology(4, 2)
    assert t2.ncells == 8 * t1.ncells                       # every direction refined x2


BAD_DESIGNS = [
    dict(edge=0.0), dict(edge=-1e-4), dict(edge=float("nan")), dict(strip_aspect=0.0),
    dict(strip_aspect=float("inf")), dict(strip_fraction=0.0), dict(strip_fraction=1.2),
    dict(length=0.0), dict(offset=-1e-6), dict(offset=0.6 * A),       # offset + c > a
]


@pytest.mark.parametrize("bad", BAD_DESIGNS)
def test_bad_design_raises_valueerror_naming_parameter(bad):
    kw = dict(edge=A, strip_aspect=1.0, strip_fraction=0.5, offset=0.0, length=L) | bad
    name = next(iter(bad))
    with pytest.raises(ValueError, match=name):
        make_design(**kw)


@pytest.mark.parametrize("args,kwargs,match", [
    ((2, 1), {}, "n = 2"), ((9, 1), {}, "n = 9"), ((4.5, 1), {}, "n = 4.5"),
    ((4, 1), {"chirality": 0}, "chirality"),
    ((4, 0), {}, "level"),
    ((4, MeshResolution(2, 2, 2, 2, 5)), {}, "nz"),
    ((4, MeshResolution(1, 2, 2, 2, 4)), {}, "even"),
    ((4, MeshResolution(2, 2, 2, 0, 4)), {}, "m_thick"),
    ((4, MeshResolution(2, 2, 2, 2, 4, interface_ratio=0.5)), {}, "interface_ratio"),
    ((4, MeshResolution(2, 2, 2, 2, 4, z_free_ratio=0.9)), {}, "z_free_ratio"),
])
def test_bad_topology_raises_valueerror(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        build_topology(*args, **kwargs)


def test_design_must_match_topology_variant():
    with pytest.raises(ValueError, match="offset"):
        node_coordinates(build_topology(4, 1), design(offset=0.1 * A))
    with pytest.raises(ValueError, match="offset"):
        node_coordinates(build_topology(4, 1, has_offset=True), design(offset=0.0))
    with pytest.raises(ValueError, match="strip_fraction"):
        node_coordinates(build_topology(4, 1), design(fraction=1.0))
    with pytest.raises(ValueError, match="strip_fraction"):
        node_coordinates(build_topology(4, 1, has_free_face=False), design(fraction=0.5))


def test_axial_layers_follow_the_length():
    # layers of a/(2 l) for any L/a; L = 5a keeps the table's nz = 10 l
    for lv in (1, 2):
        assert mesh_resolution(lv, length_ratio=5.0).nz == 10 * lv
        assert mesh_resolution(lv, length_ratio=10.0).nz == 20 * lv
        assert mesh_resolution(lv, length_ratio=50.0).nz == 100 * lv
    assert mesh_resolution(1, length_ratio=0.2).nz == 4             # node layers at L/4, L/2, 3L/4
    # ... so that a short rod (L = a) on the default mesh can report its mid-length twist rate
    from twistopt.models.observables import twist_rate
    nz = mesh_resolution(1, length_ratio=1.0).nz
    z = np.linspace(0.0, 2e-4, nz + 1)
    assert float(twist_rate(3.0 * z, z)) == pytest.approx(3.0, rel=1e-12)
    # a finite-difference step in L or a must not change the topology at the default L/a = 5
    assert mesh_resolution(1, length_ratio=5.0 * (1 + 1e-6)).nz == mesh_resolution(1, length_ratio=5.0 * (1 - 1e-6)).nz
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="length_ratio"):
            mesh_resolution(1, length_ratio=bad)


def test_axial_refinement_multiplies_only_the_layer_count():
    base = mesh_resolution(2, length_ratio=5.0)
    fine = mesh_resolution(2, length_ratio=5.0, axial=3)
    assert fine.nz == 3 * base.nz
    assert fine._replace(nz=base.nz) == base
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="axial"):
            mesh_resolution(1, axial=bad)


def test_axial_refinement_reaches_the_3d_mesh_from_the_config():
    from twistopt.config import load_config
    from twistopt.models.full3d import actuator_topology, spec_from_config

    nz = [actuator_topology(spec_from_config(load_config(None, ["mesh.refinement=1", f"mesh.axial_refinement={k}"]))).nz
          for k in (1, 2)]
    assert nz[1] == 2 * nz[0]


def test_grading_reaches_the_3d_mesh_and_the_reduced_section_from_the_config():
    from twistopt.config import load_config
    from twistopt.models.full3d import actuator_topology, section_topology, spec_from_config

    for offset in ("0", "20"):
        spec = spec_from_config(load_config(None, ["mesh.refinement=2", "mesh.grading=3",
                                                   f"geometry.offset_um={offset}"]))
        top, sec = actuator_topology(spec), section_topology(spec)
        assert top.resolution.interface_ratio == sec.resolution.interface_ratio == 3.0
        assert top.section == sec                          # L/a = 5: the same counts, nz included
        assert sec.has_offset == (offset != "0")


def test_design_section_grading_reaches_the_optimiser_and_the_sweep():
    """design.section_grading grades the design layer's section as mesh.grading grades simulate's
    (the same counts and ratio as full3d.section_topology of an equal config)."""
    from twistopt.config import load_config
    from twistopt.design.objectives import ReducedEvaluator, design_section
    from twistopt.design.space import DesignSpace
    from twistopt.models.full3d import section_topology, spec_from_config

    cfg = load_config(None, ["design.section_refinement=2", "design.section_grading=3"])
    sec = design_section(4, cfg.design.section_refinement, cfg.design.section_grading)
    same = section_topology(spec_from_config(load_config(None, ["mesh.refinement=2", "mesh.grading=3"])))
    assert sec.resolution.interface_ratio == 3.0
    assert np.array_equal(sec.weights, same.weights) and np.array_equal(sec.quads, same.quads)
    space = DesignSpace(strip_aspect=(0.5, 1.5), strip_fraction=(0.3, 0.6), length_ratio=(3.0, 8.0), core_area=4e-8)
    ev = ReducedEvaluator(4, space, refinement=2, grading=3.0)
    assert ev.am.topology.resolution.interface_ratio == 3.0
    assert ReducedEvaluator(4, space, refinement=2).am.topology.resolution.interface_ratio == 1.0


def test_power_grading_reaches_the_meshes_and_refines_the_corners_like_h_squared():
    """mesh.grading_power / design.section_grading_power: the 3-D mesh, the reduced section and the
    design section get the power map; along the strip's bonded face the corner element is
    a c (1/m)**2 / 2 long at every level (level l: m = 2 l elements), the middle one the longest."""
    from twistopt.config import ConfigError, load_config
    from twistopt.design.objectives import design_section
    from twistopt.models.full3d import actuator_topology, section_topology, spec_from_config

    for level in (2, 3):
        spec = spec_from_config(load_config(None, [f"mesh.refinement={level}", "mesh.grading_power=2"]))
        top, sec = actuator_topology(spec), section_topology(spec)
        assert top.section == sec and sec.resolution.interface_power == 2.0
        cfg = load_config(None, [f"design.section_refinement={level}", "design.section_grading_power=2"])
        dsec = design_section(4, level, cfg.design.section_grading, grading_power=cfg.design.section_grading_power)
        assert np.array_equal(dsec.weights, sec.weights)
        xy = np.asarray(section_coordinates(sec, design(aspect=1.0, fraction=0.5)))
        m = 2 * level
        face = xy[np.r_[sec.core_loop, sec.core_loop[:1]][:2 * m + 1]]
        h = np.linalg.norm(np.diff(face, axis=0), axis=1)
        strip = h[m:]                                           # P_0 -> S_0, length c = a/2
        np.testing.assert_allclose(strip[[0, -1]], 0.5 * A * 0.5 * (2.0 / m) ** 2, rtol=1e-12)
        assert strip.argmax() in (m // 2 - 1, m // 2)
    for bad in (["mesh.grading=3", "mesh.grading_power=2"],
                ["design.section_grading=2", "design.section_grading_power=1.5"]):
        with pytest.raises(ConfigError, match="choose one grading"):
            load_config(None, bad)
    with pytest.raises(ValueError, match="choose one section grading"):
        build_section_topology(4, MeshResolution(4, 4, 2, 2, 4, interface_ratio=2.0, interface_power=2.0))


@pytest.mark.parametrize("has_offset", [False, True])
def test_face_grading_is_finest_at_every_strip_corner(has_offset):
    """Along face 0 (V_0 -> P_0 -> S_0 [-> V_1]) the element edges shrink towards each strip
    corner by the interface ratio: P_0 and S_0 always, V_0 too when strip n-1 ends there (no gap);
    a gap is finest at S_0 and coarse at the plain gel corner V_1."""
    r, off = 3.0, (0.1 * A if has_offset else 0.0)
    res = MeshResolution(4, 4, 4 if has_offset else 2, 2, 4, interface_ratio=r)
    sec = build_section_topology(4, res, has_offset=has_offset)
    xy = np.asarray(section_coordinates(sec, design(aspect=1.0, fraction=0.5, offset=off)))
    m_face = 4 + 4 + (4 if has_offset else 0)
    face = xy[np.r_[sec.core_loop, sec.core_loop[:1]][:m_face + 1]]
    h = np.linalg.norm(np.diff(face, axis=0), axis=1)
    free, strip, gap = h[:4], h[4:8], h[8:]
    np.testing.assert_allclose(strip.max() / strip.min(), r, rtol=1e-12)
    np.testing.assert_allclose(strip[[0, -1]], strip.min(), rtol=1e-12)      # P_0 and S_0
    assert free[-1] == pytest.approx(free.min(), rel=1e-12)                  # at P_0
    np.testing.assert_allclose(free.max() / free.min(), r, rtol=1e-12)
    if has_offset:
        assert free[0] == pytest.approx(free.max(), rel=1e-12)              # V_0: a plain gel corner
        assert gap[0] == pytest.approx(gap.min(), rel=1e-12) and gap[-1] == pytest.approx(gap.max(), rel=1e-12)
        np.testing.assert_allclose(gap.max() / gap.min(), r, rtol=1e-12)
    else:
        assert free[0] == pytest.approx(free.min(), rel=1e-12)              # V_0 = S_3: strip 3's corner
    np.testing.assert_allclose(h.sum(), A, rtol=1e-12)                      # the whole face, once
