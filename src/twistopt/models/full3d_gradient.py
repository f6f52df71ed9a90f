"""Implicit design and material gradients of the full 3-D actuator model.

Design (differentiate the equilibrium, never the Newton iterations): at a converged
state u*(p) at temperature T the free residual R(u_f; X(d), mats(m)) = 0 holds, with
p = (d, m), d = (a [m], b/c, c/a, offset [m], L [m]) the design vector of
`mesh.actuator.ActuatorDesign` and m = (mu_e/NkT, Nv, f, pKa) the material vector of
`models.reduced.MaterialVector`.  For an observable J(u, p)

    dJ/dp = dJ/dp|explicit - lam^T dR/dp,     K lam = dJ/du_f,

with K = dR/du_f factored ONCE at u* (all observables share it: one multi-RHS
solve) and dR/dp one VJP of `system.residual` through `node_coordinates` (linear in
d) and the material PyTrees (lam0 = reference_stretch(T0, pH, m) is implicit there).
Observables, plain JAX functions of (u_f, p):
- theta: the free-end Procrustes rotation plus the unwrapped multiple of 2 pi
  taken from the ramp (a constant);
- twist_rate: least-squares slope of the layer rotations over the middle half,
  with the layer z (proportional to L) differentiable;
- strip_moment: mean z-moment of one strip across z = L/2 (`Full3D` section forces).
The maximum twist over a ramp is differentiated at the T of the maximum (envelope:
T* moves, but dtheta/dT = 0 there or T* is the fixed end of the ramp).
`equilibrium` is a `jax.custom_vjp` map p -> u_f* (host Newton forward, adjoint
backward) so that jax.grad of any user function of the state works.  Not jit-able
(host solvers); call it eagerly or under jax.grad / jax.vjp.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from twistopt.materials import elastomer as elast
from twistopt.materials.gel import BOLTZMANN, GelState
from twistopt.mesh.actuator import ActuatorDesign, node_coordinates
from twistopt.models import observables as obs
from twistopt.solve import implicit
from twistopt.solve.newton import newton

DESIGN_NAMES = ActuatorDesign._fields
MATERIAL_NAMES = ("mu_ratio", "Nv", "f", "pKa")
OBSERVABLES = ("twist", "twist_rate", "strip_moment")
#: Temperature of the elastomer modulus definition mu_e = ratio x N k T(290 K) [K] (as in full3d).
MODULUS_TEMPERATURE = 290.0


def design_vector(spec) -> jax.Array:
    """d [5] = (a [m], b/c, c/a, offset [m], L [m]) of an ActuatorSpec."""
    return jnp.array([spec.edge, spec.strip_aspect, spec.strip_fraction, spec.offset, spec.length],
                     dtype=jnp.float64)


def material_vector(spec) -> jax.Array:
    """m [4] = (mu_e/NkT(290 K), Nv, f, pKa) of an ActuatorSpec."""
    return jnp.array([spec.elastomer_shear_ratio, spec.params.Nv, spec.params.f, spec.params.pKa],
                     dtype=jnp.float64)


def coordinates(model, d) -> jax.Array:
    """Reference node coordinates [nnodes, 3] (m) of design vector d [5] (differentiable)."""
    return node_coordinates(model.topology, ActuatorDesign(*(d[i] for i in range(5))))


def materials(model, m, T) -> tuple:
    """The (gel, elastomer) material PyTrees of `Full3D.mats` from m [4] at T [K]."""
    from twistopt.swelling import reference_stretch

    spec = model.spec
    params = spec.params._replace(Nv=m[1], f=m[2], pKa=m[3])
    lam0 = reference_stretch(spec.T_reference, spec.ph, params, spec.mixing)
    mu = m[0] * m[1] * BOLTZMANN * MODULUS_TEMPERATURE / params.v
    gel = GelState(jnp.float64(T), jnp.float64(spec.ph), lam0, params)
    return (gel, elast.ElastomerParams(mu=mu, kappa=spec.elastomer_bulk_ratio * mu))


def with_parameters(model, d, m):
    """The same compiled model at another design d [5] and material m [4] (no recompilation:
    system, solver and section-force functions are shared; X, spec and lam0 change)."""
    from twistopt.swelling import reference_stretch

    d = [float(v) for v in np.asarray(d)]
    m = [float(v) for v in np.asarray(m)]
    spec = model.spec
    params = spec.params._replace(Nv=m[1], f=m[2], pKa=m[3])
    new = dataclasses.replace(spec, edge=d[0], strip_aspect=d[1], strip_fraction=d[2], offset=d[3],
                              length=d[4], params=params, elastomer_shear_ratio=m[0])
    new.design  # validates
    X = node_coordinates(model.topology, new.design)
    lam0 = float(reference_stretch(new.T_reference, new.ph, params, new.mixing))
    return dataclasses.replace(model, spec=new, X=X, lam0=lam0)


def _layer_z_indices(model):
    top = model.topology
    nsec = int(top.section.weights.shape[0])
    layers = np.arange(int(top.nz) + 1)
    return nsec, layers


def observables(model, u_f, u_p, d, m, T, twist_turns: float = 0.0) -> dict:
    """theta [rad], twist_rate [rad/m], strip_moment [N m] as JAX functions of (u_f, d, m).

    twist_turns: the (constant) multiple of 2 pi that unwraps the end rotation, i.e.
    round((theta_ramp - wrapped) / 2 pi) from the load path.
    """
    top, system = model.topology, model.system
    X = coordinates(model, d)
    mats = materials(model, m, T)
    u = system.displacement(u_f, u_p)
    x = X + u
    fe = np.asarray(top.free_end)
    area = obs.section_node_areas(X[fe], top.section.quads)          # as full3d.observe
    theta = obs.end_rotation(X[fe], x[fe], area) + 2.0 * math.pi * twist_turns
    nsec, layers = _layer_z_indices(model)
    angles = obs.unwrap_angles(obs.layer_rotations(X, x, nsec, area))
    zf = np.asarray(top.z_fraction)
    keep = np.flatnonzero((zf >= 0.25 - 1e-12) & (zf <= 0.75 + 1e-12))   # as observables.twist_rate
    z = X[keep * nsec, 2]
    dz = z - jnp.mean(z)
    rate = jnp.sum(dz * (angles[keep] - jnp.mean(angles[keep]))) / jnp.sum(dz * dz)
    mom = model._fns["moments"](u, X, mats, model._fns["conns"], model._fns["mid"])
    return dict(twist=theta, twist_rate=rate, strip_moment=jnp.mean(mom[: int(top.n)]))


def twist_turns(model, u, twist_unwrapped: float) -> float:
    """The multiple of 2 pi between a ramp's unwrapped twist and the wrapped end rotation."""
    fe = np.asarray(model.topology.free_end)
    area = obs.section_node_areas(model.X[fe], model.topology.section.quads)
    wrapped = float(obs.end_rotation(model.X[fe], model.X[fe] + jnp.asarray(u)[fe], area))
    return float(round((twist_unwrapped - wrapped) / (2.0 * math.pi)))


