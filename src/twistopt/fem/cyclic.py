"""Cyclic symmetry: a system restricted to the states invariant under k-fold rotation about z.

The pinwheel actuator's mesh, clamp and loads map onto themselves under a turn by 2 pi / k for
every k dividing n.  A state u with u(R x) = R u(x) (R the turn) is then an equilibrium of the
whole rod as soon as the energy is stationary among such states (symmetric criticality: the
residual of a symmetric state is symmetric, and its projection on the symmetric states vanishes
only if it does).  Writing those states as u_f = P z, with z the displacements of one
representative node per orbit of the turn times sqrt(orbit size) (only u_z on the axis, whose
u_x, u_y the symmetry pins to 0), the energy E(P z) has gradient P^T r and Hessian P^T K P: the
same Newton machinery on k times fewer unknowns, and one well-defined branch of states past a
symmetry-breaking bifurcation (whose stability within the symmetric states is the reduced
tangent's inertia, and in the whole rod the full tangent's).  P's columns are orthonormal, so
for symmetric states |P^T r| = |r|, |z| = |u_f| and the shifted tangent P^T (K + s I) P =
P^T K P + s I: Newton on z takes the whole rod's Newton steps, with the same convergence tests,
the same shifts and so the same step control, while the states are symmetric.

`cyclic_reduction` builds P and the linear map from the stored upper triangle of K_ff to that of
P^T K P once per topology; `SymmetricSystem` wraps an `fem.FESystem` with the same methods on z.
`fourier_blocks` splits the whole rod's DOFs into the turn's invariant subspaces: at a symmetric
state the whole rod's tangent is block diagonal in them, so its inertia (the stability of the
symmetric state in the whole rod) is the sum of smaller blocks', and the block of a negative
eigenvalue names the symmetry its mode keeps.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .dirichlet import DofPartition

#: Two nodes are the same point when they are closer than this fraction of the mesh's extent.
MATCH_TOL = 1e-9


def turn(k: int) -> np.ndarray:
    """The rotation by 2 pi / k about z [3, 3], with round-off entries set to exact zeros."""
    a = 2.0 * np.pi / k
    R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    R[np.abs(R) < 1e-14] = 0.0
    return R


def turn_powers(k: int) -> np.ndarray:
    """[k, 3, 3]: the turn's powers R^0 .. R^(k-1)."""
    return np.stack([np.linalg.matrix_power(turn(k), j) for j in range(k)])


def node_turn_map(X, k: int) -> np.ndarray:
    """perm [nnodes]: X[perm[i]] = R X[i] for the turn R by 2 pi / k; ValueError if the nodes do
    not map onto themselves (the mesh is not k-fold symmetric about the z axis)."""
    X = np.asarray(X, dtype=np.float64)
    extent = float(np.ptp(X, axis=0).max())
    dist, perm = cKDTree(X).query(X @ turn(k).T)
    if dist.max() > MATCH_TOL * extent or np.unique(perm).size != perm.size:
        raise ValueError(f"symmetry = {k}: the mesh does not map onto itself under a turn by 360/{k} degrees "
                         f"about z (largest mismatch {dist.max() / extent:.2e} of its extent); allowed: divisors "
                         "of the polygon count")
    return perm


def state_symmetry(u, X, k: int, rtol: float = 1e-7) -> int:
    """The largest divisor g of k whose turn by 2 pi / g maps the displacement field u [nnodes, 3]
    on the nodes X onto itself (u(R x) = R u(x) to rtol of max |u|): the rotational symmetry a state
    keeps within C_k (1: none).  A state reached from a symmetric one along a mode of wavenumber m
    keeps the turns by multiples of 2 pi / gcd(m, k) and no others (`FourierBlock.keeps`), so after a symmetry-breaking
    bifurcation this says which subgroup the path stays in."""
    u = np.asarray(u, dtype=np.float64)
    scale = float(np.abs(u).max())
    for g in sorted((d for d in range(2, int(k) + 1) if k % d == 0), reverse=True):
        perm = node_turn_map(X, g)
        if float(np.abs(u[perm] - u @ turn(g).T).max()) <= rtol * scale:
            return g
    return 1


class ReducedPartition(NamedTuple):
    """What callers read off a partition: sizes only (the unknowns are not a subset of the DOFs)."""
    n_free: int
    n_prescribed: int
    nnodes: int


class ReducedPattern(NamedTuple):
    indptr: np.ndarray
    indices: np.ndarray
    nnz: int


