"""Sparse symmetric linear solvers behind one small protocol.

Design: ``analyse(indptr, indices, backend)`` is called once per sparsity
pattern (upper triangle of a symmetric matrix, CSR, 0-based, sorted column
indices, diagonal present) and returns a solver; ``solver.factor(data)``
factorises one set of values on that pattern and returns a factor with
``.solve(b)`` and ``.negative_eigenvalues`` (int, or None when the backend
cannot tell).  Backends:

* ``"pardiso"``: MKL PARDISO, symmetric indefinite (mtype -2), its phases
  called directly: 11 (analysis, once), 22 (factor), 33 (solve).  Inertia
  from iparm(22)/iparm(23).  One PARDISO handle per solver, so only the most
  recent factor of a solver can solve; an older one raises.
* ``"scipy"``: scipy.sparse.linalg.splu on the full symmetric matrix
  (portable fallback; SuperLU pivots unsymmetrically, so negative_eigenvalues
  is None).
* ``"auto"``: pardiso when importable, else scipy.
"""
from __future__ import annotations

import ctypes
from typing import Optional

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

BACKENDS = ("auto", "pardiso", "scipy")


class LinearSolveError(RuntimeError):
    """A factorisation or solve failed; the message says which and why."""


def pardiso_available() -> bool:
    try:
        import pypardiso  # noqa: F401
        return True
    except Exception:     # ImportError, or mkl_rt not found (OSError/ImportError)
        return False


def _check_pattern(indptr, indices):
    indptr = np.ascontiguousarray(indptr, dtype=np.int32)
    indices = np.ascontiguousarray(indices, dtype=np.int32)
    n = indptr.size - 1
    if n < 1 or indptr[0] != 0 or indptr[-1] != indices.size or np.any(np.diff(indptr) < 1):
        raise ValueError(f"indptr must be a CSR row pointer of n >= 1 non-empty rows ending at "
                         f"len(indices) = {indices.size}; got n = {n}, last = {indptr[-1]}")
    rows = np.repeat(np.arange(n, dtype=np.int32), np.diff(indptr))
    if np.any(indices < rows) or np.any(indices >= n):
        raise ValueError("indices must hold the upper triangle (row <= col < n) of a "
                         "symmetric matrix")
    first = indices[indptr[:-1]]
    if np.any(first != np.arange(n)):
        bad = int(np.flatnonzero(first != np.arange(n))[0])
        raise ValueError(f"every row must store its diagonal first (sorted columns); "
                         f"row {bad} starts at column {first[bad]}")
    if np.any(np.diff(indices)[np.diff(rows) == 0] <= 0):
        raise ValueError("column indices must be strictly increasing within each row")
    return indptr, indices, rows


class _Factor:
    negative_eigenvalues: Optional[int] = None

    def solve(self, b):
        raise NotImplementedError


class PardisoFactor(_Factor):
    """A PARDISO LDL^T factor.  solve(b [n] or [n, k]) -> x of b's shape."""

    def __init__(self, solver, data, generation, negative, perturbed):
        self._solver, self._data, self._generation = solver, data, generation
        self.negative_eigenvalues = negative
        self.perturbed_pivots = perturbed

    def solve(self, b):
        s = self._solver
        if self._generation != s._generation:
            raise LinearSolveError("this PARDISO factor was superseded by a later factor() "
                                   "of the same solver; refactor to solve with it")
        b = np.asarray(b, dtype=np.float64)
        if b.shape[0] != s.n:
            raise ValueError(f"b must have {s.n} rows, got shape {b.shape}")
        bf = np.asfortranarray(b)
        x = np.zeros_like(bf)
        nrhs = 1 if b.ndim == 1 else b.shape[1]
        s._call(33, self._data, bf, x, nrhs)
        return np.ascontiguousarray(x)