class Sensitivity(NamedTuple):
    """Values and gradients of the observables at one equilibrium (SI).

    values[name]: float; design[name]: d value / d (a, b/c, c/a, offset, L) [5] (per m for
    a, offset, L); material[name]: d value / d (mu_e/NkT, Nv, f, pKa) [4]; T: K;
    residual: ||R|| at the state (N); timings: seconds (factor, solve, vjp).
    """
    values: dict
    design: dict
    material: dict
    T: float
    residual: float
    timings: dict


def _split(u, partition):
    flat = np.asarray(u, dtype=np.float64).reshape(-1)
    return jnp.asarray(flat[partition.free]), jnp.asarray(flat[partition.prescribed])


def sensitivities(model, u, T: float, twist_unwrapped: float, d=None, m=None,
                  names=OBSERVABLES) -> Sensitivity:
    """Implicit gradients of the observables at a converged state u [nnodes, 3] at T [K].

    One factorisation of K(u*) (the final Newton factor belongs to the previous iterate,
    so it is refactored once here), one multi-RHS solve, one VJP of the residual per
    observable.  d, m default to the model's spec.
    """
    import time

    from twistopt.models.full3d import unconstrained

    model = unconstrained(model)
    d = design_vector(model.spec) if d is None else jnp.asarray(d, jnp.float64)
    m = material_vector(model.spec) if m is None else jnp.asarray(m, jnp.float64)
    system = model.system
    u_f, u_p = _split(u, system.partition)
    turns = twist_turns(model, u, twist_unwrapped)
    timings = {}
    t0 = time.perf_counter()
    X, mats = coordinates(model, d), materials(model, m, T)
    r, data = system.residual_and_tangent(u_f, u_p, X, mats)
    factor = model.solver.factor(np.asarray(data))
    timings["factor"] = time.perf_counter() - t0

    def obj(x, p):
        o = observables(model, x, u_p, p[0], p[1], T, turns)
        return jnp.stack([o[k] for k in names])

    t0 = time.perf_counter()
    vals, vjp_obs = jax.vjp(obj, u_f, (d, m))
    eye = np.eye(len(names))
    explicit = [vjp_obs(jnp.asarray(e)) for e in eye]                # [(gx, (gd, gm))]
    gx = np.stack([np.asarray(g[0]) for g in explicit], axis=1)       # [n_free, k]
    t1 = time.perf_counter()
    lam = factor.solve(gx)                                            # K lam = dJ/du_f
    timings["solve"] = time.perf_counter() - t1
    _, vjp_res = jax.vjp(lambda p: system.residual(u_f, u_p, coordinates(model, p[0]),
                                                   materials(model, p[1], T)), (d, m))
    out_d, out_m = {}, {}
    for i, k in enumerate(names):
        (rd, rm), = vjp_res(jnp.asarray(lam[:, i]))
        out_d[k] = np.asarray(explicit[i][1][0] - rd)
        out_m[k] = np.asarray(explicit[i][1][1] - rm)
    timings["vjp"] = time.perf_counter() - t0 - timings["solve"]
    values = {k: float(vals[i]) for i, k in enumerate(names)}
    return Sensitivity(values, out_d, out_m, float(T), float(np.linalg.norm(np.asarray(r))), timings)


