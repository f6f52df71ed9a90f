"""The exact reduced (cross-section) model of a long actuator: section load, equilibria, ramps.

Design (GEOMETRY.md "Reduced model for long actuators"):
- `make_reduced_model(topology)` builds, once per section topology (static), the
  `reduced_assembly.ReducedModel`: pattern, analysed linear solver, jitted energy,
  residual, tangent and observables of (x, Load).
- `section_load(model, design, material, T, pH)` turns dynamic inputs (design in metres,
  `MaterialVector`, temperature, pH) into the `Load` PyTree, differentiably: node
  coordinates from `mesh.actuator.section_coordinates`, lam0 from
  `swelling.reference_stretch` at T0, mu_e = (mu_e/NkT) x NkT at 290 K.
- `solve_ramp` follows the equilibrium in T with `twistopt.solve.stepping.load_path`
  (Newton with energy line search; adaptive steps) and records tau, lambda_z, strip and
  core moments, theta = tau (L - l_c a) at the requested temperatures.
- Implicit design gradients of its equilibria: `models.reduced_gradient`; what a ramp says
  about where its states leave the model's exactness (symmetry, bending, winding):
  `models.reduced_diagnostics`.
- Not jit-able end to end (the linear solver is on the host); batches are a Python loop
  over designs reusing the symbolic factorisation (`evaluate_designs`).  The same ramp as
  one compiled JAX program (dense Cholesky; loop or vmap over designs) is
  `models.reduced_batch`; it reproduces solve_ramp to round-off (tests/test_reduced_batch.py).
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple, Optional, Sequence

import numpy as np
import jax
import jax.numpy as jnp

from twistopt import swelling
from twistopt.materials import elastomer as elastomer_model
from twistopt.materials.gel import BOLTZMANN, GelParams, GelState
from twistopt.mesh import actuator
from twistopt.models import reduced_assembly as ra
from twistopt.models import reduced_section as rs
from twistopt.models.reduced_diagnostics import (bending_note, section_asymmetry, symmetry_break,
                                                symmetry_break_note, symmetry_frame, wobble_note)
from twistopt.solve import continuation, stepping
from twistopt.solve.linear import lowest_eigenpair, symmetric_matrix
from twistopt.solve.newton import newton
from twistopt.tensor import det3

#: Clamped-end correction length l_c in units of the edge a, per polygon count n:
#: theta = tau (L - l_c a).  PROVENANCE: placeholders (0.0), NOT results.  Measured with
#: `benchmarks/reduced_vs_full3d.py` (3-D refinement 1 against the level-1 section, 320 K, pH 2):
#: square b = c = a/2: l_c = -2.25 (L/a = 5) and -1.81 (L/a = 10); triangle b/c = 0.5, c/a = 0.3:
#: l_c = +1.45 (L/a = 5).  With twice the 3-D layers (`--axial 2`, L/a = 10, mu_e/NkT = 1) the
#: square's l_c is -2.60 / -2.57 / -3.02 at 315 / 318 / 320 K.  The end correction changes sign
#: with the strip shape, with L/a, with T and with the 3-D mesh, so it is not a per-n constant and
#: no single value per n is stored.  Re-measured 2026-12-20 (mu_e/NkT = 0.9674, area-weighted twist,
#: `--axial 2`, 320 K): L/a = 5: n = 3 +2.50, n = 4 -3.24, n = 5 +0.24, hexagon +0.44 (b/c 0.5 +0.99,
#: b/c 1.5 -0.60); hexagon L/a = 2.5 / 10: +0.13 / +0.84 (docs/measurements.md).
CLAMPED_END_CORRECTION = {n: 0.0 for n in range(3, 9)}
CLAMPED_END_CORRECTION_PROVENANCE = ("placeholder 0.0 for every n: measured l_c depends on the strip shape "
                                     "and L/a (square -2.25 / -1.81 at L/a = 5 / 10, triangle optimum +1.45), "
                                     "see benchmarks/reduced_vs_full3d.py")

#: Temperature of the elastomer modulus definition mu_e = ratio x N k T(290 K) [K].
MODULUS_TEMPERATURE = 290.0
REFERENCE_TEMPERATURE = 290.0
DESIGN_NAMES = actuator.ActuatorDesign._fields
MATERIAL_NAMES = ("mu_ratio", "Nv", "f", "pKa")
NEWTON_OPTIONS = dict(rtol=1e-10, atol=0.0, force_scale=1.0, max_iter=40)
#: Newton iterations allowed per adaptive step of a ramp before the step is cut.
RAMP_STEP_ITERATIONS = 12
#: A ramp that stalls below its step floor snaps: energy minimisation this far on [K] (then
#: 1/5 and 1/25 of it), with this Newton budget (as the 3-D model, `solve.continuation`).
SNAP_STEP_K = 0.25
SNAP_ITERATIONS = 400
#: If every snap minimisation fails, a last one at T + SNAP_STEP_K adds negative-curvature steps
#: (Newton policy "curvature", first step CURVATURE_STEP in the dimensionless unknowns, i.e. 1e-3 a,
#: as the 3-D model) with this budget.  Random designs (`twistopt stress --random 12 --seed 1`):
#: n = 6 and 7 at pH 13.3 / 12.8 with mu_e/NkT = 8.3 / 12 stopped at 310.5 / 311.0 K after every
#: plain snap ran out of its 400 iterations; with it both ramps reached their end temperatures.
#: After it, `continuation.ramp` polishes the nearest attempt (descent-only shifts) and the ramp
#: accepts a saddle there, which it leaves along its softest mode: rand2-4 (`--random 12 --seed 2`,
#: n = 8, pH 11.9, exact) stopped at 309.43 K with the curvature attempt at |r| = 2.6e-5; with it, it
#: reaches 330.1 K.
CURVATURE_STEP = 1e-3
CURVATURE_ITERATIONS = 3000
#: The reduced model's kinematics (`Settings.kinematics`).
KINEMATICS = ("twist", "helical")


class MaterialVector(NamedTuple):
    """Design-relevant material parameters: mu_e/NkT(290 K), N v, f, pKa (dimensionless)."""
    mu_ratio: Any = 1.0
    Nv: Any = 0.01
    f: Any = 0.05
    pKa: Any = 4.3


#: Default penalty H / NkT(290 K) of the gradient-regularised gel: above the gel's non-convexity
#: in the reference Jacobian (min h'' ~ -110 NkT at pH 2, -140 NkT at pH 7, 320 K), which the
#: penalty's 1/J^4 growth exceeds in the collapsed range (phi / J ~ 3.5).
GRADIENT_PENALTY = 20.0


class Settings(NamedTuple):
    """Fixed (non-differentiated) settings: mixing (static str), base GelParams for the
    other constants, kappa/mu_e, reference temperature T0 [K]; the gel's gradient
    regularisation (reduced_section.regularisation_density): length l [m] (0: none, the
    local model), penalty H / NkT(290 K); kinematics: "twist" (GEOMETRY.md: twist about z, no
    curvature) or "helical" (also uniform bending and shear: a free rod's uniform state whatever
    symmetry it keeps, reduced_section)."""
    mixing: str = "truncated"
    base_params: GelParams = GelParams()
    bulk_ratio: float = elastomer_model.default_bulk_ratio
    T0: float = REFERENCE_TEMPERATURE
    gradient_length: float = 0.0
    gradient_penalty: float = GRADIENT_PENALTY
    kinematics: str = "twist"


class ActuatorReduced(NamedTuple):
    """A reduced model of one actuator section topology (static)."""
    topology: Any
    model: ra.ReducedModel
    settings: Settings


def settings_from_spec(spec) -> Settings:
    """The reduced model's Settings of a `full3d.ActuatorSpec` (a validated config)."""
    return Settings(mixing=spec.mixing, base_params=spec.params, bulk_ratio=spec.elastomer_bulk_ratio,
                    T0=spec.T_reference, gradient_length=spec.gradient_length,
                    gradient_penalty=spec.gradient_penalty, kinematics=spec.reduced_kinematics)


