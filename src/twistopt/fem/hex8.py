"""Trilinear 8-node hexahedron (Q1) with 2x2x2 Gauss quadrature.

Design: the reference element (Gauss points, shape functions and their
reference gradients) is a set of small numpy constants; everything that
depends on node coordinates is a pure JAX function of ``X`` so that shape
gradients flow through the geometry.  Mesh validity is checked once, in numpy,
at set-up (`check_elements`); the differentiable path does no checking.

Local node order is VTK's: bottom face (zeta = -1) counter-clockwise from
(-1,-1), then the top face in the same order.
"""
from __future__ import annotations

import numpy as np
import jax.numpy as jnp

from .kinematics import det3, inv3

# Reference corner coordinates in VTK order, shape [8, 3].
CORNERS = np.array(
    [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
     [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], dtype=np.float64)

#: Gauss points [8, 3] (the corners scaled by 1/sqrt(3)) and weights [8].
GAUSS_POINTS = CORNERS / np.sqrt(3.0)
GAUSS_WEIGHTS = np.ones(8, dtype=np.float64)


def shape_values(xi: np.ndarray) -> np.ndarray:
    """Shape functions N_a(xi) at points xi [nq, 3] -> [nq, 8]."""
    xi = np.atleast_2d(xi)
    return np.prod(1.0 + xi[:, None, :] * CORNERS[None, :, :], axis=-1) / 8.0


def reference_gradients(xi: np.ndarray) -> np.ndarray:
    """dN_a/dxi_j at points xi [nq, 3] -> [nq, 8, 3]."""
    xi = np.atleast_2d(xi)
    f = 1.0 + xi[:, None, :] * CORNERS[None, :, :]          # [nq, 8, 3]
    out = np.empty(f.shape)
    for j in range(3):
        others = [k for k in range(3) if k != j]
        out[..., j] = CORNERS[None, :, j] * f[..., others[0]] * f[..., others[1]] / 8.0
    return out


_DN_GAUSS = reference_gradients(GAUSS_POINTS)   # [nq, 8, 3]


def element_geometry(X, conn):
    """Physical shape gradients and quadrature weights of every element.

    X: node coordinates [nnodes, 3] (m), a JAX array (differentiable).
    conn: connectivity [ne, 8] (int).
    Returns (dNdX [ne, nq, 8, 3] in 1/m, dV [ne, nq] = w_q det J_q in m^3).
    """
    Xe = X[conn]                                                  # [ne, 8, 3]
    jac = jnp.einsum("qaj,eai->eqij", _DN_GAUSS, Xe)              # dX_i/dxi_j
    det = det3(jac)
    inv = inv3(jac)                                               # dxi_j/dX_i = inv[j, i]
    dNdX = jnp.einsum("qaj,eqji->eqai", _DN_GAUSS, inv)
    return dNdX, det * GAUSS_WEIGHTS[None, :]


def check_elements(X, conn, *, rel_tol: float = 1e-12) -> None:
    """Raise ValueError if any element is inverted or degenerate.

    The Jacobian determinant is checked at the 8 Gauss points and the 8
    corners (a trilinear hex can fold between Gauss points); it must exceed
    rel_tol times the element's bounding-box volume.
    """
    X = np.asarray(X, dtype=np.float64)
    conn = np.asarray(conn)
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"X must have shape [nnodes, 3], got {X.shape}")
    if conn.ndim != 2 or conn.shape[1] != 8:
        raise ValueError(f"conn must have shape [ne, 8], got {conn.shape}")
    if conn.size and (conn.min() < 0 or conn.max() >= X.shape[0]):
        raise ValueError(f"conn entries must lie in [0, {X.shape[0] - 1}], "
                         f"got [{conn.min()}, {conn.max()}]")
    Xe = X[conn]
    pts = np.concatenate([GAUSS_POINTS, CORNERS])
    jac = np.einsum("qaj,eai->eqij", reference_gradients(pts), Xe)
    det = np.linalg.det(jac)                                      # [ne, 16]
    box = np.prod(Xe.max(axis=1) - Xe.min(axis=1), axis=-1) / 8.0  # det scale
    bad = det.min(axis=1) <= rel_tol * np.maximum(box, np.finfo(float).tiny)
    if np.any(bad):
        e = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"element {e} is inverted or degenerate: min det J = {det[e].min():.3e} "
            f"(must be > {rel_tol:g} x its box volume/8 = {box[e]:.3e}); "
            f"{int(bad.sum())} bad element(s) in total")
