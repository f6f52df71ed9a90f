"""Implicit gradients of the reduced model's ramp observables (final/max twist, twist rate,
strip moment) with respect to the design d [5] and the material m [4].

Design: `models.reduced_gradient.equilibrium` is a custom-VJP map (d, m) -> x* at one T (host
Newton forward from a warm start, one adjoint solve backward with the factor of K(x*),
never through the Newton iterations).  One `jax.vjp` of (d, m) -> (theta, tau, M_strip)
at the final state gives all three gradients; its backward pass reuses the cached factor.
The maximum twist is differentiated at the temperature of the maximum (envelope theorem);
its state comes from the same ramp truncated there.  Gradients are fine on the twisted
branch; at the bifurcation point itself (reduced model, ~308-310 K) they do not exist.
The returned `Sensitivity` is the 3-D model's (`models.full3d_gradient`), so the two
models are reported the same way: twist [rad], twist_rate [rad/m], strip_moment [N m].
"""
from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from twistopt.models import reduced as R
from twistopt.models import reduced_gradient as RG
from twistopt.models.full3d_gradient import OBSERVABLES, Sensitivity


def state_sensitivities(am, d, m, T: float, pH: float, warm_start, names=OBSERVABLES,
                        state: dict | None = None) -> Sensitivity:
    """Values and implicit gradients of the observables at the equilibrium near warm_start.

    state: if given, state["x"] receives the equilibrium x* (dimensionless free state).
    """
    d = R.as_design_vector(d)
    m = R.as_material_vector(m)
    t0 = time.perf_counter()

    def f(dd, mm):
        o = RG.reduced_outputs(am, dd, mm, T, pH, warm_start)
        out = dict(twist=o["theta"], twist_rate=o["tau"], strip_moment=o["strip_moment"])
        return jnp.stack([out[k] for k in names]), o["x"]

    vals, vjp, x = jax.vjp(f, d, m, has_aux=True)
    if state is not None:
        state["x"] = np.asarray(x)
    t1 = time.perf_counter()
    gd, gm = {}, {}
    for i, k in enumerate(names):
        a, b = vjp(jnp.zeros(len(names)).at[i].set(1.0))
        gd[k], gm[k] = np.asarray(a), np.asarray(b)
    return Sensitivity({k: float(vals[i]) for i, k in enumerate(names)}, gd, gm, float(T), float("nan"),
                       dict(forward=t1 - t0, adjoint=time.perf_counter() - t1))


def ramp_sensitivities(am, d, m=R.MaterialVector(), pH: float = 2.0, temperatures=None,
                       ramp=None, **ramp_options) -> dict:
    """A reduced ramp and the gradients of final twist, twist rate and strip moment at its
    last temperature, and of the maximum |twist| at the temperature of the maximum.

    Returns dict(final=Sensitivity, maximum=Sensitivity, ramp=ReducedResult).
    ramp: an already computed `solve_ramp` result for (d, m) (reused, not recomputed).
    """
    d = R.as_design_vector(d)
    m = R.as_material_vector(m)
    if ramp is None:
        ramp = R.solve_ramp(am, R.as_design(d), R.as_material(m), pH, temperatures, **ramp_options)
    if not bool(np.all(ramp.converged)):
        raise RuntimeError(f"reduced ramp did not reach its last temperature: {ramp.message}")
    final = state_sensitivities(am, d, m, float(ramp.T[-1]), pH, ramp.x)
    k = int(np.argmax(np.abs(ramp.theta)))
    if k == ramp.T.size - 1:
        maximum = final
    else:   # the state at T_k: the same ramp stopped there (same branch, same seeding)
        part = R.solve_ramp(am, R.as_design(d), R.as_material(m), pH, ramp.T[: k + 1], **ramp_options)
        maximum = state_sensitivities(am, d, m, float(ramp.T[k]), pH, part.x, names=("twist",))
    return dict(final=final, maximum=maximum, ramp=ramp)
