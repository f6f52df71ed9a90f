"""The gel shell bonded on a rigid pillar (STUDIES.md item 3), on twistopt's FE core.

Design: a quarter of a thin annular slice R_i <= R <= R_o, one hex layer thick, meshed as
a structured (r, theta, z) box mapped to the annulus (`box_mesh` of the free-swelling
verification, so the hex orientation is positive). Conditions: u = 0 on R = R_i (bonded
to the rigid pillar), u_y = 0 on theta = 0 and u_x = 0 on theta = pi/2 (symmetry),
u_z = 0 everywhere (plane strain: both end faces held), R = R_o free. The gel is one
pointwise ElementGroup of `materials.gel.reference_energy` (free-swollen reference at T0
and the run's pH), heated with `solve.continuation.ramp`. Observables per converged step:
the outer radius ratio r(R_o)/R_o (all outer nodes agree by the discrete rotational
symmetry) and the Cauchy hoop stress of the innermost rings of elements at their centres,
extrapolated linearly to R = R_i (the pillar). `pillar_reference` is the independent 1-D
solution it is compared with. Units: SI.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from twistopt.materials.gel import BOLTZMANN, GelParams, cauchy_stress
from twistopt.mesh.export import cell_deformation_gradient
from twistopt.models.verification import box_mesh, gel_problem
from twistopt.solve import continuation


def annulus_slice(R_i: float, R_o: float, nr: int, ntheta: int, thickness: float):
    """Quarter annulus slice: (X [nnodes, 3] m, cells [ne, 8], (r, theta) index of each node).

    Cells are ordered radial-index-major: cell (i, j) is i * ntheta + j (box_mesh order with
    one layer), i = 0 the ring at the pillar.
    """
    for name, val in (("nr", nr), ("ntheta", ntheta)):
        if isinstance(val, bool) or int(val) != val or val < 1:
            raise ValueError(f"{name} = {val!r} is out of range; allowed: integer >= 1")
    if not (0.0 < R_i < R_o):
        raise ValueError(f"R_i, R_o = {R_i!r}, {R_o!r}: need 0 < R_i < R_o")
    if not thickness > 0.0:
        raise ValueError(f"thickness = {thickness!r} is out of range; allowed: > 0")
    P, cells = box_mesh(nr, ntheta, 1, (R_o - R_i, 0.5 * np.pi, thickness))
    r, th = R_i + P[:, 0], P[:, 1]
    X = np.stack([r * np.cos(th), r * np.sin(th), P[:, 2]], axis=1)
    return X, cells, P


class PillarResult(NamedTuple):
    temperatures: np.ndarray     # converged steps [K]
    outer_ratio: np.ndarray      # r(R_o)/R_o per step
    hoop_pillar: np.ndarray      # Cauchy hoop stress extrapolated to R_i per step (Pa)
    hoop_ring: np.ndarray        # hoop stress at the first ring's centres per step (Pa)
    ring_radius: float           # reference radius of the first ring's centres (m)
    min_J: np.ndarray            # smallest element-centre J (from the reference) per step
    lam0: float
    dofs: int
    snaps: list                  # (T_before, T_after) of snaps by energy minimisation


def pillar_ramp(params: GelParams, pH: float, T_end: float, *, mixing: str = "truncated", nr: int = 4,
                ntheta: int = 4, R_i: float = 100e-6, radius_ratio: float = 2.0, T0: float = 290.0,
                step: float = 1.0, max_step: float = 2.0, min_step: float = 1e-3, snap_step: float = 0.05,
                stops=(), rtol: float = 1e-9) -> PillarResult:
    """Heat the bonded shell from T0 to T_end [K]; see the module docstring.

    stops: temperatures the ramp must land on exactly (the ramp is split there), so that
    results can be compared with a reference at those temperatures.
    """
    R_o = radius_ratio * R_i
    X, cells, P = annulus_slice(R_i, R_o, nr, ntheta, (R_o - R_i) / nr)
    tol = 1e-9 * R_i
    inner = np.abs(P[:, 0]) < tol
    outer = np.abs(P[:, 0] - (R_o - R_i)) < tol
    mask = np.zeros(X.shape, bool)
    mask[inner] = True
    mask[np.abs(P[:, 1]) < 1e-12, 1] = True
    mask[np.abs(P[:, 1] - 0.5 * np.pi) < 1e-12, 0] = True
    mask[:, 2] = True
    gp = gel_problem(X, cells, mask, params, mixing, pH, T0)
    system, solver, problem, lam0, u_p = gp.system, gp.solver, gp.problem, gp.lam0, gp.u_p
    force_scale = params.Nv * BOLTZMANN * T0 / params.v * R_i * (R_o - R_i) / nr

    centres = X[cells].mean(axis=1)
    rings = [np.arange(i * ntheta, (i + 1) * ntheta) for i in (0, 1)] if nr >= 2 else [np.arange(ntheta)]
    ring_R = [float(np.mean(np.linalg.norm(centres[r, :2], axis=1))) for r in rings]
    stress = jax.jit(jax.vmap(lambda F, st: cauchy_stress(F, st, mixing), in_axes=(0, None)))
    out = dict(T=[], outer=[], hoop0=[], hoop1=[], minJ=[])

    def record(T, x, res=None):
        u = np.asarray(system.displacement(jnp.asarray(x), u_p))
        xc = X + u
        out["T"].append(float(T))
        out["outer"].append(float(np.mean(np.linalg.norm(xc[outer, :2], axis=1)) / R_o))
        F = np.asarray(cell_deformation_gradient(X, xc, cells))
        out["minJ"].append(float(np.min(np.linalg.det(F))))
        hoops = []
        for ring in rings:
            sig = np.asarray(stress(jnp.asarray(F[ring]), problem.load(T)[0]))
            c = (xc[cells[ring]]).mean(axis=1)
            e_t = np.stack([-c[:, 1], c[:, 0], np.zeros(len(ring))], 1) / np.linalg.norm(c[:, :2], axis=1)[:, None]
            hoops.append(float(np.mean(np.einsum("ei,eij,ej->e", e_t, sig, e_t))))
        out["hoop0"].append(hoops[0])
        out["hoop1"].append(hoops[-1])

    x = np.zeros(system.partition.n_free)
    record(T0, x)
    snaps = []
    legs = [T for T in sorted(set(float(s) for s in stops)) if T0 < T < T_end] + [float(T_end)]
    start = T0
    for T_leg in legs:
        r = continuation.ramp(problem, solver, x, start, T_leg, step=step, min_step=min_step, max_step=max_step,
                              force_scale=force_scale, snap_step=snap_step, rtol=rtol, callback=record)
        snaps += [(s.load_before, s.load_after) for s in r.snaps]
        x, start = r.x, T_leg
    h0, h1 = np.asarray(out["hoop0"]), np.asarray(out["hoop1"])
    if len(rings) == 2:   # linear extrapolation of the two ring-centre values to R_i
        hoop_pillar = h0 + (h0 - h1) * (ring_R[0] - R_i) / (ring_R[1] - ring_R[0])
    else:
        hoop_pillar = h0
    return PillarResult(np.asarray(out["T"]), np.asarray(out["outer"]), hoop_pillar, h0, ring_R[0],
                        np.asarray(out["minJ"]), lam0, system.partition.n_free, snaps)
