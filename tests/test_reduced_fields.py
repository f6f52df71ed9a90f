"""The reduced model's uniform state swept into a 3-D field (models.reduced_fields).

References: the closed-form rotation about z for the twist kinematics; R' = R K^ and r' = R v by
central differences for a helix; the 3-D model's own observables (layer rotations) on the swept
mesh; the helix radius of the centroid line fitted to the swept points, against the reduced
model's `centreline_radius`."""
import json

import jax
import meshio
import numpy as np
import pytest

import twistopt
from twistopt.mesh import actuator
from twistopt.models import observables as obs
from twistopt.models import reduced as R
from twistopt.models import reduced_fields as rf


def test_rod_map_is_the_twist_rotation_and_solves_the_helix_equations():
    Z = np.linspace(0.0, 1e-3, 7)
    Rm, r = rf.rod_map([0.0, 0.0, 3e3], [0.0, 0.0, 0.9], Z)
    c, s = np.cos(3e3 * Z), np.sin(3e3 * Z)
    assert np.allclose(Rm[:, 0, 0], c, atol=1e-13) and np.allclose(Rm[:, 1, 0], s, atol=1e-13)
    assert np.allclose(r, np.c_[0 * Z, 0 * Z, 0.9 * Z], atol=1e-16)
    K, v = np.array([400.0, -250.0, 3e3]), np.array([0.01, -0.02, 0.9])
    h = 1e-7
    Rm, r = rf.rod_map(K, v, [5e-4 - h, 5e-4, 5e-4 + h])
    Kx = np.array([[0, -K[2], K[1]], [K[2], 0, -K[0]], [-K[1], K[0], 0]])
    assert np.allclose((Rm[2] - Rm[0]) / (2 * h), Rm[1] @ Kx, rtol=0, atol=1e-6 * np.abs(Rm[1] @ Kx).max())
    assert np.allclose((r[2] - r[0]) / (2 * h), Rm[1] @ v, rtol=0, atol=1e-6)
    assert np.allclose(Rm[1] @ Rm[1].T, np.eye(3), atol=1e-13)


@pytest.fixture(scope="module")
def twisted_square():
    am = R.make_reduced_model(actuator.build_section_topology(4, 1))
    d = actuator.make_design(200e-6, length=1e-3)
    states = {}
    res = R.solve_ramp(am, d, temperatures=np.array([290.0, 300.0, 320.0]),
                       on_state=lambda T, x, q: states.__setitem__(T, (np.array(x), q)))
    return am, d, res, states


def test_the_ramp_reports_every_recorded_state(twisted_square):
    am, d, res, states = twisted_square
    assert sorted(states) == [290.0, 300.0, 320.0]
    assert np.array_equal(states[320.0][0], res.x)


def test_a_swept_twisted_state_turns_each_layer_by_tau_z(twisted_square):
    am, d, res, states = twisted_square
    x, q = states[320.0]
    tau, lam = float(res.tau[-1]), float(res.lambda_z[-1])
    assert abs(tau) * 200e-6 > 0.1                                   # twisted
    X, y, cells, phase = rf.state_fields(am, x, q, 1e-3)
    nsec = am.topology.nnodes
    layers = X.shape[0] // nsec - 1
    assert layers == 10 and cells.shape == (layers * am.topology.ncells, 8)   # the 3-D mesh's a/2 layers
    Z = X[::nsec, 2]
    rot = np.asarray(obs.unwrap_angles(obs.layer_rotations(X, y, nsec)))
    assert np.allclose(rot - rot[0], tau * Z, rtol=0, atol=1e-12)
    assert np.allclose(y[nsec * np.arange(layers + 1), 2] - y[0, 2], lam * Z, rtol=0, atol=1e-15)
    u0 = y[:nsec] - X[:nsec]
    assert np.allclose(u0, np.asarray(R.observe(am, x, q).u), rtol=0, atol=1e-18)
    from twistopt.mesh.export import actuator_fields
    _, cd = actuator_fields(X, y, cells, phase)
    J = cd["J"].reshape(layers, -1)
    assert np.all(J > 0) and np.allclose(J, J[0], rtol=1e-11)      # the same state in every layer