@dataclass(frozen=True, eq=False)
class CyclicReduction:
    """u_f = P z for the k-fold symmetric states; `tangent_map` @ K_ff data = P^T K P data."""
    k: int
    P: sp.csr_matrix                 # [n_free, m]
    pattern: ReducedPattern          # upper-triangle CSR of P^T K P
    tangent_map: sp.csr_matrix       # [pattern.nnz, ff.nnz]
    columns: np.ndarray              # [nnodes, 3]: z's column of component d of the orbit whose lowest node
                                     # is i (-1 elsewhere, and where prescribed or pinned on the axis)

    @property
    def m(self) -> int:
        return int(self.P.shape[1])

    def expand(self, z) -> np.ndarray:
        return self.P @ np.asarray(z, dtype=np.float64)

    def project(self, r) -> np.ndarray:
        """P^T r: the gradient of E(P z) from the gradient r of E(u_f)."""
        return self.P.T @ np.asarray(r, dtype=np.float64)

    def restrict(self, u_f) -> np.ndarray:
        """The z whose P z is nearest u_f (exact for a symmetric u_f): P^T u_f (P^T P = I)."""
        return self.project(u_f)

    def asymmetry(self, u_f) -> float:
        """|u_f - P restrict(u_f)| / |u_f|: 0 for a k-fold symmetric state."""
        u_f = np.asarray(u_f, dtype=np.float64)
        norm = float(np.linalg.norm(u_f))
        return 0.0 if norm == 0.0 else float(np.linalg.norm(u_f - self.expand(self.restrict(u_f)))) / norm


def cyclic_reduction(X, mask, ff_indptr, ff_indices, k: int) -> CyclicReduction:
    """The k-fold reduction of the free DOFs of a [nnodes, 3] field with prescribed-DOF mask `mask`
    (True = prescribed; flat DOF 3 node + i, free DOFs in increasing flat order, as
    `fem.DofPartition`), and of the upper-triangle CSR pattern (ff_indptr, ff_indices) of K_ff.

    Prescribed values are the caller's: they must be k-fold symmetric themselves (zero on the
    axis' x, y).  ValueError if k < 1, the mesh is not k-fold symmetric, or the mask differs
    between the nodes of one orbit (or between x and y where the turn mixes them)."""
    if int(k) != k or k < 1:
        raise ValueError(f"symmetry = {k}: allowed: an integer >= 1 dividing the polygon count")
    k = int(k)
    part = DofPartition(np.asarray(mask, dtype=bool))
    mask, nn, free_number = part.mask, part.nnodes, part.free_number
    if k > 1:
        axis, reps, orbit = _checked_orbits(node_turn_map(X, k), mask, k)
        orbits = {int(a): [int(a)] for a in axis}
        orbits.update({int(r): [int(n) for n in o] for r, o in zip(reps, orbit)})
    else:
        orbits = {i: [i] for i in range(nn)}
    R = turn(k)
    rows, cols, vals = [], [], []
    columns = np.full((nn, 3), -1, np.int64)
    m = 0
    for rep in sorted(orbits):                     # the columns in the order of each orbit's lowest node
        orbit = orbits[rep]
        comps = [2] if (len(orbit) == 1 and k > 1) else [0, 1, 2]
        for d in comps:
            if mask[rep, d]:
                continue
            Rs = np.eye(3)
            for node in orbit:
                for c in range(3):
                    if Rs[c, d] != 0.0:
                        rows.append(free_number[3 * node + c])
                        cols.append(m)
                        vals.append(Rs[c, d] / np.sqrt(len(orbit)))
                Rs = R @ Rs
                Rs[np.abs(Rs) < 1e-14] = 0.0
            columns[rep, d] = m
            m += 1
    rows, cols = np.asarray(rows, np.int64), np.asarray(cols, np.int64)
    if (rows < 0).any():
        raise ValueError(f"symmetry = {k}: a free unknown maps onto a prescribed DOF")
    P = sp.csr_matrix((np.asarray(vals), (rows, cols)), shape=(part.n_free, m))
    pattern, tmap = _reduced_tangent_map(P, np.asarray(ff_indptr), np.asarray(ff_indices))
    return CyclicReduction(k, P, pattern, tmap, columns)


def _row_nonzeros(Pc: sp.csr_matrix, rows):
    """Every nonzero of the rows `rows` of Pc: (t, column, value), t the position in `rows`."""
    counts = np.diff(Pc.indptr)[rows]
    t = np.repeat(np.arange(rows.size), counts)
    pos = np.repeat(Pc.indptr[rows], counts) + np.arange(t.size) - np.repeat(np.cumsum(counts) - counts, counts)
    return t, Pc.indices[pos], Pc.data[pos]


