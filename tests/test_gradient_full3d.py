"""Implicit gradients of the 3-D model (final twist, twist rate, strip moment) with respect to
the design (a, b/c, c/a, offset, L) and the material (mu_e/NkT, Nv, f, pKa), against central
finite differences of independent Newton re-solves (float64, relative error <= 1e-4).

Tiny mesh, ramp 290 -> 300 K: the clamp breaks the mirror symmetry, so the twist is smooth
and non-zero there (no bifurcation)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import twistopt  # noqa: F401
from twistopt.config import load_config
from twistopt.mesh.actuator import MeshResolution
from twistopt.models import full3d_gradient as G
from twistopt.models.full3d import build_full3d, spec_from_config

TINY = MeshResolution(m_free=2, m_strip=2, m_gap=2, m_thick=2, nz=4)
T_END = 300.0


@pytest.fixture(scope="module")
def run():
    # offset > 0 so that the mesh has a gap and the offset derivative exists
    spec = spec_from_config(load_config(overrides=["geometry.offset_um=20"]))
    model = build_full3d(spec, resolution=TINY)
    out = G.ramp_sensitivities(model, 290.0, T_END, step=5.0, max_step=5.0, rtol=1e-11)
    return model, out


def _central(model, u, d0, m0, which, i, h):
    vec = d0 if which == "d" else m0
    vals = []
    for s in (1.0, -1.0):
        e = np.zeros(vec.size)
        e[i] = s * h
        d, m = (d0 + e, m0) if which == "d" else (d0, m0 + e)
        x = G.equilibrium(model, T_END, u, rtol=1e-12)((jnp.asarray(d), jnp.asarray(m)))
        o = G.observables(model, x, G._split(u, model.system.partition)[1], jnp.asarray(d), jnp.asarray(m), T_END)
        vals.append({k: float(v) for k, v in o.items()})
    return {k: (vals[0][k] - vals[1][k]) / (2 * h) for k in G.OBSERVABLES}


def _fd(model, u, d0, m0, which, i, rel=1e-3):
    """Richardson-extrapolated central differences (steps h and h/2, h = rel |v_i|): the O(h^2)
    truncation cancels and the step stays large against the re-solves' round-off.  With one
    central difference at h = 1e-4 |v_i| that round-off reached 2e-4 of d(strip moment)/df
    at pH 2, where f moves the moment by only ~6e-6 of itself per unit relative change."""
    v = abs(float((d0 if which == "d" else m0)[i]))
    D1, D2 = (_central(model, u, d0, m0, which, i, h) for h in (rel * v, 0.5 * rel * v))
    return {k: (4.0 * D2[k] - D1[k]) / 3.0 for k in G.OBSERVABLES}


def test_values_match_the_ramp_observables(run):
    model, out = run
    fin, last = out["final"], out["ramp"].history[-1]
    assert fin.T == pytest.approx(T_END)
    assert abs(last["twist"]) > 1e-3
    for k in G.OBSERVABLES:
        assert fin.values[k] == pytest.approx(last[k], rel=1e-10, abs=0), k
    # the twist grows monotonically here: the maximum is the final state
    assert out["maximum"].values["twist"] == pytest.approx(fin.values["twist"], rel=1e-12)


@pytest.mark.parametrize("which, names", [("d", G.DESIGN_NAMES), ("m", G.MATERIAL_NAMES)])
def test_gradients_match_central_differences(run, which, names):
    model, out = run
    fin = out["final"]
    d0, m0 = np.asarray(G.design_vector(model.spec)), np.asarray(G.material_vector(model.spec))
    for i, name in enumerate(names):
        fd = _fd(model, out["ramp"].u, d0, m0, which, i)
        for k in G.OBSERVABLES:
            g = (fin.design if which == "d" else fin.material)[k][i]
            assert abs(g - fd[k]) <= 1e-4 * abs(fd[k]) and fd[k] != 0.0, (name, k, g, fd[k])


def test_jax_grad_through_custom_vjp_equilibrium(run):
    model, out = run
    u = out["ramp"].u
    u_p = G._split(u, model.system.partition)[1]
    x_of = G.equilibrium(model, T_END, u, rtol=1e-12)

    def user(d, m):   # any user function of the equilibrium state
        x = x_of((d, m))
        o = G.observables(model, x, u_p, d, m, T_END)
        return o["twist"] + 1e9 * o["strip_moment"]

    gd, gm = jax.grad(user, argnums=(0, 1))(G.design_vector(model.spec), G.material_vector(model.spec))
    fin = out["final"]
    np.testing.assert_allclose(np.asarray(gd), fin.design["twist"] + 1e9 * fin.design["strip_moment"], rtol=1e-8)
    np.testing.assert_allclose(np.asarray(gm), fin.material["twist"] + 1e9 * fin.material["strip_moment"],
                               rtol=1e-8)


def test_config_units():
    s = G.Sensitivity({}, {"twist": np.array([1.0, 2.0, 3.0, 4.0, 5.0])}, {}, 300.0, 0.0, {})
    g = G.gradient_in_config_units(s, has_offset=False)
    assert g == dict(edge_um=1e-6, strip_aspect=2.0, strip_fraction=3.0, offset_um=None, length_mm=5e-3)


def test_scale_invariance_of_the_gradient(run):
    """GEOMETRY.md: theta is invariant under (a, offset, L) -> s (a, offset, L), so its gradient
    is orthogonal to that direction (Euler): a dtheta/da + offset dtheta/doff + L dtheta/dL = 0;
    the moment scales as s^3: the same sum for M is 3 M."""
    model, out = run
    fin = out["final"]
    d = np.asarray(G.design_vector(model.spec))
    idx = [0, 3, 4]
    gt = fin.design["twist"]
    assert abs(sum(d[i] * gt[i] for i in idx)) <= 1e-7 * sum(abs(d[i] * gt[i]) for i in idx)
    gm = fin.design["strip_moment"]
    assert sum(d[i] * gm[i] for i in idx) == pytest.approx(3.0 * fin.values["strip_moment"], rel=1e-7)