def test_the_swept_helix_has_the_reported_centreline_radius():
    import jax.numpy as jnp

    from twistopt.models import reduced_section as rs

    am = R.make_reduced_model(actuator.build_section_topology(3, 1), R.Settings(kinematics="helical"))
    d = actuator.make_design(200e-6, length=1e-3)
    keep = {}
    res = R.solve_ramp(am, d, temperatures=np.arange(290.0, 320.5, 1.0),
                       on_state=lambda T, x, q: keep.__setitem__("last", (np.array(x), q)))
    x, q = keep["last"]
    radius = float(res.centreline_radius[-1])
    assert radius > 0.5 * 200e-6                                    # the triangle winds about its axis
    P, K, v = R.rod_state(am, x, q)
    X, y, cells, _ = rf.swept_mesh(am.topology, np.asarray(q.X), P, K, v, 2e-3, 64)
    # the section's area centroid, by the section's Gauss rule, is one fixed combination of the nodes
    _, dA = rs.quad_geometry(jnp.asarray(q.X), jnp.asarray(am.topology.quads))
    w = np.zeros(am.topology.nnodes)
    np.add.at(w, np.asarray(am.topology.quads), np.einsum("eq,qa->ea", np.asarray(dA), rs._N_GAUSS))
    w /= w.sum()
    nsec = am.topology.nnodes
    c = np.einsum("i,jia->ja", w, y.reshape(-1, nsec, 3))          # [layers + 1, 3]
    k = K / np.linalg.norm(K)                                       # the helix axis (R K = K)
    e1 = np.cross(k, [1.0, 0.0, 0.0]); e1 /= np.linalg.norm(e1)
    e2 = np.cross(k, e1)
    pts = np.c_[c @ e1, c @ e2]
    # least-squares circle: |p|^2 = 2 p.c0 + (r^2 - |c0|^2)
    A = np.c_[2 * pts, np.ones(len(pts))]
    sol = np.linalg.lstsq(A, (pts ** 2).sum(1), rcond=None)[0]
    fitted = np.sqrt(sol[2] + sol[:2] @ sol[:2])
    assert fitted == pytest.approx(radius, rel=1e-8)
    assert np.allclose(np.hypot(*(pts - sol[:2]).T), fitted, rtol=1e-8)


def test_reduced_simulate_writes_fields(tmp_path):
    from twistopt.cli import main

    code = main(["simulate", "--set", "model.kind=reduced", "--set", "mesh.refinement=1", "--set", "load.T_end_K=294",
                 "--set", "output.fields=true", "--set", "output.plot=false", "--out", str(tmp_path)])
    assert code == 0
    result = json.loads((tmp_path / "result.json").read_text())
    final = meshio.read(tmp_path / "final.vtu")
    assert final.points.max(axis=0)[2] == pytest.approx(1e-3)
    assert np.all(final.cell_data["J"][0] > 0)
    u = final.point_data["displacement"]
    lam = result["axial_stretch"][-1]
    top = np.isclose(final.points[:, 2], 1e-3)
    assert np.allclose(u[top, 2] - u[np.isclose(final.points[:, 2], 0.0), 2], (lam - 1.0) * 1e-3, atol=1e-15)
    with meshio.xdmf.TimeSeriesReader(str(tmp_path / "fields.xdmf")) as reader:
        reader.read_points_cells()
        assert reader.num_steps == len(result["temperature_K"])


