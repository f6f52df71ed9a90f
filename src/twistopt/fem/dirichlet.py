"""Dirichlet conditions as a partition of the degrees of freedom.

Design: a boolean mask on [nnodes, 3] marks prescribed DOFs; the partition
stores the (static, numpy) flat indices of the free and prescribed DOFs.
Prescribed values are a dynamic array ``u_p`` [n_prescribed] supplied at
every call, so moving a boundary never recompiles.  Flat DOF index = 3*node + i.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import jax.numpy as jnp


@dataclass(frozen=True, eq=False)
class DofPartition:
    """Free/prescribed split of the DOFs of a [nnodes, 3] displacement field.

    mask: [nnodes, 3] bool, True where the DOF is prescribed.
    """
    mask: np.ndarray

    def __post_init__(self):
        m = np.asarray(self.mask)
        if m.ndim != 2 or m.shape[1] != 3:
            raise ValueError(f"mask must have shape [nnodes, 3], got {m.shape}")
        if m.dtype != bool:
            raise ValueError(f"mask must be boolean, got dtype {m.dtype}")
        if m.all():
            raise ValueError("mask prescribes every DOF; at least one must be free")
        m = m.copy()
        m.setflags(write=False)
        object.__setattr__(self, "mask", m)
        free = np.flatnonzero(~m.ravel()).astype(np.int32)
        pres = np.flatnonzero(m.ravel()).astype(np.int32)
        # number of each DOF within its own block (-1 where it is not in it)
        fnum = np.full(m.size, -1, np.int32)
        fnum[free] = np.arange(free.size, dtype=np.int32)
        pnum = np.full(m.size, -1, np.int32)
        pnum[pres] = np.arange(pres.size, dtype=np.int32)
        for name, val in (("free", free), ("prescribed", pres),
                          ("free_number", fnum), ("prescribed_number", pnum)):
            val.setflags(write=False)
            object.__setattr__(self, name, val)

    @property
    def nnodes(self) -> int:
        return int(self.mask.shape[0])

    @property
    def n_free(self) -> int:
        return int(self.free.size)

    @property
    def n_prescribed(self) -> int:
        return int(self.prescribed.size)


def scatter(u_f, u_p, free, prescribed, nnodes: int):
    """Full displacement [nnodes, 3] from free values u_f [nf] and prescribed u_p [np].

    free/prescribed are the partition's index arrays (pass them as jit
    arguments, not closure constants).
    """
    u = jnp.zeros(3 * nnodes, dtype=jnp.result_type(u_f, u_p))
    u = u.at[free].set(u_f).at[prescribed].set(u_p)
    return u.reshape(nnodes, 3)


def gather(u, index):
    """Flat values of a [nnodes, 3] field at flat DOF indices index -> [len(index)]."""
    return u.reshape(-1)[index]
