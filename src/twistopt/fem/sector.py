"""Sector assembly: the k-fold symmetric system's energy, residual and tangent from one element per
orbit of the turn.

At a k-fold symmetric state (u(R x) = R u(x), R the turn, the mesh and the materials' isotropy
mapping onto themselves) the element E = R^j(e) has the element matrix of e rotated:
K_E = Rb K_e Rb^T with Rb = diag(R^j) over its nodes (in the matching local order), and the rows
of P (`fem.cyclic.CyclicReduction`, u_f = P z) at E's nodes are R^j times those at e's.  So
P_E^T K_E P_E = P_e^T K_e P_e: every element of an orbit adds the same matrix to P^T K P, and

    P^T K P = sum over one element e per orbit of  s_e P_e^T K_e P_e,    P^T r = sum s_e P_e^T r_e,

s_e the orbit's size, and the energy is sum s_e E_e.  The Gauss-point work is then that of 1/k of
the elements, and the element matrices scatter straight into P^T K P's pattern (no whole-rod
K_ff data, no `tangent_map` product).  P_e is block diagonal: node a of e, the p-th turned image
of its orbit's lowest node (orbit of size s), gets R^p / sqrt(s) on that node's columns of z.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import jax
import jax.numpy as jnp

from .cyclic import CyclicReduction, _checked_orbits, node_turn_map, turn_powers
from .kernels import group_element_energies, group_residuals_and_tangents
from .sparsity import BlockMap, _block, assemble


@dataclass(frozen=True, eq=False)
class SectorGroup:
    """One element group's orbit representatives: conn [nr, 8] (an element per orbit), weight [nr]
    (the orbit's size), rotation [nr, 8, 3, 3] (P_e's node blocks: global component x column slot)
    and slots [nr, 24] (the column of z of slot 3 a + d, -1 where there is none); and for every
    element E of the group, which representative it is turned from (`element_orbits`)."""
    conn: np.ndarray
    weight: np.ndarray
    rotation: np.ndarray
    slots: np.ndarray
    which: np.ndarray
    power: np.ndarray
    local: np.ndarray


def element_orbits(conn: np.ndarray, perm: np.ndarray, k: int):
    """The orbits of the turn on the elements conn [ne, 8] (node map `perm`,
    `fem.cyclic.node_turn_map`): (representatives [nr] (the lowest element of every orbit), sizes [nr]
    (its number of elements), and per element E: which [ne] (its orbit's position in representatives),
    power [ne] (E is the representative turned `power` times) and local [ne, 8] (conn[E][local[E, a]] is
    node a of the representative, turned)).  ValueError where a turned element is not one of conn's (the
    group does not map onto itself)."""
    conn = np.asarray(conn)
    ne = conn.shape[0]
    index = {tuple(sorted(c)): e for e, c in enumerate(conn.tolist())}
    image = np.empty(ne, np.int64)
    for e, c in enumerate(perm[conn].tolist()):
        E = index.get(tuple(sorted(c)))
        if E is None:
            raise ValueError(f"symmetry = {k}: element {e} turned by 360/{k} degrees is not an element of its group")
        image[e] = E
    reps, sizes = [], []
    which, power, local = np.full(ne, -1, np.int64), np.zeros(ne, np.int64), np.zeros((ne, 8), np.int64)
    for e in range(ne):
        if which[e] >= 0:
            continue
        nodes, E, t = conn[e].copy(), e, 0
        while True:
            which[E], power[E] = len(reps), t
            pos = {int(n): a for a, n in enumerate(conn[E])}
            local[E] = [pos[int(n)] for n in nodes]
            E, t, nodes = int(image[E]), t + 1, perm[nodes]
            if E == e:
                break
        reps.append(e)
        sizes.append(t)
    return np.asarray(reps, np.int64), np.asarray(sizes, np.int64), which, power, local


def _node_orbits(X, mask, k: int):
    """Per node: its orbit's lowest node, the power p with node = perm^p(that node), the orbit's size."""
    perm = node_turn_map(X, k)
    axis, reps, orbit = _checked_orbits(perm, mask, k)
    nn = perm.size
    rep_of, power, size = np.arange(nn), np.zeros(nn, np.int64), np.ones(nn, np.int64)
    for j in range(k):
        rep_of[orbit[:, j]] = reps
        power[orbit[:, j]] = j
    size[orbit.ravel()] = k
    return perm, rep_of, power, size


def sector_groups(groups, X, partition, reduction: CyclicReduction) -> tuple:
    """`SectorGroup`s of the element groups for the reduction's k-fold turn."""
    k = reduction.k
    mask = partition.mask
    perm, rep_of, power, size = _node_orbits(np.asarray(X, np.float64), mask, k)
    Rp = turn_powers(k)
    out = []
    for g in groups:
        reps, sizes, which, power_e, local = element_orbits(g.conn, perm, k)
        conn = np.asarray(g.conn)[reps]
        rotation = Rp[power[conn]] / np.sqrt(size[conn])[..., None, None]          # [nr, 8, 3, 3]
        slots = reduction.columns[rep_of[conn]]                                     # [nr, 8, 3]
        out.append(SectorGroup(conn.astype(np.int32), sizes.astype(np.float64), rotation, slots.reshape(-1, 24),
                               which, power_e, local))
    return tuple(out)