def _reduced_tangent_map(P: sp.csr_matrix, indptr, indices):
    """(pattern, S): the upper-triangle CSR pattern of P^T K P and the sparse S with
    data(P^T K P) = S @ data(K), K given by its upper triangle (indptr, indices)."""
    n = indptr.size - 1
    i = np.repeat(np.arange(n), np.diff(indptr))     # row of every stored entry (i <= j)
    j = np.asarray(indices, np.int64)
    # every product P_ia P_jb of one stored entry: (entry, a, b, coefficient)
    Pc = P.tocsr()
    ei, a, ca = _row_nonzeros(Pc, i)
    eb, b, cb = _row_nonzeros(Pc, j[ei])
    ent, a, coef = ei[eb], a[eb], ca[eb] * cb
    # K_ij gives P_ia K_ij P_jb to (a, b); K_ji = K_ij (i != j) gives it to (b, a): keep the upper ones
    upper, mirrored = a <= b, (i[ent] != j[ent]) & (b <= a)
    tr, tc = np.concatenate([a[upper], b[mirrored]]), np.concatenate([b[upper], a[mirrored]])
    te, tv = np.concatenate([ent[upper], ent[mirrored]]), np.concatenate([coef[upper], coef[mirrored]])
    m = P.shape[1]
    key = tr * m + tc
    uniq, target = np.unique(key, return_inverse=True)
    rr, cc = uniq // m, uniq % m
    indptr_r = np.concatenate([[0], np.cumsum(np.bincount(rr, minlength=m))]).astype(np.int32)
    S = sp.csr_matrix((tv, (target, te)), shape=(uniq.size, j.size))
    S.sum_duplicates()
    return ReducedPattern(indptr_r, cc.astype(np.int32), int(uniq.size)), S


@dataclass(frozen=True, eq=False)
class SymmetricSystem:
    """An `fem.FESystem` restricted to k-fold symmetric states: the same methods, with the
    unknowns z (`CyclicReduction`) in place of u_f.  Prescribed values u_p as the base system's
    (k-fold symmetric themselves).  With a `sector` (`fem.sector.Sector`) the energy, residual and
    tangent come from one element per orbit of the turn, straight into P^T K P; without one,
    from the whole rod's, projected."""
    base: object
    reduction: CyclicReduction
    sector: object = None

    @property
    def partition(self) -> ReducedPartition:
        p = self.base.partition
        return ReducedPartition(self.reduction.m, p.n_prescribed, p.nnodes)

    @property
    def ff(self) -> ReducedPattern:
        return self.reduction.pattern

    @property
    def nnodes(self) -> int:
        return self.base.nnodes

    def free_values(self, u) -> np.ndarray:
        """z of a full displacement u [nnodes, 3] (its symmetric part)."""
        return self.reduction.restrict(self.base.free_values(u))

    def prescribed_values(self, u) -> np.ndarray:
        return self.base.prescribed_values(u)

    def displacement(self, z, u_p):
        return self.base.displacement(self.reduction.expand(z), u_p)

    def energy(self, z, u_p, X, mats):
        if self.sector is not None:
            return self.sector.energy(self.displacement(z, u_p), X, mats)
        return self.base.energy(self.reduction.expand(z), u_p, X, mats)

    def total_energy(self, u, X, mats):
        return self.base.total_energy(u, X, mats)

    def full_residual(self, u, X, mats):
        return self.base.full_residual(u, X, mats)

    def residual(self, z, u_p, X, mats):
        if self.sector is not None:
            return np.asarray(self.sector.residual(self.displacement(z, u_p), X, mats))
        return self.reduction.project(self.base.residual(self.reduction.expand(z), u_p, X, mats))

    def energy_gradient(self, z, u_p, X, mats):
        return self.reduction.project(self.base.energy_gradient(self.reduction.expand(z), u_p, X, mats))

    def linearised_residual(self, z, u_p, X, mats, dmats):
        return self.reduction.project(self.base.linearised_residual(self.reduction.expand(z), u_p, X, mats, dmats))

    def residual_and_tangent(self, z, u_p, X, mats):
        if self.sector is not None:
            r, data = self.sector.residual_and_tangent(self.displacement(z, u_p), X, mats)
            return np.asarray(r), np.asarray(data)
        r, data = self.base.residual_and_tangent(self.reduction.expand(z), u_p, X, mats)
        return self.reduction.project(r), self.reduction.tangent_map @ np.asarray(data)

    def tangent(self, z, u_p, X, mats):
        if self.sector is not None:
            return np.asarray(self.sector.tangent(self.displacement(z, u_p), X, mats))
        return self.reduction.tangent_map @ np.asarray(self.base.tangent(self.reduction.expand(z), u_p, X, mats))

    def whole_tangent(self, z, u_p, X, mats) -> np.ndarray:
        """The whole rod's K_ff upper-CSR data (`base.ff`) at the symmetric state z: from the sector's
        element matrices where there is one (no whole-rod kernels compiled), else the base's."""
        if self.sector is not None:
            return np.asarray(self.sector.whole_tangent(self.displacement(z, u_p), X, mats))
        return np.asarray(self.base.residual_and_tangent(jnp.asarray(self.reduction.expand(z)), u_p, X, mats)[1])

    def compiled_counts(self) -> dict:
        return {**self.base.compiled_counts(), **(self.sector.compiled_counts() if self.sector is not None else {})}


