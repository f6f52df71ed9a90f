"""FE core: patch test, rigid-motion invariance, tangent vs FD, residual vs scikit-fem."""
import numpy as np
import pytest
import jax
import jax.numpy as jnp

import twistopt  # noqa: F401
from twistopt.fem import DofPartition, ElementGroup, build_system, check_elements
from twistopt.fem.kinematics import det3
from twistopt.models.cube import box_mesh, neo_hookean
from twistopt.solve import analyse, newton

MAT_NH = {"mu": 1.0, "lam": 10.0}
MAT_INC = {"mu": 1.0, "kappa": 50.0}


def w_iso(F, mat):
    return 0.5 * mat["mu"] * (det3(F) ** (-2.0 / 3.0) * jnp.sum(F * F) - 3.0)


def u_vol(theta, mat):
    return 0.5 * mat["kappa"] * (theta - 1.0) ** 2 + 0.1 * mat["kappa"] * (theta - 1.0) ** 3


def group(conn, form):
    if form == "pointwise":
        return ElementGroup(conn, form, neo_hookean), MAT_NH
    return ElementGroup(conn, form, w_iso, u_vol), MAT_INC


def distorted_block(n=3, amp=0.12, seed=0):
    """Unit-cube mesh with interior nodes moved randomly (boundary nodes stay on their faces)."""
    X, conn = box_mesh(n, n, n)
    rng = np.random.default_rng(seed)
    interior = np.all((X > 1e-9) & (X < 1 - 1e-9), axis=1)
    X = X.copy()
    X[interior] += amp / n * rng.uniform(-1, 1, size=(interior.sum(), 3))
    check_elements(X, conn)
    return X, conn, interior


F0 = np.array([[1.10, 0.05, -0.03], [0.02, 0.95, 0.04], [-0.01, 0.03, 1.05]])