def sector_pattern(sectors, m: int) -> BlockMap:
    """The upper-triangle CSR pattern of P^T K P from the representatives' slots, with the map from
    their stacked [nr, 24, 24] projected element matrices."""
    slots = np.concatenate([s.slots for s in sectors])
    rows = np.repeat(slots, 24, axis=1).ravel()
    cols = np.tile(slots, (1, 24)).ravel()
    return _block(rows, cols, (rows >= 0) & (cols >= 0) & (rows <= cols), m, m)


@dataclass(frozen=True, eq=False)
class Sector:
    """Compiled sector assembly of one topology: methods on the full displacement u [nnodes, 3]
    of a k-fold symmetric state (`fem.cyclic.SymmetricSystem` builds u from z).  Each group's
    Gauss-point pass is compiled once for its representatives and serves both the symmetric
    system's P^T K P and the whole rod's K_ff (`whole_tangent`, for the stability check), so a
    symmetric ramp never compiles the whole rod's kernels."""
    groups: tuple
    sectors: tuple
    pattern: BlockMap
    m: int
    arrays: dict
    _fns: dict

    def _passes(self, name, u, X, mats):
        return [f(u, X, mat, c) for f, mat, c in zip(self._fns[name], mats, self.arrays["conns"])]

    def energy(self, u, X, mats):
        return self._fns["energy"](self.arrays, u, X, mats)

    def residual(self, u, X, mats):
        return self._fns["finish_residual"](self.arrays, self._passes("residual_pass", u, X, mats))

    def residual_and_tangent(self, u, X, mats):
        return self._fns["finish_projected"](self.arrays, self._passes("pass", u, X, mats))

    def tangent(self, u, X, mats):
        return self.residual_and_tangent(u, X, mats)[1]

    def whole_tangent(self, u, X, mats):
        """The whole rod's K_ff upper-CSR data (its `fem.FESystem`'s pattern) at the symmetric state u,
        from the representatives' element matrices turned onto every element of their orbits."""
        return self._fns["finish_whole"](self.arrays, self._passes("pass", u, X, mats))

    def compiled_counts(self) -> dict:
        out = {}
        for name, f in self._fns.items():
            for i, g in enumerate(f if isinstance(f, tuple) else (f,)):
                out[f"sector_{name}" + (f"[{i}]" if isinstance(f, tuple) else "")] = g._cache_size()
        return out


