"""The assembled FE system: energy, residual and sparse tangent of a model.

Design: `build_system` takes the static parts (element groups sharing one
node set, the Dirichlet partition), computes the sparsity pattern once, puts
all index arrays on the device once, and returns an `FESystem` whose methods
are jit-compiled pure functions of the dynamic values

    u_f [n_free], u_p [n_prescribed], X [nnodes, 3] (m), mats (tuple of PyTrees, one per group).

Index arrays are passed to the compiled functions as ARGUMENTS (closing over
them makes XLA constant-fold them for minutes).  The residual comes from the
Gauss-point stresses (equal to jax.grad of the total energy, `energy_gradient`);
the tangent is assembled from the per-point material tangents (see kernels.py)
into the upper-triangle CSR data of K_ff.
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

    def free_values(self, u) -> np.ndarray:
        """u_f [n_free] of a full displacement u [nnodes, 3] (the inverse of `displacement`)."""
        return np.asarray(u, dtype=np.float64).reshape(-1)[self.partition.free]

    def prescribed_values(self, u) -> np.ndarray:
        """u_p [n_prescribed] of a full displacement u [nnodes, 3]."""
        return np.asarray(u, dtype=np.float64).reshape(-1)[self.partition.prescribed]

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
        """dE/du_f [n_free] (N), from the Gauss-point stresses (equal to `energy_gradient`)."""
        return self._fns["residual"](self.arrays, u_f, u_p, X, mats)

    def energy_gradient(self, u_f, u_p, X, mats):
        """dE/du_f [n_free] (N) by jax.grad of the energy (the reference for `residual`)."""
        return self._fns["energy_gradient"](self.arrays, u_f, u_p, X, mats)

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

    def compiled_counts(self) -> dict:
        """{name: number of compiled versions} of every jitted function behind the methods
        (new values of the same shapes must not add any)."""
        out = {}
        for name, f in self._fns.items():
            for i, g in enumerate(getattr(f, "parts", (f,))):
                if hasattr(g, "_cache_size"):
                    out[name if i == 0 else f"{name}[{i}]"] = g._cache_size()
        return out


#: Up to this many elements an assembling method is one compiled executable; above it each
#: group's Gauss-point pass is compiled on its own and the assembly apart.  Measured on this
#: 2-core machine (/tmp/s19/ab2.py, 2026-12-17): one executable is 0.3-0.5 ms faster at
#: refinement 1 (320 elements), equal at 2 (2,560), 10-35 % slower at 3 (8,640; 71-77 against
#: 48-66 ms), where XLA's schedule of the larger arrays in one program loses.
FUSED_MAX_ELEMENTS = 4000

#: In the separately compiled form a group's Gauss-point pass runs over chunks of at most this
#: many elements, one compiled executable called once per chunk: the pass's intermediate arrays
#: then stay in cache.  Measured on this 2-core machine (/work/s30/chunk3.py, 2026-12-25, one
#: thread): the level-4 square's 10,240-element groups take 78-98 ms in one pass and 32-46 ms in
#: chunks of 1,536-2,048; 3.7 us per element up to ~2,560 elements, 8-9 us at 10,240.
CHUNK_ELEMENTS = 2048


def _chunked(conn: np.ndarray, size: int) -> tuple:
    """conn [ne, 8] as equal chunks of at most `size` elements (the last padded by repeating its
    last element, whose results the caller drops): one compiled shape for all of them."""
    nch = -(-conn.shape[0] // size)
    per = -(-conn.shape[0] // nch)
    padded = np.concatenate([conn, np.repeat(conn[-1:], nch * per - conn.shape[0], axis=0)])
    return tuple(padded[i * per:(i + 1) * per] for i in range(nch))


def build_system(groups: Sequence[ElementGroup], partition: DofPartition, X, *,
                 fused_max_elements: int = FUSED_MAX_ELEMENTS,
                 chunk_elements: int = CHUNK_ELEMENTS) -> FESystem:
    """Validate the mesh, build the pattern and compile-ready functions.

    groups: element groups sharing the node set of X [nnodes, 3] (m);
    partition: DofPartition of the same nnodes.  X is used only to check
    the elements here; every method takes the (dynamic) coordinates again.
    fused_max_elements: above this many elements the assembling methods run as separately
    compiled parts (`FUSED_MAX_ELEMENTS`), each group's pass over chunks of at most
    `chunk_elements` elements (`CHUNK_ELEMENTS`).
    """
    if int(chunk_elements) != chunk_elements or chunk_elements < 1:
        raise ValueError(f"chunk_elements = {chunk_elements}: allowed: an integer >= 1")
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

    def energy_gradient(arr, u_f, u_p, X, mats):
        return jax.grad(energy, argnums=1)(arr, u_f, u_p, X, mats)

    def linearised_residual(arr, u_f, u_p, X, mats, dmats):
        r, dr = jax.jvp(lambda mm: energy_gradient(arr, u_f, u_p, X, mm), (mats,), (dmats,))
        return r + dr

    def in_turn(kernel, u, X, mats, conns):
        """kernel(group, u, X, mat, conn) of every group inside one executable, one group after
        the other, the results materialised before the assembly reads them: without the
        barriers XLA interleaves the groups' Gauss-point arrays and fuses the assembly into
        their loops (refinement 2: 41-57 ms against 22-24 ms for separately compiled groups)."""
        out, dep = [], None
        for g, m, c in zip(groups, mats, conns):
            if dep is not None:
                dep, u = jax.lax.optimization_barrier((dep, u))
            out.append(kernel(g, u, X, m, c))
            dep = out[-1]
        return jax.lax.optimization_barrier(out)

    def element_residuals(group, u, X, mat, conn):
        return group_residuals_and_tangents(group, u, X, mat, conn)[0]

    # Finishing steps: element arrays of all groups -> assembled vectors / CSR data.
    def kff(arr, Ke):
        return assemble(Ke, arr["ff_select"], arr["ff_target"], ff.nnz)

    def finish_residual(arr, parts):
        re = jnp.concatenate(parts).reshape(-1)
        return jax.ops.segment_sum(re, arr["edofs"], num_segments=3 * nnodes)[arr["free"]]

    def finish_residual_and_tangent(arr, parts):
        return (finish_residual(arr, [r_e for r_e, _ in parts]),
                kff(arr, jnp.concatenate([K for _, K in parts])))

    def finish_blocks(arr, parts):
        Ke = jnp.concatenate(parts)
        return kff(arr, Ke), assemble(Ke, arr["fp_select"], arr["fp_target"], fp.nnz)

    finishes = dict(
        residual=(element_residuals, finish_residual),
        residual_and_tangent=(group_residuals_and_tangents, finish_residual_and_tangent),
        tangent=(group_tangents, lambda arr, parts: kff(arr, jnp.concatenate(parts))),
        tangent_blocks=(group_tangents, finish_blocks),
        element_matrices=(group_tangents, lambda arr, parts: jnp.concatenate(parts)))

    fns = dict(scatter=jax.jit(_u), energy=jax.jit(energy), total_energy=jax.jit(energy_full),
               full_residual=jax.jit(full_residual), energy_gradient=jax.jit(energy_gradient),
               linearised_residual=jax.jit(linearised_residual))
    if sum(g.n_elements for g in groups) <= fused_max_elements:
        # one executable per method
        def fused(kernel, finish):
            def method(arr, u_f, u_p, X, mats):
                _check_mats(mats)
                return finish(arr, in_turn(kernel, _u(arr, u_f, u_p), X, mats, arr["conns"]))
            return jax.jit(method)
        fns.update({name: fused(k, f) for name, (k, f) in finishes.items()})
    else:
        fns.update(_split_methods(groups, ff, fp, int(chunk_elements), fns["scatter"], _check_mats,
                                  {name: k for name, (k, _) in finishes.items()}, finish_residual, arrays))
    return FESystem(groups, partition, ff, fp, arrays, fns)


def _chunk_maps(block: BlockMap, starts, valid, entries: int = 576) -> tuple:
    """Per chunk (first element `starts[c]` of the stack, `valid[c]` real elements): the block's
    (select, target) restricted to that chunk's entries, select counted from the chunk's own
    first entry.  Targets stay sorted, so a chunk's entries scatter-add in the order of the whole
    stack's (`assemble`) and the data come out bit for bit the same."""
    element = np.asarray(block.select, np.int64) // entries
    out = []
    for s0, v in zip(starts, valid):
        keep = (element >= s0) & (element < s0 + v)
        out.append((jnp.asarray((block.select[keep] - s0 * entries).astype(np.int32)),
                    jnp.asarray(block.target[keep])))
    return tuple(out)