@pytest.mark.parametrize("form", ["pointwise", "mean_dilatation"])
def test_patch_homogeneous_deformation(form):
    X, conn, interior = distorted_block()
    mask = np.repeat(~interior[:, None], 3, axis=1)
    part = DofPartition(mask)
    g, mat = group(conn, form)
    s = build_system([g], part, X)
    u_exact = X @ (F0 - np.eye(3)).T
    u_p = jnp.asarray(u_exact.ravel()[part.prescribed])
    Xj, mats = jnp.asarray(X), (mat,)
    # exact interior force: zero at the exact state
    r = np.asarray(s.residual(u_exact.ravel()[part.free], u_p, Xj, mats))
    scale = np.abs(np.asarray(s.full_residual(jnp.asarray(u_exact), Xj, mats))).max()
    assert np.abs(r).max() <= 1e-12 * scale
    # and Newton from zero reproduces the homogeneous field in the interior
    solver = analyse(s.ff.indptr, s.ff.indices, "scipy")
    res = newton(lambda x: s.energy(x, u_p, Xj, mats),
                 lambda x: s.residual_and_tangent(x, u_p, Xj, mats), solver,
                 np.zeros(part.n_free), rtol=1e-13)
    assert res.converged, res.message
    np.testing.assert_allclose(res.x, u_exact.ravel()[part.free], atol=1e-12)
    # the reaction on face x = 1 is the exact traction P N times its area (= 1)
    P = np.asarray(jax.grad(g.energy)(jnp.asarray(F0), mat)) if form == "pointwise" else \
        np.asarray(jax.grad(lambda F: w_iso(F, mat) + u_vol(det3(F), mat))(jnp.asarray(F0)))
    rf = np.asarray(s.full_residual(jnp.asarray(u_exact), Xj, mats))
    face = np.isclose(X[:, 0], 1.0)
    np.testing.assert_allclose(rf[face].sum(axis=0), P[:, 0], rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("form", ["pointwise", "mean_dilatation"])
def test_rigid_motion_invariance(form):
    X, conn, _ = distorted_block(2, seed=1)
    mask = np.zeros(X.shape, bool)
    mask[0] = True
    part = DofPartition(mask)
    g, mat = group(conn, form)
    s = build_system([g], part, X)
    rng = np.random.default_rng(2)
    u = 0.05 * rng.standard_normal(X.shape)
    R = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    c = rng.standard_normal(3)
    u2 = (X + u) @ R.T + c - X                     # x' = R x + c
    Xj, mats = jnp.asarray(X), (mat,)
    E1 = float(s.energy(jnp.asarray(u.ravel()[part.free]), jnp.asarray(u.ravel()[part.prescribed]), Xj, mats))
    E2 = float(s.energy(jnp.asarray(u2.ravel()[part.free]), jnp.asarray(u2.ravel()[part.prescribed]), Xj, mats))
    assert abs(E1) > 1e-3
    assert abs(E2 - E1) <= 1e-13 * abs(E1)
    r1 = np.asarray(s.full_residual(jnp.asarray(u), Xj, mats))
    r2 = np.asarray(s.full_residual(jnp.asarray(u2), Xj, mats))
    np.testing.assert_allclose(r2, r1 @ R.T, atol=1e-13 * np.abs(r1).max())
    np.testing.assert_allclose(r1.sum(axis=0), 0.0, atol=1e-13 * np.abs(r1).max())  # equilibrium of a free body


def upper_to_dense(indptr, indices, data, n):
    A = np.zeros((n, n))
    rows = np.repeat(np.arange(n), np.diff(indptr))
    A[rows, indices] = data
    return A + np.triu(A, 1).T


@pytest.mark.parametrize("form", ["pointwise", "mean_dilatation"])
def test_tangent_matches_central_fd_of_residual(form):
    X, conn, _ = distorted_block(2, seed=3)
    mask = np.zeros(X.shape, bool)
    mask[np.isclose(X[:, 2], 0.0)] = True
    mask[np.isclose(X[:, 2], 1.0), 0] = True          # some prescribed, some free on a face
    part = DofPartition(mask)
    g, mat = group(conn, form)
    s = build_system([g], part, X)
    rng = np.random.default_rng(4)
    u = 0.08 * rng.standard_normal(X.shape)
    Xj, mats = jnp.asarray(X), (mat,)
    u_f, u_p = u.ravel()[part.free], jnp.asarray(u.ravel()[part.prescribed])
    kff, kfp = map(np.asarray, s.tangent_blocks(jnp.asarray(u_f), u_p, Xj, mats))
    K = upper_to_dense(s.ff.indptr, s.ff.indices, kff, part.n_free)
    h = 1e-6
    n = part.n_free
    E = np.eye(n)
    fd = np.stack([(np.asarray(s.residual(u_f + h * E[j], u_p, Xj, mats))
                    - np.asarray(s.residual(u_f - h * E[j], u_p, Xj, mats))) / (2 * h)
                   for j in range(n)], axis=1)
    np.testing.assert_allclose(K, fd, rtol=0, atol=1e-7 * np.abs(K).max())
    # K_fp against FD of r_f in the prescribed values
    Kfp = np.zeros((n, part.n_prescribed))
    rows = np.repeat(np.arange(n), np.diff(s.fp.indptr))
    Kfp[rows, s.fp.indices] = kfp
    for j in range(0, part.n_prescribed, 5):
        d = np.zeros(part.n_prescribed)
        d[j] = h
        col = (np.asarray(s.residual(u_f, u_p + d, Xj, mats))
               - np.asarray(s.residual(u_f, u_p - d, Xj, mats))) / (2 * h)
        np.testing.assert_allclose(Kfp[:, j], col, atol=1e-7 * np.abs(K).max())


def test_residual_matches_scikit_fem():
    skfem = pytest.importorskip("skfem")
    from skfem.helpers import ddot, det, grad, inv, transpose
    m = skfem.MeshHex.init_tensor(*(np.linspace(0, 1, 3),) * 3)
    p = m.p.copy()
    interior = np.all((p > 1e-9) & (p < 1 - 1e-9), axis=0)
    rng = np.random.default_rng(5)
    p[:, interior] += 0.05 * rng.uniform(-1, 1, size=(3, interior.sum()))
    m = skfem.MeshHex(p, m.t)
    # skfem's hex numbering -> VTK order (see skfem.MeshHex1 docstring)
    conn = m.t.T[:, [0, 3, 6, 2, 1, 5, 7, 4]]
    X = m.p.T
    basis = skfem.Basis(m, skfem.ElementVector(skfem.ElementHex1()), intorder=3)
    assert basis.X.shape[-1] == 8                  # 2x2x2 Gauss, as in hex8
    u = 0.05 * rng.standard_normal(X.shape)
    mu, lam = MAT_NH["mu"], MAT_NH["lam"]
    nd = basis.nodal_dofs                          # [3, nnodes]
    U = np.zeros(basis.N)
    U[nd.T.ravel()] = u.ravel()

    @skfem.LinearForm
    def piola(v, w):
        F = grad(w["u"])
        F = F + np.eye(3)[:, :, None, None]
        J = det(F)
        FinvT = transpose(inv(F))
        P = mu * (F - FinvT) + lam * np.log(J) * FinvT
        return ddot(P, grad(v))

    r_sk = piola.assemble(basis, u=basis.interpolate(U))[nd.T]  # [nnodes, 3]
    mask = np.zeros(X.shape, bool)
    mask[0] = True
    part = DofPartition(mask)
    s = build_system([ElementGroup(conn, "pointwise", neo_hookean)], part, X)
    r = np.asarray(s.full_residual(jnp.asarray(u), jnp.asarray(X), (MAT_NH,)))
    np.testing.assert_allclose(r, r_sk, rtol=0, atol=1e-10 * np.abs(r_sk).max())


def test_bad_input_raises_valueerror():
    X, conn = box_mesh(1, 1, 1)
    with pytest.raises(ValueError, match="formulation"):
        ElementGroup(conn, "bbar", neo_hookean)
    with pytest.raises(ValueError, match="volumetric"):
        ElementGroup(conn, "mean_dilatation", w_iso)
    with pytest.raises(ValueError, match="conn"):
        ElementGroup(conn[:, :4], "pointwise", neo_hookean)
    bad = conn[:, [1, 0, 3, 2, 5, 4, 7, 6]]        # mirrored: inverted element
    with pytest.raises(ValueError, match="inverted"):
        check_elements(X, bad)
    with pytest.raises(ValueError, match="mask"):
        DofPartition(np.ones((8, 3), bool))
    part = DofPartition(np.zeros((8, 3), bool))
    with pytest.raises(ValueError, match="inverted"):
        build_system([ElementGroup(bad, "pointwise", neo_hookean)], part, X)


def test_new_values_do_not_recompile():
    X, conn, _ = distorted_block(2, seed=6)
    mask = np.zeros(X.shape, bool)
    mask[np.isclose(X[:, 2], 0.0)] = True
    part = DofPartition(mask)
    s = build_system([ElementGroup(conn, "pointwise", neo_hookean)], part, X)
    for k in range(3):   # new displacements, coordinates and moduli: same compiled code
        mats = ({"mu": jnp.float64(1.0 + k), "lam": jnp.float64(3.0 * k + 1.0)},)
        s.residual_and_tangent(jnp.full(part.n_free, 0.01 * k), jnp.zeros(part.n_prescribed),
                               jnp.asarray(X) * (1.0 + 0.1 * k), mats)
    counts = s.compiled_counts()
    assert counts["residual_and_tangent"] == 1, counts
    assert max(counts.values()) == 1, counts


def _neo_hookean_terms(F, mat):
    """`neo_hookean`'s (P, TangentTerms): P = mu F + h C, h = (lam ln J - mu)/J, cc = dh/dJ."""
    from twistopt.tensor import TangentTerms, cofactor3
    J = det3(F)
    h = (mat["lam"] * jnp.log(J) - mat["mu"]) / J
    cc = (mat["lam"] + mat["mu"] - mat["lam"] * jnp.log(J)) / J**2
    return mat["mu"] * F + h * cofactor3(F), TangentTerms(ii=mat["mu"], cc=cc, h=h)


@pytest.mark.parametrize("form", ["pointwise", "mean_dilatation"])
def test_structured_tangent_terms_match_autodiff_assembly(form):
    """A group that gives its tangent as TangentTerms (no [3,3,3,3] array; the cf term in the
    elastomer's) assembles the same residual and tangent as jax.grad / jax.hessian of its
    energy, on a distorted block at a large random deformation."""
    from twistopt.materials import elastomer as el
    X, conn, _ = distorted_block(3, seed=5)
    part = DofPartition(np.isclose(X[:, 2], 0.0)[:, None] & np.ones((1, 3), bool))
    if form == "pointwise":
        plain, mat = ElementGroup(conn, form, neo_hookean), MAT_NH
        terms = ElementGroup(conn, form, neo_hookean, stress_and_tangent_terms=_neo_hookean_terms)
    else:
        mat = {"mu": 1.3, "kappa": 50.0}
        iso = lambda F, m: el.isochoric_energy(F, m["mu"])  # noqa: E731
        plain = ElementGroup(conn, form, iso, u_vol)
        terms = ElementGroup(conn, form, iso, u_vol,
                             stress_and_tangent_terms=lambda F, m: el.isochoric_stress_and_tangent_terms(F, m["mu"]))
    rng = np.random.default_rng(6)
    u = 0.04 * rng.standard_normal(X.shape)          # ~12 % of an element: large, not inverted
    Xj = jnp.asarray(X)
    u_f, u_p = jnp.asarray(u.ravel()[part.free]), jnp.asarray(u.ravel()[part.prescribed])
    s0, s1 = build_system([plain], part, X), build_system([terms], part, X)
    r0, k0 = map(np.asarray, s0.residual_and_tangent(u_f, u_p, Xj, (mat,)))
    r1, k1 = map(np.asarray, s1.residual_and_tangent(u_f, u_p, Xj, (mat,)))
    g = np.asarray(s1.energy_gradient(u_f, u_p, Xj, (mat,)))          # jax.grad of the energy
    for s in (s0, s1):                                                # the stress-pass residual
        np.testing.assert_allclose(np.asarray(s.residual(u_f, u_p, Xj, (mat,))), g, rtol=0,
                                   atol=1e-12 * np.abs(g).max())
    np.testing.assert_allclose(r0, g, rtol=0, atol=1e-12 * np.abs(g).max())
    assert np.all(np.isfinite(k0)) and np.abs(k0).max() > 0
    np.testing.assert_allclose(r1, r0, rtol=0, atol=1e-12 * np.abs(r0).max())
    np.testing.assert_allclose(k1, k0, rtol=0, atol=1e-12 * np.abs(k0).max())


@pytest.mark.parametrize("with_cf", [False, True])
def test_structured_contraction_equals_general_contraction(with_cf):
    """`_contract_terms` equals `_contract` of the written-out tangent, including points with
    det F < 0 (the identity behind its h term holds for any invertible F)."""
    from twistopt.fem.kernels import _contract, _contract_terms
    from twistopt.tensor import TangentTerms, tangent_from_terms
    rng = np.random.default_rng(7)
    ne, nq = 5, 8
    dNdX = jnp.asarray(rng.normal(size=(ne, nq, 8, 3)))
    dV = jnp.asarray(rng.uniform(0.5, 1.0, size=(ne, nq)))
    F = np.eye(3) + 0.4 * rng.normal(size=(ne, nq, 3, 3))
    F[0, 0] = np.diag([1.0, 1.0, -0.7])
    F = jnp.asarray(F)
    ii, cc, h, cf = (jnp.asarray(rng.normal(size=(ne, nq))) for _ in range(4))
    t = TangentTerms(ii, cc, h, cf if with_cf else None)
    A = jax.vmap(jax.vmap(tangent_from_terms))(F, t)
    ref = np.asarray(_contract(dNdX, dV, A)).reshape(ne, 24, 24)
    got = np.asarray(_contract_terms(dNdX, dV, F, t))
    assert np.min(np.asarray(det3(F))) < 0
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13 * np.abs(ref).max())


