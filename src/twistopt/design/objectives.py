"""Design objectives: an evaluator maps a unit design vector z to values and z-gradients.

Design: the optimiser needs, at each z, the objective (twist at T_end, twist rate or
strip moment, signed by the chirality so that larger is better), the strip moment (for
the minimum-moment constraint) and their gradients in z.  `ReducedEvaluator` uses the
reduced model (fast inner model): the first evaluation of a polygon count walks the
temperature ramp once (bifurcation seeding picks the twisted branch); every later
evaluation is one Newton solve at T_end from the previous equilibrium (continuation in
the design, a nearby design has a nearby state) plus one adjoint solve; if that Newton
fails (a far trial point) the neighbour's state is carried over by continuation in the
design (`reduced.design_path`), and only if that fails is the ramp walked again.  The warm state is part of the evaluator's
checkpoint (`state` / `restore`), so a resumed optimisation reproduces the same
evaluations.  Any object with `evaluate(z) -> Evaluation`, `state()`, `restore(blob)`
can replace it (tests use synthetic evaluators).
"""
from __future__ import annotations

from typing import NamedTuple, Optional

import jax
import numpy as np

from twistopt.design.space import DesignSpace
from twistopt.models import reduced as R

OBJECTIVES = ("final_twist", "twist_rate", "strip_moment")
_KEY = dict(final_twist="twist", twist_rate="twist_rate", strip_moment="strip_moment")


class Evaluation(NamedTuple):
    """objective (to maximise) and its z-gradient [k]; twist [rad], twist_rate [rad/m] and
    strip_moment [N m] (signed as computed); moment_magnitude |M| [N m] and its z-gradient;
    design: physical design vector [5] (a, b/c, c/a, offset, L in m)."""
    objective: float
    objective_grad: np.ndarray
    moment_magnitude: float
    moment_grad: np.ndarray
    twist: float
    twist_rate: float
    strip_moment: float
    design: np.ndarray


def twisted_state(am, d, material, T: float, pH: float) -> np.ndarray:
    """Equilibrium on the twisted branch at T: energy minimisation from the reference state,
    then, if the (symmetric) minimiser is unstable, the reduced model's bifurcation seeding
    along the softest mode (sign = chirality, a convention).  Much cheaper than the ramp
    (which crawls through the gel's steep transition); where the energy landscape has a
    single stable twisted state at T this is the ramp's state (paper square, level-1
    section, 320 K: 3.176536 rad both ways, checked by hand).  Raises RuntimeError on failure."""
    q = R.section_load(am, R.as_design(d), R.as_material(material), T, pH)
    res = R.solve_at(am, q, None, max_iter=600, indefinite="positive")
    if R.negative_eigenvalues(am, res.x, q):
        x, _, neg = R.leave_unstable_state(am, res.x, q, dict(R.NEWTON_OPTIONS))
        if neg:
            raise RuntimeError(f"reduced model: no stable state found at T = {T:.6g} K ({neg} negative "
                               "eigenvalues after seeding)")
        return np.asarray(x)
    return np.asarray(res.x)


def branch_state(am, d, material, pH: float, temperatures) -> np.ndarray:
    """A state on the twisted branch at temperatures[-1] with no warm start: the direct
    minimiser (`twisted_state`) when the ramp is just [T0, T_end], else (or if that fails)
    the heating ramp over temperatures.  Raises RuntimeError if the ramp fails too."""
    temperatures = np.asarray(temperatures, dtype=np.float64)
    if temperatures.size == 2:
        try:
            return twisted_state(am, d, material, float(temperatures[-1]), pH)
        except RuntimeError:
            pass        # fall back to walking the ramp
    return R.solve_ramp(am, R.as_design(d), R.as_material(material), pH, temperatures).x


def design_section(n: int, refinement: int = 1, grading: float = 1.0, *, chirality: int = 1,
                   has_offset: bool = False, grading_power: float = 1.0):
    """The design layer's section mesh (design.section_refinement, section_grading, section_grading_power)."""
    from twistopt.mesh import actuator

    res = actuator.mesh_resolution(refinement, has_offset=has_offset, interface_ratio=grading,
                                   interface_power=grading_power)
    return actuator.build_section_topology(n, res, chirality=chirality, has_offset=has_offset, has_free_face=True)