def _orbits(perm: np.ndarray, k: int):
    """(axis nodes, reps, orbit [reps, k]): the nodes the turn fixes, and for every other orbit its
    lowest node and its nodes in turn order (orbit[:, j] = perm^j(rep))."""
    nn = perm.size
    images = [np.arange(nn)]
    for _ in range(k - 1):
        images.append(perm[images[-1]])
    images = np.stack(images, axis=1)                    # [nn, k]: perm^j(i)
    axis = np.flatnonzero(perm == np.arange(nn))
    closes = perm[images[:, -1]] == np.arange(nn)
    if not closes.all():
        raise ValueError(f"symmetry = {k}: node {int(np.flatnonzero(~closes)[0])}'s orbit under the turn does not "
                         f"close after {k} turns")
    free = np.setdiff1d(np.arange(nn), axis)
    reps = free[images[free].min(axis=1) == free]
    orbit = images[reps]
    if np.unique(orbit).size != orbit.size or orbit.size + axis.size != nn:
        raise ValueError(f"symmetry = {k}: the turn's orbits are not all of 1 or {k} nodes")
    return axis, reps, orbit


def _checked_orbits(perm: np.ndarray, mask: np.ndarray, k: int):
    """`_orbits`, and ValueError where the prescribed-DOF mask [nnodes, 3] differs between the nodes
    of an orbit, or between x and y where the turn mixes them (k > 2)."""
    axis, reps, orbit = _orbits(perm, k)
    differs = (mask[orbit] != mask[orbit[:, :1]]).any(axis=(1, 2))
    mixed = (mask[:, 0] != mask[:, 1]) if k > 2 else np.zeros(perm.size, bool)
    bad = np.concatenate([reps[differs], np.flatnonzero(mixed)])
    if bad.size:
        raise ValueError(f"symmetry = {k}: the prescribed DOFs of node {int(bad.min())} and its turned images differ")
    return axis, reps, orbit


def _copies(m: int, k: int) -> int:
    """2 where W_m holds a cosine and a sine copy of each mode (0 < m < k / 2), else 1."""
    return 1 if m == 0 or 2 * m == k else 2


@dataclass(frozen=True, eq=False)
class FourierBlock:
    """The real invariant subspace W_m of the turn T on the free DOFs: the states whose complex
    parts satisfy T v = exp(+-2 pi i m / k) v.  B's columns are an orthonormal basis of it."""
    m: int
    k: int
    B: sp.csr_matrix                 # [n_free, dim W_m]

    @property
    def copies(self) -> int:
        """How often each of K's eigenvalues on W_m appears there: 2 for 0 < m < k / 2 (its cosine
        and sine copies, an exactly degenerate pair), else 1."""
        return _copies(self.m, self.k)

    @property
    def keeps(self) -> int:
        """The symmetry every state of W_m keeps: T^j v = v exactly when k divides j m, so the turns by
        2 pi / gcd(m, k) (m = 0: all k of them)."""
        return int(np.gcd(self.m, self.k))