class PardisoSolver:
    """MKL PARDISO, real symmetric indefinite, analysis done at construction."""
    backend = "pardiso"

    def __init__(self, indptr, indices):
        import pypardiso
        self.indptr, self.indices, _ = _check_pattern(indptr, indices)
        self.n = self.indptr.size - 1
        self.diagonal = self.indptr[:-1].copy()       # position of a_ii in data
        self._lib = pypardiso.PyPardisoSolver(mtype=-2)   # used only to locate mkl_rt
        self._pardiso = self._lib._mkl_pardiso
        self.pt = np.zeros(64, dtype=np.int64)
        self.iparm = np.zeros(64, dtype=np.int32)
        ip = self.iparm
        ip[0] = 1     # user-set iparm
        ip[1] = 2     # METIS nested dissection ordering
        ip[7] = 0     # max iterative refinement steps: auto (2 if pivots perturbed)
        ip[9] = 8     # pivot perturbation 1e-8 (default for symmetric indefinite)
        ip[10] = 0    # no scaling and (ip[12]) no matching: analysis needs no values
        ip[12] = 0
        ip[20] = 1    # Bunch-Kaufman 1x1/2x2 pivoting
        ip[34] = 1    # zero-based ia/ja
        self._generation = 0
        dummy = np.ones(self.indices.size)
        b = np.zeros((self.n, 1), order="F")
        self._call(11, dummy, b, b.copy(), 1)

    def _call(self, phase, data, b, x, nrhs):
        err = ctypes.c_int32(0)
        i32 = ctypes.POINTER(ctypes.c_int32)
        f64 = ctypes.POINTER(ctypes.c_double)
        self._pardiso(self.pt.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
                      ctypes.byref(ctypes.c_int32(1)), ctypes.byref(ctypes.c_int32(1)),
                      ctypes.byref(ctypes.c_int32(-2)), ctypes.byref(ctypes.c_int32(phase)),
                      ctypes.byref(ctypes.c_int32(self.n)), data.ctypes.data_as(f64),
                      self.indptr.ctypes.data_as(i32), self.indices.ctypes.data_as(i32),
                      None, ctypes.byref(ctypes.c_int32(nrhs)), self.iparm.ctypes.data_as(i32),
                      ctypes.byref(ctypes.c_int32(0)), b.ctypes.data_as(f64),
                      x.ctypes.data_as(f64), ctypes.byref(err))
        if err.value != 0:
            raise LinearSolveError(f"PARDISO phase {phase} failed with error {err.value} "
                                   f"(n = {self.n}, nnz = {self.indices.size}); "
                                   "-4: zero pivot, -2: out of memory, -3: reordering problem")

    def factor(self, data) -> PardisoFactor:
        data = np.ascontiguousarray(data, dtype=np.float64)
        if data.shape != self.indices.shape:
            raise ValueError(f"data must have shape {self.indices.shape}, got {data.shape}")
        if not np.all(np.isfinite(data)):
            raise LinearSolveError(f"matrix has {int((~np.isfinite(data)).sum())} non-finite "
                                   "entries; refusing to factor")
        b = np.zeros((self.n, 1), order="F")
        self._generation += 1
        self._call(22, data, b, b.copy(), 1)
        return PardisoFactor(self, data, self._generation,
                             int(self.iparm[22]), int(self.iparm[13]))

    def release(self):
        """Free PARDISO's internal memory (the solver is unusable afterwards)."""
        b = np.zeros((self.n, 1), order="F")
        self._call(-1, np.ones(self.indices.size), b, b.copy(), 1)
        self._generation += 1


class ScipyFactor(_Factor):
    def __init__(self, lu):
        self._lu = lu
        self.negative_eigenvalues = None

    def solve(self, b):
        b = np.asarray(b, dtype=np.float64)
        x = self._lu.solve(b)
        if not np.all(np.isfinite(x)):
            raise LinearSolveError("SuperLU solve produced non-finite values (singular matrix?)")
        return x


def symmetric_matrix(indptr, indices, data) -> sp.csr_matrix:
    """The full symmetric matrix (scipy CSR) of upper-triangle CSR data on a pattern of this
    protocol (for eigen-analyses; the solvers keep their own layouts)."""
    n = len(indptr) - 1
    U = sp.csr_matrix((np.asarray(data, dtype=np.float64), indices, indptr), shape=(n, n))
    return (U + sp.triu(U, 1).T).tocsr()


#: Shifts below 0 (each x4 further) that `lowest_eigenpair` tries for negative eigenvalues the
#: inertia counts but the search about 0 did not reach.
NEGATIVE_SEARCH_SHIFTS = 12