class ReducedEvaluator:
    """Reduced-model evaluator of one polygon count n over a DesignSpace."""
    model_kind = "reduced"

    def __init__(self, n: int, space: DesignSpace, *, objective: str = "final_twist",
                 material=R.MaterialVector(), pH: float = 2.0, T_end: float = 320.0,
                 ramp_temperatures=None, refinement: int = 1, grading: float = 1.0, chirality: int = 1,
                 settings: R.Settings = R.Settings(), grading_power: float = 1.0):
        if objective not in OBJECTIVES:
            raise ValueError(f"objective = {objective!r} is not available (allowed: {', '.join(OBJECTIVES)})")
        if not 290.0 < T_end <= 400.0:
            raise ValueError(f"T_end = {T_end!r} K is outside the allowed range 290 < T_end <= 400")
        self.n, self.space, self.objective = int(n), space, objective
        self.material, self.pH, self.T_end = R.as_material_vector(material), float(pH), float(T_end)
        self.chirality = int(chirality)
        topo = design_section(self.n, refinement, grading, chirality=chirality, has_offset=space.has_offset,
                              grading_power=grading_power)
        sample = R.as_design(space.design_vector(self.n, space.centre()))
        if settings.kinematics != "twist":
            raise ValueError(f"model.reduced_kinematics = {settings.kinematics!r}: the design objective takes the "
                             "twist kinematics only (allowed: 'twist')")
        self.am = R.make_reduced_model(topo, settings, sample_design=sample)
        T0 = settings.T0
        self.temperatures = (np.asarray(ramp_temperatures, float) if ramp_temperatures is not None
                             else np.array([T0, T_end]))
        self.warm: Optional[np.ndarray] = None
        self.warm_design: Optional[np.ndarray] = None     # the design the warm state belongs to
        self.ramps = 0
        self.design_paths = 0

    def state(self) -> dict:
        return dict(warm=None if self.warm is None else self.warm.tolist(), ramps=self.ramps,
                    warm_design=None if self.warm_design is None else self.warm_design.tolist(),
                    design_paths=self.design_paths)

    def restore(self, blob: dict) -> None:
        self.warm = None if blob.get("warm") is None else np.asarray(blob["warm"], dtype=np.float64)
        wd = blob.get("warm_design")
        self.warm_design = None if wd is None else np.asarray(wd, dtype=np.float64)
        self.ramps = int(blob.get("ramps", 0))
        self.design_paths = int(blob.get("design_paths", 0))

    def _from_neighbour(self, d):
        """A state at design d carried from the warm state by continuation in the design
        (far cheaper than a new temperature ramp); None if there is no warm state or the
        path fails."""
        if self.warm is None or self.warm_design is None:
            return None
        self.design_paths += 1
        try:
            return R.design_path(self.am, self.warm, self.warm_design, d, self.material, self.T_end, self.pH)
        except RuntimeError:       # SolveFailure included
            return None

    def _ramp(self, d):
        """A state on the twisted branch at T_end for design d (no warm start available)."""
        self.ramps += 1
        return branch_state(self.am, d, self.material, self.pH, self.temperatures)

    def evaluate(self, z, update_warm: bool = True) -> Evaluation:
        from twistopt.design.gradients import state_sensitivities

        z = np.asarray(z, dtype=np.float64)
        d_of_z = lambda zz: self.space.design_vector(self.n, zz)    # noqa: E731 (linear in z)
        d = d_of_z(z)
        J = np.asarray(jax.jacfwd(d_of_z)(jax.numpy.asarray(z))).reshape(5, z.size)
        warm = self.warm if self.warm is not None else self._ramp(d)
        held: dict = {}
        try:
            s = state_sensitivities(self.am, d, self.material, self.T_end, self.pH, warm, state=held)
        except RuntimeError:
            # Newton from the neighbour failed (a far trial point): continue in the design
            # from the neighbour, and only if that fails walk the temperature ramp.
            warm = self._from_neighbour(d)
            if warm is None:
                warm = self._ramp(d)
            s = state_sensitivities(self.am, d, self.material, self.T_end, self.pH, warm, state=held)
        if update_warm:
            self.warm = np.asarray(held["x"], dtype=np.float64)
            self.warm_design = np.asarray(d, dtype=np.float64)
        sm = s.values["strip_moment"]
        sgn_m = np.sign(sm) if sm != 0 else 1.0
        m_grad = sgn_m * (s.design["strip_moment"] @ J)
        if self.objective == "strip_moment":        # a strip must deliver torque: maximise |M|
            obj, obj_grad = abs(sm), m_grad
        else:                                       # the twist sign is the chirality's (convention)
            key = _KEY[self.objective]
            obj, obj_grad = self.chirality * s.values[key], self.chirality * (s.design[key] @ J)
        return Evaluation(float(obj), np.asarray(obj_grad), abs(sm), np.asarray(m_grad), s.values["twist"],
                          s.values["twist_rate"], sm, np.asarray(d))