@pytest.mark.parametrize("chunk", [2048, 5])
def test_split_and_fused_assembly_agree(chunk):
    """Above FUSED_MAX_ELEMENTS the assembling methods run as separately compiled parts, each
    group's pass over chunks of at most CHUNK_ELEMENTS elements: the same numbers as the
    one-executable form (forced here on a small two-group mesh; chunk 5 splits its groups of 13
    and 14 elements into padded chunks of 5), each pass compiled once."""
    X, conn, _ = distorted_block(3, seed=8)
    part = DofPartition(np.isclose(X[:, 2], 0.0)[:, None] & np.ones((1, 3), bool))
    half = conn.shape[0] // 2
    groups = [ElementGroup(conn[:half], "pointwise", neo_hookean, stress_and_tangent_terms=_neo_hookean_terms),
              ElementGroup(conn[half:], "mean_dilatation", w_iso, u_vol)]
    mats = (MAT_NH, MAT_INC)
    rng = np.random.default_rng(9)
    u = 0.03 * rng.standard_normal(X.shape)
    u_f, u_p, Xj = jnp.asarray(u.ravel()[part.free]), jnp.asarray(u.ravel()[part.prescribed]), jnp.asarray(X)
    fused = build_system(groups, part, X)
    split = build_system(groups, part, X, fused_max_elements=0, chunk_elements=chunk)
    for name in ("residual", "residual_and_tangent", "tangent", "tangent_blocks", "element_matrices"):
        a = jax.tree_util.tree_leaves(getattr(fused, name)(u_f, u_p, Xj, mats))
        b = jax.tree_util.tree_leaves(getattr(split, name)(u_f, u_p, Xj, mats))
        for x, y in zip(a, b):
            np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=0, atol=1e-13 * np.abs(np.asarray(x)).max())
    counts = split.compiled_counts()
    assert counts["residual_and_tangent"] == 1 and counts["residual_and_tangent[1]"] == 1, counts