def make_reduced_model(topology, settings: Settings = Settings(), *, backend: str = "auto",
                       prescribe_tau: bool = False, energies: Optional[rs.SectionEnergies] = None,
                       sample_design=None) -> ActuatorReduced:
    """Static set-up for a `mesh.actuator.SectionTopology` (or ActuatorTopology).

    sample_design: a design of the topology whose quads are checked for orientation.  The pinned
    nodes (the rigid-motion gauge) are picked on the topology's canonical design -- a = 200 um with
    the paper's ratios, offset 20 um if the topology has a gap -- whatever the sample: a gauge that
    followed the first design of a sweep made every later design of its topology depend on it
    (the same reduced case passed alone and failed after another design of its topology: past a
    saddle the gauge's round-off picks the branch).
    """
    if settings.mixing not in ("truncated", "exact"):
        raise ValueError(f"mixing must be 'truncated' or 'exact', got {settings.mixing!r}")
    if not settings.bulk_ratio >= 10.0:
        raise ValueError(f"bulk_ratio must be >= 10 (kappa/mu_e), got {settings.bulk_ratio}")
    if not settings.gradient_length >= 0.0:
        raise ValueError(f"gradient_length must be >= 0 m, got {settings.gradient_length}")
    if settings.kinematics not in KINEMATICS:
        raise ValueError(f"kinematics must be one of {KINEMATICS}, got {settings.kinematics!r}")
    if settings.gradient_length > 0.0 and not settings.gradient_penalty > 0.0:
        raise ValueError(f"gradient_penalty must be > 0 with a gradient length, got {settings.gradient_penalty}")
    sec = topology.section if isinstance(topology, actuator.ActuatorTopology) else topology
    a = 200e-6
    off = 0.1 * a if sec.has_offset else 0.0
    frac = 0.5 if sec.has_free_face else 1.0 - off / a
    X = np.asarray(actuator.section_coordinates(sec, actuator.make_design(a, 1.0, frac, off, 5 * a)))
    if sample_design is not None:
        det = rs.quad_jacobians_numpy(np.asarray(actuator.section_coordinates(sec, sample_design)), sec.quads)
        if np.any(det <= 0):
            raise ValueError(f"sample_design: quad {int(np.flatnonzero((det <= 0).any(axis=1))[0])} of the section "
                             "is inverted or not counter-clockwise")
    en = energies if energies is not None else rs.default_energies(settings.mixing)
    model = ra.build_reduced_model(sec.quads, sec.phase, sec.strip_index, X, en,
                                   prescribe_tau=prescribe_tau, backend=backend,
                                   regularised=settings.gradient_length > 0.0,
                                   helical=settings.kinematics == "helical")
    return ActuatorReduced(sec, model, settings)


