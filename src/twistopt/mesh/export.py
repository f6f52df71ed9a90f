"""Mesh and field export for ParaView through meshio: VTU snapshots, XDMF time series.

Design: writers take plain arrays (node coordinates, connectivity, dicts of
point / cell fields; JAX arrays are converted) and check shapes before writing.
Every file is rendered to a temporary name in the destination folder and then
``os.replace``d, so a reader never sees half a file.  XDMF is written in its
inline XML flavour: one self-contained file (meshio's HDF5 flavour would need
h5py and puts the .h5 next to the current directory, not next to the file).
Fields helpers: the deformation gradient at hex centres and the logarithmic
(Hencky) strain 0.5 log(F^T F) via an eigendecomposition, batched.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Mapping

import jax
import jax.numpy as jnp
import meshio
import numpy as np

from twistopt.io.files import ordinary_mode

__all__ = ["hencky_strain", "hencky_principal", "cell_deformation_gradient", "actuator_fields",
           "write_vtu", "XdmfSeriesWriter", "write_xdmf_series"]

_CELL_TYPES = {8: "hexahedron", 4: "quad"}


# ----------------------------------------------------------------------------- fields

def _check_singular(lam, what):
    if not isinstance(lam, jax.core.Tracer) and not bool(jnp.all(lam > 0.0)):
        bad = int(jnp.sum(~(lam > 0.0).all(axis=-1)))
        raise ValueError(f"{what}: {bad} deformation gradient(s) are singular (F^T F has an eigenvalue <= 0); "
                         "the logarithmic strain is undefined there")


def hencky_principal(F) -> jax.Array:
    """Principal logarithmic strains [..., 3] (ascending) of F [..., 3, 3]: 0.5 log eig(F^T F)."""
    F = jnp.asarray(F, dtype=jnp.float64)
    lam = jnp.linalg.eigvalsh(jnp.swapaxes(F, -1, -2) @ F)
    _check_singular(lam, "hencky_principal")
    return 0.5 * jnp.log(lam)


def hencky_strain(F) -> jax.Array:
    """Logarithmic (Hencky) strain tensor [..., 3, 3] of F [..., 3, 3]: 0.5 log(F^T F).

    Computed by eigh of C = F^T F (symmetric positive definite), so it is the
    material (Lagrangian) Hencky strain; dimensionless.
    """
    F = jnp.asarray(F, dtype=jnp.float64)
    lam, Q = jnp.linalg.eigh(jnp.swapaxes(F, -1, -2) @ F)
    _check_singular(lam, "hencky_strain")
    return jnp.einsum("...ik,...k,...jk->...ij", Q, 0.5 * jnp.log(lam), Q)


# Hex8 reference gradients at the centre (xi = 0), VTK node order: dN_a/dxi_j = s_aj / 8.
_HEX_SIGNS = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                       [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], dtype=np.float64) / 8.0


def cell_deformation_gradient(X_ref, x_cur, cells) -> jax.Array:
    """Deformation gradient at the centre of each trilinear hex: F [ne, 3, 3].

    X_ref, x_cur: reference / current node coordinates [nnodes, 3] (m).
    cells: hex8 connectivity [ne, 8] in VTK order.
    """
    X_ref, x_cur = jnp.asarray(X_ref), jnp.asarray(x_cur)
    cells = np.asarray(cells)
    dX = jnp.einsum("aj,eai->eij", _HEX_SIGNS, X_ref[cells])        # dX_i/dxi_j
    dx = jnp.einsum("aj,eai->eij", _HEX_SIGNS, x_cur[cells])
    return dx @ jnp.linalg.inv(dX)


def actuator_fields(X_ref, x_cur, cells, phase=None) -> tuple[dict, dict]:
    """Standard ParaView fields of a deformed hex mesh: (point_data, cell_data).

    point_data: displacement [nn, 3] (m).  cell_data (at the cell centre):
    J [ne], hencky [ne, 9] (row-major 3x3, a ParaView tensor),
    hencky_max_principal [ne], and phase [ne] when given.
    """
    F = cell_deformation_gradient(X_ref, x_cur, cells)
    cell = {"J": np.asarray(jnp.linalg.det(F)),
            "hencky": np.asarray(hencky_strain(F)).reshape(-1, 9),
            "hencky_max_principal": np.asarray(hencky_principal(F)[:, -1])}
    if phase is not None:
        cell["phase"] = np.asarray(phase)
    return {"displacement": np.asarray(x_cur) - np.asarray(X_ref)}, cell


# ----------------------------------------------------------------------------- checks

def _points_cells(X, cells):
    X = np.asarray(X, dtype=np.float64)
    cells = np.asarray(cells)
    if X.ndim != 2 or X.shape[1] not in (2, 3):
        raise ValueError(f"X: expected node coordinates of shape [nnodes, 2 or 3], got {X.shape}")
    if cells.ndim != 2 or cells.shape[1] not in _CELL_TYPES:
        raise ValueError(f"cells: expected [ncells, 8] (hexahedra) or [ncells, 4] (quads), got {cells.shape}")
    if not np.issubdtype(cells.dtype, np.integer):
        raise ValueError(f"cells: expected integer node ids, got dtype {cells.dtype}")
    if cells.size and (cells.min() < 0 or cells.max() >= X.shape[0]):
        raise ValueError(f"cells: node ids must lie in 0..{X.shape[0] - 1}, got {cells.min()}..{cells.max()}")
    if X.shape[1] == 2:
        X = np.concatenate([X, np.zeros((X.shape[0], 1))], axis=1)
    return X, [(_CELL_TYPES[cells.shape[1]], cells.astype(np.int64))]


def _fields(data: Mapping | None, count: int, kind: str) -> dict:
    out = {}
    for name, value in (data or {}).items():
        arr = np.asarray(value)
        if arr.ndim == 0 or arr.shape[0] != count:
            raise ValueError(f"{kind} {name!r}: expected leading dimension {count}, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{kind} {name!r}: contains NaN or inf")
        out[name] = arr.reshape(count, -1) if arr.ndim > 2 else arr    # 3x3 tensors -> 9 components
    return out


def _replace_atomic(render, path: Path, suffix: str) -> Path:
    """Call render(tmp_path) on a temporary file next to ``path``, then rename it."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        render(tmp)
        ordinary_mode(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


# ----------------------------------------------------------------------------- writers

def write_vtu(path, X, cells, point_data: Mapping | None = None, cell_data: Mapping | None = None) -> Path:
    """Write one mesh with fields to a VTU file (atomic).

    X: [nnodes, 2 or 3] (m; 2-D gets z = 0).  cells: [ne, 8] hex or [ne, 4] quads.
    point_data / cell_data: name -> array with leading dimension nnodes / ne;
    [n, 3, 3] tensors are stored as 9 components (row-major).
    """
    points, blocks = _points_cells(X, cells)
    mesh = meshio.Mesh(points, blocks,
                       point_data=_fields(point_data, points.shape[0], "point_data"),
                       cell_data={k: [v] for k, v in _fields(cell_data, blocks[0][1].shape[0], "cell_data").items()})
    return _replace_atomic(lambda tmp: meshio.write(tmp, mesh, file_format="vtu"), Path(path), ".vtu")


class XdmfSeriesWriter:
    """XDMF time series on a fixed mesh, e.g. a temperature ramp (time = T in K).

    Use as a context manager; `write(time, point_data, cell_data)` once per
    step.  The file appears (atomically) only when the block exits normally;
    on an exception nothing is left behind.
    """

    def __init__(self, path, X, cells):
        self.path = Path(path)
        self._points, self._blocks = _points_cells(X, cells)
        self._writer = None
        self._tmp = None
        self._last_time = -np.inf

    def __enter__(self):
        fd, self._tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".xdmf", dir=self.path.parent)
        os.close(fd)
        self._writer = meshio.xdmf.TimeSeriesWriter(self._tmp, data_format="XML")
        self._writer.__enter__()
        self._writer.write_points_cells(self._points, self._blocks)
        return self

    def write(self, time: float, point_data: Mapping | None = None, cell_data: Mapping | None = None) -> None:
        """Append one step at ``time`` (strictly increasing, finite)."""
        time = float(time)
        if not np.isfinite(time) or time <= self._last_time:
            raise ValueError(f"time = {time!r}: steps must be finite and strictly increasing "
                             f"(previous {self._last_time!r})")
        self._last_time = time
        pd = _fields(point_data, self._points.shape[0], "point_data")
        cd = {k: [v] for k, v in _fields(cell_data, self._blocks[0][1].shape[0], "cell_data").items()}
        self._writer.write_data(time, point_data=pd, cell_data=cd)

    def __exit__(self, exc_type, exc, tb):
        try:
            if exc_type is None:
                self._writer.__exit__(None, None, None)      # renders the XML into the temp file
                ordinary_mode(self._tmp)
                os.replace(self._tmp, self.path)
        finally:
            if self._tmp and os.path.exists(self._tmp):
                os.remove(self._tmp)
        return False


def write_xdmf_series(path, X, cells, times, point_data=None, cell_data=None) -> Path:
    """Write a whole series at once: times [nt]; point_data / cell_data: sequences
    (length nt) of field dicts, or None."""
    times = list(times)
    point_data = list(point_data) if point_data is not None else [None] * len(times)
    cell_data = list(cell_data) if cell_data is not None else [None] * len(times)
    if not (len(point_data) == len(cell_data) == len(times)):
        raise ValueError(f"times, point_data, cell_data: expected equal lengths, got "
                         f"{len(times)}, {len(point_data)}, {len(cell_data)}")
    with XdmfSeriesWriter(path, X, cells) as w:
        for t, pd, cd in zip(times, point_data, cell_data):
            w.write(t, pd, cd)
    return Path(path)
