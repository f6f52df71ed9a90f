"""The full 3-D biphasic actuator: mesh + materials + FE system + temperature ramp.

Design: `build_full3d(cfg)` does all static work once per topology (mesh topology,
element groups, sparsity pattern, symbolic factorisation, compiled kernels) and
returns a `Full3D`. The dynamic values -- node coordinates (the design), the
material PyTrees (T, pH, lam0, parameters, moduli) -- are arguments, so a new design
or temperature never recompiles. `run_ramp` walks T with the shared adaptive load
stepping of `twistopt.solve` and records the observables of GEOMETRY.md after every
converged step. Energies are per unit reference volume: the mesh is drawn in the
free-swollen reference at T0 and the run's pH (MODEL.md "Reference state").

Sign conventions: twist theta is the unwrapped rotation of the free end about +z
(right-handed); moments are z-moments about the rod axis transmitted across the
mid-length section from the half z > L/2 onto the half z < L/2 (N m).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from twistopt.config import MAX_AXIAL_REFINEMENT
from twistopt.fem import DofPartition, ElementGroup, build_system
from twistopt.fem.kernels import group_energy
from twistopt.fem.cyclic import fourier_tangent_blocks, state_symmetry, symmetric_system
from twistopt.materials import elastomer as elast
from twistopt.materials.gel import (BOLTZMANN, GelParams, GelState, reference_energy,
                                    reference_stress_and_tangent_terms)
from twistopt.mesh.actuator import (ELASTOMER, GEL, ActuatorTopology, SectionTopology, build_section_topology,
                                    extrude_section, make_design, mesh_resolution, node_coordinates)
from twistopt.mesh.export import cell_deformation_gradient
from twistopt.mesh.quality import check_edge_ratio
from twistopt.models import observables as obs
from twistopt.solve import SolveFailure, analyse, continuation, equilibrium_problem
from twistopt.solve.stepping import add_timings, count_newton, inertia_at, work_record
from twistopt.swelling import reference_stretch
from twistopt.tensor import det3


class Materials(NamedTuple):
    """Dynamic material data: the gel state and the elastomer moduli (SI)."""
    gel: GelState
    elastomer: elast.ElastomerParams


@dataclass(frozen=True)
class ActuatorSpec:
    """Everything a 3-D (or reduced) actuator run needs, in SI units."""
    polygon: int
    edge: float
    strip_aspect: float
    strip_fraction: float
    offset: float
    length: float
    chirality: int
    params: GelParams
    mixing: str
    ph: float
    T_reference: float
    elastomer_shear_ratio: float
    elastomer_bulk_ratio: float
    refinement: int
    axial_refinement: int = 1      # extra factor on the axial layer count (layers a/(2 l k))
    axial_grading: float = 1.0     # largest / smallest axial layer per half, smallest at both ends
    grading: float = 1.0           # section grading towards the strip corners (MeshResolution.interface_ratio)
    grading_power: float = 1.0     # or by the power map (MeshResolution.interface_power)
    gradient_length: float = 0.0   # gel gradient regularisation [m] (reduced model only)
    gradient_penalty: float = 20.0
    reduced_kinematics: str = "twist"   # the reduced model's kinematics ("twist" or "helical")
    symmetry: int = 1              # 3-D: solve on the k-fold symmetric states only (fem.cyclic)
    release_symmetry: bool = True  # ... up to where they are unstable in the whole rod (run_ramp)

    @property
    def design(self):
        return make_design(self.edge, self.strip_aspect, self.strip_fraction, self.offset, self.length)

    def shear_scale(self) -> float:
        """N k T at the reference temperature [Pa]: the gel's network modulus."""
        return self.params.Nv * BOLTZMANN * self.T_reference / self.params.v

    def elastomer_params(self) -> elast.ElastomerParams:
        mu = self.elastomer_shear_ratio * self.params.Nv * BOLTZMANN * 290.0 / self.params.v
        return elast.ElastomerParams(mu=mu, kappa=self.elastomer_bulk_ratio * mu)


def spec_from_config(cfg) -> ActuatorSpec:
    """The SI actuator description of a validated Config."""
    from twistopt.commands.common import gel_params

    g, m, ld = cfg.geometry, cfg.material, cfg.load
    return ActuatorSpec(
        polygon=g.polygon, edge=g.edge_um * 1e-6, strip_aspect=g.strip_aspect,
        strip_fraction=g.strip_fraction, offset=g.offset_um * 1e-6, length=g.length_mm * 1e-3,
        chirality=g.chirality, params=gel_params(cfg), mixing=m.mixing, ph=ld.ph,
        T_reference=ld.T_reference_K, elastomer_shear_ratio=m.elastomer_shear_ratio,
        elastomer_bulk_ratio=m.elastomer_bulk_ratio, refinement=cfg.mesh.refinement,
        axial_refinement=cfg.mesh.axial_refinement, axial_grading=cfg.mesh.axial_grading,
        grading=cfg.mesh.grading, grading_power=cfg.mesh.grading_power,
        gradient_length=m.gradient_length_um * 1e-6, gradient_penalty=m.gradient_penalty,
        reduced_kinematics=cfg.model.reduced_kinematics, symmetry=cfg.model.symmetry,
        release_symmetry=cfg.model.release_symmetry)


def _topology_flags(spec: ActuatorSpec) -> dict:
    return dict(has_offset=spec.offset > 0.0,
                has_free_face=spec.offset + spec.strip_fraction * spec.edge < spec.edge * (1 - 1e-12))


#: The largest 3-D mesh built: peak memory grew ~50 kB per DOF up to 69,240 DOFs (docs/benchmarks.md,
#: scaling), so 500,000 DOFs is ~25 GB, this machine class's memory.  Checked before any array of
#: the mesh exists (L/a = 1e9 asked for 4e9 cells and died allocating 30 GiB).
MAX_FULL3D_DOFS = 500_000


def actuator_topology(spec: ActuatorSpec, resolution=None) -> ActuatorTopology:
    """The 3-D mesh of `spec` at its refinement, axial refinement and gradings (or `resolution`);
    ValueError (one line) if it would exceed MAX_FULL3D_DOFS."""
    flags = _topology_flags(spec)
    res = resolution if resolution is not None else mesh_resolution(
        spec.refinement, has_offset=flags["has_offset"], length_ratio=spec.length / spec.edge,
        axial=spec.axial_refinement, interface_ratio=spec.grading, interface_power=spec.grading_power,
        z_ratio=spec.axial_grading, z_free_ratio=spec.axial_grading)
    section = build_section_topology(spec.polygon, res, chirality=spec.chirality, **flags)
    nz = section.resolution.nz
    dofs = 3 * section.nnodes * (nz + 1)
    if dofs > MAX_FULL3D_DOFS:
        raise ValueError(f"full3d: the mesh would have {dofs:,} DOFs ({nz:,} layers for L/a = "
                         f"{spec.length / spec.edge:.4g}), above the allowed {MAX_FULL3D_DOFS:,} (~50 kB of memory "
                         "each): use model.kind = 'reduced' (exact for long rods, any L), a shorter rod or a lower "
                         "mesh.refinement / mesh.axial_refinement")
    return extrude_section(section)


def mesh_states(spec: ActuatorSpec):
    """state(u) -> (X, x, cells, phase) of the 3-D mesh of `spec` (reference and current node
    positions for the field writers; the mesh is built once, here)."""
    from twistopt.mesh.actuator import node_coordinates

    topology = actuator_topology(spec)
    X = np.asarray(node_coordinates(topology, spec.design))
    cells, phase = np.asarray(topology.cells), np.asarray(topology.phase)
    return lambda u: (X, X + np.asarray(u), cells, phase)


def section_topology(spec: ActuatorSpec) -> SectionTopology:
    """The reduced model's cross-section mesh of `spec`: the 3-D mesh's section (same refinement, grading)."""
    flags = _topology_flags(spec)
    res = mesh_resolution(spec.refinement, has_offset=flags["has_offset"], interface_ratio=spec.grading,
                          interface_power=spec.grading_power)
    return build_section_topology(spec.polygon, res, chirality=spec.chirality, **flags)