def as_design(d) -> actuator.ActuatorDesign:
    """ActuatorDesign from a design vector [5] (edge, b/c, c/a, offset, length; metres)."""
    if isinstance(d, actuator.ActuatorDesign):
        return d
    d = jnp.asarray(d, dtype=jnp.float64)
    if d.shape != (5,):
        raise ValueError(f"design vector must have shape (5,) = {DESIGN_NAMES}, got {d.shape}")
    return actuator.ActuatorDesign(*d)


def as_material(m) -> MaterialVector:
    """MaterialVector from a vector [4] (mu_e/NkT, Nv, f, pKa)."""
    if isinstance(m, MaterialVector):
        return m
    m = jnp.asarray(m, dtype=jnp.float64)
    if m.shape != (4,):
        raise ValueError(f"material vector must have shape (4,) = {MATERIAL_NAMES}, got {m.shape}")
    return MaterialVector(*m)


def stress_scale(Nv, v) -> Any:
    """N k T at 290 K [Pa] (the elastomer modulus unit and the energy scale)."""
    return Nv * BOLTZMANN * MODULUS_TEMPERATURE / v


def section_load(am: ActuatorReduced, design, material, T, pH, tau=0.0) -> ra.Load:
    """Differentiable Load for one (design [m], MaterialVector, T [K], pH); tau [rad/m]
    is used only when the model prescribes it."""
    design, mv = as_design(design), as_material(material)
    st = am.settings
    params = st.base_params._replace(Nv=mv.Nv, f=mv.f, pKa=mv.pKa)
    lam0 = swelling.reference_stretch(st.T0, pH, params, st.mixing)
    NkT = stress_scale(params.Nv, params.v)
    mu_e = mv.mu_ratio * NkT
    mat = rs.SectionMaterial(GelState(jnp.asarray(T, jnp.float64), jnp.asarray(pH, jnp.float64),
                                      lam0, params), mu_e, st.bulk_ratio * mu_e,
                             st.gradient_penalty * NkT, NkT * st.gradient_length ** 2)
    X = actuator.section_coordinates(am.topology, design)
    return ra.Load(X, mat, ra.Scales(jnp.asarray(design.edge, jnp.float64), NkT),
                   jnp.asarray(tau, jnp.float64))


class SectionState(NamedTuple):
    """Physical observables of one equilibrium (SI): u [nn, 3] m, tau rad/m, lambda_z,
    strip_moment [nstrips] N m, core_moment N m, element_moment [ne] N m, resultants
    (`SectionResultants`: force and moment of all section tractions).  The helical kinematics:
    tau, lambda_z and the moments are the Kirchhoff-Cosserat twist rate of the line of the
    section's area centroid, that line's stretch and the torques about it (`reduced_assembly`'s
    rod_frame); curvature (k_x, k_y) rad/m and shear (v_x, v_y) are in the pins' section frame
    (gauge-dependent; zeros for the twist kinematics); bending_curvature [rad/m] is the centroid
    line's curvature of the frame (0 for a straight rod); centreline_radius [m] the radius of the
    helix the centroid traces about the axis K (0 where it is on the axis, as in every state with a
    rotational symmetry)."""
    u: Any
    tau: Any
    lambda_z: Any
    strip_moment: Any
    core_moment: Any
    element_moment: Any
    resultants: Any = None
    curvature: Any = None
    shear: Any = None
    centreline_radius: Any = None
    bending_curvature: Any = None


def at_temperature(q: ra.Load, T) -> ra.Load:
    """q at another temperature: a ramp builds the design-dependent parts of its Load (node
    coordinates, the reference swelling lam0) once, not at every step."""
    gel = q.material.gel._replace(T=jnp.asarray(T, jnp.float64))
    return q._replace(material=q.material._replace(gel=gel))


def observe(am: ActuatorReduced, x, q: ra.Load) -> SectionState:
    """Observables of a (dimensionless, free) state x for Load q; a JAX function of (x, q)."""
    u, tau, lam, m, owner, r, h = am.model.fns["observe"](jnp.asarray(x), q, am.model.args)
    return SectionState(u, tau, lam, owner[:-1], owner[-1], m, SectionResultants.of(r), h["curvature"],
                        h["shear"], h["centreline_radius"], h["bending_curvature"])


class SectionResultants(NamedTuple):
    """Force (N) and moment about the section centre (N m) of a state's section tractions P e_z:
    force = (V_x, V_y, N), moment = (M_x, M_y, M_z) (`reduced_section.element_resultants`)."""
    force: Any
    moment: Any

    @classmethod
    def of(cls, r) -> "SectionResultants":
        """From the [6] vector (force, moment) of the model's `observables` (JAX; traceable)."""
        return cls(r[:3], r[3:])

    @property
    def bending_moment(self) -> float:
        """|(M_x, M_y)| [N m]: 0 where the reduced kinematics (no curvature) is exact for a free
        rod; a state that needs this bending reaction is not its exact uniform state."""
        return float(np.hypot(*self.moment[:2]))


