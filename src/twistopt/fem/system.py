"""The assembled FE system: energy, residual and sparse tangent of a model.

Design: `build_system` takes the static parts (element groups sharing one
node set, the Dirichlet partition), computes the sparsity pattern once, puts
all index arrays on the device once, and returns an `FESystem` whose methods
are jit-compiled pure functions of the dynamic values

    u_f [n_free], u_p [n_prescribed], X [nnodes, 3] (m), mats (tuple of PyTrees, one per group).

Index arrays are passed to the compiled functions as ARGUMENTS (closing over
them makes XLA constant-fold them for minutes).  The residual is jax.grad of
the total energy; the tangent is assembled from the per-point material
tangents (see kernels.py) into the upper-triangle CSR data of K_ff.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import jax
import jax.numpy as jnp

from .dirichlet import DofPartition, scatter
from .groups import ElementGroup
from .hex8 import check_elements
from .kernels import group_energy, group_residuals_and_tangents, group_tangents
from .sparsity import BlockMap, assemble, build_blocks, element_dofs


@dataclass(frozen=True, eq=False)
class FESystem:
    """Compiled energy/residual/tangent of one topology (build with `build_system`).

    ff: BlockMap of K_ff (upper triangle CSR); fp: BlockMap of K_fp (full CSR).
    All methods take (u_f, u_p, X, mats); see the module docstring for shapes.
    """
    groups: tuple
    partition: DofPartition
    ff: BlockMap
    fp: BlockMap
    arrays: dict
    _fns: dict

    @property
    def nnodes(self) -> int:
        return self.partition.nnodes

    def displacement(self, u_f, u_p):
        """Full displacement [nnodes, 3] (m)."""
        return self._fns["scatter"](self.arrays, u_f, u_p)

    def energy(self, u_f, u_p, X, mats):
        """Total stored energy (J)."""
        return self._fns["energy"](self.arrays, u_f, u_p, X, mats)

    def total_energy(self, u, X, mats):
        """Total stored energy (J) of a full displacement u [nnodes, 3] (m)."""
        return self._fns["total_energy"](self.arrays, u, X, mats)

    def full_residual(self, u, X, mats):
        """dE/du at every DOF [nnodes, 3] (N): out-of-balance force, = reaction at prescribed DOFs."""
        return self._fns["full_residual"](self.arrays, u, X, mats)

    def residual(self, u_f, u_p, X, mats):
        """dE/du_f [n_free] (N)."""
        return self._fns["residual"](self.arrays, u_f, u_p, X, mats)

    def linearised_residual(self, u_f, u_p, X, mats, dmats):
        """r_f + dr_f/dmats . dmats [n_free] (N): the load-stepping predictor's right-hand
        side for a change of the material/stimulus PyTree (compiled once per topology)."""
        return self._fns["linearised_residual"](self.arrays, u_f, u_p, X, mats, dmats)

    def residual_and_tangent(self, u_f, u_p, X, mats):
        """(r_f [n_free], K_ff upper-CSR data [ff.nnz]) at one state."""
        return self._fns["residual_and_tangent"](self.arrays, u_f, u_p, X, mats)

    def tangent(self, u_f, u_p, X, mats):
        """K_ff upper-CSR data [ff.nnz] (N/m)."""
        return self._fns["tangent"](self.arrays, u_f, u_p, X, mats)

    def tangent_blocks(self, u_f, u_p, X, mats):
        """(K_ff upper-CSR data [ff.nnz], K_fp CSR data [fp.nnz])."""
        return self._fns["tangent_blocks"](self.arrays, u_f, u_p, X, mats)

    def element_matrices(self, u_f, u_p, X, mats):
        """Stacked element tangents of all groups [ne_total, 24, 24]."""
        return self._fns["element_matrices"](self.arrays, u_f, u_p, X, mats)


def build_system(groups: Sequence[ElementGroup], partition: DofPartition, X) -> FESystem:
    """Validate the mesh, build the pattern and compile-ready functions.

    groups: element groups sharing the node set of X [nnodes, 3] (m);
    partition: DofPartition of the same nnodes.  X is used only to check
    the elements here; every method takes the (dynamic) coordinates again.
    """
    groups = tuple(groups)
    if not groups:
        raise ValueError("groups must contain at least one ElementGroup, got none")
    for g in groups:
        if not isinstance(g, ElementGroup):
            raise ValueError(f"groups must hold ElementGroup objects, got {type(g)}")
    X = np.asarray(X, dtype=np.float64)
    if X.shape != (partition.nnodes, 3):
        raise ValueError(f"X must have shape ({partition.nnodes}, 3) to match the "
                         f"partition, got {X.shape}")
    for g in groups:
        try:
            check_elements(X, g.conn)
        except ValueError as err:
            raise ValueError(f"group {g.name!r}: {err}") from None
    ff, fp = build_blocks([g.conn for g in groups], partition)
    nnodes = partition.nnodes
    arrays = dict(
        conns=tuple(jnp.asarray(g.conn) for g in groups),
        edofs=jnp.asarray(element_dofs([g.conn for g in groups]).reshape(-1)),
        free=jnp.asarray(partition.free), prescribed=jnp.asarray(partition.prescribed),
        ff_select=jnp.asarray(ff.select), ff_target=jnp.asarray(ff.target),
        fp_select=jnp.asarray(fp.select), fp_target=jnp.asarray(fp.target),
    )

    def _check_mats(mats):
        if not isinstance(mats, (tuple, list)) or len(mats) != len(groups):
            raise ValueError(f"mats must be a tuple of {len(groups)} material PyTrees "
                             f"(one per group), got {type(mats).__name__} of length "
                             f"{len(mats) if isinstance(mats, (tuple, list)) else 'n/a'}")

    def energy_full(arr, u, X, mats):
        _check_mats(mats)
        return sum(group_energy(g, u, X, m, c) for g, m, c in zip(groups, mats, arr["conns"]))

    def _u(arr, u_f, u_p):
        return scatter(u_f, u_p, arr["free"], arr["prescribed"], nnodes)

    def energy(arr, u_f, u_p, X, mats):
        return energy_full(arr, _u(arr, u_f, u_p), X, mats)

    def full_residual(arr, u, X, mats):
        return jax.grad(energy_full, argnums=1)(arr, u, X, mats)

    def residual(arr, u_f, u_p, X, mats):
        return jax.grad(energy, argnums=1)(arr, u_f, u_p, X, mats)

    def linearised_residual(arr, u_f, u_p, X, mats, dmats):
        r, dr = jax.jvp(lambda mm: residual(arr, u_f, u_p, X, mm), (mats,), (dmats,))
        return r + dr

    def in_turn(kernel, u, X, mats, conns):
        """kernel(group, u, X, mat, conn) of every group, one group after the other: without
        the barrier XLA interleaves the groups' Gauss-point arrays, and at refinement 2 the
        doubled working set made the pass 1.7x slower (36 against 21 ms, measured)."""
        out, dep = [], None
        for g, m, c in zip(groups, mats, conns):
            if dep is not None:
                dep, u = jax.lax.optimization_barrier((dep, u))
            out.append(kernel(g, u, X, m, c))
            dep = out[-1]
        return out

    def element_matrices(arr, u_f, u_p, X, mats):
        _check_mats(mats)
        u = _u(arr, u_f, u_p)
        return jnp.concatenate(in_turn(group_tangents, u, X, mats, arr["conns"]))

    def kff(arr, Ke):
        return assemble(Ke, arr["ff_select"], arr["ff_target"], ff.nnz)

    def tangent(arr, u_f, u_p, X, mats):
        return kff(arr, element_matrices(arr, u_f, u_p, X, mats))

    def residual_and_tangent(arr, u_f, u_p, X, mats):
        # one pass over the Gauss points: the element residuals come from the same stresses
        # as the tangents (equal to jax.grad of the energy, tests)
        _check_mats(mats)
        u = _u(arr, u_f, u_p)
        parts = in_turn(group_residuals_and_tangents, u, X, mats, arr["conns"])
        re = jnp.concatenate([r_e for r_e, _ in parts]).reshape(-1)
        r = jax.ops.segment_sum(re, arr["edofs"], num_segments=3 * nnodes)
        return r[arr["free"]], kff(arr, jnp.concatenate([K for _, K in parts]))

    def tangent_blocks(arr, u_f, u_p, X, mats):
        Ke = element_matrices(arr, u_f, u_p, X, mats)
        return kff(arr, Ke), assemble(Ke, arr["fp_select"], arr["fp_target"], fp.nnz)

    fns = dict(scatter=jax.jit(_u), energy=jax.jit(energy), total_energy=jax.jit(energy_full),
               full_residual=jax.jit(full_residual), residual=jax.jit(residual),
               linearised_residual=jax.jit(linearised_residual),
               tangent=jax.jit(tangent), residual_and_tangent=jax.jit(residual_and_tangent),
               tangent_blocks=jax.jit(tangent_blocks),
               element_matrices=jax.jit(element_matrices))
    return FESystem(groups, partition, ff, fp, arrays, fns)