def fourier_blocks(X, mask, k: int) -> tuple:
    """The whole rod's free DOFs split into the turn's real invariant subspaces W_0 ... W_{k // 2}
    (`FourierBlock`s, whose bases together form an orthogonal matrix).  The tangent K at a k-fold
    symmetric state commutes with the turn, so it maps every W_m into itself: B_m^T K B_m are the
    diagonal blocks of K in that basis and its eigenvalues are theirs together (those of W_m,
    0 < m < k / 2, twice, as K's come in pairs there).  The inertia of K is the sum of the blocks',
    on matrices of about 1 / k (W_0, W_{k/2}) and 2 / k (the others) of its size, and the block of
    a negative eigenvalue says which symmetry the unstable mode keeps (`FourierBlock.keeps`).

    Free orbits (k nodes) give every W_m three columns per free component (a cosine and a sine
    combination for 0 < m < k / 2); an axis node gives u_z to W_0 and u_x, u_y to W_1.  The mask
    (True = prescribed, free DOFs in increasing flat order as `fem.DofPartition`) must be the same
    on every node of an orbit, and on x and y where the turn mixes them."""
    if int(k) != k or k < 2:
        raise ValueError(f"symmetry = {k}: allowed: an integer >= 2 dividing the polygon count")
    k = int(k)
    part = DofPartition(np.asarray(mask, dtype=bool))
    mask, free_number = part.mask, part.free_number
    axis, reps, orbit = _checked_orbits(node_turn_map(X, k), mask, k)
    Rj = turn_powers(k)
    blocks = []
    for m in range(k // 2 + 1):
        phase = 2.0 * np.pi * m * np.arange(k) / k
        weights = [np.sqrt(1.0 / k) * np.cos(phase)] if _copies(m, k) == 1 else \
            [np.sqrt(2.0 / k) * np.cos(phase), np.sqrt(2.0 / k) * np.sin(phase)]
        rows, cols, vals = [], [], []
        ncol = 0
        for d in range(3):                               # the rep's component the column starts from
            live = ~mask[reps, d]
            r_nodes = orbit[live]                        # [nr, k]
            nr = r_nodes.shape[0]
            for w in weights:
                col = ncol + np.arange(nr)
                for j in range(k):
                    for c in range(3):
                        coef = Rj[j][c, d] * w[j]
                        if abs(coef) < 1e-14:
                            continue
                        rows.append(free_number[3 * r_nodes[:, j] + c])
                        cols.append(col)
                        vals.append(np.full(nr, coef))
                ncol += nr
        axis_comps = [2] if m == 0 else ([0, 1] if m == 1 else [])
        for c in axis_comps:
            live = axis[~mask[axis, c]]
            rows.append(free_number[3 * live + c])
            cols.append(ncol + np.arange(live.size))
            vals.append(np.ones(live.size))
            ncol += live.size
        rows, cols = np.concatenate(rows).astype(np.int64), np.concatenate(cols).astype(np.int64)
        if (rows < 0).any():
            raise ValueError(f"symmetry = {k}: a free unknown maps onto a prescribed DOF")
        B = sp.csr_matrix((np.concatenate(vals), (rows, cols)), shape=(part.n_free, ncol))
        blocks.append(FourierBlock(m, k, B))
    if sum(b.B.shape[1] for b in blocks) != part.n_free:
        raise ValueError(f"symmetry = {k}: the Fourier blocks do not cover the free DOFs")
    return tuple(blocks)


@dataclass(frozen=True, eq=False)
class BlockTangent:
    """One Fourier block of the whole rod's tangent: data(B^T K B) = tangent_map @ data(K_ff)."""
    block: FourierBlock
    pattern: ReducedPattern          # upper-triangle CSR of B^T K B
    tangent_map: sp.csr_matrix       # [pattern.nnz, ff.nnz]


def fourier_tangent_blocks(X, mask, ff_indptr, ff_indices, k: int) -> tuple:
    """`fourier_blocks` with the linear maps from the stored upper triangle of K_ff to each block's
    (`BlockTangent`), once per topology.  On the level-4 square (69,240 whole-rod DOFs, k = 4) each
    map has about as many entries as K_ff's upper triangle."""
    return tuple(BlockTangent(b, *_reduced_tangent_map(b.B, np.asarray(ff_indptr), np.asarray(ff_indices)))
                 for b in fourier_blocks(X, mask, k))


def symmetric_system(system, X, k: int, sector: bool = True) -> SymmetricSystem:
    """`system` (an `fem.FESystem` on nodes X) restricted to k-fold symmetric states; sector=True
    assembles them from one element per orbit of the turn (`fem.sector`), False from the whole rod."""
    red = cyclic_reduction(X, system.partition.mask, system.ff.indptr, system.ff.indices, k)
    if not sector or k == 1:
        return SymmetricSystem(system, red)
    from .sector import build_sector          # sector imports this module
    return SymmetricSystem(system, red, build_sector(system.groups, X, system.partition, red, system.ff))