def _split_methods(groups, ff: BlockMap, fp: BlockMap, chunk_elements: int, scatter_fn, check_mats,
                   kernels: dict, finish_residual, arrays: dict) -> dict:
    """The assembling methods as separately compiled parts composed on the host: each group's
    Gauss-point pass (one executable per group and kernel) called on equal chunks of at most
    `chunk_elements` of its elements (`CHUNK_ELEMENTS`), then one executable that scatter-adds the
    chunks' element matrices into the CSR data chunk by chunk (no copy of the whole stack).
    `arrays` gains the chunks' connectivities and maps (they are arguments, not constants)."""
    passes = {k: tuple(jax.jit(lambda u, X, m, c, g=g, k=k: k(g, u, X, m, c)) for g in groups)
              for k in set(kernels.values())}
    owner, conns, starts, valid = [], [], [], []
    offset = 0
    for gi, g in enumerate(groups):
        for c, part in enumerate(_chunked(np.asarray(g.conn), chunk_elements)):
            owner.append(gi)
            conns.append(jnp.asarray(part))
            starts.append(offset + c * part.shape[0])
            valid.append(min(part.shape[0], g.n_elements - c * part.shape[0]))
        offset += g.n_elements
    arrays["chunk_conns"] = tuple(conns)
    arrays["ff_chunks"] = _chunk_maps(ff, starts, valid)
    arrays["fp_chunks"] = _chunk_maps(fp, starts, valid)

    def scatter_add(maps, Ks, nnz):
        data = jnp.zeros(nnz, Ks[0].dtype)
        for K, (sel, tgt) in zip(Ks, maps):
            data = data.at[tgt].add(K.reshape(-1)[sel], indices_are_sorted=True)
        return data

    def kff(arr, Ks):
        return scatter_add(arr["ff_chunks"], Ks, ff.nnz)

    def residual(arr, rs):
        return finish_residual(arr, [r[:v] for r, v in zip(rs, valid)])

    finishes = dict(
        residual=residual,
        residual_and_tangent=lambda arr, parts: (residual(arr, [r for r, _ in parts]), kff(arr, [K for _, K in parts])),
        tangent=kff,
        tangent_blocks=lambda arr, parts: (kff(arr, parts), scatter_add(arr["fp_chunks"], parts, fp.nnz)),
        element_matrices=lambda arr, parts: jnp.concatenate([K[:v] for K, v in zip(parts, valid)]))

    def split(kernel, finish):
        finish = jax.jit(finish)
        mine = passes[kernel]

        def method(arr, u_f, u_p, X, mats):
            check_mats(mats)
            u = scatter_fn(arr, u_f, u_p)
            return finish(arr, [mine[gi](u, X, mats[gi], c) for gi, c in zip(owner, arr["chunk_conns"])])
        method.parts = (finish,) + mine
        return method
    return {name: split(kernels[name], finishes[name]) for name in kernels}
