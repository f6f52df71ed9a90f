"""Linear solvers: PARDISO and SuperLU agree, inertia of a known indefinite matrix, validation."""
import numpy as np
import pytest
import scipy.sparse as sp

from twistopt.solve import LinearSolveError, analyse, pardiso_available

BACKENDS = ["scipy"] + (["pardiso"] if pardiso_available() else [])


def banded_symmetric(n, eigs, seed=0, band=3):
    """Dense-free construction of a sparse symmetric matrix with prescribed inertia:
    A = Q D Q^T is dense, so instead take a banded A and read its inertia from eigvalsh."""
    rng = np.random.default_rng(seed)
    A = np.zeros((n, n))
    for k in range(band + 1):
        v = rng.standard_normal(n - k)
        A += np.diag(v, k) + (np.diag(v, -k) if k else 0)
    A += np.diag(eigs)
    return A


def upper_csr(A):
    U = sp.csr_matrix(np.triu(A))
    U.sort_indices()
    # keep the full band pattern even where values vanish
    return U.indptr, U.indices, U.data


@pytest.mark.parametrize("backend", BACKENDS)
def test_solution_matches_dense_and_other_backend(backend):
    n = 60
    A = banded_symmetric(n, np.linspace(-5, 8, n))
    indptr, indices, data = upper_csr(A)
    b = np.random.default_rng(1).standard_normal((n, 2))
    solver = analyse(indptr, indices, backend)
    f = solver.factor(data)
    x = f.solve(b)
    np.testing.assert_allclose(A @ x, b, atol=1e-10 * np.abs(b).max())
    np.testing.assert_allclose(f.solve(b[:, 0]), x[:, 0], rtol=1e-12, atol=1e-12)
    # values change, pattern (and analysis) reused
    A2 = A + np.diag(np.full(n, 0.5))
    x2 = solver.factor(upper_csr(A2)[2]).solve(b[:, 0])
    np.testing.assert_allclose(A2 @ x2, b[:, 0], atol=1e-10)


@pytest.mark.skipif(not pardiso_available(), reason="pypardiso/MKL not importable")
def test_pardiso_inertia_and_agreement_with_scipy():
    n = 80
    A = banded_symmetric(n, np.concatenate([-np.full(7, 9.0), np.full(n - 7, 9.0)]), seed=2)
    expected = int(np.sum(np.linalg.eigvalsh(A) < 0))
    assert 0 < expected < n
    indptr, indices, data = upper_csr(A)
    fp = analyse(indptr, indices, "pardiso").factor(data)
    fs = analyse(indptr, indices, "scipy").factor(data)
    assert fp.negative_eigenvalues == expected
    assert fs.negative_eigenvalues is None          # SuperLU cannot tell (documented)
    b = np.arange(n, dtype=float)
    np.testing.assert_allclose(fp.solve(b), fs.solve(b), rtol=1e-10, atol=1e-12)
    spd = A @ A + np.eye(n)
    assert analyse(*upper_csr(spd)[:2], "pardiso").factor(upper_csr(spd)[2]).negative_eigenvalues == 0


@pytest.mark.skipif(not pardiso_available(), reason="pypardiso/MKL not importable")
def test_superseded_pardiso_factor_refuses_to_solve():
    A = banded_symmetric(20, np.full(20, 10.0))
    indptr, indices, data = upper_csr(A)
    s = analyse(indptr, indices, "pardiso")
    f1 = s.factor(data)
    s.factor(data * 2)
    with pytest.raises(LinearSolveError, match="superseded"):
        f1.solve(np.ones(20))


@pytest.mark.parametrize("backend", BACKENDS)
def test_bad_patterns_and_values(backend):
    A = banded_symmetric(10, np.full(10, 10.0))
    indptr, indices, data = upper_csr(A)
    with pytest.raises(ValueError, match="backend"):
        analyse(indptr, indices, "umfpack")
    full = sp.csr_matrix(A)
    with pytest.raises(ValueError, match="upper triangle"):
        analyse(full.indptr, full.indices, backend)
    s = analyse(indptr, indices, backend)
    with pytest.raises(ValueError, match="shape"):
        s.factor(data[:-1])
    bad = data.copy()
    bad[3] = np.nan
    with pytest.raises(LinearSolveError, match="non-finite"):
        s.factor(bad)


@pytest.mark.parametrize("dense_max", [1000, 10])
def test_lowest_eigenpair_dense_and_shift_invert_agree_with_eigh(dense_max):
    """One negative eigenvalue behind eight soft positive ones nearer zero (the 3-D saddle's
    spectrum at 308.18 K, sharpened): the shift-invert path must widen its search to find it."""
    from twistopt.solve.linear import lowest_eigenpair
    rng = np.random.default_rng(3)
    n = 120
    w_ref = np.concatenate([[-4.4e-3], np.linspace(1e-4, 4e-3, 8), np.linspace(0.05, 2.0, n - 9)])
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    K = sp.csr_matrix((Q * w_ref) @ Q.T)
    w, v = lowest_eigenpair(K, dense_max=dense_max)
    assert w == pytest.approx(-4.4e-3, rel=1e-8)
    assert abs(abs(v @ Q[:, 0]) - 1.0) < 1e-8
    np.testing.assert_allclose(K @ v, w * v, atol=1e-10)


