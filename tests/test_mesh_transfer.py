"""Mesh sequencing: nodal fields carried between hex meshes of one rod (`mesh.transfer`)."""
import numpy as np
import pytest

from twistopt.mesh.actuator import MeshResolution, build_topology, make_design, node_coordinates
from twistopt.mesh.transfer import locate_in_layers, locate_in_quads, rod_interpolation


def _rod(n, resolution, design):
    topo = build_topology(n, resolution, has_offset=bool(design.offset > 0))
    return topo, np.asarray(node_coordinates(topo, design))


@pytest.mark.parametrize("n, offset, coarse, fine", [
    (4, 0.0, 1, 2),
    (5, 0.1, 1, 2),
    (3, 0.0, MeshResolution(2, 2, 0, 2, 4), MeshResolution(3, 5, 0, 3, 7 + 1)),   # non-nested meshes
])
def test_affine_field_arrives_exactly(n, offset, coarse, fine):
    design = make_design(100e-6, 1.0, 0.5, offset * 100e-6 if offset else 0.0, 1e-3)
    src, Xs = _rod(n, coarse, design)
    dst, Xt = _rod(n, fine, design)
    A = np.array([[0.3, -1.2, 0.5], [2.0, 0.1, -0.4], [0.7, 0.9, 1.1]])
    c = np.array([1e-6, -2e-6, 3e-6])
    interp = rod_interpolation(src, Xs, dst, Xt)
    got = interp.apply(Xs @ A.T + c)
    assert np.max(np.abs(got - (Xt @ A.T + c))) <= 1e-12 * np.max(np.abs(Xt))
    assert np.allclose(interp.weights.sum(axis=1), 1.0, atol=1e-13)
    assert np.all(interp.weights >= -1e-13)
    # a mesh onto itself is the identity
    same = rod_interpolation(src, Xs, src, Xs).apply(Xs)
    assert np.max(np.abs(same - Xs)) <= 1e-12 * np.max(np.abs(Xs))


def test_quadratic_field_error_falls_with_the_source_mesh():
    """Interpolation of a smooth non-affine field: the error at a fixed fine mesh falls as h^2."""
    design = make_design(100e-6, 1.0, 0.5, 0.0, 1e-3)
    dst, Xt = _rod(4, 4, design)
    f = lambda X: np.sin(X[:, 0] / 60e-6) * np.cos(X[:, 1] / 60e-6) + (X[:, 2] / 1e-3) ** 2
    errors = []
    for level in (1, 2):
        src, Xs = _rod(4, level, design)
        errors.append(np.max(np.abs(rod_interpolation(src, Xs, dst, Xt).apply(f(Xs)) - f(Xt))))
    assert errors[1] < 0.5 * errors[0]


def test_point_outside_the_section_is_refused():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    quads = np.array([[0, 1, 2, 3]])
    q, w = locate_in_quads(xy, quads, [[0.25, 0.5]])
    assert q.tolist() == [0] and np.allclose(w @ xy, [0.25, 0.5])
    with pytest.raises(ValueError, match="lies in no quad"):
        locate_in_quads(xy, quads, [[1.5, 0.5]])


def test_layers():
    j, t = locate_in_layers([0.0, 1.0, 3.0], [0.0, 0.5, 1.0, 2.0, 3.0])
    assert j.tolist() == [0, 0, 1, 1, 1] and np.allclose(t, [0, 0.5, 0, 0.5, 1.0])
    with pytest.raises(ValueError, match="leaves the source rod"):
        locate_in_layers([0.0, 1.0], [1.5])
    with pytest.raises(ValueError, match="strictly increasing"):
        locate_in_layers([0.0, 0.0, 1.0], [0.5])


def test_different_sections_are_refused():
    src, Xs = _rod(4, 1, make_design(100e-6, 1.0, 0.5, 0.0, 1e-3))
    dst, Xt = _rod(4, 1, make_design(120e-6, 1.0, 0.5, 0.0, 1e-3))
    with pytest.raises(ValueError, match="lies in no quad"):
        rod_interpolation(src, Xs, dst, Xt)
