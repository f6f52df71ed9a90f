"""Mesh quality guards: the element shapes a 3-D result is trusted on."""
from __future__ import annotations

import numpy as np

#: Largest element edge ratio (longest / shortest edge of one hex) a 3-D result is trusted on.
#: Measured (stress test): L/a = 50 on nz = 4 layers (edge ratio ~ 50) gave a twist of -2.18 rad
#: at 300 K where nz = 40 gives +0.036 rad, with every other check passing.
MAX_EDGE_RATIO = 20.0

_EDGES = np.array([(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
                   (0, 4), (1, 5), (2, 6), (3, 7)])


def edge_ratio(X, cells) -> float:
    """Max over hex8 cells [ne, 8] (VTK order) of longest / shortest of the 12 edges; X [nnodes, 3]."""
    X, cells = np.asarray(X), np.asarray(cells)
    e = np.linalg.norm(X[cells[:, _EDGES[:, 0]]] - X[cells[:, _EDGES[:, 1]]], axis=-1)   # [ne, 12]
    return float(np.max(e.max(axis=1) / e.min(axis=1)))


def check_edge_ratio(X, cells, what: str = "mesh") -> float:
    """The edge ratio, or ValueError (one line) above MAX_EDGE_RATIO."""
    r = edge_ratio(X, cells)
    if not r <= MAX_EDGE_RATIO:
        raise ValueError(f"{what}: element edge ratio {r:.3g} is above the allowed {MAX_EDGE_RATIO:g} "
                         "(such needle elements gave silently wrong twists): its thinnest strip or "
                         "face segment is too small for the axial layers of this mesh level")
    return r
