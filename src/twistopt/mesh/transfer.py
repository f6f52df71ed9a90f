"""Nodal fields carried from one hex mesh of a rod to another of the same design (mesh sequencing).

Both meshes are a section extruded in layers (`mesh.actuator`: node i + j*nsec is section node i
on layer j).  A field of the source mesh is evaluated at the target's nodes with the source
elements' own shape functions -- bilinear on the section quad that holds the node, linear between
the two layers around it -- so a field the source mesh represents exactly (an affine one) arrives
exactly, and a converged state of a coarse mesh becomes a start for a finer one that is already
close to its equilibrium (nested iteration: `models.full3d.prolong`).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from twistopt.fem import quad4


class Interpolation(NamedTuple):
    """Target node t takes sum_k weights[t, k] * field[nodes[t, k]] of the source field."""
    nodes: np.ndarray       # [n_target, 8] source node ids
    weights: np.ndarray     # [n_target, 8], each row sums to 1

    def apply(self, field) -> np.ndarray:
        """The source field [n_source, ...] at the target nodes -> [n_target, ...]."""
        f = np.asarray(field, dtype=np.float64)
        w = self.weights.reshape(self.weights.shape + (1,) * (f.ndim - 1))
        return np.sum(w * f[self.nodes], axis=1)


def locate_in_quads(xy, quads, points, *, tol: float = 1e-7):
    """For each point [m, 2], the quad of (xy [nn, 2], quads [nq, 4]) that holds it and its
    bilinear shape-function weights -> (quad ids [m], weights [m, 4]).

    Each point is tried against the quads whose bounding box holds it, by Newton inversion of the
    bilinear map; the quad whose local coordinates exceed [-1, 1] least wins, and a point that no
    quad holds to within `tol` (in local coordinates) raises ValueError."""
    xy = np.asarray(xy, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    quads = np.asarray(quads)
    corners = xy[quads]                                      # [nq, 4, 2]
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    pad = 1e-9 * np.max(hi - lo)
    inside = np.all((points[:, None, :] >= lo[None] - pad) & (points[:, None, :] <= hi[None] + pad), axis=-1)
    pi, qi = np.nonzero(inside)                              # candidate (point, quad) pairs
    c = corners[qi]                                          # [k, 4, 2]
    p = points[pi]
    xi = np.zeros((pi.size, 2))
    with np.errstate(all="ignore"):
        for _ in range(30):
            N, dN = quad4.shape_values(xi), quad4.shape_gradients(xi)
            r = np.einsum("ka,kai->ki", N, c) - p
            J = np.einsum("kai,kaj->kij", c, dN)            # dx_i / dxi_j
            det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
            step = np.stack([J[:, 1, 1] * r[:, 0] - J[:, 0, 1] * r[:, 1],
                             -J[:, 1, 0] * r[:, 0] + J[:, 0, 0] * r[:, 1]], axis=-1) / det[:, None]
            xi = np.clip(xi - step, -4.0, 4.0)               # a quad beside the point must not run off
        N = quad4.shape_values(xi)
        miss = np.linalg.norm(np.einsum("ka,kai->ki", N, c) - p, axis=-1)
        outside = np.max(np.abs(xi), axis=-1) - 1.0
        # a clipped inversion can end beside the point: count only those that hit it
        outside = np.where(np.isfinite(outside) & (miss <= 1e-9 * np.max(hi - lo)), outside, np.inf)
    best = np.full(points.shape[0], np.inf)
    np.minimum.at(best, pi, outside)
    if np.any(best > tol):
        i = int(np.argmax(best))
        raise ValueError(f"point {points[i].tolist()} lies in no quad of the source section (nearest by "
                         f"{best[i]:.3g} in local coordinates, allowed {tol:g}): the meshes are not of one section")
    win = np.flatnonzero(outside == best[pi])
    win = win[np.unique(pi[win], return_index=True)[1]]     # one winning pair per point, in point order
    weights = quad4.shape_values(np.clip(xi[win], -1.0, 1.0))
    return qi[win], weights


def locate_in_layers(z_layers, z, *, tol: float = 1e-9):
    """The layer interval [z_layers[j], z_layers[j + 1]] holding each z [m] and the linear weight
    of its upper end -> (j [m], t [m]); z_layers strictly increasing."""
    zl = np.asarray(z_layers, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    if zl.ndim != 1 or zl.size < 2 or np.any(np.diff(zl) <= 0):
        raise ValueError("z_layers must be a strictly increasing 1-D array of >= 2 values")
    span = zl[-1] - zl[0]
    if np.any(z < zl[0] - tol * span) or np.any(z > zl[-1] + tol * span):
        raise ValueError(f"z from {z.min():.6g} to {z.max():.6g} leaves the source rod "
                         f"[{zl[0]:.6g}, {zl[-1]:.6g}]")
    j = np.clip(np.searchsorted(zl, z, side="right") - 1, 0, zl.size - 2)
    t = np.clip((z - zl[j]) / (zl[j + 1] - zl[j]), 0.0, 1.0)
    return j, t


def rod_interpolation(source_topology, source_X, target_topology, target_X) -> Interpolation:
    """The interpolation of nodal fields from one extruded rod mesh (topology, reference
    coordinates [nn, 3]) to another: both must be prismatic (every layer the same section)."""
    def split(topology, X, name):
        X = np.asarray(X, dtype=np.float64)
        ns = topology.section.nnodes
        layers = X.reshape(-1, ns, 3)
        if np.max(np.abs(layers[:, :, :2] - layers[:1, :, :2])) > 1e-12 * np.max(np.abs(X)):
            raise ValueError(f"the {name} mesh is not prismatic (its layers hold different sections)")
        return layers[0, :, :2], layers[:, 0, 2], ns
    sxy, sz, sns = split(source_topology, source_X, "source")
    txy, tz, tns = split(target_topology, target_X, "target")
    quad, wq = locate_in_quads(sxy, source_topology.section.quads, txy)
    j, t = locate_in_layers(sz, tz)
    corner = np.asarray(source_topology.section.quads)[quad]        # [tns, 4] section node ids
    # target node (layer l, section node i) <- corners of quad(i) on source layers j(l), j(l) + 1
    lower = corner[None, :, :] + (j * sns)[:, None, None]           # [nl, tns, 4]
    nodes = np.concatenate([lower, lower + sns], axis=-1).reshape(-1, 8)
    w = np.concatenate([wq[None] * (1.0 - t)[:, None, None], wq[None] * t[:, None, None]], axis=-1)
    return Interpolation(nodes, w.reshape(-1, 8))
