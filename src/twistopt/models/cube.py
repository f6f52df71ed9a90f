"""The peer-race problem: a twisted neo-Hookean unit cube.

Unit cube [0,1]^3 of n^3 hex8 elements, compressible neo-Hookean
psi = mu/2 (I1 - 3) - mu ln J + lam/2 (ln J)^2 ("pointwise" group).  Face z = 0
clamped; every node of face z = 1 moved rigidly: (x, y) rotated about the z
axis through the origin by theta, u_z = 0.  theta is stepped to 90 degrees in
equal increments with full Newton per increment.  Observable: the reaction
moment about the z axis, M = sum_top (x r_y - y r_x) with current (x, y) and
r the assembled residual (dE/du) at the node, and dM/dmat by implicit
differentiation.  It runs on exactly the generic core (fem.build_system,
solve.load_path, solve.implicit_gradient) the actuator uses.
"""
from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np
import jax
import jax.numpy as jnp

from ..fem import DofPartition, ElementGroup, FESystem, build_system
from ..fem.kinematics import det3
from ..solve import (EquilibriumProblem, PathResult, analyse, equilibrium_problem,
                     implicit_gradient, load_path)


def box_mesh(nx: int, ny: int, nz: int, size=(1.0, 1.0, 1.0)):
    """Structured hex8 mesh of [0,Lx]x[0,Ly]x[0,Lz].

    Returns X [(nx+1)(ny+1)(nz+1), 3] (m) and conn [nx*ny*nz, 8] (VTK order);
    node (i, j, k) has index i + (nx+1) * (j + (ny+1) * k).
    """
    for name, v in (("nx", nx), ("ny", ny), ("nz", nz)):
        if int(v) != v or v < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {v}")
    xs = [np.linspace(0.0, L, m + 1) for L, m in zip(size, (nx, ny, nz))]
    Z, Y, Xg = np.meshgrid(xs[2], xs[1], xs[0], indexing="ij")
    X = np.stack([Xg.ravel(), Y.ravel(), Z.ravel()], axis=1)
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    i, j, k = (a.transpose(2, 1, 0).ravel() for a in (i, j, k))
    nid = lambda a, b, c: a + (nx + 1) * (b + (ny + 1) * c)
    conn = np.stack([nid(i, j, k), nid(i + 1, j, k), nid(i + 1, j + 1, k), nid(i, j + 1, k),
                     nid(i, j, k + 1), nid(i + 1, j, k + 1), nid(i + 1, j + 1, k + 1),
                     nid(i, j + 1, k + 1)], axis=1).astype(np.int32)
    return X, conn


def neo_hookean(F, mat):
    """psi(F) = mu/2 (I1 - 3) - mu ln J + lam/2 (ln J)^2 (J/m^3); mat = {"mu", "lam"} (Pa)."""
    J = det3(F)
    lnJ = jnp.log(J)              # NaN for J <= 0: the line search rejects such states
    return 0.5 * mat["mu"] * (jnp.sum(F * F) - 3.0) - mat["mu"] * lnJ + 0.5 * mat["lam"] * lnJ**2


class Cube(NamedTuple):
    """Set-up of one mesh size: system, solver, problem and boundary data."""
    n: int
    X: jnp.ndarray
    system: FESystem
    solver: object
    problem: EquilibriumProblem
    top: np.ndarray            # node indices on z = 1
    moment: object             # jitted (x, u_p, mats) -> M
    load: object               # theta (rad) -> u_p [n_prescribed] (m)


def _rotation_displacement(top_xy, theta):
    """(u_x, u_y) [n_top] of nodes at top_xy [n_top, 2] rotated by theta (rad) about z."""
    c, s = jnp.cos(theta), jnp.sin(theta)
    ux = c * top_xy[:, 0] - s * top_xy[:, 1] - top_xy[:, 0]
    uy = s * top_xy[:, 0] + c * top_xy[:, 1] - top_xy[:, 1]
    return ux, uy


