"""Geometric observables of a deformed actuator (pure geometry, no FE).

Design: every observable is a pure function of node coordinates (reference
X_ref, current x_cur, in m) and static index arrays; the differentiable ones
(rotations, twist rate, volume ratios) are jnp and jit-able so objectives can
be built on them.
- Rotation of a node set: the z-rotation of the best-fit rigid motion (2-D
  Procrustes about the centroids): angle = atan2(sum w cross, sum w dot).  Exact for
  rigid motions, in (-pi, pi]; `unwrap` / `unwrap_angles` make it continuous
  along a load path or along z (twists exceed 2 pi).  The actuator's end twist
  weights each node by its tributary area (`section_node_areas`): the fit of the
  whole face, int |Q p + c - y|^2 dA, what a distributing coupling measures.
  Equal node weights would weight the face by the mesh's node density: on a
  mesh graded towards the strips that read the 300.5 K twist up to 7 % higher
  than the face's own fit, and each mesh family converged to its own limit.
- Volume ratios integrate det F exactly for trilinear hexes (2x2x2 Gauss) and
  for the reduced model's cross-section kinematics (2x2 Gauss on quads).
- Interpenetration of strips is a detection/report tool (numpy, not
  differentiable): loop vertices of one body tested inside another's deformed
  cross-section polygon, per node layer, projected onto the xy plane.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from twistopt.fem import hex8, quad4

__all__ = ["wrap_angle", "section_node_areas", "end_rotation", "layer_rotations", "unwrap", "unwrap_angles", "twist_rate",
           "volume_ratio", "section_volume_ratio", "max_hencky", "polygon_penetration",
           "Interpenetration", "strip_interpenetration"]

_TWO_PI = 2.0 * np.pi


def wrap_angle(x) -> jax.Array:
    """Map angles (rad) to (-pi, pi]."""
    x = jnp.asarray(x, dtype=jnp.float64)
    return x - _TWO_PI * jnp.ceil((x - np.pi) / _TWO_PI)


def section_node_areas(xy, quads) -> jax.Array:
    """Tributary area int N_i dA of every node of a bilinear quad mesh [nnodes] (m^2).

    xy: [nnodes, 2] (or more columns; x, y used) reference coordinates; quads: [nq, 4]
    static node ids (either orientation).  2x2 Gauss, exact for bilinear quads; the
    areas sum to the mesh's area.  jnp, so differentiable w.r.t. xy (the design).
    """
    xy = jnp.asarray(xy)[:, :2]
    q = np.asarray(quads)
    jac = jnp.einsum("gaj,eai->egij", _QUAD_DN, xy[q])                  # [nq, 4 gauss, 2, 2]
    det = jnp.abs(jac[..., 0, 0] * jac[..., 1, 1] - jac[..., 0, 1] * jac[..., 1, 0])
    contrib = jnp.einsum("eg,ga->ea", det, _QUAD_N)                     # [nq, 4 nodes]
    return jnp.zeros(xy.shape[0], dtype=xy.dtype).at[q.reshape(-1)].add(contrib.reshape(-1))


def end_rotation(X_ref, x_cur, weights=None) -> jax.Array:
    """Rotation about z (rad, in (-pi, pi]) of the best-fit rigid motion of a node set.

    X_ref, x_cur: [..., N, 2 or 3] reference / current coordinates of the same N
    nodes (only x, y are used).  Leading axes are batched.
    weights: [N] >= 0 (e.g. `section_node_areas`): minimise sum w |Q P + c - x|^2,
    centroids weighted alike; None: equal weights.
    """
    P = jnp.asarray(X_ref)[..., :2]
    Q = jnp.asarray(x_cur)[..., :2]
    w = jnp.ones(P.shape[-2], dtype=P.dtype) if weights is None else jnp.asarray(weights)
    w = w / jnp.sum(w)
    P = P - jnp.sum(w[:, None] * P, axis=-2, keepdims=True)
    Q = Q - jnp.sum(w[:, None] * Q, axis=-2, keepdims=True)
    cross = jnp.sum(w * (P[..., 0] * Q[..., 1] - P[..., 1] * Q[..., 0]), axis=-1)
    dot = jnp.sum(w * (P[..., 0] * Q[..., 0] + P[..., 1] * Q[..., 1]), axis=-1)
    return wrap_angle(jnp.arctan2(cross, dot))


def layer_rotations(X_ref, x_cur, nsec: int, weights=None) -> jax.Array:
    """Wrapped rotation [nlayers] of every node layer of an extruded mesh.

    Node i + j*nsec is section node i in layer j (`mesh.actuator` numbering).
    weights: [nsec] per section node (the same in every layer), or None (equal).
    """
    X_ref, x_cur = jnp.asarray(X_ref), jnp.asarray(x_cur)
    if X_ref.shape[0] % nsec:
        raise ValueError(f"nsec = {nsec} does not divide the node count {X_ref.shape[0]}")
    shape = (X_ref.shape[0] // nsec, nsec, X_ref.shape[1])
    return end_rotation(X_ref.reshape(shape), x_cur.reshape(shape), weights)


def unwrap(previous_unwrapped, new_wrapped) -> jax.Array:
    """Continue an unwrapped angle: the value congruent to new_wrapped (mod 2 pi)
    nearest to previous_unwrapped.  Valid while steps change the angle by < pi."""
    prev = jnp.asarray(previous_unwrapped, dtype=jnp.float64)
    return prev + wrap_angle(jnp.asarray(new_wrapped) - prev)


def unwrap_angles(angles, axis: int = 0) -> jax.Array:
    """Unwrap a sequence of wrapped angles [..., n, ...] along ``axis`` (starts at angles[0])."""
    a = jnp.moveaxis(jnp.asarray(angles, dtype=jnp.float64), axis, 0)
    steps = wrap_angle(jnp.diff(a, axis=0))
    out = jnp.concatenate([a[:1], a[:1] + jnp.cumsum(steps, axis=0)], axis=0)
    return jnp.moveaxis(out, 0, axis)


def twist_rate(section_angles, z, middle: tuple[float, float] = (0.25, 0.75)) -> jax.Array:
    """Least-squares slope d(theta)/dz (rad/m) over the middle region of the rod.

    section_angles: [nz] rotations of the node layers (wrapped or not; they are
        unwrapped along z, so consecutive layers must differ by < pi).
    z: [nz] layer positions (m), concrete (the region is selected statically).
    middle: fractions (lo, hi) of the z range kept, away from the clamp and free end.
    """
    z_np = np.asarray(z, dtype=np.float64)
    lo, hi = middle
    if not 0.0 <= lo < hi <= 1.0:
        raise ValueError(f"middle = {middle!r}: need 0 <= lo < hi <= 1")
    z0, z1 = z_np.min(), z_np.max()
    keep = np.flatnonzero((z_np >= z0 + lo * (z1 - z0) - 1e-12 * (z1 - z0))
                          & (z_np <= z0 + hi * (z1 - z0) + 1e-12 * (z1 - z0)))
    if len(keep) < 2:
        raise ValueError(f"the middle region {middle!r} of the rod holds {len(keep)} of its {len(z_np)} node layers; "
                         f"the mid-length twist rate needs >= 2: use >= 4 axial element layers (resolution nz)")
    theta = unwrap_angles(section_angles)[keep]
    zk = jnp.asarray(z_np[keep])
    dz = zk - zk.mean()
    return jnp.sum(dz * (theta - theta.mean())) / jnp.sum(dz * dz)


# ----------------------------------------------------------------------------- volume

# reference elements (hex8: VTK node order; quad4: counter-clockwise), at their Gauss points
_HEX_DN_GAUSS = hex8.reference_gradients(hex8.GAUSS_POINTS)                          # [8, 8, 3]
_QUAD_N = quad4.N_GAUSS                                                              # [4, 4]
_QUAD_DN = quad4.DN_GAUSS                                                            # [4, 4, 2]


def _hex_volumes(X, cells):
    jac = jnp.einsum("qaj,eai->eqij", _HEX_DN_GAUSS, X[cells])
    return jnp.linalg.det(jac).sum(axis=1)


def volume_ratio(X_ref, x_cur, cells, cell_mask=None) -> jax.Array:
    """Current over reference volume of the (masked) hex8 cells, exact for trilinear maps.

    cells [ne, 8] (VTK order); cell_mask [ne] bool (e.g. phase == GEL for the core).
    """
    cells = np.asarray(cells)
    if cell_mask is not None:
        cells = cells[np.asarray(cell_mask, dtype=bool)]
    return _hex_volumes(jnp.asarray(x_cur), cells).sum() / _hex_volumes(jnp.asarray(X_ref), cells).sum()


def section_volume_ratio(X_sec, p, quads, tau, lambda_z, cell_mask=None) -> jax.Array:
    """Volume ratio per unit length of the reduced model y = Q(tau Z) p(X, Y) + lambda_z Z e_z.

    X_sec [nsec, 2] (m): reference section; p [nsec, 3] (m): deformed section
    (with warping p_z); quads [nq, 4] counter-clockwise; tau (rad/m), lambda_z (-).
    Returns int det F dA / int dA with F = Q [p_X, p_Y, tau e_z x p + lambda_z e_z];
    exact on bilinear quads (det F dA is of degree <= 2 per reference variable).
    """
    quads = np.asarray(quads)
    if cell_mask is not None:
        quads = quads[np.asarray(cell_mask, dtype=bool)]
    Xe, pe = jnp.asarray(X_sec)[quads], jnp.asarray(p)[quads]             # [nq, 4, 2], [nq, 4, 3]
    dX = jnp.einsum("gaj,eai->egij", _QUAD_DN, Xe)                         # [nq, 4, 2, 2]
    ref = jnp.linalg.det(dX).sum()
    pxi = jnp.einsum("ga,eai->egi", _QUAD_DN[..., 0], pe)
    peta = jnp.einsum("ga,eai->egi", _QUAD_DN[..., 1], pe)
    pg = jnp.einsum("ga,eai->egi", _QUAD_N, pe)
    ez = jnp.array([0.0, 0.0, 1.0])
    v = tau * jnp.cross(jnp.broadcast_to(ez, pg.shape), pg) + lambda_z * ez
    cur = jnp.sum(pxi * jnp.cross(peta, v))
    return cur / ref


def hencky_extremes(F) -> tuple[jax.Array, jax.Array]:
    """(largest absolute principal logarithmic strain, smallest eigenvalue of C = F^T F) over a
    batch F [..., 3, 3]; jit-able (the caller checks the eigenvalue: <= 0 is a singular F)."""
    F = jnp.asarray(F, dtype=jnp.float64)
    lam = jnp.linalg.eigvalsh(jnp.swapaxes(F, -1, -2) @ F)
    return jnp.max(jnp.abs(0.5 * jnp.log(lam))), jnp.min(lam)


def max_hencky(F) -> jax.Array:
    """Largest absolute principal logarithmic strain over a batch F [..., 3, 3]."""
    hencky, c_min = hencky_extremes(F)
    if not isinstance(c_min, jax.core.Tracer) and not bool(c_min > 0):
        raise ValueError("max_hencky: singular deformation gradient (F^T F has an eigenvalue <= 0)")
    return hencky


# ----------------------------------------------------------------------------- contact check

def _inside(points, poly):
    """Even-odd point-in-polygon: points [m, 2], closed polygon vertices [k, 2] -> bool [m]."""
    a, b = poly, np.roll(poly, -1, axis=0)
    y = points[:, 1:2]
    straddle = (a[None, :, 1] > y) != (b[None, :, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = a[None, :, 0] + (y - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / (b[None, :, 1] - a[None, :, 1])
    hits = straddle & (points[:, 0:1] < x_cross)
    return hits.sum(axis=1) % 2 == 1


def _distance_to_boundary(points, poly):
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    ab2 = np.sum(ab * ab, axis=1)
    ab2 = np.where(ab2 > 0.0, ab2, 1.0)          # a collapsed edge is its end point (t = 0)
    t = np.clip(np.einsum("mki,ki->mk", points[:, None, :] - a[None], ab) / ab2, 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=-1).min(axis=1)


def polygon_penetration(points, polygons) -> np.ndarray:
    """Penetration depths between bodies: depth[p, q] = max over points of body p
    inside polygon q of their distance to q's boundary (0 if none; diagonal 0).

    points: sequence of [m_p, 2] test points per body; polygons: sequence of
    [k_q, 2] closed polygons (same bodies, same order).  Units of the input.
    """
    nb = len(polygons)
    depth = np.zeros((nb, nb))
    for p in range(nb):
        pts = np.asarray(points[p], dtype=np.float64)
        for q in range(nb):
            if p == q or len(pts) == 0:
                continue
            poly = np.asarray(polygons[q], dtype=np.float64)
            lo, hi = poly.min(axis=0), poly.max(axis=0)       # cheap bounding-box cull
            cand = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
            if len(cand):
                ins = _inside(cand, poly)
                if ins.any():
                    depth[p, q] = _distance_to_boundary(cand[ins], poly).max()
    return depth


class Interpenetration(NamedTuple):
    """max_depth (m) and pairs: tuple of (layer, body_p, body_q, depth) with depth > tol;
    bodies 0..n-1 are strips, n is the gel core (when a core loop was given)."""
    max_depth: float
    pairs: tuple


def strip_interpenetration(x_cur, strip_loops, nsec: int, core_loop=None, tol: float = 0.0) -> Interpenetration:
    """Detect interpenetration of distinct strips (and strips with the core) layer by layer.

    x_cur: [nnodes, 3] current coordinates (m) of an extruded mesh (node
    i + j*nsec); strip_loops [n, k]: section node ids of each strip's boundary;
    core_loop [k_c]: the core boundary (optional).  Each layer's loops are
    projected onto xy (coarse: the deformed layer is not exactly planar) and
    every loop vertex of one body is tested inside the others' polygons.
    tol (m): depths <= tol are not reported (shared bonded nodes give 0).
    """
    x = np.asarray(x_cur, dtype=np.float64)
    if x.shape[0] % nsec:
        raise ValueError(f"nsec = {nsec} does not divide the node count {x.shape[0]}")
    loops = [np.asarray(lp) for lp in strip_loops] + ([np.asarray(core_loop)] if core_loop is not None else [])
    pairs, worst = [], 0.0
    for j in range(x.shape[0] // nsec):
        polys = [x[lp + j * nsec, :2] for lp in loops]
        depth = polygon_penetration(polys, polys)
        worst = max(worst, float(depth.max()))
        for p, q in zip(*np.nonzero(depth > tol)):
            pairs.append((j, int(p), int(q), float(depth[p, q])))
    return Interpenetration(max_depth=worst, pairs=tuple(pairs))
