"""Mesh quality guards: the element shapes a 3-D result is trusted on."""
from __future__ import annotations

import numpy as np

#: Largest element edge ratio (longest / shortest edge of one hex) a 3-D result is trusted on.
#: Measured (stress test): L/a = 50 on nz = 4 layers (edge ratio ~ 50) gave a twist of -2.18 rad
#: at 300 K where nz = 40 gives +0.036 rad, with every other check passing.
MAX_EDGE_RATIO = 20.0

_EDGES = np.array([(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
                   (0, 4), (1, 5), (2, 6), (3, 7)])


def _worst_cell(X, cells):
    """(edge ratio, the worst cell's edge vectors [12, 3]) over hex8 cells [ne, 8] (VTK order)."""
    X, cells = np.asarray(X), np.asarray(cells)
    v = X[cells[:, _EDGES[:, 1]]] - X[cells[:, _EDGES[:, 0]]]                             # [ne, 12, 3]
    e = np.linalg.norm(v, axis=-1)
    ratios = e.max(axis=1) / e.min(axis=1)
    k = int(np.argmax(ratios))
    return float(ratios[k]), v[k]


def edge_ratio(X, cells) -> float:
    """Max over hex8 cells [ne, 8] (VTK order) of longest / shortest of the 12 edges; X [nnodes, 3]."""
    return _worst_cell(X, cells)[0]


def check_edge_ratio(X, cells, what: str = "mesh", axial_refinement: int | None = None,
                     max_axial_refinement: int | None = None) -> float:
    """The edge ratio, or ValueError (one line) above MAX_EDGE_RATIO that says which edges are
    too long and, where they are the axial ones (a rod axis along z), the mesh.axial_refinement
    that brings the ratio within bounds (axial_refinement: the mesh's current factor), or that
    none up to max_axial_refinement does."""
    r, v = _worst_cell(X, cells)
    if not r <= MAX_EDGE_RATIO:
        e = np.linalg.norm(v, axis=-1)
        longest = v[int(np.argmax(e))]
        if abs(longest[2]) >= 0.9 * np.linalg.norm(longest):
            # the ratio falls in proportion to the layer height while the axial edges are the longest
            k = int(np.ceil((axial_refinement or 1) * r / MAX_EDGE_RATIO))
            if max_axial_refinement is not None and k > max_axial_refinement:
                fix = (f"the axial layers are too long for its thinnest strip or face segment, and it would "
                       f"take mesh.axial_refinement = {k} (allowed up to {max_axial_refinement}): make that "
                       "segment thicker (geometry.strip_aspect, strip_fraction or offset_um)")
            else:
                fix = (f"the axial layers are too long for its thinnest strip or face segment: set "
                       f"mesh.axial_refinement = {k}" + ("" if axial_refinement is None else
                                                         f" (now {axial_refinement})") + " or more")
        else:
            fix = ("a cross-section segment is much thinner than its neighbours (a small offset or a thin "
                   "strip): raise mesh.refinement or change the design")
        raise ValueError(f"{what}: element edge ratio {r:.3g} is above the allowed {MAX_EDGE_RATIO:g} "
                         f"(such needle elements gave silently wrong twists): {fix}")
    return r