@dataclass(frozen=True, eq=False)
class Full3D:
    """Static half of a 3-D actuator model (build with `build_full3d`)."""
    spec: ActuatorSpec
    topology: ActuatorTopology
    X: jax.Array                      # reference node coordinates [nnodes, 3] (m)
    system: object                    # fem.FESystem (clamped z = 0)
    solver: object                    # analysed linear solver of K_ff
    lam0: float                       # free-swelling stretch of the reference state
    _fns: dict = field(repr=False)
    blocked: bool = False             # free end held fixed too (reaction moment reported)
    whole_rod_solver: object = None   # with spec.symmetry > 1: the analysed solver of the whole rod's K_ff
    whole_rod_blocks: tuple = ()      # ... and (fem.cyclic.BlockTangent, its analysed solver) per Fourier block
    #: {g: (system, solver, whole_rod_blocks)} of the g-fold symmetric states built for this rod, shared by
    #: every model derived from one build (`with_symmetry`): a path that releases a symmetry and regains
    #: it compiles the sector assembly and analyses the solvers once per g.
    symmetric_systems: dict = field(default_factory=dict, repr=False)

    @property
    def dofs(self) -> int:
        return self.system.partition.n_free

    @property
    def elements(self) -> int:
        return int(self.topology.cells.shape[0])

    def materials(self, T, ph=None) -> Materials:
        ph = self.spec.ph if ph is None else ph
        return Materials(GelState(jnp.float64(T), jnp.float64(ph), jnp.float64(self.lam0), self.spec.params),
                         self.spec.elastomer_params())

    def mats(self, m: Materials):
        return (m.gel, m.elastomer)


def _groups(topology: ActuatorTopology, mixing: str):
    cells = np.asarray(topology.cells)
    phase = np.asarray(topology.phase)
    gel = ElementGroup(cells[phase == GEL], "pointwise",
                       lambda F, st: reference_energy(F, st, mixing), name="gel",
                       stress_and_tangent_terms=lambda F, st: reference_stress_and_tangent_terms(F, st, mixing))
    rubber = ElementGroup(cells[phase == ELASTOMER], "mean_dilatation",
                          lambda F, p: elast.isochoric_energy(F, p.mu),
                          lambda th, p: elast.volumetric_energy(th, p.kappa), name="elastomer",
                          stress_and_tangent_terms=lambda F, p: elast.isochoric_stress_and_tangent_terms(F, p.mu))
    return gel, rubber


def build_full3d(spec: ActuatorSpec, *, linear: str = "auto", resolution=None,
                 blocked: bool = False) -> Full3D:
    """Static set-up: topology, groups, clamped partition, pattern, symbolic analysis.

    blocked=True also prescribes every DOF of the free end (the blocked-end case).
    """
    if spec.gradient_length > 0.0:
        raise ValueError(f"material.gradient_length_um = {spec.gradient_length * 1e6:g}: the gradient-regularised "
                         "gel exists only in the reduced model (model.kind = 'reduced'); allowed here: 0")
    topology = actuator_topology(spec, resolution)
    X = node_coordinates(topology, spec.design)
    mask = np.zeros((X.shape[0], 3), bool)
    mask[np.asarray(topology.clamped)] = True
    if blocked:
        mask[np.asarray(topology.free_end)] = True
    groups = _groups(topology, spec.mixing)
    system = build_system(groups, DofPartition(mask), X)
    whole, blocks = None, ()
    if spec.symmetry > 1:
        if spec.polygon % spec.symmetry:
            raise ValueError(f"model.symmetry = {spec.symmetry}: allowed: a divisor of the polygon count {spec.polygon}")
        whole = analyse(system.ff.indptr, system.ff.indices, linear)
        blocks = _whole_rod_blocks(system, X, spec.symmetry, whole)
        system = symmetric_system(system, np.asarray(X), spec.symmetry)
    solver = analyse(system.ff.indptr, system.ff.indices, linear)
    lam0 = float(reference_stretch(spec.T_reference, spec.ph, spec.params, spec.mixing))
    fns = _observable_functions(topology, groups, spec.length)
    model = Full3D(spec, topology, X, system, solver, lam0, fns, blocked, whole, blocks)
    if spec.symmetry > 1:
        model.symmetric_systems[spec.symmetry] = (system, solver, blocks)
    return model


def _whole_rod_blocks(whole_system, X, k: int, whole_solver) -> tuple:
    """The Fourier blocks of the whole rod's tangent for the k-fold turn, each with its analysed
    solver (`fem.cyclic.fourier_tangent_blocks`); () where the whole rod's solver gives no inertia
    (scipy), which then serves alone."""
    if whole_solver.backend != "pardiso":
        return ()
    return tuple((bt, analyse(bt.pattern.indptr, bt.pattern.indices, whole_solver.backend))
                 for bt in fourier_tangent_blocks(np.asarray(X), whole_system.partition.mask, whole_system.ff.indptr,
                                                  whole_system.ff.indices, k))


def unconstrained(model: Full3D) -> Full3D:
    """The same rod with no symmetry imposed (the whole rod's system and solver, shared; `model`
    itself where none is imposed).  A symmetric equilibrium is one of the whole rod too, so its
    design gradients are the whole rod's adjoint's (`full3d_gradient`)."""
    if model.whole_rod_solver is None:
        return model
    return dataclasses.replace(model, spec=dataclasses.replace(model.spec, symmetry=1), system=model.system.base,
                               solver=model.whole_rod_solver, whole_rod_solver=None, whole_rod_blocks=())


def with_symmetry(model: Full3D, g: int) -> Full3D:
    """The same rod on its g-fold symmetric states (g dividing the polygon count; 1: `unconstrained`),
    sharing the whole rod's system and analysed solver with `model`: where a symmetric path
    bifurcates along a mode that keeps a subgroup of its symmetry, the ramp goes on in that
    subgroup (`run_ramp`'s release), on fewer unknowns than the whole rod's."""
    g = int(g)
    if g == model.spec.symmetry:
        return model
    whole = unconstrained(model)
    if g == 1:
        return whole
    if model.spec.polygon % g:
        raise ValueError(f"with_symmetry: g = {g}: allowed: a divisor of the polygon count {model.spec.polygon}")
    if g not in model.symmetric_systems:
        system = symmetric_system(whole.system, np.asarray(model.X), g)
        model.symmetric_systems[g] = (system, analyse(system.ff.indptr, system.ff.indices, whole.solver.backend),
                                      _whole_rod_blocks(whole.system, model.X, g, whole.solver))
    system, solver, blocks = model.symmetric_systems[g]
    return dataclasses.replace(model, spec=dataclasses.replace(model.spec, symmetry=g), system=system,
                               solver=solver, whole_rod_solver=whole.solver, whole_rod_blocks=blocks)


class WholeRodStability(NamedTuple):
    """The whole rod's tangent's inertia at a k-fold symmetric state: `negative` eigenvalues in all,
    and per Fourier block (wavenumber m, the symmetry its modes keep, its negative eigenvalues;
    () where the whole rod was factored as one matrix)."""
    negative: Optional[int]
    by_block: tuple = ()

    def unstable_modes(self) -> list:
        """[[m, symmetry kept, negative eigenvalues]] of the blocks with negative eigenvalues."""
        return [list(b) for b in self.by_block if b[2]]


def _whole_rod_tangent(model: Full3D, x, u_p, q) -> np.ndarray:
    # from the sector's element matrices (or the base's residual_and_tangent): functions Newton on z
    # has compiled already
    return model.system.whole_tangent(x, u_p, model.X, q)


def whole_rod_stability(model: Full3D, x, u_p, q) -> Optional[WholeRodStability]:
    """The whole rod's tangent's inertia at the state x of a model solved on k-fold symmetric states
    (None for a model without imposed symmetry).  With PARDISO, from the Fourier blocks
    (`fem.cyclic.fourier_blocks`): the same count as one factorisation of the whole K_ff, on
    matrices of 1/k to 2/k of its size, and it says which symmetry each unstable mode keeps."""
    if model.whole_rod_solver is None:
        return None
    data = _whole_rod_tangent(model, x, u_p, q)
    if not model.whole_rod_blocks:
        return WholeRodStability(model.whole_rod_solver.factor(data).negative_eigenvalues)
    by_block = tuple((bt.block.m, bt.block.keeps, sol.factor(bt.tangent_map @ data).negative_eigenvalues)
                     for bt, sol in model.whole_rod_blocks)
    counts = [b[2] for b in by_block]
    return WholeRodStability(None if None in counts else int(sum(counts)), by_block)


