"""Implicit differentiation of an equilibrium R(x*, p) = 0.

Design: never differentiate through Newton.  For an objective J(x*, p),

    dJ/dp = dJ/dp|explicit - lam^T dR/dp,   K^T lam = dJ/dx,   K = dR/dx,

one linear solve with the factor of K at x* (K is symmetric here: R is an
energy gradient), and dR/dp by a JAX VJP of the residual with respect to the
parameter PyTree p (node coordinates, material PyTree, ...).  Two forms:
`implicit_gradient` (plain function, reuses a given factor) and
`equilibrium_map` (a jax.custom_vjp function p -> x*, so jax.grad of any user
function of x* works; it runs the host solver, so call it eagerly or under
jax.grad / jax.vjp, not under jax.jit).
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import jax
import jax.numpy as jnp


def adjoint_vjp(residual: Callable, x_star, params, factor, xbar):
    """Cotangent of p for a cotangent xbar [n] of x*(p): -(dR/dp)^T K^{-1} xbar.

    residual(x, params) -> [n]; factor: factor of K = dR/dx at (x*, p) (symmetric).
    """
    lam = jnp.asarray(factor.solve(np.asarray(xbar, dtype=np.float64)))
    _, vjp = jax.vjp(lambda p: residual(x_star, p), params)
    (pbar,) = vjp(lam)
    return jax.tree_util.tree_map(lambda a: -a, pbar)


def implicit_gradient(objective: Callable, residual: Callable, x_star, params, factor):
    """(J, dJ/dp) at an equilibrium x* of residual(x, params) = 0.

    objective(x, params) -> scalar (JAX); params: any PyTree of arrays;
    factor: factor of dR/dx at (x*, params) with .solve (e.g. solve.linear).
    The explicit and implicit parts are summed; dJ/dp has params' structure.
    """
    J, (gx, gp) = jax.value_and_grad(objective, argnums=(0, 1))(x_star, params)
    pbar = adjoint_vjp(residual, x_star, params, factor, gx)
    return J, jax.tree_util.tree_map(jnp.add, gp, pbar)


def equilibrium_map(solve: Callable, residual: Callable, tangent_factor: Callable) -> Callable:
    """A differentiable p -> x*(p) from a host solver.

    solve(params) -> x* [n] (numpy/JAX, concrete params);
    residual(x, params) -> [n] (JAX);
    tangent_factor(x*, params) -> factor of dR/dx at x* (called in the backward pass).
    """
    @jax.custom_vjp
    def x_of(params):
        return jnp.asarray(solve(params))

    def fwd(params):
        x = x_of(params)
        return x, (x, params)

    def bwd(res, xbar):
        x, params = res
        return (adjoint_vjp(residual, x, params, tangent_factor(x, params), xbar),)

    x_of.defvjp(fwd, bwd)
    return x_of