class StateTracker:
    """An `on_step` callback for run_ramp / simulate that keeps the final state and the
    state of the largest |twist| (for the max-twist gradient); chains another callback."""

    def __init__(self, chain: Optional[Callable] = None):
        self.chain = chain
        self.final = None
        self.maximum = None

    def __call__(self, T, u, o):
        rec = dict(T=float(T), u=np.asarray(u), twist=float(o["twist"]))
        self.final = rec
        if self.maximum is None or abs(rec["twist"]) >= abs(self.maximum["twist"]):
            self.maximum = rec
        if self.chain is not None:
            self.chain(T, u, o)


def ramp_sensitivities(model, T_start: float, T_end: float, **ramp_options) -> dict:
    """A ramp plus the gradients of final twist, max twist, twist rate and strip moment.

    Returns dict(final=Sensitivity at T_end, maximum=Sensitivity at the T of max |twist|,
    ramp=RampResult, forward_s, gradient_s).
    """
    import time

    from twistopt.models.full3d import run_ramp

    tracker = StateTracker(ramp_options.pop("on_step", None))
    t0 = time.perf_counter()
    res = run_ramp(model, T_start, T_end, on_step=tracker, **ramp_options)
    t1 = time.perf_counter()
    if tracker.final is None:
        raise RuntimeError("ramp_sensitivities: the ramp recorded no converged step")
    fin = sensitivities(model, tracker.final["u"], tracker.final["T"], tracker.final["twist"])
    mx = tracker.maximum
    if mx["T"] == tracker.final["T"]:
        top = fin
    else:
        top = sensitivities(model, mx["u"], mx["T"], mx["twist"], names=("twist",))
    return dict(final=fin, maximum=top, ramp=res, forward_s=t1 - t0, gradient_s=time.perf_counter() - t1)