def whole_rod_softest_mode(model: Full3D, x, u_p, q, stability: WholeRodStability):
    """(lowest eigenvalue, its unit eigenvector on the whole rod's free DOFs, its Fourier block's
    wavenumber) of the whole rod's tangent at the symmetric state x, searched in the blocks the
    inertia `stability` finds unstable (each told its count: `solve.lowest_eigenpair`); None
    without blocks or where none is unstable."""
    from twistopt.solve.linear import lowest_eigenpair, symmetric_matrix

    counts = {b[0]: b[2] for b in stability.by_block}
    unstable = [(bt, counts[bt.block.m]) for bt, _ in model.whole_rod_blocks if counts.get(bt.block.m)]
    if not unstable:
        return None
    data = _whole_rod_tangent(model, x, u_p, q)
    best = None
    for bt, count in unstable:
        Km = symmetric_matrix(bt.pattern.indptr, bt.pattern.indices, bt.tangent_map @ data)
        # a block with two copies of each eigenvalue (`FourierBlock.copies`): Lanczos finds one vector
        # per degenerate pair, so it is told the distinct count (told the block's, it searched every
        # shift below 0 for copies it cannot find: 1,100 s of the level-2 released ramp)
        w, v = lowest_eigenpair(Km, negative=-(-count // bt.block.copies))
        if best is None or w < best[0]:
            best = (w, np.asarray(bt.block.B @ v), bt.block.m)
    return best


def _observable_functions(topology: ActuatorTopology, groups, length: float):
    """The compiled observables of a state: `moments` (the mid-length section moment of each
    strip and of the core, from the nodal forces of the layer just below z = L/2, split by
    body) and `geometry` (`_geometry_function`).

    The z-moment a body carries across the mid-length section is sum over its section
    nodes of (x f_y - y f_x), where f is the nodal internal force of that body's cells
    in the layer below the section: the force the upper half exerts on the lower half
    through that body (a variationally consistent section resultant).
    """
    cells = np.asarray(topology.cells)
    layer = np.asarray(topology.layer)
    strip = np.asarray(topology.strip_index)
    below = layer == (int(topology.nz) // 2 - 1)
    gel, rubber = groups
    n = int(topology.n)
    bodies = [cells[below & (strip == k)] for k in range(n)] + [cells[below & (strip < 0)]]
    if len({b.shape for b in bodies[:n]}) != 1:   # the pinwheel repeats one strip block n times
        raise ValueError(f"the {n} strips' mid-length layers differ in cell count: "
                         f"{[b.shape[0] for b in bodies[:n]]}")
    mid = np.asarray(topology.mid_section)

    def body_moment(group, mat, conn, u, X, mid_nodes):
        f = jax.grad(lambda uu: group_energy(group, uu, X, mat, conn))(u)[mid_nodes]
        x = (X + u)[mid_nodes]
        return jnp.sum(x[:, 0] * f[:, 1] - x[:, 1] * f[:, 0])

    def moments(u, X, mats, conns, mid_nodes):
        # one traced body vmapped over the strips (traced one by one, it compiled n times)
        m = jax.vmap(lambda c: body_moment(rubber, mats[1], c, u, X, mid_nodes))(jnp.stack(conns[:n]))
        return jnp.concatenate([m, body_moment(gel, mats[0], conns[n], u, X, mid_nodes)[None]])

    return dict(moments=jax.jit(moments),
                conns=tuple(jnp.asarray(b) for b in bodies), mid=jnp.asarray(mid),
                geometry=_geometry_function(topology, length))


def _geometry_function(topology: ActuatorTopology, length: float):
    """The compiled kinematic observables of a state: geometry(u, X) -> (wrapped end rotation,
    mid-length twist rate, axial stretch x L, end-face centroid deflection, core volume ratio,
    largest |Hencky strain|, smallest eigenvalue of C over the cells, gel J min, gel J max).
    One program: evaluated op by op they compiled ~60 small programs on a ramp's first step
    (5 s of a 24 s level-2 ramp)."""
    fe = np.asarray(topology.free_end)
    quads = topology.section.quads
    nsec = int(topology.section.weights.shape[0])
    cells = np.asarray(topology.cells)
    gel_mask = np.asarray(topology.phase) == GEL
    z = float(length) * np.asarray(topology.z_fraction)     # the node layers' z (node_coordinates)

    def geometry(u, X):
        x = X + u
        area = obs.section_node_areas(X[fe], quads)          # the face's fit, not the nodes'
        end = obs.end_rotation(X[fe], x[fe], area)
        rate = obs.twist_rate(obs.layer_rotations(X, x, nsec, area), z)
        w = area / jnp.sum(area)
        deflection = jnp.hypot(*jnp.sum(w[:, None] * u[fe, :2], axis=0))    # of the face's centroid
        F = cell_deformation_gradient(X, x, cells)
        Jc = det3(F)
        hencky, c_min = obs.hencky_extremes(F)
        return (end, rate, jnp.mean(u[fe, 2]), deflection, obs.volume_ratio(X, x, cells, gel_mask),
                hencky, c_min, jnp.min(Jc[gel_mask]), jnp.max(Jc[gel_mask]))

    return jax.jit(geometry)


class StepObservables(NamedTuple):
    T: float
    twist: float               # unwrapped end rotation [rad]
    twist_rate: float          # middle-region dtheta/dz [rad/m]
    strip_moment: float        # mean z-moment of one strip at mid-length [N m]
    core_moment: float         # z-moment of the core at mid-length [N m]
    section_moment: float      # strips + core (zero in free twisting) [N m]
    axial_stretch: float
    core_volume_ratio: float
    max_hencky: float
    newton_iterations: int
    negative_eigenvalues: Optional[int]
    reaction_moment: float     # end reaction moment when blocked, else 0 [N m]


def observe(model: Full3D, u, mats, previous_twist: float, moments: bool = True) -> dict:
    """Observables of one displacement state u [nnodes, 3] (SI).  moments=False: a twist-only
    scene -- the section moments are not computed (None; strip_moments empty)."""
    top, X = model.topology, model.X
    n = int(top.n)
    end, rate, uz, deflection, volume, hencky, c_min, j_min, j_max = (
        float(v) for v in model._fns["geometry"](jnp.asarray(u), X))
    if not c_min > 0.0:
        raise ValueError("max_hencky: singular deformation gradient (F^T F has an eigenvalue <= 0)")
    theta = float(obs.unwrap(previous_twist, end))
    if moments:
        m = np.asarray(model._fns["moments"](u, X, model.mats(mats), model._fns["conns"], model._fns["mid"]))
        strip, strips, core, section = float(np.mean(m[:n])), m[:n], float(m[n]), float(np.sum(m))
    else:
        strip, strips, core, section = None, np.zeros(0), None, None
    reaction = 0.0
    if model.blocked:
        fe = np.asarray(top.free_end)
        r = model.system.full_residual(u, X, model.mats(mats))[fe]
        x = X[fe] + u[fe]
        reaction = float(jnp.sum(x[:, 0] * r[:, 1] - x[:, 1] * r[:, 0]))
    return dict(reaction_moment=reaction, twist=theta, twist_rate=rate, strip_moment=strip,
                strip_moments=strips, core_moment=core, section_moment=section,
                axial_stretch=1.0 + uz / model.spec.length, end_deflection=deflection,
                core_volume_ratio=volume, max_hencky=hencky,
                # Spread of the gel's volume ratio: a swollen/collapsed coexistence (NUMERICS.md 2)
                # shows as gel_J_max / gel_J_min >> 1 in one section.
                gel_J_min=j_min, gel_J_max=j_max)


class RampResult(NamedTuple):
    history: list              # one dict per converged step (observables + Newton stats)
    u: np.ndarray              # final displacement [nnodes, 3]
    x_free: np.ndarray         # final free DOFs (warm start of a continuation)
    converged: bool
    message: str
    runtime_s: float
    newton_iterations: int     # of the recorded (converged) steps, as in history
    timings: dict
    snaps: list                # detected snaps: dict(T_before, T_after, twist_before, twist_after)
    work: dict = {}            # all Newton solves (stepping.count_newton): failed ones, and converged ones
                               # not recorded (leave_saddle's other side of a saddle), included
    saddles: list = []         # T [K] of every converged state with negative tangent eigenvalues met
                               # (left along its softest mode, or followed where that failed)
    released: Optional[float] = None   # T [K] where an imposed symmetry was first released
    symmetry_changes: list = []        # every release or regain: (T [K], the symmetry imposed from there; 1 = none)
    symmetry: int = 1                  # the symmetry imposed at the end: x_free is `with_symmetry(model,
                                       # symmetry)`'s (u is always the whole rod's displacement)


def _force_scale(model: Full3D) -> float:
    """A physical force scale for the residual test: NkT a^2 [N]."""
    return model.spec.shear_scale() * model.spec.edge ** 2


def cylindrical_path(model: Full3D, u_p=None) -> Callable:
    """Path extrapolation for `newton`'s option `extrapolate` that follows rotations about the rod's
    axis: every node's current position in cylindrical coordinates (radius, angle about z, z) is
    extrapolated on the parabola through three states, which keeps a section that turns on a circle
    (a straight-line extrapolation of a turning section leaves the circle, and the stiff strips pay
    for it).  On the first seven snaps of the square a = 100 um, L/a = 10, pH 5 (refinement 1) it took
    1,802 Newton iterations (every 20, 2 corrections), `newton.quadratic_path` 2,118 (every 20, 3
    corrections) and no extrapolation 3,145, to the same end states (/work/s22/exp/snapdbg4.py)."""
    from twistopt.solve.newton import quadratic_path

    system, X = model.system, np.asarray(model.X)
    u_p = jnp.zeros(system.partition.n_prescribed) if u_p is None else jnp.asarray(u_p)

    def cylindrical(x):
        y = X + np.asarray(system.displacement(jnp.asarray(x), u_p))
        return np.hypot(y[:, 0], y[:, 1]), np.arctan2(y[:, 1], y[:, 0]), y[:, 2]

    def extrapolate(xa, xb, xc, s):
        (ra, pa, za), (rb, pb, zb), (rc, pc, zc) = cylindrical(xa), cylindrical(xb), cylindrical(xc)
        pb = pa + np.angle(np.exp(1j * (pb - pa)))          # unwrapped: the spans turn by less than pi
        pc = pb + np.angle(np.exp(1j * (pc - pb)))
        r, phi, z = (quadratic_path(a, b, c, s) for a, b, c in ((ra, rb, rc), (pa, pb, pc), (za, zb, zc)))
        y = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
        return system.free_values(y - X)
    return extrapolate


def prolong(coarse: Full3D, u_coarse, fine: Full3D) -> np.ndarray:
    """The free DOFs of `fine` [n_free] interpolated from the displacement u_coarse [nn, 3] of
    another mesh of the same rod (`mesh.transfer`: the coarse elements' shape functions), a start
    for `run_ramp(fine, T, T, x0=..., settle_start=True)` (nested iteration: on the square before
    the transition it leaves Newton a few iterations where a ramp takes tens).  ValueError if the
    two models are not the same rod (design or length) or a model holds its free end."""
    from twistopt.mesh.transfer import rod_interpolation

    a, b = coarse.spec, fine.spec
    same = (a.polygon, a.chirality, a.edge, a.strip_aspect, a.strip_fraction, a.offset, a.length) == \
           (b.polygon, b.chirality, b.edge, b.strip_aspect, b.strip_fraction, b.offset, b.length)
    if not same:
        raise ValueError("prolong: the coarse and the fine model are not the same rod (polygon, chirality, a, b/c, "
                         "c/a, offset, L must agree)")
    if coarse.blocked or fine.blocked:
        raise ValueError("prolong: a blocked-end model prescribes its free end; allowed: free-end models only")
    u = np.asarray(u_coarse, dtype=np.float64).reshape(-1, 3)
    if u.shape[0] != coarse.topology.nnodes:
        raise ValueError(f"u_coarse must have {coarse.topology.nnodes} nodes, got {u.shape[0]}")
    interp = rod_interpolation(coarse.topology, coarse.X, fine.topology, fine.X)
    return fine.system.free_values(interp.apply(u))


def _minimise(model: Full3D, problem, q, seed, *, rtol: float, max_iter: int, work, **options):
    """Newton minimisation at load q from seed (pure minimisation unless options say otherwise),
    counted in the work record -> NewtonResult."""
    from twistopt.solve.newton import newton

    res = newton(lambda z: problem.energy(z, q), lambda z: problem.residual_and_tangent(z, q), model.solver, seed,
                 rtol=rtol, force_scale=_force_scale(model), max_iter=max_iter, **{"indefinite": "positive", **options})
    count_newton(work, res)
    return res


def _settle(model: Full3D, problem, x, T: float, *, rtol: float, max_iter: int, work, indefinite: str = "positive"):
    """Minimise at T from x (not an equilibrium) -> NewtonResult; SolveFailure if it does not converge."""
    q = problem.load(T)
    res = _minimise(model, problem, q, x, rtol=rtol, max_iter=max_iter, work=work,
                    residual=lambda z: problem.residual(z, q), indefinite=indefinite)
    if not res.converged:
        raise SolveFailure(f"settling the start at T = {T:.6g} K: Newton (pure minimisation, {max_iter} "
                           f"iterations) did not converge: {res.message}", load=T, step=0.0,
                           residual_history=list(res.residual_history),
                           tried=[f"pure-minimisation Newton from the given start: {res.message}"])
    return res


def turned_end(model: Full3D, u, angle: float) -> np.ndarray:
    """Displacements u [nn, 3] with every node's current position turned about the free end
    face's current centroid axis (parallel to z) by angle Z/L: the free end turns by `angle`
    (its face fit: Procrustes, exact for rotations), the clamped end stays."""
    X = np.asarray(model.X)
    x = X + np.asarray(u).reshape(X.shape)
    c = x[np.asarray(model.topology.free_end), :2].mean(axis=0)
    phi = angle * X[:, 2] / model.spec.length
    dx, dy = x[:, 0] - c[0], x[:, 1] - c[1]
    x[:, 0] = c[0] + np.cos(phi) * dx - np.sin(phi) * dy
    x[:, 1] = c[1] + np.sin(phi) * dx + np.cos(phi) * dy
    return x - X


def _problem(model: Full3D, u_p):
    """The equilibrium problem of `model` with prescribed values u_p (load: T -> material data)."""
    system, X = model.system, model.X

    def load(T):
        return model.mats(model.materials(T))

    return equilibrium_problem(
        energy=lambda x, q: system.energy(jnp.asarray(x), u_p, X, q),
        residual=lambda x, q: system.residual(x, u_p, X, q),
        residual_and_tangent=lambda x, q: system.residual_and_tangent(jnp.asarray(x), u_p, X, q),
        load=load,
        linearised_residual=lambda x, q, dq: system.linearised_residual(jnp.asarray(x), u_p, X, q, dq))


def run_ramp(model: Full3D, T_start: float, T_end: float, *, step: float = 1.0, min_step: float = 2e-3,
             max_step: float = 2.0, rtol: float = 1e-8, max_newton: int = 30,
             progress: Optional[Callable[[str], None]] = None, on_step: Optional[Callable] = None,
             stop_when: Optional[Callable[[dict], bool]] = None, snap_step: float = 0.25,
             snap_iterations: int = 1000, x0=None, twist0: float = 0.0, u_p=None,
             leave_saddles: bool = True, work: Optional[dict] = None,
             curvature_iterations: int = 3000, moments: bool = True, settle_start: bool = False,
             settle_indefinite: str = "positive", extrapolate_snaps: bool = True,
             release_symmetry: Optional[bool] = None, asked_symmetry: int = 0,
             _announce_start: bool = False) -> RampResult:
    """Quasi-static temperature ramp T_start -> T_end from the reference state.

    settle_start (with x0): x0 is not an equilibrium at T_start (the blocked end turned back to
    its blocking angle, or a coarser mesh's state carried over by `prolong`); minimise from it at
    T_start first, the start recorded is that state.  settle_indefinite: the Newton policy of that
    minimisation (`solve.newton`); a prolonged start is strongly indefinite (the elastomer's
    incompressibility at the finer mesh), and "shift" took 317 iterations at 300.5 K from level 1
    to 2 where the default "positive" took 8.

    work: the Newton work record (`stepping.count_newton`) to add to (None: a new one); the
    result's .work is it.  On a SolveFailure it holds the work done up to the failure.

    leave_saddles: a converged step whose tangent has negative eigenvalues (PARDISO's inertia;
    the path crossed a bifurcation) is left along its softest mode by `leave_saddle` (the
    lower-energy side) before it is recorded, and the ramp goes on from there; the message
    lists where.  If no minimisation from the saddle converges, the saddle is recorded and
    followed as without the option (and no later saddle is seeded).

    stop_when(obs) -> True ends the ramp after that step (scene-aware early stop).
    moments=False: a twist-only scene, no section moments (`observe`); the walk from the
    reference to a T_start elsewhere never computes them (it is not recorded).
    snap_iterations: Newton budget of one snap's energy minimisation (the square at L/a = 10,
    refinement 1, needs 730 at 308.19 K; 300 failed there).
    extrapolate_snaps: the pure minimisations of snaps and saddle pushes extrapolate their path
    (`cylindrical_path`; False: plain Newton, as before the twenty-second session).
    curvature_iterations: budget of the last snap attempt and of the last attempt to leave a
    saddle, with negative-curvature steps of 1e-3 a first (`continuation.ramp`, `leave_saddle`;
    0 = none).  The square a = 100 um, L/a = 10, pH 2
    (refinement 1) crept near a saddle with 2 negative pivots through every plain snap at
    308.19 K; with them it left the saddle and converged in about 1,400 iterations.
    A SolveFailure from the stepping propagates with its diagnostics and, in its ``path``,
    the history recorded up to the failure.

    release_symmetry (a model with model.symmetry = k > 1): where a state of the imposed symmetry
    (the start included) is unstable in the whole rod (its full tangent has negative eigenvalues: a
    symmetry-breaking bifurcation), that state is left along the whole rod's softest mode
    (`leave_saddle`, not recorded), and the ramp goes on with the symmetry the state it reached
    keeps (`fem.cyclic.state_symmetry`: a mode of wavenumber m keeps gcd(m, k)-fold symmetry; the
    square's 4-fold states break into 2-fold ones), unconstrained where it keeps none or no push
    converged (`with_symmetry`); a later instability releases again, and a recorded state (stable
    in the whole rod) that has regained more of the symmetry asked for is continued in that
    symmetry again (past the square's transition the path passes through asymmetric states into
    2-fold ones).  An unconstrained ramp keeps every symmetry its stable states have, so this is its
    path on fewer unknowns.  The result's `released` is the first release's T, `symmetry_changes`
    every change (T, symmetry from there), `symmetry` the one imposed at the end (x_free is that
    model's); every state records `imposed_symmetry`.  False: the imposed symmetry is kept to T_end
    (one well-defined branch; every state's stability in the whole rod is recorded in its
    history).  None: the spec's (`model.release_symmetry`).
    asked_symmetry: the symmetry asked for, which a recorded state may regain (0: the model's own);
    a ramp continued from another's end (`x0`) on `with_symmetry(model, result.symmetry)` passes
    the first ramp's, so that it still regains what the first one had released.
    """
    if release_symmetry is None:
        release_symmetry = model.spec.release_symmetry
    group = asked_symmetry or model.spec.symmetry       # the symmetry asked for: a release may regain it
    if group % model.spec.symmetry or model.spec.polygon % group:
        raise ValueError(f"run_ramp: asked_symmetry = {asked_symmetry}: allowed: 0, or a divisor of the polygon count "
                         f"{model.spec.polygon} that the model's symmetry {model.spec.symmetry} divides")
    system, X = model.system, model.X
    part = system.partition
    u_p = jnp.zeros(part.n_prescribed) if u_p is None else jnp.asarray(u_p)
    history: list = []
    snaps: list = []
    t0 = time.perf_counter()
    state = dict(twist=0.0, seed=leave_saddles)
    work = work_record() if work is None else work
    timings: dict = {}             # seconds of every Newton solve of this ramp (snaps, restarts included)

    problem = _problem(model, u_p)
    load = problem.load

    class _Stop(Exception):
        pass

    class _Release(Exception):        # the imposed symmetry's state is unstable in the whole rod
        def __init__(self, T, x_, stability):
            super().__init__()
            self.T, self.x, self.stability = float(T), np.array(x_), stability

    class _Capture(Exception):        # a recorded state has regained more of the symmetry asked for
        def __init__(self, T, x_, kept):
            super().__init__()
            self.T, self.x, self.kept = float(T), np.array(x_), kept

    class _Unstable(Exception):       # a converged step is a saddle: leave it before recording it
        def __init__(self, T, x_, res):
            super().__init__()
            self.T, self.x, self.res = float(T), np.array(x_), res

    def callback(T, x, res):
        reported = res.negative_eigenvalues
        res = confirm_inertia(model, problem, load(T), x, res)
        if reported and res.negative_eigenvalues == 0:
            state["alarms"] = state.get("alarms", 0) + 1
        if state["seed"] and res.negative_eigenvalues and not state.get("snapping"):
            raise _Unstable(T, x, res)
        u = system.displacement(jnp.asarray(x), u_p)
        o = observe(model, u, model.materials(T), state["twist"], moments)
        o.update(T=float(T), newton_iterations=int(res.iterations),
                 negative_eigenvalues=res.negative_eigenvalues,
                 residual=float(res.residual_history[-1]) if res.residual_history else 0.0)
        if group > 1:
            o["imposed_symmetry"] = model.spec.symmetry
        if model.whole_rod_solver is not None:
            st = whole_rod_stability(model, x, u_p, load(T))
            o["whole_rod_negative_eigenvalues"] = st.negative
            if st.unstable_modes():
                o["whole_rod_unstable_modes"] = st.unstable_modes()
            if release_symmetry and st.negative:
                raise _Release(T, x, st)
        if state.pop("snapping", False):
            snaps.append(dict(T_before=history[-1]["T"], T_after=o["T"], twist_before=history[-1]["twist"],
                              twist_after=o["twist"], newton_iterations=o["newton_iterations"]))
        state["twist"] = o["twist"]
        history.append(o)
        if progress is not None:
            moment = "" if o["strip_moment"] is None else f"  strip moment = {o['strip_moment']:+.4e} N m"
            progress(f"T = {o['T']:8.3f} K  twist = {o['twist']:+.5f} rad{moment}  Newton {o['newton_iterations']}")
        if on_step is not None:
            on_step(T, u, o)
        if stop_when is not None and stop_when(o):
            state["stop_x"] = np.array(x)
            raise _Stop
        # (a state unstable in the whole rod was released above; one unstable in its own model is not regained)
        if release_symmetry and group > model.spec.symmetry and not res.negative_eigenvalues:
            kept = state_symmetry(u, model.X, group)
            if kept > model.spec.symmetry:
                raise _Capture(T, x, kept)

    # what a ramp continued from here (the walk to T_start, another symmetry after a change) runs with
    stepping = dict(step=step, min_step=min_step, max_step=max_step, rtol=rtol, max_newton=max_newton,
                    snap_step=snap_step, snap_iterations=snap_iterations, leave_saddles=leave_saddles,
                    curvature_iterations=curvature_iterations, extrapolate_snaps=extrapolate_snaps)
    scene = dict(progress=progress, on_step=on_step, stop_when=stop_when, moments=moments)
    path = cylindrical_path(model, u_p) if extrapolate_snaps else None
    fresh = x0 is None          # a continued ramp (x0 given) has handed out its start already
    if x0 is None and abs(T_start - model.spec.T_reference) > 1e-12:
        # The mesh is the free-swollen state at T_reference: walk there first, unrecorded.
        pre = run_ramp(model, model.spec.T_reference, T_start, **stepping, work=work, moments=False,
                       release_symmetry=release_symmetry, asked_symmetry=group)
        x0, twist0 = pre.x_free, pre.history[-1]["twist"]
        if pre.symmetry != model.spec.symmetry:      # released on the way: the rest in the symmetry kept
            rest = run_ramp(with_symmetry(model, pre.symmetry), T_start, T_end, **stepping, **scene, x0=x0,
                            twist0=twist0, u_p=u_p, work=work, release_symmetry=release_symmetry,
                            _announce_start=True, asked_symmetry=group)
            walk = pre.message.replace("; reached T_end", "")
            return rest._replace(message=f"on the unrecorded walk to T_start: {walk}; {rest.message}",
                                 released=pre.released, symmetry_changes=pre.symmetry_changes + rest.symmetry_changes)
    x = np.zeros(part.n_free) if x0 is None else np.asarray(x0, dtype=np.float64)
    settled = None
    if settle_start and x0 is not None:
        settled = _settle(model, problem, x, T_start, rtol=rtol, max_iter=snap_iterations, work=work,
                          indefinite=settle_indefinite)
        add_timings(timings, settled.timings)
        x = np.array(settled.x)
    state["twist"] = twist0
    u0 = system.displacement(jnp.asarray(x), u_p)
    o0 = observe(model, u0, model.materials(T_start), twist0, moments)
    o0.update(T=float(T_start), newton_iterations=0, negative_eigenvalues=None, residual=0.0)
    if settled is not None:
        o0.update(newton_iterations=int(settled.iterations), negative_eigenvalues=settled.negative_eigenvalues,
                  residual=float(settled.residual_history[-1]) if settled.residual_history else 0.0)
    if group > 1:
        o0["imposed_symmetry"] = model.spec.symmetry
    if model.whole_rod_solver is not None:
        st = whole_rod_stability(model, x, u_p, load(T_start))
        o0["whole_rod_negative_eigenvalues"] = st.negative
        if st.unstable_modes():
            o0["whole_rod_unstable_modes"] = st.unstable_modes()
        if release_symmetry and st.negative:   # a continued start (after a release)
            return _released_ramp(model, _Release(T_start, x, st), T_end, u_p,
                                  history, snaps, timings, work, [], [], t0, {**stepping, **scene}, twist0, group)
    history.append(o0)
    if on_step is not None and (fresh or _announce_start):
        on_step(T_start, u0, o0)
    msg = "reached T_end"
    left = []
    try:
        x_a, T_a = x, T_start
        while True:
            try:
                ramp_res = continuation.ramp(problem, model.solver, x_a, T_a, T_end, step=step, min_step=min_step,
                                             max_step=max_step, force_scale=_force_scale(model), rtol=rtol,
                                             max_newton=max_newton, snap_step=snap_step,
                                             snap_iterations=snap_iterations, callback=callback,
                                             on_snap=lambda sn: state.update(snapping=True), work=work,
                                             timings=timings,
                                             curvature_step=1e-3 * model.spec.edge if curvature_iterations else None,
                                             curvature_iterations=curvature_iterations, snap_extrapolate=path)
                break
            except _Unstable as un:
                # the path crossed a bifurcation: leave the saddle along its softest mode to the
                # lower-energy side (a state with negative eigenvalues is not one a slow heating
                # experiment sees, and a shifted Newton drifts off it only slowly)
                res = leave_saddle(model, problem, un.x, un.T, rtol=rtol, max_iter=snap_iterations, work=work,
                                   curvature_iterations=curvature_iterations, extrapolate=path,
                                   negative=un.res.negative_eigenvalues)      # confirmed at un.x
                if res is None or res.negative_eigenvalues:      # do not seed again: follow it as before
                    state["seed"] = False
                left.append(un.T if res is not None else None)
                if res is None:
                    state.setdefault("followed", []).append(un.T)
                T_a, x_a = un.T, (un.x if res is None else np.array(res.x))
                callback(T_a, x_a, un.res if res is None else res)
        x = ramp_res.x
    except _Stop:
        x, msg = state["stop_x"], "stopped: requested end point reached"
    except _Release as rel:
        return _released_ramp(model, rel, T_end, u_p, history, snaps, timings, work, left, state.get("followed", []),
                              t0, {**stepping, **scene}, state["twist"], group)
    except _Capture as cap:
        return _captured_ramp(model, cap, T_end, u_p, history, snaps, timings, work, left, state.get("followed", []),
                              t0, {**stepping, **scene}, group)
    except SolveFailure as fail:      # keep the path walked (the same records as a finished ramp's)
        fail.path = history
        raise
    saddles = [T_ for T_ in left if T_ is not None] + list(state.get("followed", []))
    if state.get("alarms"):
        msg += (f"; {state['alarms']} state(s) whose last Newton factor had negative pivots are stable "
                "(K at the state itself has none)")
    msg += _saddle_note(left)
    x_final = x
    u = np.asarray(system.displacement(jnp.asarray(x_final), u_p))
    its = int(sum(h["newton_iterations"] for h in history))
    return RampResult(history, u, np.asarray(x_final), True, msg, time.perf_counter() - t0, its,
                      timings, snaps, work, sorted(saddles), symmetry=model.spec.symmetry)


def _saddle_note(left) -> str:
    """The ramp message's part on the saddles met (T, or None where one could not be left)."""
    return "".join(f"; left a saddle at T = {T_:.6g} K along its softest mode" if T_ is not None else
                   "; a saddle could not be left (followed on)" for T_ in left)


def _whole_free(model: Full3D, x) -> np.ndarray:
    """The whole rod's free DOFs of `model`'s unknowns x."""
    return np.asarray(x) if model.whole_rod_solver is None else model.system.reduction.expand(x)


def _joined(rest: RampResult, history, snaps, timings, left, followed, t0, msg: str, change) -> RampResult:
    """A ramp's records up to a change of the imposed symmetry, joined with the ramp `rest` after it."""
    add_timings(timings, rest.timings)
    return rest._replace(history=history + rest.history, snaps=snaps + rest.snaps, timings=timings,
                         runtime_s=time.perf_counter() - t0, message=f"{msg}{_saddle_note(left)}; {rest.message}",
                         newton_iterations=int(sum(h["newton_iterations"] for h in history + rest.history)),
                         saddles=sorted([T_ for T_ in left if T_ is not None] + list(followed) + list(rest.saddles)),
                         symmetry_changes=[change] + list(rest.symmetry_changes))


def _released_ramp(model: Full3D, rel, T_end, u_p, history, snaps, timings, work, left, followed, t0, options,
                   twist, group):
    """The rest of a ramp whose imposed-symmetry state `rel` (T, x, negative eigenvalues) is unstable in
    the whole rod: leave it along the whole rod's softest mode, go on to T_end with the symmetry the
    state reached keeps (unconstrained if none, or if no push converged) and the ramp's `options`, join
    the records."""
    k = model.spec.symmetry
    whole = unconstrained(model)
    wproblem = _problem(whole, u_p)
    x_whole = _whole_free(model, rel.x)
    path = cylindrical_path(whole, u_p) if options["extrapolate_snaps"] else None
    # the softest mode from the unstable Fourier blocks (smaller eigen-problems, and its wavenumber)
    mode = whole_rod_softest_mode(model, rel.x, u_p, wproblem.load(rel.T), rel.stability)
    res = leave_saddle(whole, wproblem, x_whole, rel.T, rtol=options["rtol"], max_iter=options["snap_iterations"],
                       work=work, curvature_iterations=options["curvature_iterations"], extrapolate=path,
                       negative=rel.stability.negative,      # the whole rod's inertia at this state (whole_rod_stability)
                       mode=None if mode is None else mode[:2])
    kept = 1
    if res is not None:
        kept = state_symmetry(whole.system.displacement(jnp.asarray(res.x), u_p), model.X, k)
        kept = 1 if kept >= k else kept       # back on the symmetric state: nothing learnt, go on unconstrained
    g = None if mode is None else int(np.gcd(mode[2], k))
    along = "" if mode is None else (f" (wavenumber {mode[2]}, a mode that keeps "
                                     f"{f'{g}-fold symmetry' if g > 1 else 'no rotational symmetry'})")
    how = (f"left along the whole rod's softest mode{along}" if res is not None else
           "no minimisation along the whole rod's softest mode converged: the ramp goes on from the symmetric state")
    then = f"{kept}-fold symmetry from there, which the state it reached keeps" if kept > 1 else "unconstrained from there"
    if options["progress"] is not None:
        options["progress"](f"T = {rel.T:8.3f} K  the imposed {k}-fold symmetric state is unstable in the whole rod "
                            f"({rel.stability.negative} negative eigenvalue(s)): {how}; {then}")
    nxt = with_symmetry(model, kept)
    x_next = x_whole if res is None else np.array(res.x)
    if kept > 1:
        x_next = nxt.system.reduction.restrict(x_next)
    rest = run_ramp(nxt, rel.T, T_end, x0=x_next, twist0=twist, u_p=u_p, work=work, settle_start=True,
                    _announce_start=True, release_symmetry=True, asked_symmetry=group, **options)
    msg = (f"imposed {k}-fold symmetry up to T = {rel.T:.6g} K, where its state was unstable in the whole rod "
           f"({rel.stability.negative} negative eigenvalue(s)); {then} ({how})")
    return _joined(rest, history, snaps, timings, left, followed, t0, msg, (rel.T, kept))._replace(released=rel.T)


def _captured_ramp(model: Full3D, cap, T_end, u_p, history, snaps, timings, work, left, followed, t0, options,
                   group):
    """The rest of a ramp whose recorded state `cap` (T, x, kept) has regained `kept`-fold symmetry:
    go on in that symmetry from it (its record stands; the settled start is not recorded twice)."""
    nxt = with_symmetry(model, cap.kept)
    x_next = nxt.system.reduction.restrict(_whole_free(model, cap.x))
    if options["progress"] is not None:
        options["progress"](f"T = {cap.T:8.3f} K  the state keeps {cap.kept}-fold symmetry: imposed again from here")
    rest = run_ramp(nxt, cap.T, T_end, x0=x_next, twist0=history[-1]["twist"], u_p=u_p, work=work,
                    settle_start=True, release_symmetry=True, asked_symmetry=group, **options)
    rest = rest._replace(history=rest.history[1:])
    msg = (f"{cap.kept}-fold symmetry imposed again from T = {cap.T:.6g} K, where the path's state (stable in the "
           "whole rod) kept it")
    return _joined(rest, history, snaps, timings, left, followed, t0, msg, (cap.T, cap.kept))


def confirm_inertia(model: Full3D, problem, q, x, res):
    """res with negative_eigenvalues of K(x) itself where Newton reported negative pivots.

    A NewtonResult's inertia is that of its last factor, which belongs to the iterate before x:
    the square a = 100 um, L/a = 10, pH 2 (refinement 1) reported 2 at 307.34 K while K(x) had
    none (lowest eigenvalue +1.1e-4), and the ramp then treated a stable state as a saddle it
    could not leave.  One more factorisation, only where negative pivots were reported; the
    stepping's predictor refactors when its factor is superseded by this one."""
    if not res.negative_eigenvalues:
        return res
    return res._replace(negative_eigenvalues=inertia_at(problem, model.solver, x, q))


def leave_saddle(model: Full3D, problem, x, T: float, *, rtol: float, max_iter: int,
                 work: Optional[dict] = None, curvature_iterations: int = 0,
                 extrapolate: Optional[Callable] = None, negative: Optional[int] = None,
                 mode: Optional[tuple] = None):
    """Leave the saddle x at T along the eigenvector of the tangent's lowest (negative)
    eigenvalue: push both ways (amplitude 1e-3 a, then 1e-4 a where it inverts an element or
    does not converge), minimise each with Newton in pure-minimisation mode, and return the
    converged result of lower energy (`NewtonResult`), or None if the lowest eigenvalue is not
    negative or no minimisation converged.  If none converged and curvature_iterations > 0, a
    last minimisation from the first finite push takes negative-curvature steps (Newton policy "curvature",
    first step 1e-3 a) with that budget: near a saddle the shifted steps creep (the square
    a = 100 um, L/a = 10, pH 2 at 307.34 K: every push failed after 1000 iterations).
    work: Newton work record (`stepping.count_newton`); extrapolate: the pushes' path extrapolation
    (`cylindrical_path`, None: none); negative: the inertia of the tangent at x where the caller has
    it (None: one more factorisation here).  The eigen-search needs that count: negative eigenvalues
    can lie behind many soft positive ones (the level-3 square at 320 K).  mode: (lowest eigenvalue,
    its eigenvector) where the caller has found it (`whole_rod_softest_mode`): no search here."""
    from twistopt.solve.linear import lowest_eigenpair, symmetric_matrix

    q = problem.load(float(T))
    sol = model.solver
    if mode is not None:
        w, v = mode
    else:
        _, data = problem.residual_and_tangent(x, q)
        if negative is None:
            negative = sol.factor(np.asarray(data)).negative_eigenvalues
        w, v = lowest_eigenpair(symmetric_matrix(sol.indptr, sol.indices, data), negative=negative)
    if w >= 0:
        return None
    amp = 1e-3 * model.spec.edge / np.max(np.abs(v))
    energy = lambda z: problem.energy(z, q)                                # noqa: E731
    best = None
    for sign in (1.0, -1.0):
        for scale in (1.0, 0.1):
            seed = np.asarray(x) + sign * scale * amp * v
            if not np.isfinite(float(energy(seed))):
                continue
            res = _minimise(model, problem, q, seed, rtol=rtol, max_iter=max_iter, work=work, extrapolate=extrapolate)
            if res.converged:
                if best is None or res.energy < best.energy:
                    best = res
                break
    seeds = [np.asarray(x) + scale * amp * v for scale in (1.0, 0.1)]
    seeds = [z for z in seeds if np.isfinite(float(energy(z)))]
    if best is None and curvature_iterations and seeds:     # from the push: at x itself r = 0 already
        res = _minimise(model, problem, q, seeds[0], rtol=rtol, max_iter=curvature_iterations, work=work,
                        indefinite="curvature", curvature_step=1e-3 * model.spec.edge)
        best = res if res.converged else None
    return best


def simulate(spec: ActuatorSpec, T_start: float, T_end: float, *, block_at: Optional[float] = None,
             linear: str = "auto", progress=None, on_step=None, resolution=None, **ramp_options) -> dict:
    """The whole 3-D scene: free ramp, or free until the twist reaches ``block_at`` [rad]
    and then the end held fixed up to T_end. Returns plain data (SI).

    ramp_options may hold a ``stop_when(obs)`` (e.g. a wall-clock budget) for the free case;
    with block_at the stop is the blocking itself."""
    t0 = time.perf_counter()
    model = build_full3d(spec, linear=linear, resolution=resolution)
    check_edge_ratio(model.X, model.topology.cells, "simulate (full3d)", spec.axial_refinement,
                     MAX_AXIAL_REFINEMENT)
    stop = ramp_options.pop("stop_when", None)
    if block_at is not None:
        if stop is not None:
            raise ValueError("simulate: stop_when and block_at exclude each other")
        stop = lambda o: abs(o["twist"]) >= block_at  # noqa: E731
    work = work_record()
    first = run_ramp(model, T_start, T_end, progress=progress, on_step=on_step, stop_when=stop, work=work,
                     **ramp_options)
    history, snaps, its = list(first.history), list(first.snaps), first.newton_iterations
    message, blocked_at = first.message, None
    released, changes = first.released, list(first.symmetry_changes)
    if block_at is not None and first.message.startswith("stopped"):
        # The step that reached block_at may have gone past it (a snap jumps over it): the end is
        # turned back to exactly block_at and held there, and the state at that T is re-solved.
        free_twist = history[-1]["twist"]
        target = float(np.copysign(block_at, free_twist))
        blocked_at = dict(T=history[-1]["T"], twist=target, free_twist=free_twist)
        # a ramp that released its imposed symmetry goes on in the symmetry it kept (1: the whole rod)
        bspec = dataclasses.replace(spec, symmetry=first.symmetry)
        bmodel = build_full3d(bspec, linear=linear, resolution=resolution, blocked=True)
        overshoot = abs(free_twist - target) > 1e-12 * max(1.0, abs(target))
        u_held = turned_end(bmodel, first.u, target - free_twist) if overshoot else np.asarray(first.u)
        try:
            second = run_ramp(bmodel, history[-1]["T"], T_end, progress=progress, on_step=on_step,
                              x0=bmodel.system.free_values(u_held), twist0=target,
                              u_p=bmodel.system.prescribed_values(u_held), asked_symmetry=spec.symmetry,
                              work=work, settle_start=overshoot, **ramp_options)
        except SolveFailure as fail:  # the free part of the path belongs to it too
            fail.path = history + (fail.path or [])[1:]
            raise
        if overshoot:          # the held state at the blocking T replaces the free state past block_at
            history[-1] = second.history[0]
        history += second.history[1:]
        snaps += second.snaps
        its += second.newton_iterations
        released = second.released if released is None else released
        changes += second.symmetry_changes      # the held stage may release (or regain) a symmetry too
        message = (f"blocked at T = {blocked_at['T']:.4f} K (twist {target:.4f} rad"
                   + (f"; that step's free path went on to {free_twist:.4f} rad, so the end was turned back "
                      "and held" if overshoot else "") + f"); {second.message}")
        final_u = second.u
    else:
        final_u = first.u
    warnings = path_warnings(history)
    note = coarse_mesh_note(spec, history, resolution)
    if note:
        warnings.append(note)
    return dict(model=model, history=history, snaps=snaps, newton_iterations=its, newton_work=work, message=message,
                symmetry_released_at_K=released, symmetry_changes=changes,
                blocked_at=blocked_at, u=final_u, runtime_s=time.perf_counter() - t0, warnings=warnings)


#: Above this temperature the 3-D twist at refinement 1 left the finer meshes' branch (the square of
#: error_vs_time: refinement 1 +4.625 rad at 320 K, refinements 2 and 3 -3.204 / -3.232 rad, both
#: leaving +0.2 rad after 306.5 K; docs/measurements.md, 2026-12-21).
COARSE_MESH_BRANCH_K = 306.5


def coarse_mesh_note(spec: ActuatorSpec, history: list, resolution=None) -> Optional[str]:
    """A warning when a refinement-1 path went past COARSE_MESH_BRANCH_K (None otherwise, and for
    an explicit resolution): on the one design measured there, that mesh ends on another branch."""
    if resolution is not None or spec.refinement != 1 or not history:
        return None
    T = max(float(h["T"]) for h in history)
    if T <= COARSE_MESH_BRANCH_K:
        return None
    return (f"mesh.refinement = 1 past {COARSE_MESH_BRANCH_K:g} K (this path reached {T:.4g} K): on the paper's "
            "square refinement 1 ends at -0.60 rad (max -4.19) with the default mu_e/NkT = 0.8782, where refinement 2 "
            "ends at +4.71 rad, and at +4.63 rad with mu_e/NkT = 1, where refinements 2 and 3 end at -3.20 / -3.23 rad; "
            "check the twist past the transition with mesh.refinement = 2 (docs/measurements.md)")


#: Strip moments that spread by more than this fraction of the largest one: the state broke the
#: section's n-fold symmetry (symmetric states agree to ~1e-9 of it, the broken ones by 10-100 %).
SYMMETRY_SPREAD = 1e-4


def symmetry_break(history: list) -> Optional[tuple]:
    """(T [K], spread / max |strip moment|, n) of the first state whose n strip moments differ by
    more than SYMMETRY_SPREAD of the largest, or None (states without strip moments are skipped).
    Moments below 1e-6 of the path's largest are round-off (the reference state's ~1e-20 N m
    against ~1e-9 N m), not a broken symmetry."""
    moments = [np.asarray(h.get("strip_moments", ()), dtype=float) for h in history]
    floor = 1e-6 * max((float(np.max(np.abs(m))) for m in moments if m.size), default=0.0)
    for h, m in zip(history, moments):
        if m.size > 1 and np.max(np.abs(m)) > floor:
            spread = float((np.max(m) - np.min(m)) / np.max(np.abs(m)))
            if spread > SYMMETRY_SPREAD:
                return float(h["T"]), spread, int(m.size)
    return None


def symmetry_order(strip_moments, rel: float = SYMMETRY_SPREAD) -> int:
    """The rotational symmetry a state kept, read off its n strip moments: the largest k dividing n
    whose rotation by 2 pi / k (strip i -> i + n/k) maps the moments onto themselves to `rel` of the
    largest (n: the section's full symmetry; 1: none).  Past the transition the paper's square
    reaches states that keep 2-fold symmetry (strips 1, 3 alike and 2, 4 alike; the end face's
    centroid stays on the axis) and states that keep none (all four differ, the end deflects by
    ~1 um), depending on the mesh (docs/measurements.md, 2026-12-24)."""
    m = np.asarray(strip_moments, dtype=float)
    if m.ndim != 1 or m.size < 1:
        raise ValueError(f"symmetry_order: strip_moments must be one moment per strip, got shape {m.shape}")
    n, scale = m.size, float(np.max(np.abs(m)))
    for k in range(n, 1, -1):
        if n % k == 0 and np.max(np.abs(m - np.roll(m, n // k))) <= rel * scale:
            return k
    return 1


def path_warnings(history: list) -> list:
    """Signs that the computed path may depend on the mesh (NUMERICS.md 2): a twist that
    reverses its initial direction, gel that coexists swollen and collapsed, or a state that
    broke the section's n-fold symmetry (its strip moments differ)."""
    out = []
    twist = np.array([h["twist"] for h in history])
    big = np.flatnonzero(np.abs(twist) > 1e-3)
    if big.size:
        s0 = np.sign(twist[big[0]])
        flips = np.flatnonzero(np.sign(twist[big]) == -s0)
        if flips.size:
            h = history[big[flips[0]]]
            out.append(f"twist reversed its initial direction at T = {h['T']:.4f} K (twist {h['twist']:+.4f} rad): "
                       "the path may depend on the mesh; refine and compare (NUMERICS.md 2)")
    ratio = [h["gel_J_max"] / h["gel_J_min"] for h in history if h.get("gel_J_min")]
    if ratio and max(ratio) > 2.0:
        i = int(np.argmax(ratio))
        out.append(f"gel volume ratio spans a factor {max(ratio):.2f} at T = {history[i]['T']:.4f} K: swollen and "
                   "collapsed gel coexist; check the J field and refine (NUMERICS.md 2)")
    if history and history[-1].get("negative_eigenvalues"):
        last = history[-1]
        out.append(f"the final state (T = {last['T']:.6g} K) is a saddle: its tangent has {last['negative_eigenvalues']} "
                   "negative eigenvalue(s) (no push along its softest mode converged, or none was tried); a slowly "
                   "heated rod would leave it, so its numbers may not be the physical path's (refine the steps or "
                   "the mesh)")
    unstable = [h for h in history if h.get("whole_rod_negative_eigenvalues")]
    if unstable:
        first, last = unstable[0], history[-1]
        end = last.get("whole_rod_negative_eigenvalues")
        modes = first.get("whole_rod_unstable_modes")
        which = "" if not modes else " in " + ", ".join(
            f"{c} of wavenumber {m_} ({f'modes keeping {g}-fold symmetry' if g > 1 else 'modes keeping none'})"
            for m_, g, c in modes)
        out.append(f"the states of the imposed rotational symmetry (model.symmetry) are unstable in the whole rod from "
                   f"T = {first['T']:.6g} K ({first['whole_rod_negative_eigenvalues']} negative tangent eigenvalue(s) "
                   f"there{which}, {end if end is not None else 'unknown'} at {last['T']:.6g} K): an unconstrained rod "
                   "leaves this branch along a symmetry-breaking mode (model.symmetry = 1 follows it)")
    broken = symmetry_break(history)
    if broken:
        from twistopt.models.reduced_diagnostics import symmetry_break_note

        T, spread, n = broken
        last = history[-1]
        kept = ""
        if np.size(last.get("strip_moments", ())) == n:
            k = symmetry_order(last["strip_moments"])
            kept = (f"; the state at {last['T']:.6g} K keeps {k}-fold symmetry" if k > 1 else
                    f"; the state at {last['T']:.6g} K keeps no rotational symmetry"
                    + (f" (end face deflected {1e6 * last['end_deflection']:.3g} um)" if "end_deflection" in last else ""))
        out.append(symmetry_break_note(n, T, moment_spread=spread) + f"{kept}: which state past the transition a "
                   "ramp reaches depends on the mesh here; compare refinements and their symmetry (docs/measurements.md)")
    return out
