"""Implicit design gradients of the reduced model: the equilibrium as a custom-VJP map.

`equilibrium_prescribed` maps (design [5], material [4]) at (T, pH) to the converged free
state x* with `twistopt.solve.implicit.equilibrium_map`: forward = host Newton from a warm
start (so the branch is the warm start's), backward = one adjoint solve with the factor of
K(x*) computed once after convergence, never through the Newton iterations.
`reduced_outputs` / `reduced_twist` are plain JAX functions of x*, so jax.grad gives
d(twist)/d(design, material).  Not jit-able (the linear solver is on the host).
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from twistopt.models.reduced import (ActuatorReduced, as_design_vector, as_material_vector, observe,
                                     section_load, solve_at, twist_angle)
from twistopt.solve import implicit


def equilibrium(am: ActuatorReduced, design_vector, material_vector, T, pH, warm_start,
                **newton_options):
    """See `equilibrium_prescribed`; free tau (the model must not prescribe it)."""
    if am.model.prescribe_tau:
        raise ValueError("equilibrium: this model prescribes tau; use equilibrium_prescribed")
    return equilibrium_prescribed(am, design_vector, material_vector, T, pH, warm_start, 0.0,
                                  **newton_options)


def equilibrium_prescribed(am: ActuatorReduced, design_vector, material_vector, T, pH, warm_start,
                           tau, **newton_options):
    """x*(design [5], material [4]) at (T [K], pH): dimensionless free state, differentiable.

    warm_start: a converged state on the wanted branch (e.g. `solve_ramp(...).x` or the
    state at a nearby design); Newton starts there, so the branch is the warm start's.
    Gradients: one adjoint solve with the factor of K(x*) (jax.grad / jax.vjp, not jit).
    """
    m, A = am.model, am.model.args
    cache = {}

    def load_of(params):
        d, mv = params
        return section_load(am, d, mv, T, pH, tau)

    def solve(params):
        q = load_of(params)
        res = solve_at(am, q, warm_start, **newton_options)
        _, data = m.fns["residual_and_tangent"](jnp.asarray(res.x), q, A)
        cache["factor"] = m.solver.factor(np.asarray(data))     # factor of K(x*), once
        return res.x

    def residual(x, params):
        return m.fns["residual"](x, load_of(params), A)

    def tangent_factor(x, params):
        f = cache.get("factor")
        try:                       # PARDISO factors are invalidated by a later factor()
            f.solve(np.zeros(m.nfree))
            return f
        except Exception:
            _, data = m.fns["residual_and_tangent"](x, load_of(params), A)
            return m.solver.factor(np.asarray(data))

    x_of = implicit.equilibrium_map(solve, residual, tangent_factor)
    return x_of((as_design_vector(design_vector), as_material_vector(material_vector)))


def reduced_outputs(am: ActuatorReduced, design_vector, material_vector, T, pH, warm_start,
                    **newton_options) -> dict:
    """Differentiable outputs at equilibrium: tau [rad/m], theta [rad], lambda_z,
    strip_moment (of strip 0) [N m], core_moment [N m]; plus x (the state)."""
    d, mv = as_design_vector(design_vector), as_material_vector(material_vector)
    x = equilibrium(am, d, mv, T, pH, warm_start, **newton_options)
    s = observe(am, x, section_load(am, d, mv, T, pH))
    return dict(tau=s.tau, theta=twist_angle(am, s.tau, d), lambda_z=s.lambda_z,
                strip_moment=s.strip_moment[0], core_moment=s.core_moment, x=x)


def reduced_twist(am: ActuatorReduced, design_vector, material_vector, T, pH, warm_start,
                  **newton_options):
    """theta = tau (L - l_c a) [rad] at equilibrium; jax.grad-able w.r.t. design and material."""
    return reduced_outputs(am, design_vector, material_vector, T, pH, warm_start,
                           **newton_options)["theta"]
