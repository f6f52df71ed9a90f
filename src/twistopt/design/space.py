"""The design space: box bounds in dimensionless ratios, mapped to a physical design.

Design: the optimiser works on a unit box z in [0, 1]^k (k free variables), which
keeps L-BFGS-B and adam well scaled whatever the physical units.  `DesignSpace`
maps z and a polygon count n to the physical design vector
d = (edge a [m], b/c, c/a, offset [m], L [m]) of `twistopt.models.reduced`:

- edge: fixed by the equal-core-area constraint, a(n) = sqrt(4 A tan(pi/n) / n)
  (regular n-gon of edge a has area n a^2 / (4 tan(pi/n))), or a fixed edge;
- b/c, c/a: bounded directly;
- offset/a and L/a: bounded as ratios (GEOMETRY.md scale invariance: at fixed
  ratios the twist is independent of a, so ratios are the natural variables).

A variable whose lower and upper bound coincide is fixed (not part of z).  The
geometric constraint offset + c <= a is enforced by the box itself: validation
requires offset_hi + c_hi < 1.  Offset is a topology switch (a gap in the mesh),
so a varying offset needs offset_lo > 0; offset = 0 must be fixed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

#: Free-variable names in z order (a subset, in this order, is free).
RATIO_NAMES = ("strip_aspect", "strip_fraction", "offset_ratio", "length_ratio")


def polygon_area(n: int, edge):
    """Area of the regular n-gon of edge a [m^2]."""
    return n * edge ** 2 / (4.0 * math.tan(math.pi / n))


def edge_for_area(n: int, area: float) -> float:
    """Edge a [m] of the regular n-gon of area [m^2]."""
    return math.sqrt(4.0 * area * math.tan(math.pi / n) / n)


def _check_bounds(name, lo, hi, lo_min, hi_max, lo_open=True):
    ok_lo = lo > lo_min if lo_open else lo >= lo_min
    if not (math.isfinite(lo) and math.isfinite(hi) and ok_lo and hi <= hi_max and lo <= hi):
        op = ">" if lo_open else ">="
        raise ValueError(f"{name} = ({lo!r}, {hi!r}) is outside the allowed range: "
                         f"{op} {lo_min:g}, <= {hi_max:g}, lower <= upper")


@dataclass(frozen=True)
class DesignSpace:
    """Bounds (lower, upper) of the ratios; the core size by area or edge (SI).

    core_area [m^2] > 0 ties the edge to n (equal core area); otherwise edge [m] is fixed.
    """
    strip_aspect: tuple = (0.5, 1.5)
    strip_fraction: tuple = (0.3, 0.7)
    offset_ratio: tuple = (0.0, 0.0)
    length_ratio: tuple = (5.0, 5.0)
    core_area: Optional[float] = 4e-8
    edge: Optional[float] = None

    def __post_init__(self):
        _check_bounds("strip_aspect", *self.strip_aspect, 0.0, 10.0)
        _check_bounds("strip_fraction", *self.strip_fraction, 0.0, 1.0)
        _check_bounds("offset_ratio", *self.offset_ratio, 0.0, 1.0, lo_open=False)
        _check_bounds("length_ratio", *self.length_ratio, 0.0, 1e4)
        lo, hi = self.offset_ratio
        if hi > 0.0 and lo <= 0.0:
            raise ValueError(f"offset_ratio = ({lo!r}, {hi!r}): a varying offset needs a lower bound > 0 "
                             "(a gap is a mesh topology switch); fix offset at 0 with (0, 0)")
        if self.offset_ratio[1] + self.strip_fraction[1] >= 1.0:
            raise ValueError(f"offset_ratio upper + strip_fraction upper = {self.offset_ratio[1]!r} + "
                             f"{self.strip_fraction[1]!r} must be < 1 (offset + c < a)")
        if (self.core_area is None) == (self.edge is None):
            raise ValueError(f"give exactly one of core_area (m^2) and edge (m); got core_area = "
                             f"{self.core_area!r}, edge = {self.edge!r}")
        size = self.core_area if self.core_area is not None else self.edge
        if not (math.isfinite(size) and size > 0):
            raise ValueError(f"{'core_area' if self.core_area is not None else 'edge'} = {size!r} "
                             "must be finite and > 0")

    @property
    def free(self) -> tuple:
        """Names of the free ratios (those with lower < upper), in z order."""
        return tuple(k for k in RATIO_NAMES if getattr(self, k)[0] < getattr(self, k)[1])

    @property
    def has_offset(self) -> bool:
        return self.offset_ratio[1] > 0.0

    def edge_of(self, n: int) -> float:
        return edge_for_area(n, self.core_area) if self.core_area is not None else float(self.edge)

    def ratios(self, z) -> dict:
        """All four ratios from a unit vector z [k] (jnp or numpy; differentiable)."""
        z = list(z) if len(self.free) else []
        out, i = {}, 0
        for k in RATIO_NAMES:
            lo, hi = getattr(self, k)
            if lo < hi:
                out[k] = lo + (hi - lo) * z[i]
                i += 1
            else:
                out[k] = lo
        return out

    def design_vector(self, n: int, z):
        """Physical design vector [5] = (a [m], b/c, c/a, offset [m], L [m]) from z [k]."""
        import jax.numpy as jnp

        r = self.ratios(z)
        a = self.edge_of(n)
        return jnp.stack([jnp.asarray(v, jnp.float64) for v in
                          (a, r["strip_aspect"], r["strip_fraction"], a * r["offset_ratio"],
                           a * r["length_ratio"])])

    def z_of_ratios(self, **ratios) -> np.ndarray:
        """Unit vector z of given ratio values (clipped into the box)."""
        z = []
        for k in self.free:
            lo, hi = getattr(self, k)
            z.append(min(max((float(ratios[k]) - lo) / (hi - lo), 0.0), 1.0))
        return np.asarray(z, dtype=np.float64)

    def centre(self) -> np.ndarray:
        return np.full(len(self.free), 0.5)
