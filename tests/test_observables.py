"""Observables against closed forms and an independent Procrustes (scipy)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.linalg import orthogonal_procrustes

import twistopt  # noqa: F401
from twistopt.mesh import build_topology, make_design, node_coordinates
from twistopt.mesh.blocks import BlockBuilder, graded_spacing
from twistopt.mesh.actuator import build_section_topology, mesh_resolution, section_coordinates
from twistopt.models.observables import (end_rotation, layer_rotations, max_hencky, polygon_penetration,
                                         section_node_areas, section_volume_ratio, strip_interpenetration,
                                         twist_rate, unwrap, unwrap_angles, volume_ratio, wrap_angle)

A, L = 2.0e-4, 1.0e-3


def rot(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def rod():
    top = build_topology(4, 1)
    return top, np.asarray(node_coordinates(top, make_design(A, 1.0, 0.5, 0.0, L)))


def test_wrap_angle_range():
    x = np.array([-3 * np.pi, -np.pi, -1.0, 0.0, np.pi, 2.5 * np.pi, 11.0])
    w = np.asarray(wrap_angle(x))
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(x), atol=1e-14)
    np.testing.assert_allclose(np.sin(w), np.sin(x), atol=1e-14)


def test_rigid_rotation_recovered_up_to_10_rad_with_unwrapping(rod):
    top, X = rod
    end = X[top.free_end]
    thetas = np.linspace(0.0, 10.5, 43)                # steps of 0.25 rad along a load path
    shift = np.array([3e-5, -1e-5, 2e-4])
    wrapped, running = [], 0.0
    for th in thetas:
        w = float(end_rotation(end, end @ rot(th).T + shift))
        assert -np.pi < w <= np.pi
        wrapped.append(w)
        running = float(unwrap(running, w))
        assert running == pytest.approx(th, abs=1e-12)
    np.testing.assert_allclose(unwrap_angles(np.array(wrapped)), thetas, atol=1e-12)
    # the plain atan2 value is wrong past pi: unwrapping is what makes it right
    assert np.max(np.abs(np.array(wrapped) - thetas)) > 6.0


def test_procrustes_on_noisy_rotation_matches_scipy():
    rng = np.random.default_rng(1)
    P = rng.uniform(-1e-4, 1e-4, size=(60, 3))
    for th in (0.3, -2.0, 3.1):
        Q = P @ rot(th).T + 2e-6 * rng.standard_normal(P.shape) + np.array([1e-5, 2e-5, 0.0])
        Pc = P[:, :2] - P[:, :2].mean(0)
        Qc = Q[:, :2] - Q[:, :2].mean(0)
        R, _ = orthogonal_procrustes(Pc, Qc)             # Qc ~ Pc @ R, R = Rot(theta)^T
        ref = np.arctan2(R[0, 1], R[0, 0])
        assert float(end_rotation(P, Q)) == pytest.approx(ref, abs=1e-12)
        assert abs(float(end_rotation(P, Q)) - th) < 0.05  # and close to the true one


def test_end_rotation_gradient_matches_central_differences(rod):
    top, X = rod
    end = X[top.free_end]
    rng = np.random.default_rng(2)
    x = end @ rot(0.7).T + 1e-6 * rng.standard_normal(end.shape)
    g = np.asarray(jax.grad(lambda y: end_rotation(end, y))(jnp.asarray(x)))
    eps = 1e-9
    for i, j in [(0, 0), (3, 1), (17, 0), (len(end) - 1, 1)]:
        e = np.zeros_like(x)
        e[i, j] = eps
        fd = (float(end_rotation(end, x + e)) - float(end_rotation(end, x - e))) / (2 * eps)
        assert g[i, j] == pytest.approx(fd, rel=1e-6, abs=1e-6 * np.abs(g).max())
    assert np.allclose(g[:, 2], 0.0)


def test_section_node_areas_integrate_bilinear_fields_exactly():
    """int N_i dA on a distorted quad mesh: the weights sum to the shoelace area, and because
    x = sum N_i x_i on bilinear quads, sum w_i x_i is the exact first moment (shoelace centroid)."""
    b = BlockBuilder(4)
    c = [b.control(i) for i in range(4)]
    t1, t2 = graded_spacing(3, 2.0), graded_spacing(4, 1.5, "both")
    bottom, top = b.segment(c[0], c[1], t1), b.segment(c[3], c[2], t1)
    left, right = b.segment(c[0], c[3], t2), b.segment(c[1], c[2], t2)
    b.block((bottom, t1), (top, t1), (left, t2), (right, t2), tag=0)
    W, quads, _ = b.result()
    corners = np.array([[0.0, 0.0], [3.0, 0.4], [2.6, 2.2], [-0.5, 1.7]])
    xy = W @ corners
    w = np.asarray(section_node_areas(xy, quads))
    x0, y0 = corners[:, 0], corners[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    cross = x0 * y1 - x1 * y0
    area = 0.5 * cross.sum()
    centroid = np.array([((x0 + x1) * cross).sum(), ((y0 + y1) * cross).sum()]) / (6 * area)
    assert np.all(w > 0)
    assert w.sum() == pytest.approx(area, rel=1e-13)
    np.testing.assert_allclose(w @ xy / w.sum(), centroid, rtol=1e-12)
    np.testing.assert_allclose(section_node_areas(xy, quads[:, ::-1]), w, rtol=1e-13)   # orientation-free


def test_area_weighted_end_rotation_converges_to_the_face_fit_at_rate_two():
    """The best-fit rotation of a non-rigid field y = Rot(phi(r)) X, phi = 0.3 (r/R)^2, on the
    paper's section: the face's fit atan2(int r^2 sin phi dA, int r^2 cos phi dA) (the section is
    exactly straight-sided, so 6x6 Gauss of the exact field on a level-8 mesh gives it), against
    the nodal fits on two mesh families.  Tributary-area weights converge at rate 2 on both; equal
    node weights converge at rate ~1 on uniform meshes (and towards another value on graded ones)."""
    design = make_design(A, 1.0, 0.5, 0.0, L)
    phi0, R = 0.3, A / np.sqrt(2.0)

    def deformed(xy):
        ph = phi0 * (xy ** 2).sum(1) / R ** 2
        return np.stack([np.cos(ph) * xy[:, 0] - np.sin(ph) * xy[:, 1],
                         np.sin(ph) * xy[:, 0] + np.cos(ph) * xy[:, 1]], 1)

    sec = build_section_topology(4, 8)
    P = np.asarray(section_coordinates(sec, design))[sec.quads]
    g, gw = np.polynomial.legendre.leggauss(6)
    num = den = 0.0
    for xi, wx in zip(g, gw):
        for eta, wy in zip(g, gw):
            N = 0.25 * np.array([(1 - xi) * (1 - eta), (1 + xi) * (1 - eta), (1 + xi) * (1 + eta), (1 - xi) * (1 + eta)])
            dN = 0.25 * np.array([[-(1 - eta), -(1 - xi)], [1 - eta, -(1 + xi)], [1 + eta, 1 + xi], [-(1 + eta), 1 - xi]])
            pt, J = np.einsum("a,qai->qi", N, P), np.einsum("qai,aj->qij", P, dN)
            dA = np.abs(np.linalg.det(J)) * wx * wy
            r2 = (pt ** 2).sum(1)
            num, den = num + np.sum(dA * r2 * np.sin(phi0 * r2 / R ** 2)), den + np.sum(dA * r2 * np.cos(phi0 * r2 / R ** 2))
    exact = np.arctan2(num, den)

    def errors(power, weighted):
        out = []
        for level in (2, 3):
            s = build_section_topology(4, mesh_resolution(level, interface_power=power))
            xy = np.asarray(section_coordinates(s, design))
            w = section_node_areas(xy, s.quads) if weighted else None
            out.append(abs(float(end_rotation(xy, deformed(xy), w)) - exact) / exact)
        return out, np.log(out[0] / out[1]) / np.log(1.5)

    for power in (1.0, 2.0):
        (e2, e3), rate = errors(power, True)
        assert 1.8 < rate < 2.2 and e3 < 0.02
    (e2, e3), rate = errors(1.0, False)
    assert rate < 1.3 and e3 > 0.05


def test_twist_rate_of_prescribed_twist(rod):
    top, X = rod
    tau = 11.0 / L                                     # 11 rad over the rod: far past 2 pi
    z = X[[top.layer_nodes(j)[0] for j in range(top.nz + 1)], 2]
    theta_mid = tau * z
    x = np.concatenate([X[top.layer_nodes(j)] @ rot(theta_mid[j]).T for j in range(top.nz + 1)])
    x[:, 2] *= 0.9                                     # axial shortening does not matter
    angles = np.asarray(layer_rotations(X, x, top.nsec))
    assert np.all(np.abs(angles) <= np.pi)
    assert float(twist_rate(angles, z)) == pytest.approx(tau, rel=1e-12)
    # end effects outside the middle region do not change the slope
    inside = (z > (0.2 - 1e-9) * L) & (z < (0.8 + 1e-9) * L)   # closed middle region
    bent = np.where(inside, theta_mid, theta_mid + 0.4 * np.sin(z / L))
    assert float(twist_rate(wrap_angle(bent), z, middle=(0.2, 0.8))) == pytest.approx(tau, rel=1e-12)
    with pytest.raises(ValueError, match="middle"):
        twist_rate(angles, z, middle=(0.5, 0.51))


def test_volume_ratio_of_homogeneous_deformation(rod):
    top, X = rod
    F = np.array([[0.8, 0.1, 0.0], [-0.05, 0.85, 0.2], [0.0, 0.1, 1.1]])
    x = X @ F.T
    assert float(volume_ratio(X, x, top.cells)) == pytest.approx(np.linalg.det(F), rel=1e-13)
    assert float(volume_ratio(X, x, top.cells, top.phase == 0)) == pytest.approx(np.linalg.det(F), rel=1e-13)


def test_section_volume_ratio_matches_closed_form_with_warping():
    """p = (alpha X, beta Y, kappa X Y) on [0,1]x[0,2]: det F = alpha beta lambda
    + kappa tau (beta^2 Y^2 - alpha^2 X^2); its mean is the closed form below."""
    b = BlockBuilder(4)
    c = [b.control(i) for i in range(4)]
    t1, t2 = graded_spacing(3, 2.0), graded_spacing(4, 1.5, "both")
    b.block((b.segment(c[0], c[1], t1), t1), (b.segment(c[3], c[2], t1), t1),
            (b.segment(c[0], c[3], t2), t2), (b.segment(c[1], c[2], t2), t2), tag=0)
    W, quads, _ = b.result()
    X = W @ np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0], [0.0, 2.0]])
    al, be, ka, tau, lam = 0.9, 1.2, 0.7, 2.3, 1.05
    p = np.stack([al * X[:, 0], be * X[:, 1], ka * X[:, 0] * X[:, 1]], axis=1)
    expected = al * be * lam + ka * tau * (be**2 * 8.0 / 3.0 - al**2 * 2.0 / 3.0) / 2.0
    assert float(section_volume_ratio(X, p, quads, tau, lam)) == pytest.approx(expected, rel=1e-13)


def test_max_hencky():
    F = np.stack([np.diag([0.5, 1.0, 1.5]), rot(0.4) @ np.diag([1.2, 0.9, 1.0])])
    assert float(max_hencky(F)) == pytest.approx(np.log(2.0), rel=1e-13)
    with pytest.raises(ValueError, match="singular"):
        max_hencky(np.zeros((3, 3)))


def _square(x0, y0, s, m=4):
    t = np.linspace(0, 1, m, endpoint=False)
    return np.concatenate([np.stack([x0 + s * t, np.full(m, y0)], 1), np.stack([np.full(m, x0 + s), y0 + s * t], 1),
                           np.stack([x0 + s - s * t, np.full(m, y0 + s)], 1), np.stack([np.full(m, x0), y0 + s - s * t], 1)])


def test_polygon_penetration_overlapping_vs_separated():
    a, b = _square(0.0, 0.0, 1.0), _square(0.9, 0.25, 0.5)        # b overlaps a by 0.1 in x
    d = polygon_penetration([a, b], [a, b])
    assert d[1, 0] == pytest.approx(0.1, abs=1e-14)             # b's left edge vertices inside a
    assert d[0, 1] == pytest.approx(0.1, abs=1e-14)             # a's right edge vertices inside b
    far = _square(1.2, 0.25, 0.5)
    assert np.all(polygon_penetration([a, far], [a, far]) == 0.0)
    touching = _square(1.0, 0.25, 0.5)                          # shared edge: depth 0, not reported
    assert polygon_penetration([a, touching], [a, touching]).max() < 1e-15


def test_strip_interpenetration_on_the_rod(rod):
    top, X = rod
    sec = top.section
    rest = strip_interpenetration(X, sec.strip_loops, top.nsec, sec.core_loop, tol=1e-12 * A)
    assert rest.pairs == () and rest.max_depth < 1e-12 * A
    # push strip 0's free outer corner region (not its bonded nodes) into strip 1, in the free-end layer
    x = X.copy()
    j = top.nz
    bonded = set(sec.core_loop.tolist())
    outer = np.array([i for i in sec.strip_loops[0] if i not in bonded]) + j * top.nsec
    # strip 0: x in [a/2, a], y in [0, a/2]; strip 1: x in [-a/2, 0], y in [a/2, a]
    x[outer, :2] = np.array([-0.1 * A, 0.95 * A])               # collapse them to a point inside strip 1
    rep = strip_interpenetration(x, sec.strip_loops, top.nsec, sec.core_loop, tol=1e-12 * A)
    assert {(l, p, q) for l, p, q, _ in rep.pairs} >= {(j, 0, 1)}
    assert all(l == j for l, *_ in rep.pairs)
    depth01 = max(dd for l, p, q, dd in rep.pairs if (p, q) == (0, 1))
    assert depth01 == pytest.approx(0.05 * A, rel=1e-12)        # distance to strip 1's outer face y = a
