"""Bilinear quad reference element (fem.quad4): partition of unity, nodal interpolation,
gradients vs finite differences, 2x2 Gauss exactness, and agreement with hex8's bottom face."""
import numpy as np
import pytest

from twistopt.fem import hex8, quad4

RNG = np.random.default_rng(20240607)
POINTS = RNG.uniform(-1.0, 1.0, size=(25, 2))


def test_constants():
    assert quad4.CORNERS.shape == (4, 2) and quad4.GAUSS_POINTS.shape == (4, 2)
    np.testing.assert_array_equal(quad4.CORNERS[0], [-1.0, -1.0])
    # counter-clockwise: positive signed area (shoelace)
    x, y = quad4.CORNERS.T
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) == 4.0
    np.testing.assert_allclose(quad4.GAUSS_POINTS, quad4.CORNERS / np.sqrt(3.0), rtol=0, atol=0)
    assert quad4.GAUSS_WEIGHTS.sum() == 4.0                       # area of [-1, 1]^2
    np.testing.assert_array_equal(quad4.N_GAUSS, quad4.shape_values(quad4.GAUSS_POINTS))
    np.testing.assert_array_equal(quad4.DN_GAUSS, quad4.shape_gradients(quad4.GAUSS_POINTS))


def test_partition_of_unity_and_linear_completeness():
    N = quad4.shape_values(POINTS)
    dN = quad4.shape_gradients(POINTS)
    assert N.shape == (25, 4) and dN.shape == (25, 4, 2)
    np.testing.assert_allclose(N.sum(axis=-1), 1.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(dN.sum(axis=-2), 0.0, rtol=0, atol=1e-15)
    # the corners' coordinates interpolate to the point itself (isoparametric identity)
    np.testing.assert_allclose(N @ quad4.CORNERS, POINTS, rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.einsum("ai,paj->pij", quad4.CORNERS, dN),      # d xi_i / d xi_j
                               np.broadcast_to(np.eye(2), (25, 2, 2)), rtol=0, atol=1e-15)


def test_kronecker_delta_at_corners():
    np.testing.assert_array_equal(quad4.shape_values(quad4.CORNERS), np.eye(4))


def test_batch_shapes_broadcast():
    pts = POINTS.reshape(5, 5, 2)
    assert quad4.shape_values(pts).shape == (5, 5, 4)
    assert quad4.shape_gradients(pts).shape == (5, 5, 4, 2)
    np.testing.assert_array_equal(quad4.shape_values(pts).reshape(25, 4), quad4.shape_values(POINTS))
    assert quad4.shape_values(POINTS[0]).shape == (4,)
    assert quad4.shape_gradients(POINTS[0]).shape == (4, 2)


def test_gradients_match_central_differences():
    h = 1e-6
    dN = quad4.shape_gradients(POINTS)
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        fd = (quad4.shape_values(POINTS + e) - quad4.shape_values(POINTS - e)) / (2.0 * h)
        # N is linear in each variable separately: central differences are exact up to round-off
        np.testing.assert_allclose(dN[..., j], fd, rtol=0, atol=1e-9)


def _integrate(f):
    """2x2 Gauss on [-1, 1]^2 of f(points [q, 2]) -> [q, ...]."""
    return np.tensordot(quad4.GAUSS_WEIGHTS, f(quad4.GAUSS_POINTS), axes=1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gauss_integrates_bilinear_times_bilinear_exactly(seed):
    a, b = np.random.default_rng(seed).normal(size=(2, 4))

    def bilinear(c, p):
        x, y = p[:, 0], p[:, 1]
        return c[0] + c[1] * x + c[2] * y + c[3] * x * y

    got = _integrate(lambda p: bilinear(a, p) * bilinear(b, p))
    # int over [-1,1]^2: 1 -> 4, x^2 and y^2 -> 4/3, x^2 y^2 -> 4/9, every odd monomial -> 0
    exact = 4.0 * a[0] * b[0] + 4.0 / 3.0 * (a[1] * b[1] + a[2] * b[2]) + 4.0 / 9.0 * a[3] * b[3]
    np.testing.assert_allclose(got, exact, rtol=1e-14, atol=1e-14)


def test_gauss_mass_matrix_is_exact():
    # int N_a N_b over the reference square (side 2): (1/9) [[4, 2, 1, 2], ...] (cyclic)
    M = _integrate(lambda p: quad4.shape_values(p)[:, :, None] * quad4.shape_values(p)[:, None, :])
    row = np.array([4.0, 2.0, 1.0, 2.0]) / 9.0
    exact = np.stack([np.roll(row, a) for a in range(4)])
    np.testing.assert_allclose(M, exact, rtol=1e-14, atol=1e-15)


def test_matches_hex8_bottom_face():
    """quad4 is hex8's section: on zeta = -1 hex8's first four shape functions are quad4's."""
    pts3 = np.concatenate([POINTS, -np.ones((25, 1))], axis=1)
    np.testing.assert_array_equal(hex8.CORNERS[:4, :2], quad4.CORNERS)
    np.testing.assert_allclose(hex8.shape_values(pts3)[:, :4], quad4.shape_values(POINTS), rtol=0, atol=1e-15)
    np.testing.assert_allclose(hex8.reference_gradients(pts3)[:, :4, :2], quad4.shape_gradients(POINTS),
                               rtol=0, atol=1e-15)