def test_full3d_simulate_writes_fields(tmp_path):
    """The 3-D simulate's fields come from the same writer: the series has one step per recorded
    state, its last step is final.vtu, and final.vtu's free end is turned by the reported twist."""
    from twistopt.cli import main

    code = main(["simulate", "--set", "mesh.refinement=1", "--set", "load.T_end_K=296", "--set", "output.fields=true", "--set", "output.plot=false",
                 "--out", str(tmp_path)])
    assert code == 0
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["software"]["jax"] == jax.__version__ and result["software"]["twistopt"] == twistopt.__version__
    final = meshio.read(tmp_path / "final.vtu")
    with meshio.xdmf.TimeSeriesReader(str(tmp_path / "fields.xdmf")) as reader:
        points, _ = reader.read_points_cells()
        assert reader.num_steps == len(result["temperature_K"])
        t, point_data, _ = reader.read_data(reader.num_steps - 1)
    assert t == pytest.approx(result["temperature_K"][-1])
    assert np.array_equal(final.point_data["displacement"], point_data["displacement"])
    X, u = final.points, final.point_data["displacement"]
    L = X[:, 2].max()
    assert np.all(u[np.isclose(X[:, 2], 0.0)] == 0.0)                 # the clamped end
    # the free end's rotation about the section centre (area-free least squares on its nodes;
    # the reported twist fits the face by area, so compare loosely, and its sign exactly)
    top = np.isclose(X[:, 2], L)
    p, q = X[top, :2] - X[top, :2].mean(0), (X + u)[top, :2] - (X + u)[top, :2].mean(0)
    angle = np.arctan2(np.sum(p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]), np.sum(p * q))
    twist = result["twist_rad"][-1]
    assert abs(twist) > 1e-3 and np.sign(angle) == np.sign(twist)
    assert angle == pytest.approx(twist, rel=0.1)
    assert np.all(final.cell_data["J"][0] > 0)


def test_reduced_ramp_from_another_start_walks_there_first(tmp_path):
    """A reduced ramp that starts away from the stress-free reference is walked there first,
    unrecorded (as the 3-D model does): its states are the full ramp's at the same temperatures;
    a cooling ramp's series runs in increasing time T_start - T and leaves ordinary files only."""
    import os

    from twistopt.cli import main

    def run(name, *sets):
        out = tmp_path / name
        args = ["simulate", "--out", str(out)]
        for s in ("model.kind=reduced", "mesh.refinement=1", "output.plot=false", *sets):
            args += ["--set", s]
        assert main(args) == 0
        return out, json.loads((out / "result.json").read_text())

    _, full = run("full", "load.T_end_K=300")
    _, late = run("late", "load.T_start_K=296", "load.T_end_K=300")
    assert late["temperature_K"] == full["temperature_K"][6:]
    assert np.allclose(late["axial_stretch"], full["axial_stretch"][6:], rtol=1e-12, atol=0)
    assert late["message"].startswith("walked from the reference 290 K to T_start = 296 K")
    out, cool = run("cool", "load.T_start_K=300", "load.T_end_K=297", "output.fields=true")
    assert cool["temperature_K"] == [300.0, 299.0, 298.0, 297.0]
    # the same equilibria reached from the other side: equal to the Newton tolerance
    assert np.allclose(cool["axial_stretch"], full["axial_stretch"][10:6:-1], rtol=1e-10, atol=0)
    with meshio.xdmf.TimeSeriesReader(str(out / "fields.xdmf")) as reader:
        reader.read_points_cells()
        times = [reader.read_data(k)[0] for k in range(reader.num_steps)]
    assert times == pytest.approx([0.0, 1.0, 2.0, 3.0])
    mask = os.umask(0)
    os.umask(mask)
    assert sorted(p.name for p in out.iterdir()) == ["fields.xdmf", "final.vtu", "history.csv", "result.json"]
    assert all((p.stat().st_mode & 0o777) == (0o666 & ~mask) for p in out.iterdir())


def test_a_failing_field_writer_leaves_no_partial_series(tmp_path, monkeypatch):
    from twistopt.cli import main
    from twistopt.mesh import export

    calls = []

    def failing(*args, **kw):
        calls.append(1)
        if len(calls) == 3:
            raise ValueError("disk full (test)")
        return real(*args, **kw)

    real = export.actuator_fields
    monkeypatch.setattr(export, "actuator_fields", failing)
    code = main(["simulate", "--set", "model.kind=reduced", "--set", "mesh.refinement=1", "--set", "load.T_end_K=295", "--set", "output.fields=true",
                 "--set", "output.plot=false", "--out", str(tmp_path)])
    assert code != 0 and len(calls) == 3
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".") or p.suffix in (".xdmf", ".vtu")]