def section_resultants(am: ActuatorReduced, x, q: ra.Load) -> SectionResultants:
    """Resultants of the section tractions of a (dimensionless, free) state x for Load q.

    The reduced kinematics of GEOMETRY.md has no bending curvature and pins the twist axis at the
    centre, so the in-plane moment (M_x, M_y) and force (V_x, V_y) are reactions: zero in states
    with the section's n-fold symmetry, not in states that broke it, where a free rod would
    bend (its uniform state is then a helix, `benchmarks/reduced_bending.py`)."""
    return observe(am, x, q).resultants


def rod_state(am: ActuatorReduced, x, q: ra.Load):
    """The uniform rod of a state in the model's own (pinned) frame: (P [nn, 3] m, the deformed section
    nodes at Z = 0; K [3] rad/m; v [3]) with y(X, Y, Z) = R(Z) P + r(Z), R' = R K^, r' = R v
    (`reduced_section`'s helical kinematics; the twist kinematics: K = tau e_z, v = lambda_z e_z)."""
    m = am.model
    z = np.asarray(m.fns["full_vector"](jnp.asarray(x), q, m.args), dtype=np.float64)
    ell = float(q.scales.ell)
    nn = m.nnodes
    P = np.concatenate([np.asarray(q.X), np.zeros((nn, 1))], axis=1) + ell * z[:3 * nn].reshape(nn, 3)
    hx = m.fns["helix"](jnp.asarray(x), q, m.args)
    kv = np.concatenate([np.asarray(hx["curvature"]), np.asarray(hx["shear"])])
    return P, np.array([kv[0], kv[1], z[m.ndof - 2] / ell]), np.array([kv[2], kv[3], 1.0 + z[m.ndof - 1]])