def build_cube(n: int, backend: str = "auto") -> Cube:
    """Mesh, partition, pattern, symbolic analysis and compiled functions for size n."""
    if int(n) != n or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n}")
    X, conn = box_mesh(n, n, n)
    bottom = np.flatnonzero(np.isclose(X[:, 2], 0.0))
    top = np.flatnonzero(np.isclose(X[:, 2], 1.0))
    mask = np.zeros(X.shape, bool)
    mask[bottom] = True
    mask[top] = True
    partition = DofPartition(mask)
    system = build_system([ElementGroup(conn, "pointwise", neo_hookean, name="cube")],
                          partition, X)
    solver = analyse(system.ff.indptr, system.ff.indices, backend)
    Xj = jnp.asarray(X)
    # position of every top-node dof in u_p (partition order = flat dof order)
    pnum = partition.prescribed_number.reshape(-1, 3)
    top_x, top_y = jnp.asarray(pnum[top, 0]), jnp.asarray(pnum[top, 1])
    top_xy = jnp.asarray(X[top, :2])
    n_p = partition.n_prescribed

    def load(theta):
        ux, uy = _rotation_displacement(top_xy, theta)
        u_p = jnp.zeros(n_p).at[top_x].set(ux).at[top_y].set(uy)
        return u_p

    def energy(x, q):
        return system.energy(x, q["u_p"], Xj, q["mats"])

    def residual(x, q):
        return system.residual(x, q["u_p"], Xj, q["mats"])

    def residual_and_tangent(x, q):
        return system.residual_and_tangent(x, q["u_p"], Xj, q["mats"])

    topj = jnp.asarray(top)

    @jax.jit
    def moment(x, u_p, mats):
        u = system.displacement(x, u_p)
        r = system.full_residual(u, Xj, mats)
        cur = Xj[topj] + u[topj]
        return jnp.sum(cur[:, 0] * r[topj, 1] - cur[:, 1] * r[topj, 0])

    problem = equilibrium_problem(energy, residual, residual_and_tangent, None)
    return Cube(int(n), Xj, system, solver, problem, top, moment, load)


class CubeSolution(NamedTuple):
    x: np.ndarray           # free displacements at the final angle [n_free] (m)
    u_p: jnp.ndarray        # prescribed values at the final angle
    mats: tuple
    M: float                # reaction moment (N m)
    path: PathResult
    seconds: float


def solve_cube(cube: Cube, mu: float = 1.0, lam: float = 10.0,
               theta_max: float = math.pi / 2, n_steps: int = 10, rtol: float = 1e-8,
               predictor: str = "quadratic") -> CubeSolution:
    """Rotate the top face to theta_max in n_steps equal increments; returns M."""
    load = cube.load
    if not (mu > 0 and lam > -2.0 / 3.0 * mu):
        raise ValueError(f"need mu > 0 and lam > -2 mu / 3, got mu={mu}, lam={lam}")
    if int(n_steps) != n_steps or n_steps < 1:
        raise ValueError(f"n_steps must be an integer >= 1, got {n_steps}")
    mats = ({"mu": jnp.float64(mu), "lam": jnp.float64(lam)},)
    problem = cube.problem._replace(load=lambda t: {"u_p": load(t), "mats": mats})
    t0 = time.perf_counter()
    x0 = np.zeros(cube.system.partition.n_free)
    d = theta_max / n_steps
    path = load_path(problem, cube.solver, x0, 0.0, theta_max, step=d, max_step=d,
                     min_step=d / 64, predictor=predictor, newton_options=dict(rtol=rtol))
    u_p = load(theta_max)
    M = float(cube.moment(path.x, u_p, mats))
    return CubeSolution(path.x, u_p, mats, M, path, time.perf_counter() - t0)


def moment_gradient(cube: Cube, sol: CubeSolution):
    """(M, dM/dmats) at the solution: implicit, one factor of K(x*) and one solve."""
    X = cube.X
    data = cube.system.tangent(sol.x, sol.u_p, X, sol.mats)
    factor = cube.solver.factor(np.asarray(data))
    return implicit_gradient(lambda x, m: cube.moment(x, sol.u_p, m),
                             lambda x, m: cube.system.residual(x, sol.u_p, X, m),
                             jnp.asarray(sol.x), sol.mats, factor)