def equilibrium(model, T: float, warm_u, *, rtol: float = 1e-10, max_iter: int = 30) -> Callable:
    """A differentiable map p = (d [5], m [4]) -> u_f* [n_free] at temperature T.

    warm_u [nnodes, 3]: a converged state on the wanted branch (Newton starts there);
    the prescribed DOFs are taken from it.  Forward: host Newton; backward: one adjoint
    solve with the factor of K(u*).  Raises RuntimeError if Newton fails.  A model solved on
    symmetric states is differentiated as the whole rod (`full3d.unconstrained`).
    """
    from twistopt.models.full3d import unconstrained

    model = unconstrained(model)
    system = model.system
    x0, u_p = _split(warm_u, system.partition)
    force = model.spec.shear_scale() * model.spec.edge ** 2
    cache = {}

    def residual(x, p):
        return system.residual(x, u_p, coordinates(model, p[0]), materials(model, p[1], T))

    def solve(p):
        X, mats = coordinates(model, p[0]), materials(model, p[1], T)
        res = newton(lambda z: system.energy(jnp.asarray(z), u_p, X, mats),
                     lambda z: system.residual_and_tangent(jnp.asarray(z), u_p, X, mats),
                     model.solver, np.asarray(x0), rtol=rtol, force_scale=force, max_iter=max_iter)
        if not res.converged:
            raise RuntimeError(f"full3d equilibrium: Newton failed at T = {T:.6g} K: {res.message}")
        cache["x"] = res.x
        return res.x

    def tangent_factor(x, p):
        X, mats = coordinates(model, p[0]), materials(model, p[1], T)
        return model.solver.factor(np.asarray(system.tangent(x, u_p, X, mats)))

    return implicit.equilibrium_map(solve, residual, tangent_factor)


def gradient_in_config_units(sens: Sensitivity, name: str = "twist", has_offset: bool = True) -> dict:
    """d value / d config geometry keys: per um (edge_um, offset_um), per mm (length_mm),
    per unit (ratios).  offset_um is None when the mesh has no gap (offset = 0 is a
    topology boundary: only a one-sided derivative exists there)."""
    g = sens.design[name]
    return dict(edge_um=float(g[0]) * 1e-6, strip_aspect=float(g[1]), strip_fraction=float(g[2]),
                offset_um=float(g[3]) * 1e-6 if has_offset else None, length_mm=float(g[4]) * 1e-3)


def max_twist_gradient_report(model, tracker: StateTracker) -> dict:
    """The result.json `gradient` object: d max_twist_rad / d each continuous design variable
    in config units, at the T of the maximum (envelope), by one adjoint solve."""
    import time

    if tracker.maximum is None:
        raise RuntimeError("gradient: the ramp recorded no converged step")
    t0 = time.perf_counter()
    mx = tracker.maximum
    s = sensitivities(model, mx["u"], mx["T"], mx["twist"], names=("twist",))
    out = gradient_in_config_units(s, "twist", has_offset=bool(model.topology.has_offset))
    return dict(quantity="max_twist_rad", at_temperature_K=mx["T"], value=s.values["twist"],
                units=dict(edge_um="rad/um", strip_aspect="rad", strip_fraction="rad", offset_um="rad/um",
                           length_mm="rad/mm"),
                method="implicit (adjoint) differentiation of the 3-D equilibrium at the T of the maximum",
                note=None if model.topology.has_offset else
                "offset_um: null, the mesh has no gap at offset = 0 (a topology boundary; one-sided only)",
                runtime_s=time.perf_counter() - t0, **{"d_" + k: v for k, v in out.items()})
