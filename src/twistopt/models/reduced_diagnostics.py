"""What a reduced ramp says about itself: where its states leave the model's exactness.

The reduced kinematics (GEOMETRY.md "Reduced model") are exact for a straight, uniformly
twisted rod.  A ramp's states can leave that: they break the section's n-fold symmetry
(`section_asymmetry`, `symmetry_break`), carry a bending moment that a free rod would relieve
by bending (`bending_note`), or wind the section's centroid about the axis (`wobble_note`).
Each returns the one sentence the reports print, or None.  numpy only, on converged states.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Optional

import numpy as np

from twistopt.mesh import actuator

if TYPE_CHECKING:
    from twistopt.models.reduced import ActuatorReduced

#: `section_asymmetry` above which a ramp's message says the state broke the n-fold symmetry
#: (symmetric states measure 1e-16 .. 1e-10; the square's broken ones 0.5-0.9).
ASYMMETRY_WARNING = 1e-6
#: A state's bending moment over the ramp's largest summed strip |torque| above which its message says
#: the reduced model is not exact there (states with some rotational symmetry: ~1e-13 .. 1e-10).
BENDING_WARNING = 1e-6
#: An untwisted ramp's reference moment in N k T a^3 (its torques are round-off).  The symmetric
#: untwisted states of a converged Newton carry bending moments up to ~1e-11 N k T a^3 (the square's
#: level-1 section at 300 K: 7e-12, the solver tolerance, not a bent rod), a section that loses every
#: symmetry untwisted ~1e-2 (the level-2 triangle): 1e-3 x BENDING_WARNING lies between them.
UNTWISTED_MOMENT_FLOOR = 1e-3


def bending_note(T, bending, strip_moments, moment_scale: float = 0.0) -> Optional[str]:
    """A ramp's note where its states (temperatures T [nT], `ReducedResult.bending` [nT] N m, strip
    moments [nT, nstrips] N m) carry a bending reaction above BENDING_WARNING of the reference moment:
    the ramp's largest summed strip |torque|, or UNTWISTED_MOMENT_FLOOR moment_scale (N k T a^3)
    where that is larger (an untwisted ramp's torques are round-off); None where none does."""
    # against the ramp's largest summed torque, not each state's own: that can be ~0 (untwisted, or
    # the helical model's round-off bending over an untwisted state's round-off torque gave 1.7e99)
    torque = np.max(np.sum(np.abs(np.asarray(strip_moments, dtype=np.float64).reshape(len(T), -1)), axis=1))
    reference = max(float(torque), UNTWISTED_MOMENT_FLOOR * float(moment_scale))
    if not reference > 0.0:
        return None
    ratio = np.asarray(bending, dtype=np.float64) / reference
    if not np.any(ratio > BENDING_WARNING):
        return None
    worst = int(np.argmax(ratio))
    return (f"from T = {T[int(np.argmax(ratio > BENDING_WARNING))]:g} K the states carry a bending moment that the "
            f"reduced kinematics (no curvature) holds as a reaction, up to {ratio[worst]:.2g} of the ramp's largest "
            f"summed strip torque{'' if reference == torque else f' (here {UNTWISTED_MOMENT_FLOOR:g} N k T a^3: the ramp stays untwisted)'} "
            f"(T = {T[worst]:g} K): a free rod bends there, so the reduced model is not exact "
            f"(benchmarks/reduced_bending.py)")


#: Centreline radius / a above which a ramp's message says the rod winds about its axis (the twist
#: kinematics' asymmetric states reach 0.12, the helical triangle 1.2 on level 1 and 25 on level 2).
WOBBLE_WARNING = 0.25


def wobble_note(T, radius_over_a) -> Optional[str]:
    """A ramp's note where the section's centroid winds about the rod's axis at more than
    WOBBLE_WARNING a (`ReducedResult.centreline_radius` / a, [nT]); None where it never does."""
    rho = np.asarray(radius_over_a, dtype=np.float64)
    if not np.any(rho > WOBBLE_WARNING):
        return None
    worst = int(np.argmax(rho))
    return (f"from T = {T[int(np.argmax(rho > WOBBLE_WARNING))]:g} K the section's centroid winds about the rod's "
            f"axis at up to {rho[worst]:.3g} a (T = {T[worst]:g} K): the rod is bent as well as twisted "
            f"(compare bending_curvature with tau), and theta = tau L is not the rotation of its end")


def _rotation(n: int) -> np.ndarray:
    """In-plane rotation by 2 pi / n [2, 2]."""
    c, s = np.cos(2 * np.pi / n), np.sin(2 * np.pi / n)
    return np.array([[c, -s], [s, c]])


def symmetry_frame(am: ActuatorReduced, design):
    """(rot [nn], X [nn, 2]) of a design, the arguments `section_asymmetry` needs besides the
    state: rot[i] is the node at R X_i for the rotation R by 2 pi / n about the section centre
    (the pinwheel section is n-fold symmetric for every chirality), X the section's nodes
    (numpy, once per design)."""
    from scipy.spatial import cKDTree

    from twistopt.models.reduced import as_design      # here: reduced imports this module

    X = np.asarray(actuator.section_coordinates(am.topology, as_design(design)), dtype=np.float64)
    dist, j = cKDTree(X).query(X @ _rotation(am.topology.n).T)
    bad = np.flatnonzero(dist > 1e-8 * np.ptp(X, axis=0).max())
    if bad.size:
        raise ValueError(f"symmetry_frame: node {int(bad[0])} has no image under the {am.topology.n}-fold rotation")
    return j, X


def _rigid_fit_residual(P, Q) -> np.ndarray:
    """Q - g(P) [nn, 3] for the least-squares rigid motion g of the section (rotation about the
    axis by any angle, translation) that carries the points P [nn, 3] onto Q [nn, 3]."""
    Pc, Qc = P - P.mean(axis=0), Q - Q.mean(axis=0)
    th = np.arctan2(np.sum(Pc[:, 0] * Qc[:, 1] - Pc[:, 1] * Qc[:, 0]), np.sum(Pc[:, 0] * Qc[:, 0] + Pc[:, 1] * Qc[:, 1]))
    c, s = np.cos(th), np.sin(th)
    return Qc - np.c_[c * Pc[:, 0] - s * Pc[:, 1], s * Pc[:, 0] + c * Pc[:, 1], Pc[:, 2]]


def section_asymmetry(am: ActuatorReduced, u, rot: np.ndarray, X) -> float:
    """How far a state is from the section's n-fold symmetry: with the deformed section
    x = X + u [nn, 3] (rot, X [nn, 2] the nodes: `symmetry_frame`) and its view from the rotated
    frame x'(X) = R^-1 x(R X), max_i |x_i - g(x'_i)| / max_i |x_i - h(X_i)| (Euclidean distances
    of the nodes) with g, h the best-fit rigid
    motions (rotation about the axis, translation).  0 for a symmetric state, O(1) where the
    state has broken the symmetry.  Rigid motions are removed, at any angle, so the measure
    sees the deformation only: every image of a state under the section's rotations (they
    differ by a rigid motion where the pinned DOFs are not symmetric) measures the same."""
    u = np.asarray(u, dtype=np.float64)
    X3 = np.c_[np.asarray(X, dtype=np.float64), np.zeros(len(u))]
    x = X3 + u
    Ri = _rotation(am.topology.n).T                     # R^-1
    x_view = np.c_[x[rot][:, :2] @ Ri.T, x[rot][:, 2:]]
    scale = np.max(np.linalg.norm(_rigid_fit_residual(X3, x), axis=1))     # node distances: rotation invariant
    if scale == 0:
        return 0.0
    return float(np.max(np.linalg.norm(_rigid_fit_residual(x_view, x), axis=1)) / scale)


def symmetry_break(T, asymmetry):
    """(T [K], asymmetry) of the first state of a ramp (temperatures T [nT], `section_asymmetry`
    [nT], e.g. a ReducedResult's) that broke the n-fold symmetry (> ASYMMETRY_WARNING), else None."""
    broken = np.flatnonzero(np.asarray(asymmetry) > ASYMMETRY_WARNING)
    return (float(T[broken[0]]), float(asymmetry[broken[0]])) if broken.size else None


def symmetry_break_note(n: int, T: float, asymmetry: Optional[float] = None, *,
                        moment_spread: Optional[float] = None) -> str:
    """The one sentence every report uses for a state that left the section's n-fold symmetry,
    measured by `section_asymmetry` (reduced) or by the strip moments' spread over the largest (3-D)."""
    measure = (f"asymmetry {asymmetry:.2g}" if moment_spread is None
               else f"strip moments spread {100 * moment_spread:.3g} % of the largest")
    return f"the state broke the section's {n}-fold symmetry at T = {T:.6g} K ({measure})"
