"""Bilinear 4-node quadrilateral (Q1) reference element with 2x2 Gauss quadrature.

Design: one home for the reference quad (corners, Gauss points, shape functions and their
reference gradients) as small numpy constants and functions, shared by the reduced model's
section kinematics (`models.reduced_section`), the section observables (`models.observables`)
and mesh transfer (`mesh.transfer`), which used to write it out each on their own.  It is
the section of `hex8` (the same corner order in xi, eta).

Local node order: counter-clockwise from (-1,-1), as hex8's bottom face.
"""
from __future__ import annotations

import numpy as np

#: Reference corner coordinates, counter-clockwise from (-1,-1), shape [4, 2].
CORNERS = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64)

#: Gauss points [4, 2] (the corners scaled by 1/sqrt(3)) and weights [4].
GAUSS_POINTS = CORNERS / np.sqrt(3.0)
GAUSS_WEIGHTS = np.ones(4, dtype=np.float64)


def shape_values(xi) -> np.ndarray:
    """Shape functions N_a(xi) = (1 + xi xi_a)(1 + eta eta_a) / 4 at points xi [..., 2] -> [..., 4]."""
    xi = np.asarray(xi, dtype=np.float64)
    return np.prod(1.0 + xi[..., None, :] * CORNERS, axis=-1) / 4.0


def shape_gradients(xi) -> np.ndarray:
    """dN_a/dxi_j at points xi [..., 2] -> [..., 4, 2]."""
    xi = np.asarray(xi, dtype=np.float64)
    f = 1.0 + xi[..., None, :] * CORNERS                      # [..., 4, 2]
    return np.stack([CORNERS[:, 0] * f[..., 1], CORNERS[:, 1] * f[..., 0]], axis=-1) / 4.0


#: Shape functions [4q, 4a] and reference gradients [4q, 4a, 2] at the Gauss points.
N_GAUSS = shape_values(GAUSS_POINTS)
DN_GAUSS = shape_gradients(GAUSS_POINTS)
