"""meshio export: round trips through meshio.read, atomicity, and the Hencky strain."""
import meshio
import numpy as np
import pytest
from scipy.linalg import logm
from scipy.spatial.transform import Rotation

import twistopt  # noqa: F401
from twistopt.mesh import build_topology, make_design, node_coordinates
from twistopt.mesh.export import (XdmfSeriesWriter, actuator_fields, cell_deformation_gradient,
                                  hencky_principal, hencky_strain, write_vtu, write_xdmf_series)

A, L = 2.0e-4, 1.0e-3


@pytest.fixture(scope="module")
def rod():
    top = build_topology(4, 1)
    X = np.asarray(node_coordinates(top, make_design(A, 1.0, 0.5, 0.0, L)))
    return top, X


def _homogeneous(X, F):
    return X @ F.T


def test_hencky_strain_matches_matrix_logarithm():
    rng = np.random.default_rng(0)
    F = np.eye(3) + 0.4 * rng.standard_normal((5, 3, 3))
    F[np.linalg.det(F) < 0, :, 0] *= -1                # keep det F > 0
    E = np.asarray(hencky_strain(F))
    for Fi, Ei in zip(F, E):
        np.testing.assert_allclose(Ei, 0.5 * np.real(logm(Fi.T @ Fi)), atol=1e-12)
    # rotation invariance of the material strain: F -> R F leaves it unchanged
    R = Rotation.from_rotvec([0.3, -1.2, 2.0]).as_matrix()
    np.testing.assert_allclose(hencky_strain(R @ F), E, atol=1e-12)
    # principal values of a stretch are log stretches
    lam = np.array([0.5, 1.0, 2.5])
    np.testing.assert_allclose(hencky_principal(R @ np.diag(lam)), np.log(np.sort(lam)), atol=1e-14)


def test_hencky_rejects_singular_f():
    with pytest.raises(ValueError, match="singular"):
        hencky_strain(np.diag([1.0, 0.0, 1.0]))


def test_cell_deformation_gradient_is_exact_for_homogeneous_maps(rod):
    top, X = rod
    F = np.array([[1.1, 0.2, -0.1], [0.05, 0.9, 0.3], [0.0, -0.2, 1.3]])
    Fc = np.asarray(cell_deformation_gradient(X, _homogeneous(X, F), top.cells))
    np.testing.assert_allclose(Fc, np.broadcast_to(F, Fc.shape), atol=1e-12)


def test_vtu_round_trip(rod, tmp_path):
    top, X = rod
    F = np.diag([0.8, 0.8, 1.1])
    x = _homogeneous(X, F)
    point_data, cell_data = actuator_fields(X, x, top.cells, top.phase)
    path = write_vtu(tmp_path / "rod.vtu", X, top.cells, point_data, cell_data)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rod.vtu"]      # no temp file left
    m = meshio.read(path)
    assert m.points.shape == (top.nnodes, 3)
    assert len(m.cells) == 1 and m.cells[0].type == "hexahedron"
    np.testing.assert_array_equal(m.cells[0].data, top.cells)
    np.testing.assert_allclose(m.points, X, rtol=1e-15)
    np.testing.assert_allclose(m.point_data["displacement"], x - X, rtol=1e-15)
    np.testing.assert_array_equal(m.cell_data["phase"][0], top.phase)
    np.testing.assert_allclose(m.cell_data["J"][0], np.linalg.det(F), rtol=1e-12)
    E = np.diag(np.log([0.8, 0.8, 1.1])).ravel()
    np.testing.assert_allclose(m.cell_data["hencky"][0], np.broadcast_to(E, (top.ncells, 9)), atol=1e-12)
    np.testing.assert_allclose(m.cell_data["hencky_max_principal"][0], np.log(1.1), rtol=1e-12)


def test_vtu_quads_and_tensor_reshape(rod, tmp_path):
    top, X = rod
    sec = top.section
    xy = X[:sec.nnodes, :2]
    tens = np.tile(np.eye(3), (sec.ncells, 1, 1))
    m = meshio.read(write_vtu(tmp_path / "sec.vtu", xy, sec.quads, cell_data={"T": tens, "phase": sec.phase}))
    assert m.cells[0].type == "quad" and m.points.shape == (sec.nnodes, 3)
    np.testing.assert_allclose(m.points[:, 2], 0.0)
    np.testing.assert_allclose(m.cell_data["T"][0], tens.reshape(-1, 9))


@pytest.mark.parametrize("kw,match", [
    (dict(point_data={"u": np.zeros((3, 3))}), "point_data 'u'"),
    (dict(cell_data={"J": np.full(320, np.nan)}), "NaN"),
])
def test_vtu_rejects_bad_fields_and_leaves_nothing(rod, tmp_path, kw, match):
    top, X = rod
    with pytest.raises(ValueError, match=match):
        write_vtu(tmp_path / "bad.vtu", X, top.cells, **kw)
    assert list(tmp_path.iterdir()) == []


def test_xdmf_temperature_series_round_trip(rod, tmp_path):
    top, X = rod
    temps = [290.0, 300.0, 310.0]
    frames = []
    for i, T in enumerate(temps):
        x = _homogeneous(X, np.diag([1 - 0.05 * i, 1 - 0.05 * i, 1.0]))
        frames.append(actuator_fields(X, x, top.cells, top.phase))
    path = write_xdmf_series(tmp_path / "ramp.xdmf", X, top.cells, temps,
                             [f[0] for f in frames], [f[1] for f in frames])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ramp.xdmf"]
    with meshio.xdmf.TimeSeriesReader(path) as reader:
        points, cells = reader.read_points_cells()
        assert points.shape == (top.nnodes, 3)
        np.testing.assert_array_equal(cells[0].data, top.cells)
        assert reader.num_steps == len(temps)
        for k in range(reader.num_steps):
            t, pd, cd = reader.read_data(k)
            assert t == temps[k]
            np.testing.assert_allclose(pd["displacement"], frames[k][0]["displacement"], rtol=1e-15, atol=0)
            np.testing.assert_allclose(cd["J"][0], (1 - 0.05 * k) ** 2, rtol=1e-12)
            np.testing.assert_array_equal(cd["phase"][0], top.phase)


def test_xdmf_series_is_atomic_on_error(rod, tmp_path):
    top, X = rod
    with pytest.raises(RuntimeError):
        with XdmfSeriesWriter(tmp_path / "ramp.xdmf", X, top.cells) as w:
            w.write(290.0, {"u": np.zeros_like(X)})
            raise RuntimeError("solver failed")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="strictly increasing"):
        with XdmfSeriesWriter(tmp_path / "ramp.xdmf", X, top.cells) as w:
            w.write(300.0)
            w.write(300.0)
    assert list(tmp_path.iterdir()) == []


def test_bad_mesh_arrays_raise(tmp_path):
    with pytest.raises(ValueError, match="cells"):
        write_vtu(tmp_path / "x.vtu", np.zeros((4, 3)), np.array([[0, 1, 2, 7]]))
    with pytest.raises(ValueError, match="X"):
        write_vtu(tmp_path / "x.vtu", np.zeros((4, 4)), np.array([[0, 1, 2, 3]]))
