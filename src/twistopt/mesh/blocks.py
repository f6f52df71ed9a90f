"""Structured multi-block quad meshes as fixed linear maps of a few control points.

Design: a mesh is built once, in numpy, in *weight space*.  Every node is a
fixed linear combination of ``nctrl`` control points (block corners, strip
corners, ...), stored as one row of a weight matrix ``W [nnodes, nctrl]``.
Edge nodes interpolate their two segment end nodes with a fixed (optionally
graded) parameter; block-interior nodes are a discrete transfinite (Coons)
interpolation of the four edges.  Both operations are linear, so the node
coordinates of ANY design are ``W @ P(design)`` with ``P [nctrl, dim]``: a
smooth, jit-able and differentiable function of the control points, while the
topology (node ids, connectivity, W) stays static.

Shared edges are shared by index: a segment between two nodes is created once
and looked up again (reversed if needed); no coordinate tolerance is used
anywhere, because coordinates move with the design.
"""
from __future__ import annotations

import numpy as np

__all__ = ["graded_spacing", "BlockBuilder"]


def graded_spacing(m: int, ratio: float = 1.0, cluster: str = "start", power: float = 1.0) -> np.ndarray:
    """Parameters t_0 = 0 < t_1 < ... < t_m = 1 of m elements with geometric or power-law sizes.

    m: number of elements (>= 1).
    ratio: largest / smallest element size (>= 1; 1 gives uniform spacing).
    cluster: where the smallest elements are: "start" (t = 0), "end" (t = 1)
        or "both" (symmetric, largest in the middle).
    power (>= 1): t_i = g(i/m) with the fixed map g(s) = s**power ("start"; mirrored for
        "end", and for "both" applied to each half).  Unlike a fixed ratio, the meshes of
        all m are images of uniform ones under one map, so the corner elements shrink like
        h**power: the radical mesh that restores the convergence rate near a singular corner
        (Babuska).  power > 1 needs ratio = 1.
    Returns t [m + 1] (dimensionless).
    """
    if int(m) != m or m < 1:
        raise ValueError(f"m (element count) must be an integer >= 1, got {m!r}")
    if not (ratio >= 1.0) or not np.isfinite(ratio):
        raise ValueError(f"ratio (largest/smallest element) must be finite and >= 1, got {ratio!r}")
    if cluster not in ("start", "end", "both"):
        raise ValueError(f"cluster must be 'start', 'end' or 'both', got {cluster!r}")
    if not (1.0 <= power < np.inf):
        raise ValueError(f"power (grading exponent) must be finite and >= 1, got {power!r}")
    if power > 1.0 and ratio > 1.0:
        raise ValueError(f"ratio = {ratio!r} and power = {power!r}: choose one grading (the other must be 1)")
    m = int(m)
    if power > 1.0:
        s = np.arange(m + 1, dtype=np.float64) / m
        if cluster == "start":
            t = s ** power
        elif cluster == "end":
            t = 1.0 - (1.0 - s) ** power
        else:
            t = np.where(s <= 0.5, 0.5 * (2.0 * s) ** power, 1.0 - 0.5 * (2.0 * (1.0 - s)) ** power)
        t[0], t[-1] = 0.0, 1.0
        return t
    if cluster == "both":
        # Distance (in elements) from the nearer end; sizes grow towards the middle.
        rank = np.minimum(np.arange(m), np.arange(m)[::-1]).astype(np.float64)
    else:
        rank = np.arange(m, dtype=np.float64)
    top = rank.max()
    q = ratio ** (1.0 / top) if top > 0 else 1.0
    sizes = q ** rank
    if cluster == "end":
        sizes = sizes[::-1]
    t = np.concatenate([[0.0], np.cumsum(sizes)])
    t /= t[-1]
    t[-1] = 1.0
    return t