def test_the_shift_invert_eigenpair_has_the_same_bits_in_every_process():
    """ARPACK's own start vector is random per process: a saddle push along it differed by
    ~1e-16 from run to run, and a 3-D ramp past a saddle ended 1e-11 rad apart with other
    Newton counts.  The eigenpair of one matrix must be bitwise the same in two processes."""
    import subprocess
    import sys
    code = ("import hashlib, numpy as np, scipy.sparse as sp\n"
            "from twistopt.solve.linear import lowest_eigenpair\n"
            "n = 400\n"
            "K = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(n, n)) + sp.diags(np.linspace(-0.01, 0.01, n))\n"
            "w, v = lowest_eigenpair(sp.csr_matrix(K), dense_max=10)\n"
            "print(hashlib.sha1(np.float64(w).tobytes() + v.tobytes()).hexdigest())\n")
    out = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
           for _ in range(3)]
    assert len(out[0]) == 40 and out[0] == out[1] == out[2], out


def test_importing_twistopt_turns_on_mkls_reproducible_mode_unless_the_user_chose():
    """Two-threaded PARDISO differs at round-off from run to run without MKL_CBWR (a refinement-2
    ramp ended 1.7e-7 rad apart); twistopt sets it to AUTO before MKL loads, and keeps a user's value."""
    import os
    import subprocess
    import sys
    code = "import os, twistopt; print(os.environ.get('MKL_CBWR'))"
    env = {k: v for k, v in os.environ.items() if k != "MKL_CBWR"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert out.stdout.strip() == "AUTO"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env=dict(env, MKL_CBWR="COMPATIBLE"))
    assert out.stdout.strip() == "COMPATIBLE"
    from twistopt.solve.linear import pardiso_available
    if pardiso_available():     # and MKL itself runs in that mode (MKL_CBWR_Get: 2 = AUTO)
        code = ("import ctypes, scipy.sparse as sp, twistopt\n"
                "from twistopt.solve.linear import PardisoSolver\n"
                "U = sp.triu(sp.identity(5, format='csr') * 2.0).tocsr()\n"
                "get = PardisoSolver(U.indptr, U.indices)._lib.libmkl.MKL_CBWR_Get\n"
                "get.restype, get.argtypes = ctypes.c_int, [ctypes.c_int]\n"
                "print(get(1))\n")
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
        assert out.stdout.strip() == "2", out.stdout


def test_lowest_eigenpair_finds_negative_eigenvalues_behind_many_soft_positive_ones():
    """The level-3 square at 320 K: two negative eigenvalues (-0.34, -0.22) behind dozens of soft
    positive ones (from 1.6e-4): the search about 0 alone returns a positive one; told the
    inertia's count, the search goes on below 0 and returns the lowest.  Reference: a matrix
    with known spectrum (diagonal, mixed by Givens rotations of disjoint pairs: still sparse)."""
    from twistopt.solve.linear import lowest_eigenpair

    rng = np.random.default_rng(3)
    n = 600
    lam = np.concatenate([[-0.336, -0.220], np.geomspace(1.6e-4, 5e-2, 40), rng.uniform(1.0, 1e3, n - 42)])
    rng.shuffle(lam)
    perm = rng.permutation(n)
    c, s_ = np.cos(0.7), np.sin(0.7)
    G = sp.lil_matrix((n, n))
    for i, j in perm.reshape(-1, 2):
        G[i, i], G[i, j], G[j, i], G[j, j] = c, -s_, s_, c
    G = sp.csr_matrix(G)
    K = sp.csr_matrix(G @ sp.diags(lam) @ G.T)
    w0, _ = lowest_eigenpair(K)
    assert w0 > 0                      # what the search about 0 gives: a soft positive mode
    w, v = lowest_eigenpair(K, negative=2)
    assert w == pytest.approx(-0.336, rel=1e-10)
    assert np.linalg.norm(K @ v - w * v) <= 1e-10 * np.abs(lam).max()
    # a known count that is already reached about 0 changes nothing
    assert lowest_eigenpair(K + 0.25 * sp.identity(n), negative=1)[0] == pytest.approx(-0.086, rel=1e-10)



def test_negative_eigenpairs_of_several_searches_are_counted_once_with_their_multiplicity():
    """`lowest_eigenpair`'s tally of the negative eigenvalues found: a value one search returns
    twice (an exactly degenerate pair) counts twice, the same value found again by a later search
    is not counted again, and the lowest is kept with its vector."""
    from twistopt.solve.linear import _merge_negative

    found = []
    V = np.eye(5)
    _merge_negative(found, np.array([-0.5, -0.5, 0.1, -0.2, 3.0]), V)
    assert [(f[0], f[1]) for f in found] == [(-0.5, 2), (-0.2, 1)]
    _merge_negative(found, np.array([-0.5 * (1 + 1e-12), -0.9, 2.0, 4.0, 5.0]), V)
    assert [(f[0], f[1]) for f in found] == [(-0.5, 2), (-0.2, 1), (-0.9, 1)]
    assert sum(f[1] for f in found) == 4
    np.testing.assert_array_equal(found[0][2], V[:, 0])
