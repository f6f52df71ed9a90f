"""The reduced model's uniform state as a 3-D field for ParaView: its section swept along the rod.

A uniform state maps the section point p(X, Y) at height Z to y = R(Z) p + r(Z), R' = R K^,
r' = R v, R(0) = 1, r(0) = 0 (`reduced.rod_state`; the twist kinematics has K = tau e_z and
v = lambda_z e_z).  For constant K and v, [[R, r], [0, 1]] is the exponential of the 4x4
generator Z [[K^, v], [0, 0]].  Sweeping the section's quads over layers of the rod gives a hex
mesh whose fields (`mesh.export.actuator_fields`) are those of the long rod's middle: the ends
of a 3-D rod (clamp, free face) are not in it.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm


def _cross_matrix(k) -> np.ndarray:
    return np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])


def rod_map(K, v, Z):
    """R [nz, 3, 3] and r [nz, 3] (m) of the uniform rod at heights Z [nz] (m)."""
    G = np.zeros((4, 4))
    G[:3, :3], G[:3, 3] = _cross_matrix(np.asarray(K, float)), np.asarray(v, float)
    E = np.stack([expm(float(z) * G) for z in np.asarray(Z, float)])
    return E[:, :3, :3], E[:, :3, 3]


def sweep_layers(section, length: float, edge: float) -> int:
    """Layers of the 3-D mesh of the same refinement (`mesh.actuator.mesh_resolution`: a/(2 l) each)."""
    lv = max(1, int(section.resolution.m_strip) // 2)
    return 2 * max(2, math.floor(lv * length / edge + 0.5))


def swept_mesh(section, X2, P, K, v, length: float, layers: int):
    """(X [nn, 3] reference, x [nn, 3] deformed (m), cells [ne, 8] VTK hexahedra, phase [ne]) of the
    section (`SectionTopology`, reference nodes X2 [nsec, 2] m, deformed P [nsec, 3] m) swept over
    `layers` equal layers of 0 <= Z <= length; node i + j nsec is section node i at layer j."""
    if not (isinstance(layers, int) and layers >= 1):
        raise ValueError(f"layers = {layers!r} is out of range; allowed: integer >= 1")
    if not (math.isfinite(length) and length > 0):
        raise ValueError(f"length = {length!r} is out of range; allowed: > 0 (m)")
    X2, P = np.asarray(X2, float), np.asarray(P, float)
    nsec = X2.shape[0]
    Z = np.linspace(0.0, length, layers + 1)
    R, r = rod_map(K, v, Z)
    X = np.concatenate([np.tile(X2, (layers + 1, 1)), np.repeat(Z, nsec)[:, None]], axis=1)
    x = (np.einsum("jab,ib->jia", R, P) + r[:, None, :]).reshape(-1, 3)
    lower = np.asarray(section.quads)[None] + (np.arange(layers) * nsec)[:, None, None]
    cells = np.concatenate([lower, lower + nsec], axis=-1).reshape(-1, 8)
    return X, x, cells, np.tile(np.asarray(section.phase), layers)


def state_fields(am, x, q, length: float, layers: int | None = None):
    """(X, x, cells, phase) of reduced state x at Load q swept over a rod of the given length (m)."""
    from twistopt.models.reduced import rod_state

    P, K, v = rod_state(am, x, q)
    sec = getattr(am.topology, "section", am.topology)
    if layers is None:
        layers = sweep_layers(sec, length, float(q.scales.ell))
    return swept_mesh(sec, np.asarray(q.X), P, K, v, length, layers)