def build_sector(groups, X, partition, reduction: CyclicReduction, whole_ff: BlockMap) -> Sector:
    """The sector assembly of `groups` (an `fem.FESystem`'s, whose K_ff pattern is `whole_ff`) for
    `reduction`; ValueError where a group does not map onto itself or the pattern differs from
    `reduction.pattern` (it must not)."""
    sectors = sector_groups(groups, X, partition, reduction)
    m = reduction.m
    pattern = sector_pattern(sectors, m)
    if (pattern.nnz != reduction.pattern.nnz or not np.array_equal(pattern.indptr, reduction.pattern.indptr)
            or not np.array_equal(pattern.indices, reduction.pattern.indices)):
        raise ValueError(f"symmetry = {reduction.k}: the sector's pattern differs from the reduction's")
    slots = np.concatenate([s.slots for s in sectors]).ravel()
    Rp = turn_powers(reduction.k)
    offsets = np.cumsum([0] + [s.conn.shape[0] for s in sectors])[:-1]
    # K_E[c, :, d, :] = R^p K_e[a, :, b, :] R^p^T with c = local[E, a]: gather rows through the inverse
    inverse = np.concatenate([np.argsort(s.local, axis=1) for s in sectors])
    arrays = dict(conns=tuple(jnp.asarray(s.conn) for s in sectors),
                  weights=tuple(jnp.asarray(s.weight) for s in sectors),
                  rotations=tuple(jnp.asarray(s.rotation) for s in sectors),
                  slots=jnp.asarray(np.where(slots >= 0, slots, m)),        # -1 -> a dropped extra entry
                  select=jnp.asarray(pattern.select), target=jnp.asarray(pattern.target),
                  which=jnp.asarray(np.concatenate([s.which + o for s, o in zip(sectors, offsets)])),
                  turns=jnp.asarray(np.concatenate([Rp[s.power] for s in sectors])),
                  inverse=jnp.asarray(inverse),
                  whole_select=jnp.asarray(whole_ff.select), whole_target=jnp.asarray(whole_ff.target))

    def project_r(r, Q, w):
        """s_e P_e^T r_e [nr, 24] (slot 3 a + d)."""
        ne = r.shape[0]
        return jnp.einsum("eaid,eai->ead", Q, r.reshape(ne, 8, 3)).reshape(ne, 24) * w[:, None]

    def project_K(K, Q, w):
        """s_e P_e^T K_e P_e [nr, 24, 24]."""
        ne = K.shape[0]
        KQ = jnp.einsum("eaibk,ebkf->eaibf", K.reshape(ne, 8, 3, 8, 3), Q)
        return jnp.einsum("eaid,eaibf->eadbf", Q, KQ).reshape(ne, 24, 24) * w[:, None, None]

    def residual_vector(arr, rs):
        rt = jnp.concatenate([project_r(r, Q, w) for r, Q, w in zip(rs, arr["rotations"], arr["weights"])])
        return jax.ops.segment_sum(rt.reshape(-1), arr["slots"], num_segments=m + 1)[:m]

    def finish_projected(arr, parts):
        Kt = jnp.concatenate([project_K(K, Q, w) for (_, K), Q, w in zip(parts, arr["rotations"], arr["weights"])])
        return (residual_vector(arr, [r for r, _ in parts]),
                assemble(Kt, arr["select"], arr["target"], pattern.nnz))

    def finish_whole(arr, parts):
        Ke = jnp.concatenate([K for _, K in parts]).reshape(-1, 8, 3, 8, 3)[arr["which"]]
        R = arr["turns"]
        Ke = jnp.einsum("eil,ealbm,ekm->eaibk", R, Ke, R)
        inv = arr["inverse"]
        Ke = jnp.take_along_axis(Ke, inv[:, :, None, None, None], axis=1)
        Ke = jnp.take_along_axis(Ke, inv[:, None, None, :, None], axis=3)
        return assemble(Ke.reshape(-1, 24, 24), arr["whole_select"], arr["whole_target"], whole_ff.nnz)

    def energy(arr, u, X, mats):
        return sum(jnp.sum(w * group_element_energies(g, u, X, mat, c))
                   for g, mat, c, w in zip(groups, mats, arr["conns"], arr["weights"]))

    fns = dict(energy=jax.jit(energy),
               **{"pass": tuple(jax.jit(lambda u, X, mat, c, g=g: group_residuals_and_tangents(g, u, X, mat, c))
                                for g in groups)},
               residual_pass=tuple(jax.jit(lambda u, X, mat, c, g=g: group_residuals_and_tangents(g, u, X, mat, c)[0])
                                   for g in groups),
               finish_residual=jax.jit(residual_vector), finish_projected=jax.jit(finish_projected),
               finish_whole=jax.jit(finish_whole))
    return Sector(tuple(groups), sectors, pattern, m, arrays, fns)