class BlockBuilder:
    """Accumulates nodes (as weight rows) and quads of a multi-block mesh.

    Node ids are assigned in creation order.  Use `control` for the nodes that
    sit exactly on control points, `segment` for straight edges (cached, so a
    shared edge yields the same node ids from both sides) and `block` for the
    structured interior of a four-sided patch.
    """

    def __init__(self, nctrl: int):
        self.nctrl = int(nctrl)
        self._rows: list[np.ndarray] = []
        self._control_node: dict[int, int] = {}
        self._segments: dict[tuple[int, int], np.ndarray] = {}
        # Index-based parameter (in [0, 1]) of each node along the edges it
        # was created on is NOT stored: blocks receive it with the edge.
        self.quads: list[np.ndarray] = []
        self.quad_tags: list[np.ndarray] = []

    # -- nodes -----------------------------------------------------------------
    def _new_node(self, row: np.ndarray) -> int:
        self._rows.append(np.asarray(row, dtype=np.float64))
        return len(self._rows) - 1

    def control(self, c: int) -> int:
        """Node id of control point c (created on first use)."""
        if not 0 <= c < self.nctrl:
            raise IndexError(f"control point {c} outside 0..{self.nctrl - 1}")
        if c not in self._control_node:
            row = np.zeros(self.nctrl)
            row[c] = 1.0
            self._control_node[c] = self._new_node(row)
        return self._control_node[c]

    def segment(self, a: int, b: int, t: np.ndarray) -> np.ndarray:
        """Node ids [len(t)] of the straight edge from node a to node b.

        t: parameters [m + 1] with t[0] = 0, t[-1] = 1.  A segment that exists
        already (in either direction) is returned as is (reversed if needed);
        its element count must then agree.
        """
        t = np.asarray(t, dtype=np.float64)
        m = len(t) - 1
        if (a, b) in self._segments:
            ids = self._segments[(a, b)]
        elif (b, a) in self._segments:
            ids = self._segments[(b, a)][::-1]
        else:
            ra, rb = self._rows[a], self._rows[b]
            inner = [self._new_node((1.0 - ti) * ra + ti * rb) for ti in t[1:-1]]
            ids = np.array([a, *inner, b], dtype=np.int64)
            self._segments[(a, b)] = ids
        if len(ids) - 1 != m:
            raise ValueError(f"segment {a}->{b} exists with {len(ids) - 1} elements, asked for {m}")
        return ids

    # -- blocks ----------------------------------------------------------------
    def block(self, bottom, top, left, right, tag: int) -> np.ndarray:
        """Structured patch from its four edges; appends its quads.

        Each edge is a pair (ids [k + 1], s [k + 1]) of node ids and their
        parameters in [0, 1] along the edge.  bottom and top run in the xi
        direction (from the left edge to the right edge), left and right in
        the eta direction (from bottom to top).  Corners must match:
        bottom[0] = left[0], bottom[-1] = right[0], top[0] = left[-1],
        top[-1] = right[-1].  Quads are (i, j), (i+1, j), (i+1, j+1), (i, j+1),
        counter-clockwise when (xi, eta) is a right-handed frame.
        Returns the node-id grid [m1 + 1, m2 + 1].
        """
        (b_ids, b_s), (t_ids, t_s), (l_ids, l_s), (r_ids, r_s) = [
            (np.asarray(i, dtype=np.int64), np.asarray(s, dtype=np.float64))
            for i, s in (bottom, top, left, right)]
        m1, m2 = len(b_ids) - 1, len(l_ids) - 1
        if len(t_ids) - 1 != m1 or len(r_ids) - 1 != m2:
            raise ValueError(
                f"opposite block edges need equal element counts: bottom {m1}, top {len(t_ids) - 1}, "
                f"left {m2}, right {len(r_ids) - 1}")
        if not (b_ids[0] == l_ids[0] and b_ids[-1] == r_ids[0]
                and t_ids[0] == l_ids[-1] and t_ids[-1] == r_ids[-1]):
            raise ValueError("block edges do not meet at shared corner nodes")
        rows = np.array(self._rows)
        c00, c10, c01, c11 = (rows[b_ids[0]], rows[b_ids[-1]], rows[t_ids[0]], rows[t_ids[-1]])
        grid = np.empty((m1 + 1, m2 + 1), dtype=np.int64)
        grid[:, 0], grid[:, -1], grid[0, :], grid[-1, :] = b_ids, t_ids, l_ids, r_ids
        for i in range(1, m1):
            for j in range(1, m2):
                # Grid line i joins b_s[i] to t_s[i]; line j joins l_s[j] to r_s[j];
                # their crossing in the unit square gives (xi, eta) of the node.
                # xi = b + (t - b) eta, eta = l + (r - l) xi  (linear, 2 x 2).
                db, dl = t_s[i] - b_s[i], r_s[j] - l_s[j]
                xi = (b_s[i] + db * l_s[j]) / (1.0 - db * dl)
                eta = l_s[j] + dl * xi
                row = ((1 - eta) * rows[b_ids[i]] + eta * rows[t_ids[i]]
                       + (1 - xi) * rows[l_ids[j]] + xi * rows[r_ids[j]]
                       - ((1 - xi) * (1 - eta) * c00 + xi * (1 - eta) * c10
                          + (1 - xi) * eta * c01 + xi * eta * c11))
                grid[i, j] = self._new_node(row)
        quads = np.stack([grid[:-1, :-1], grid[1:, :-1], grid[1:, 1:], grid[:-1, 1:]], axis=-1)
        quads = quads.reshape(-1, 4)
        self.quads.append(quads)
        self.quad_tags.append(np.full(len(quads), tag, dtype=np.int64))
        return grid

    # -- results ---------------------------------------------------------------
    @property
    def weights(self) -> np.ndarray:
        """W [nnodes, nctrl]: node = W @ control points."""
        return np.array(self._rows)

    def result(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(weights [nnodes, nctrl], quads [nq, 4], tags [nq])."""
        return self.weights, np.concatenate(self.quads), np.concatenate(self.quad_tags)
