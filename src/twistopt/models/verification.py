"""Verification problems of STUDIES.md built on the same FE core as the actuator.

- `swelling_block`: a free hex block of gel taken through a temperature ramp; it must
  follow the scalar free-swelling curve lambda(T)/lambda0 (STUDIES.md item 2),
  including across the discontinuous transition with exact mixing.
"""
from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from twistopt.fem import DofPartition, ElementGroup, build_system
from twistopt.materials.gel import BOLTZMANN, GelParams, GelState, reference_energy
from twistopt.solve import analyse, continuation, equilibrium_problem
from twistopt.swelling import reference_stretch


def box_mesh(nx: int, ny: int, nz: int, size=(1.0, 1.0, 1.0)):
    """Structured hex8 mesh of [0, sx] x [0, sy] x [0, sz]: (X [nnodes, 3], cells [ne, 8] VTK order)."""
    xs, ys, zs = (np.linspace(0.0, s, m + 1) for s, m in zip(size, (nx, ny, nz)))
    X = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)
    idx = np.arange(X.shape[0]).reshape(nx + 1, ny + 1, nz + 1)
    i, j, k = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"))
    cells = np.stack([idx[i, j, k], idx[i + 1, j, k], idx[i + 1, j + 1, k], idx[i, j + 1, k],
                      idx[i, j, k + 1], idx[i + 1, j, k + 1], idx[i + 1, j + 1, k + 1], idx[i, j + 1, k + 1]], 1)
    return X, cells


class GelProblem(NamedTuple):
    system: object      # fem.FESystem of the pure-gel mesh
    solver: object      # analysed linear solver of K_ff
    problem: object     # solve.EquilibriumProblem over the temperature
    lam0: float         # free-swelling stretch of the reference state
    u_p: jnp.ndarray    # prescribed values (zero)


def gel_problem(X, cells, mask, params: GelParams, mixing: str, pH: float, T0: float) -> GelProblem:
    """A pure-gel hex mesh with zero Dirichlet values on ``mask``, as an equilibrium problem in T."""
    group = ElementGroup(cells, "pointwise", lambda F, st: reference_energy(F, st, mixing), name="gel")
    system = build_system([group], DofPartition(mask), X)
    solver = analyse(system.ff.indptr, system.ff.indices)
    lam0 = float(reference_stretch(T0, pH, params, mixing))
    Xj = jnp.asarray(X)
    u_p = jnp.zeros(system.partition.n_prescribed)
    load = lambda T: (GelState(jnp.float64(T), jnp.float64(pH), jnp.float64(lam0), params),)  # noqa: E731
    problem = equilibrium_problem(
        energy=lambda x, q: system.energy(jnp.asarray(x), u_p, Xj, q),
        residual=lambda x, q: system.residual(x, u_p, Xj, q),
        residual_and_tangent=lambda x, q: system.residual_and_tangent(jnp.asarray(x), u_p, Xj, q),
        load=load)
    return GelProblem(system, solver, problem, lam0, u_p)


class SwellingBlockResult(NamedTuple):
    temperatures: np.ndarray   # converged load steps [K]
    stretch_ratio: np.ndarray  # mean edge stretch of the block, lambda/lambda0, per step
    max_deviation: np.ndarray  # max |F - mean F| over Gauss points per step (homogeneity)
    lam0: float


def swelling_block(params: GelParams, mixing: str, pH: float, T_end: float, *, T0: float = 290.0,
                   n: int = 2, edge: float = 100e-6, step: float = 1.0, max_step: float = 2.0,
                   min_step: float = 1e-3, snap_step: float = 0.05) -> SwellingBlockResult:
    """Free gel block (rigid motions fixed at three corners) heated/cooled from T0 to T_end."""
    X, cells = box_mesh(n, n, n, (edge, edge, edge))
    mask = np.zeros(X.shape, bool)
    corner = lambda p: int(np.argmin(np.linalg.norm(X - np.asarray(p) * edge, axis=1)))  # noqa: E731
    mask[corner((0, 0, 0))] = True
    mask[corner((1, 0, 0)), 1:] = True
    mask[corner((0, 1, 0)), 2] = True
    gp = gel_problem(X, cells, mask, params, mixing, pH, T0)
    system, solver, problem, lam0, u_p = gp.system, gp.solver, gp.problem, gp.lam0, gp.u_p
    force_scale = params.Nv * BOLTZMANN * T0 / params.v * edge ** 2
    temps, ratios, devs = [T0], [1.0], [0.0]
    far = corner((1, 1, 1))

    def record(T, x, res):
        u = np.asarray(system.displacement(jnp.asarray(x), u_p))
        temps.append(float(T))
        ratios.append(float(np.mean((X[far] + u[far]) / X[far])))
        grad = (u[cells[:, 6]] - u[cells[:, 0]]) / (X[cells[:, 6]] - X[cells[:, 0]])
        devs.append(float(np.max(np.abs(grad - grad.mean(axis=0)))))

    continuation.ramp(problem, solver, np.zeros(system.partition.n_free), T0, T_end, step=step,
                      min_step=min_step, max_step=max_step, force_scale=force_scale,
                      snap_step=snap_step, callback=record)
    return SwellingBlockResult(np.asarray(temps), np.asarray(ratios), np.asarray(devs), lam0)