def lowest_eigenpair(K, dense_max: int = 200, negative: Optional[int] = None) -> tuple[float, np.ndarray]:
    """(lowest eigenvalue, its unit eigenvector) of a symmetric sparse K: dense up to dense_max
    rows, else shift-invert about 0.  Soft positive modes can lie nearer 0 than the negative one
    (the 3-D square at 308.18 K: -4.4e-3 behind 1.2e-4 and 2.1e-4 twice), so the search widens
    from 6 to 24 eigenvalues nearest 0 before it settles for a non-negative lowest one.
    negative: the count of negative eigenvalues (the factorisation's inertia), if known: the
    search then goes on about shifts ever further below 0 (x4 each) until it has found that many
    (or NEGATIVE_SEARCH_SHIFTS shifts), and returns the lowest found.  Without it, negative
    eigenvalues farther from 0 than the 24 nearest positive ones are missed: the level-3 square
    at 320 K (2-fold state, 30,330 DOFs) has -0.336 and -0.220 behind positives from 1.6e-4, and
    the search about 0 alone returned +1.6e-4.
    Deterministic: the same K gives the same bits in every process."""
    n = K.shape[0]
    if n <= dense_max:
        w, v = np.linalg.eigh(K.toarray())
        i = int(np.argmin(w))
        return float(w[i]), v[:, i]
    K = sp.csc_matrix(K)
    # ARPACK's own start vector is random per process (scipy 1.18): a seeded one makes the
    # eigenvector, and with it every saddle push and the ramp after it, the same run to run
    v0 = np.random.default_rng(0).standard_normal(n)
    for k in (6, 24):
        w, v = spla.eigsh(K, k=min(k, n - 2), sigma=0.0, which="LM", v0=v0)
        if w.min() < 0:
            break
    found = []                               # [value, multiplicity, vector] per distinct negative eigenvalue
    _merge_negative(found, w, v)
    reach = float(np.max(np.abs(w)))
    for _ in range(NEGATIVE_SEARCH_SHIFTS if negative else 0):
        if sum(f[1] for f in found) >= negative:
            break
        reach *= 4.0
        w_s, v_s = spla.eigsh(K, k=min(6, n - 2), sigma=-reach, which="LM", v0=v0)
        _merge_negative(found, w_s, v_s)
        reach = max(reach, float(np.max(np.abs(w_s))))
    if found:
        lowest = min(found, key=lambda f: f[0])
        return lowest[0], lowest[2]
    i = int(np.argmin(w))
    return float(w[i]), v[:, i]


def _merge_negative(found: list, w, v, rtol: float = 1e-9) -> None:
    """Add one search's negative eigenpairs to `found` ([value, multiplicity, vector]): values equal
    to rtol are one eigenvalue, counted as often as one search returned it (both copies of a
    degenerate pair, where the search returns both), and a value found again by a later search is
    not counted again.  Lanczos often returns one vector of an exactly degenerate pair (a Fourier
    block of wavenumber 0 < m < k / 2), so such a block is told its distinct count
    (`models.full3d.whole_rod_softest_mode`): told more, the search shifts ever further below 0."""
    this = []
    for x, j in sorted((float(x), j) for j, x in enumerate(w) if x < 0):
        if this and abs(x - this[-1][0]) <= rtol * abs(this[-1][0]):
            this[-1][1] += 1
        else:
            this.append([x, 1, v[:, j]])
    for x, mult, vec in this:
        same = next((f for f in found if abs(x - f[0]) <= rtol * abs(f[0])), None)
        if same is None:
            found.append([x, mult, vec])
        else:
            same[1] = max(same[1], mult)


class ScipySolver:
    """SuperLU on the full symmetric matrix expanded from the upper triangle."""
    backend = "scipy"

    def __init__(self, indptr, indices):
        self.indptr, self.indices, rows = _check_pattern(indptr, indices)
        self.n = self.indptr.size - 1
        self.diagonal = self.indptr[:-1].copy()
        off = np.flatnonzero(rows != self.indices)
        r = np.concatenate([rows, self.indices[off]])
        c = np.concatenate([self.indices, rows[off]])
        src = np.concatenate([np.arange(rows.size), off])
        # CSC of the full matrix; `perm` maps its data to the upper-triangle data.
        full = sp.csc_matrix((np.arange(1, src.size + 1, dtype=np.float64), (r, c)),
                             shape=(self.n, self.n))
        full.sort_indices()
        self._perm = src[full.data.astype(np.int64) - 1]
        self._full = full

    def factor(self, data) -> ScipyFactor:
        data = np.asarray(data, dtype=np.float64)
        if data.shape != self.indices.shape:
            raise ValueError(f"data must have shape {self.indices.shape}, got {data.shape}")
        if not np.all(np.isfinite(data)):
            raise LinearSolveError(f"matrix has {int((~np.isfinite(data)).sum())} non-finite "
                                   "entries; refusing to factor")
        A = sp.csc_matrix((data[self._perm], self._full.indices, self._full.indptr),
                          shape=(self.n, self.n))
        try:
            lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A")
        except RuntimeError as err:
            raise LinearSolveError(f"SuperLU factorisation failed (n = {self.n}): {err}") from None
        return ScipyFactor(lu)

    def release(self):
        pass


def analyse(indptr, indices, backend: str = "auto"):
    """Symbolic set-up of a solver for one upper-triangle CSR pattern.

    backend: "auto" | "pardiso" | "scipy".  Returns PardisoSolver or ScipySolver.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "auto":
        backend = "pardiso" if pardiso_available() else "scipy"
    if backend == "pardiso":
        if not pardiso_available():
            raise ValueError("backend 'pardiso' requested but pypardiso/MKL is not importable; "
                             "use backend='scipy'")
        return PardisoSolver(indptr, indices)
    return ScipySolver(indptr, indices)
