"""Element groups: static connectivity plus a formulation and its energies.

Design: an `ElementGroup` is the static half of a material region (topology,
formulation tag, energy callables).  The dynamic half -- the material PyTree
``mat`` (moduli, temperature, ...) -- is never stored here; it is passed to
every energy call so that it can change without recompiling.  Energy
densities are per unit reference volume (J/m^3):

* ``"pointwise"``: ``energy(F, mat)`` integrated at the Gauss points.
* ``"mean_dilatation"``: ``energy(F, mat)`` is the isochoric part W_iso,
  integrated at the Gauss points, and ``volumetric(theta, mat)`` is U, taken
  on the element mean dilatation theta_e = (1/V_e) int_e J dV (V_e the
  reference volume).  For a decoupled energy this is the Simo-Taylor-Pister
  mean-dilatation / F-bar treatment, which does not lock.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Optional

import numpy as np

FORMULATIONS = ("pointwise", "mean_dilatation")


@dataclass(frozen=True, eq=False)
class ElementGroup:
    """One material region of hex8 elements.

    conn: [ne, 8] node indices (VTK hex order), numpy int.
    formulation: one of FORMULATIONS.
    energy: W(F [3,3], mat) -> scalar (pointwise W, or W_iso for mean dilatation).
    volumetric: U(theta, mat) -> scalar; required iff formulation is
        "mean_dilatation".
    name: label used in messages.
    tangent: optional d^2W/dF^2 (F, mat) -> [3,3,3,3] of `energy` written from its
        structure (e.g. `materials.gel.reference_tangent`); None: jax.hessian(energy).
    stress_and_tangent: optional (dW/dF, d^2W/dF^2) (F, mat) -> ([3,3], [3,3,3,3]) in one
        call (e.g. `materials.gel.reference_stress_and_tangent`): the residual and the
        tangent then come from one pass over the Gauss points.
    stress_and_tangent_terms: optional (dW/dF, `tensor.TangentTerms`) (F, mat) in one call
        (e.g. `materials.gel.reference_stress_and_tangent_terms`): the tangent's isotropic
        structure, which the element contraction uses instead of the [3,3,3,3] array
        (preferred over `stress_and_tangent` when both are given).
    """
    conn: np.ndarray
    formulation: str
    energy: Callable[[Any, Any], Any]
    volumetric: Optional[Callable[[Any, Any], Any]] = None
    name: str = "group"
    tangent: Optional[Callable[[Any, Any], Any]] = None
    stress_and_tangent: Optional[Callable[[Any, Any], Any]] = None
    stress_and_tangent_terms: Optional[Callable[[Any, Any], Any]] = None

    def __post_init__(self):
        conn = np.asarray(self.conn)
        if conn.ndim != 2 or conn.shape[1] != 8 or conn.shape[0] < 1:
            raise ValueError(f"conn must have shape [ne >= 1, 8], got {conn.shape}")
        if not np.issubdtype(conn.dtype, np.integer):
            raise ValueError(f"conn must be integer, got dtype {conn.dtype}")
        if conn.min() < 0:
            raise ValueError(f"conn entries must be >= 0, got min {conn.min()}")
        if self.formulation not in FORMULATIONS:
            raise ValueError(f"formulation must be one of {FORMULATIONS}, "
                             f"got {self.formulation!r}")
        if not callable(self.energy):
            raise ValueError(f"energy must be callable, got {type(self.energy)}")
        for name in ("tangent", "stress_and_tangent", "stress_and_tangent_terms"):
            if getattr(self, name) is not None and not callable(getattr(self, name)):
                raise ValueError(f"{name} must be None or callable, got {type(getattr(self, name))}")
        if self.formulation == "mean_dilatation" and not callable(self.volumetric):
            raise ValueError("volumetric must be a callable U(theta, mat) for "
                             f"formulation 'mean_dilatation', got {self.volumetric!r}")
        if self.formulation == "pointwise" and self.volumetric is not None:
            raise ValueError("volumetric must be None for formulation 'pointwise' "
                             "(put the volumetric part into energy)")
        object.__setattr__(self, "conn", np.ascontiguousarray(conn, dtype=np.int32))

    @property
    def n_elements(self) -> int:
        return int(self.conn.shape[0])
