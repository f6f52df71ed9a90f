"""Sparsity pattern of the free-free and free-prescribed tangent blocks.

Design: computed once per topology, in numpy.  The free-free block is stored
as the UPPER triangle in CSR (what a symmetric solver wants); the
free-prescribed block K_fp in full CSR (rows free, columns prescribed).  For
every entry of every element matrix we precompute where it goes in each
block's data array; assembly is then a gather plus `jax.ops.segment_sum`
over sorted targets.  Entries that map nowhere are simply not selected.
Explicit zeros are kept, so the pattern never changes and a solver's
symbolic analysis is reused.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import jax

from .dirichlet import DofPartition


@dataclass(frozen=True, eq=False)
class BlockMap:
    """CSR structure of one block and the map from stacked element entries.

    indptr [nrows+1], indices [nnz] (int32, sorted within rows): the pattern.
    select [m]: positions in the flattened stack of all element matrices.
    target [m]: data index of each selected entry, sorted ascending.
    """
    shape: tuple
    indptr: np.ndarray
    indices: np.ndarray
    select: np.ndarray
    target: np.ndarray

    @property
    def nnz(self) -> int:
        return int(self.indices.size)


def _block(rows, cols, keep, nrows, ncols) -> BlockMap:
    pos = np.flatnonzero(keep)
    key = rows[pos].astype(np.int64) * ncols + cols[pos]
    uniq, inv = np.unique(key, return_inverse=True)
    order = np.argsort(inv, kind="stable")
    r = (uniq // ncols).astype(np.int64)
    indptr = np.zeros(nrows + 1, np.int64)
    np.add.at(indptr, r + 1, 1)
    indptr = np.cumsum(indptr)
    if indptr[-1] >= 2**31:
        raise ValueError(f"pattern has {indptr[-1]} nonzeros: exceeds the 32-bit index range")
    return BlockMap((nrows, ncols), indptr.astype(np.int32),
                    (uniq % ncols).astype(np.int32),
                    pos[order].astype(np.int64 if pos.size >= 2**31 else np.int32),
                    inv[order].astype(np.int32))


def element_dofs(conns: Sequence[np.ndarray]) -> np.ndarray:
    """Flat DOF numbers [ne_total, 24] of the stacked element groups, local dof 3*a + i."""
    return np.concatenate([(3 * np.asarray(c)[:, :, None] + np.arange(3)).reshape(-1, 24) for c in conns])


def build_blocks(conns: Sequence[np.ndarray], partition: DofPartition):
    """(K_ff upper-triangle BlockMap, K_fp BlockMap) for element groups sharing one node set.

    Element matrices of all groups are stacked in order, each flattened as
    [ne, 24, 24] with local dof 3*a + i.
    """
    dofs = element_dofs(conns)
    rows = np.repeat(dofs, 24, axis=1).ravel()      # entry (e, r, c) -> dofs[e, r]
    cols = np.tile(dofs, (1, 24)).ravel()           # -> dofs[e, c]
    fr, fc = partition.free_number[rows], partition.free_number[cols]
    pc = partition.prescribed_number[cols]
    nf, npres = partition.n_free, partition.n_prescribed
    ff = _block(fr, fc, (fr >= 0) & (fc >= 0) & (fr <= fc), nf, nf)
    fp = _block(fr, pc, (fr >= 0) & (pc >= 0), nf, npres)
    missing = np.setdiff1d(np.arange(nf), fr[fr >= 0])
    if missing.size:
        raise ValueError(f"{missing.size} free DOF(s) belong to no element "
                         f"(first: flat dof {partition.free[missing[0]]}); "
                         "prescribe them or remove the orphan nodes")
    return ff, fp


def assemble(element_matrices, select, target, nnz: int):
    """Block data [nnz] from stacked element matrices [ne_total, 24, 24].

    select/target: a BlockMap's arrays, passed as (jit) arguments.
    """
    vals = element_matrices.reshape(-1)[select]
    return jax.ops.segment_sum(vals, target, num_segments=nnz, indices_are_sorted=True)