def helical_state(am: ActuatorReduced, x, q: ra.Load, helical: ActuatorReduced) -> np.ndarray:
    """The state x of `am` (any kinematics) as a free vector of the helical model `helical` of the
    same topology: the same deformed rod, moved rigidly onto the helical model's pins.

    A rigid rotation Q of the section (p -> Q p, K -> Q K, v -> Q v) leaves the rod's energy
    unchanged; Q is the one that puts the deformed positions of the +x and +y tilt gauge nodes back
    in the plane z = 0 and the +x gauge node at its reference y (the pins of
    `reduced_assembly._pinned_dofs`; the centre node stays at the origin)."""
    m, h = am.model, helical.model
    if not h.helical:
        raise ValueError("helical_state: the target model must have kinematics = 'helical'")
    if m.nnodes != h.nnodes or m.regularised != h.regularised or not np.array_equal(m.cells, h.cells):
        raise ValueError("helical_state: the two models must share the section topology and regularisation")
    z = np.asarray(m.fns["full_vector"](jnp.asarray(x), q, m.args), dtype=np.float64)
    ell = float(q.scales.ell)
    nn = m.nnodes
    X3 = np.concatenate([np.asarray(q.X), np.zeros((nn, 1))], axis=1)
    P, K, v = rod_state(am, x, q)
    gx, gy = int(h.pinned[4]) // 3, int(h.pinned[5]) // 3       # u_z pins of the +x and +y gauge nodes
    if np.abs(z[3 * (int(h.pinned[0]) // 3):][:3]).max() > 0.0:  # both models pin the centre node at u = 0
        raise RuntimeError("helical_state: the centre node of the source state is not at the origin")
    n = np.cross(P[gx], P[gy])
    n /= np.linalg.norm(n)
    g = P[gx] / np.linalg.norm(P[gx])
    t = np.cross(n, g)
    s_ = X3[gx, 1] / np.linalg.norm(P[gx])
    c_ = np.sqrt(1.0 - s_ ** 2)
    Q = np.stack([c_ * g - s_ * t, s_ * g + c_ * t, n])
    P, K, v = P @ Q.T, Q @ K, Q @ v
    zh = np.zeros(h.ndof)
    zh[:3 * nn] = ((P - X3) / ell).reshape(-1)
    if h.regularised:
        zh[3 * nn:4 * nn] = z[3 * nn:4 * nn]
    zh[h.ndof - 6:h.ndof - 2] = [K[0] * ell, K[1] * ell, v[0], v[1]]
    zh[h.ndof - 2], zh[h.ndof - 1] = K[2] * ell, v[2] - 1.0
    pinned_vals = zh[h.pinned]
    scale = max(np.abs(zh[:3 * nn]).max(), 1e-300)
    if np.abs(pinned_vals).max() > 1e-9 * scale:
        raise RuntimeError(f"helical_state: the pinned DOFs came out at {np.abs(pinned_vals).max():.2e} (internal error)")
    return zh[h.free]


def gel_jacobians(am: ActuatorReduced, x, q: ra.Load):
    """(J [ng, 4], dA [ng, 4] m^2) at the Gauss points of the gel elements: the swelling ratio
    from the free-swollen reference (~1 swollen, ~0.1 collapsed at pH 2) and the weights."""
    m = am.model
    z = m.fns["full_vector"](jnp.asarray(x), q, m.args)
    ell = q.scales.ell
    u = ell * z[:3 * m.nnodes].reshape(m.nnodes, 3)
    tau, lam = z[m.ndof - 2] / ell, 1.0 + z[m.ndof - 1]          # the section frame's, not rod_frame's
    hx = m.fns["helix"](jnp.asarray(x), q, m.args)
    kv = jnp.concatenate([hx["curvature"], hx["shear"]]) if m.helical else None
    ids = np.flatnonzero(am.model.phase == 0)
    cells = am.model.cells[ids]
    dNdX, dA = rs.quad_geometry(q.X, jnp.asarray(cells))
    x3 = jnp.concatenate([q.X, jnp.zeros((q.X.shape[0], 1))], axis=1) + u
    Fq = jax.vmap(lambda xe, d: rs.gauss_kinematics(xe, d, tau, lam, kv)[0])(x3[cells], dNdX)
    return det3(Fq), dA


def twist_angle(am: ActuatorReduced, tau, design):
    """theta = tau (L - l_c a) [rad], l_c from CLAMPED_END_CORRECTION (placeholder)."""
    design = as_design(design)
    lc = CLAMPED_END_CORRECTION[am.topology.n]
    return tau * (design.length - lc * design.edge)


def _problem(am: ActuatorReduced, load):
    """The model's compiled functions as an equilibrium problem in the parameter of load(lam) -> Load."""
    m, A = am.model, am.model.args
    return stepping.equilibrium_problem(
        lambda x, q: m.fns["energy_with_floor"](x, q, A),
        lambda x, q: m.fns["residual"](x, q, A),
        lambda x, q: m.fns["residual_and_tangent"](x, q, A),
        load,
        lambda x, q, dq: m.fns["linearised_residual"](x, q, dq, A))


def solve_at(am: ActuatorReduced, q: ra.Load, x0=None, **newton_options):
    """Newton equilibrium for Load q from x0 (default: the reference state) -> NewtonResult.

    Raises RuntimeError with Newton's message if it does not converge.
    """
    m, A = am.model, am.model.args
    x0 = np.zeros(m.nfree) if x0 is None else np.asarray(x0, dtype=np.float64)
    opts = {**NEWTON_OPTIONS, **newton_options}
    res = newton(lambda x: m.fns["energy_with_floor"](x, q, A),
                 lambda x: m.fns["residual_and_tangent"](x, q, A), m.solver, x0, **opts)
    if not res.converged:
        raise RuntimeError(f"reduced model: Newton failed at T = {float(q.material.gel.T):.6g} K: "
                           f"{res.message}")
    return res


class ReducedResult(NamedTuple):
    """Per-temperature arrays of a ramp (model = "reduced"): T [K], tau [rad/m], lambda_z,
    strip_moment [nT, nstrips] N m, core_moment [nT] N m, theta [rad], newton_iterations
    (summed over the adaptive steps to each T), negative_eigenvalues (of the last tangent),
    converged [nT] bool; x: last converged dimensionless state; message; steps: number of
    adaptive steps taken; snaps: dict(T_before, T_after, newton_iterations) per snap;
    asymmetry [nT]: `section_asymmetry` of each state (0: the section's n-fold symmetry kept);
    bending [nT]: `SectionResultants.bending_moment` [N m] of each state (0 where the kinematics
    without curvature is exact; past a break of every rotational symmetry, the bending moment a
    free rod would relax by bending);
    residual [nT]: ||r|| (dimensionless) at each state (as `reduced_batch.BatchRamp.residual`);
    work: the Newton work record (`stepping.count_newton`) of every solve the ramp made, failed
    attempts, snaps and the retried segments included (newton_iterations counts the recorded ones);
    saddles: T [K] of every unstable state (negative tangent eigenvalues) left along its softest mode;
    centreline_radius [nT] m: the radius of the helix the section's area centroid traces about the
    rod's axis (0 in states with a rotational symmetry; past a break of every one, the centreline's
    wobble, which a 3-D rod shows as a sideways offset of its end face); bending_curvature [nT] rad/m:
    the curvature of the centroid line's frame (0 in states with a rotational symmetry)."""
    T: np.ndarray
    tau: np.ndarray
    lambda_z: np.ndarray
    strip_moment: np.ndarray
    core_moment: np.ndarray
    theta: np.ndarray
    newton_iterations: np.ndarray
    negative_eigenvalues: np.ndarray
    converged: np.ndarray
    x: np.ndarray
    message: str
    steps: int
    model: str = "reduced"
    snaps: list = []
    asymmetry: Any = None
    residual: Any = None
    work: Any = None
    saddles: list = []
    bending: Any = None
    centreline_radius: Any = None
    bending_curvature: Any = None


def solve_ramp(am: ActuatorReduced, design, material=MaterialVector(), pH=2.0, temperatures=None,
               *, step: float = 1.0, min_step: float = 1e-2, max_step: float = 2.0,
               on_failure: str = "raise", newton_options: Optional[dict] = None,
               bifurcation_seed: bool = True, on_state: Optional[Callable] = None) -> ReducedResult:
    """Quasi-static temperature ramp from the stress-free reference at temperatures[0].

    temperatures: increasing or decreasing [nT] K (default 290..320 every 1 K); the first
    must be the reference T0 (the state there is x = 0).  on_failure: "raise" re-raises
    `stepping.SolveFailure`; "stop" returns the converged prefix with converged=False for
    the rest (arrays are truncated, never NaN-filled) and the failure message.  on_state(T, x, q):
    called with every recorded state (the reference included).
    Between output temperatures the path is followed by `solve.continuation.ramp`: adaptive
    steps down to min_step [K], then a snap past the limit point by energy minimisation at
    T + SNAP_STEP_K (the untwisted square collapses at ~308.5 K: with a 1e-4 K floor and no
    snap the ramp crawled there through 356 Newton solves, 242 of them failing, 84 % of its
    run time; with the 0.01 K floor of the config it failed).  Snaps are listed in .snaps.  If
    every snap minimisation fails, a last one adds negative-curvature steps (CURVATURE_STEP,
    CURVATURE_ITERATIONS), and then the nearest attempt is polished by Newton with descent-only
    shifts (a saddle it lands on is left as below) before the ramp gives up.
    bifurcation_seed: at every output temperature the tangent's inertia is checked; a
    converged state with negative eigenvalues (e.g. the untwisted symmetric state past the
    twisting bifurcation) is left along the softest eigenvector, its sign chosen so that
    tau has the sign of the section's chirality (a CONVENTION: the reduced functional is
    invariant under (tau, u_z) -> (-tau, -u_z), so it cannot pick the sign itself), and
    re-minimised with Newton in pure-minimisation mode.
    """
    if on_failure not in ("raise", "stop"):
        raise ValueError(f"on_failure must be 'raise' or 'stop', got {on_failure!r}")
    T = np.arange(290.0, 320.0 + 1e-9, 1.0) if temperatures is None else np.asarray(temperatures, float)
    if T.ndim != 1 or T.size < 1 or abs(T[0] - am.settings.T0) > 1e-12:
        raise ValueError(f"temperatures must be a 1-D array starting at T0 = {am.settings.T0} K, "
                         f"got {T[:3]}...")
    design = as_design(design)
    q0 = section_load(am, design, material, T[0], pH)
    prob = _problem(am, lambda T_: at_temperature(q0, T_))
    # A step's Newton gets RAMP_STEP_ITERATIONS: converged steps take 1-5 iterations, while
    # near the gel transition most failing attempts wander for all of them before the step
    # is cut (measured: 95 % of a triangle ramp's iterations were such failures at 40).
    opts = {**NEWTON_OPTIONS, "max_iter": RAMP_STEP_ITERATIONS, **(newton_options or {})}
    opts.pop("force_scale", None)
    extra = {k: v for k, v in opts.items() if k not in ("rtol", "max_iter")}
    extra.setdefault("indefinite", "shift")
    x = np.zeros(am.model.nfree)
    rows, its, negs, msg, events, snaps, saddles = [], [], [], "ok", [], [], []
    count = dict(steps=0, its=0, seed=bifurcation_seed)
    work = stepping.work_record()     # kept across a failed segment's retry: that work was done

    class _Unstable(Exception):       # a converged step is a saddle: leave it now, not at T_b
        def __init__(self, lam, x_):
            super().__init__()
            self.lam, self.x = lam, x_

    def counted(lam, x_, res):
        count["steps"] += 1
        count["its"] += res.iterations
        if count["seed"] and res.negative_eigenvalues:
            raise _Unstable(lam, np.array(x_))

    def leave(lam, x_):
        x_, extra_its, neg_ = leave_unstable_state(am, x_, prob.load(float(lam)), opts, work=work)
        count["its"] += extra_its
        events.append(f"left an unstable state at T = {lam:.6g} K along its softest mode")
        saddles.append(float(lam))
        if neg_:                      # it did not become stable: do not seed again here
            count["seed"] = False
        return x_

    def walk(x_, T_a, T_b, budget, got):
        """continuation.ramp from (x_, T_a) to T_b, leaving saddles as they appear: a shifted
        Newton started at a saddle drifts off it slowly (|r| doubling per iteration from
        ~1e-9), so without this most steps past the twisting bifurcation failed."""
        while True:
            try:
                return continuation.ramp(prob, am.model.solver, x_, float(T_a), float(T_b),
                                         step=min(step, abs(T_b - T_a)), min_step=min_step, max_step=max_step,
                                         force_scale=1.0, rtol=opts["rtol"], max_newton=budget,
                                         snap_step=SNAP_STEP_K, snap_iterations=SNAP_ITERATIONS,
                                         curvature_step=CURVATURE_STEP, curvature_iterations=CURVATURE_ITERATIONS,
                                         polish_saddles=True,
                                         callback=counted, on_snap=got.append, newton_options=extra, work=work)
            except _Unstable as u:
                x_, T_a = leave(u.lam, u.x), u.lam

    def residual_norm(x_, q_):
        return float(np.linalg.norm(np.asarray(am.model.fns["residual"](jnp.asarray(x_), q_, am.model.args))))

    rows.append(observe(am, x, q0)), its.append(0), negs.append(0)
    if on_state is not None:          # e.g. fields for ParaView (`reduced_fields`)
        on_state(float(T[0]), x, q0)
    res_norms = [residual_norm(x, q0)]
    bend = [0.0]                                   # the reference state is stress free
    for T_a, T_b in zip(T[:-1], T[1:]):
        path = None
        # fast attempt first; a segment that fails is walked again with NEWTON_OPTIONS' full budget
        for budget in sorted({opts["max_iter"], max(opts["max_iter"], NEWTON_OPTIONS["max_iter"])}):
            before, n_events, n_saddles = dict(count), len(events), len(saddles)
            # snaps as they happen (on_snap): a snap that lands on a saddle is left at once, so it
            # never reaches the RampResult of its walk
            got: list = []
            try:
                path = walk(x, T_a, T_b, budget, got)
                break
            except stepping.SolveFailure as err:    # the retry starts from the same state
                failure = err
                count.update(before)
                del events[n_events:]
                del saddles[n_saddles:]
        if path is None:
            if on_failure == "raise":
                raise failure
            msg = str(failure)
            break
        x = path.x
        snaps += [dict(T_before=sn.load_before, T_after=sn.load_after, newton_iterations=sn.iterations)
                  for sn in got]
        q_b = prob.load(float(T_b))
        neg = negative_eigenvalues(am, x, q_b)
        if neg and bifurcation_seed:
            x = leave(float(T_b), x)
            neg = negative_eigenvalues(am, x, q_b)
        its.append(count["its"])
        count["its"] = 0
        negs.append(neg)
        rows.append(observe(am, x, q_b))
        if on_state is not None:
            on_state(float(T_b), x, q_b)
        bend.append(rows[-1].resultants.bending_moment)
        res_norms.append(residual_norm(x, q_b))
    k = len(rows)
    tau = np.array([float(r.tau) for r in rows])
    rot, X = symmetry_frame(am, design)
    asym = np.array([section_asymmetry(am, r.u, rot, X) for r in rows])
    broken = symmetry_break(T[:k], asym)
    if broken:
        events.append(symmetry_break_note(am.topology.n, *broken)
                      + ": another mesh or path may reach a different state")
        note = bending_note(T[:k], np.array(bend), np.array([np.asarray(r.strip_moment) for r in rows]),
                            float(q0.scales.sigma) * float(q0.scales.ell) ** 3)
        if note:
            events.append(note)
    rho = np.array([float(r.centreline_radius) for r in rows])
    wound = wobble_note(T[:k], rho / float(design.edge))
    if wound:
        events.append(wound)
    conv = np.zeros(T.size, dtype=bool)
    conv[:k] = True
    if snaps:
        events.insert(0, f"{len(snaps)} snap(s) past limit points: " + ", ".join(
            f"{sn['T_before']:.4f} -> {sn['T_after']:.4f} K" for sn in snaps))
    if events:
        msg = "; ".join(events) + ("" if msg == "ok" else "; " + msg)
    return ReducedResult(T[:k], tau, np.array([float(r.lambda_z) for r in rows]),
                         np.array([np.asarray(r.strip_moment) for r in rows]),
                         np.array([float(r.core_moment) for r in rows]),
                         np.asarray(twist_angle(am, tau, design)), np.array(its), np.array(negs),
                         conv, x, msg, count["steps"], snaps=snaps, asymmetry=asym,
                         residual=np.array(res_norms), work=work, saddles=saddles, bending=np.array(bend),
                         centreline_radius=rho,
                         bending_curvature=np.array([float(r.bending_curvature) for r in rows]))


def design_path(am: ActuatorReduced, x0, design0, design1, material, T, pH, *, step: float = 0.25,
                min_step: float = 1.0 / 32) -> np.ndarray:
    """Continuation in the design at fixed (T, pH): the equilibrium x0 of design0 carried to
    design1 along d(s) = design0 + s (design1 - design0), s = 0 -> 1, with adaptive steps
    (reuses the compiled model and the symbolic factorisation).  No snapping: a fold in the
    design (the branch ends; another state would be a different, path-dependent answer than
    heating that design) fails fast (step floor 1/32) so the caller walks the temperature
    ramp of design1 instead.  A state that ends unstable
    (the path crossed the twisting bifurcation) is left along its softest mode.  Raises
    `stepping.SolveFailure` / RuntimeError if the path cannot be followed."""
    d0 = np.asarray(as_design_vector(design0), dtype=np.float64)
    d1 = np.asarray(as_design_vector(design1), dtype=np.float64)
    m = am.model
    prob = _problem(am, lambda s_: section_load(am, d0 + s_ * (d1 - d0), material, T, pH))
    opts = {**NEWTON_OPTIONS, "max_iter": RAMP_STEP_ITERATIONS}
    opts.pop("force_scale", None)
    path = stepping.load_path(prob, m.solver, np.asarray(x0, dtype=np.float64), 0.0, 1.0, step=step,
                              min_step=min_step, max_step=1.0, force_scale=1.0, newton_options=opts)
    x = path.x
    q = prob.load(1.0)
    if negative_eigenvalues(am, x, q):
        x, _, neg = leave_unstable_state(am, x, q, opts)
        if neg:
            raise RuntimeError(f"reduced model: design continuation ended on an unstable state "
                               f"({neg} negative eigenvalues) at T = {float(T):.6g} K")
    return np.asarray(x)


def _tangent_matrix(am: ActuatorReduced, x, q):
    """Full symmetric free-free tangent (scipy CSR) at x."""
    m = am.model
    _, data = m.fns["residual_and_tangent"](jnp.asarray(x), q, m.args)
    return symmetric_matrix(m.indptr, m.indices, data)


def negative_eigenvalues(am: ActuatorReduced, x, q) -> int:
    """Inertia of K(x): PARDISO's count when available, else a dense/sparse eigen check."""
    m = am.model
    _, data = m.fns["residual_and_tangent"](jnp.asarray(x), q, m.args)
    f = m.solver.factor(np.asarray(data))
    if f.negative_eigenvalues is not None:
        return int(f.negative_eigenvalues)
    K = _tangent_matrix(am, x, q)
    return int(np.sum(np.linalg.eigvalsh(K.toarray()) < 0))


#: The pushes that leave a saddle along its softest mode: (fraction of the amplitude, Newton
#: budget), tried in order (`leave_unstable_state`; `reduced_batch` the same).  A large push can
#: invert elements: shrink it.  Last, a middle push with a longer budget: with a stiff elastomer
#: (mu_e/NkT = 1000, refinement 2, 309 K) the softest mode has no twist (amp = 1), its eigenvalue
#: is -1.3e-5 against max |K_ii| = 1e6 and the energy drop next to the saddle is below round-off;
#: Newton stalled beside the saddle from the small pushes (|r| ~ 1e-7 after 400 iterations) and
#: needed 830 iterations from amplitude 1, 218 from 0.3.
SEED_LADDER = ((1.0, 400), (0.1, 400), (0.01, 400), (0.3, 1500))


def saddle_push(am: ActuatorReduced, v):
    """(push, amp): the softest mode v scaled to |tau ell| ~ 1e-3 (amp = 1e-2 without a tau unknown)
    and signed so that tau takes the section's chirality; the ladder's pushes are fractions of it."""
    itau = int(np.searchsorted(am.model.free, am.model.ndof - 2))
    has_tau = itau < am.model.nfree and am.model.free[itau] == am.model.ndof - 2
    sign = float(am.topology.chirality)
    if has_tau and v[itau] != 0.0:
        sign *= np.sign(v[itau])
    amp = 1e-3 / max(abs(v[itau]), 1e-3) if has_tau else 1e-2
    return sign * amp * np.asarray(v), amp


def leave_unstable_state(am: ActuatorReduced, x, q, opts, work: Optional[dict] = None):
    """Perturb x along the softest mode (|tau ell| ~ 1e-3) and minimise; (x, its, neg).
    Raises `stepping.SolveFailure` naming the amplitudes tried if no minimisation converges.
    work: Newton work record to add every minimisation to (`stepping.count_newton`)."""
    w, v = lowest_eigenpair(_tangent_matrix(am, x, q), dense_max=4000)
    push, amp = saddle_push(am, v)
    opts = {**opts, "force_scale": 1.0, "indefinite": "positive"}
    energy = lambda z: am.model.fns["energy_with_floor"](z, q, am.model.args)  # noqa: E731
    tried = []
    for scale, budget in SEED_LADDER:
        x_seed = x + scale * push
        if not np.isfinite(float(energy(x_seed))):
            tried.append(f"amplitude {scale * amp:.2e}: inverted elements")
            continue
        res = newton(energy, lambda z: am.model.fns["residual_and_tangent"](z, q, am.model.args),
                     am.model.solver, x_seed, **{**opts, "max_iter": budget})
        stepping.count_newton(work, res)
        if res.converged:
            break
        tried.append(f"amplitude {scale * amp:.2e}: {res.message}")
    else:                              # a SolveFailure, so that a ramp with on_failure="stop" stops
        T = float(q.material.gel.T)
        raise stepping.SolveFailure(f"reduced model: leaving the unstable state at T = {T:.6g} K "
                                    f"(lowest eigenvalue {w:.3e}) failed: " + "; ".join(tried),
                                    load=T, step=0.0, residual_history=[], tried=tried)
    return res.x, res.iterations, negative_eigenvalues(am, res.x, q)


def as_design_vector(d):
    if isinstance(d, actuator.ActuatorDesign):
        return jnp.stack([jnp.asarray(v, jnp.float64) for v in d])
    return jnp.asarray(d, dtype=jnp.float64)


def as_material_vector(m):
    if isinstance(m, MaterialVector):
        return jnp.stack([jnp.asarray(v, jnp.float64) for v in m])
    return jnp.asarray(m, dtype=jnp.float64)


def evaluate_designs(am: ActuatorReduced, designs: Sequence, material=MaterialVector(), pH=2.0,
                     temperatures=None, **ramp_options) -> list:
    """solve_ramp for each design [k, 5] of one topology: a Python loop sharing the model's
    symbolic factorisation and compiled functions (vmap cannot pass through the host solver)."""
    return [solve_ramp(am, d, material, pH, temperatures, **ramp_options) for d in designs]
