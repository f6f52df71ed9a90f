"""Structured mesh of the pinwheel actuator: n-gon gel core plus n elastomer strips.

Design (GEOMETRY.md "Cross-section", "Structured hex mesh"):
- Static topology, dynamic coordinates.  `build_section_topology` builds, in
  numpy, the quad mesh of the cross-section as a fixed weight matrix over a few
  control points (see `blocks`); `build_topology` extrudes it into nz layers of
  hexahedra (node i of the section is node i + j*nsec of layer j, cell q of the
  section is cell q + j*nq of layer j).  Topologies are frozen and hashable, so
  they can be static arguments of jit.
- `section_coordinates` / `node_coordinates` evaluate the control points (core
  centre O, vertices V_k, strip corners) from an `ActuatorDesign` in jnp and map
  them through the weights: smooth, jit-able and differentiable in the design.
- Face k (outward normal at angle 2 pi k/n, counter-clockwise tangent t_k) runs
  from vertex V_k to V_{k+1}: free segment (m_free elements), strip k from P_k
  to S_k (m_strip), then the offset gap to V_{k+1} (m_gap).  The strip sits next
  to the later vertex V_{k+1}; for n = 4 this is exactly GEOMETRY.md's square.
- Core block k is the quad (O, M_{k-1}, V_k, M_k), M_k the face node at the
  middle INDEX of face k (m_face/2).  A structured quad needs equal counts on
  opposite edges; choosing the corner by index makes every count combination
  with an even face total conforming without sub-blocks.  When
  m_free = m_strip + m_gap (the `mesh_resolution` table), M_k = P_k: the blocks
  are GEOMETRY.md's (O, P_{k-1}, V_k, P_k).  Core radial edges have m_face/2
  elements.  Strip k is an m_thick x m_strip block on the face nodes P_k..S_k.
- Degenerate designs are topology variants, never zero-size elements:
  offset = 0 -> no gap (has_offset=False); offset + c = a -> no free segment
  (has_free_face=False, then P_k is V_k and c is a - offset by construction).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from twistopt.mesh.blocks import BlockBuilder, graded_spacing

__all__ = [
    "ActuatorDesign", "MeshResolution", "SectionTopology", "ActuatorTopology",
    "make_design", "validate_design", "mesh_resolution",
    "build_section_topology", "build_topology", "section_coordinates", "node_coordinates",
    "control_points", "GEL", "ELASTOMER",
]

GEL, ELASTOMER = 0, 1   # phase labels


class ActuatorDesign(NamedTuple):
    """Geometric design, all lengths in metres (JAX or Python scalars).

    edge: core edge a.  strip_aspect: b/c (thickness over width).
    strip_fraction: c/a.  offset: gap between the strip and the later vertex.
    length: rod length L.
    """
    edge: jax.Array
    strip_aspect: jax.Array
    strip_fraction: jax.Array
    offset: jax.Array
    length: jax.Array


class MeshResolution(NamedTuple):
    """Element counts and grading (static).

    m_free, m_strip, m_gap: elements along a face on the free segment, the
    strip and the offset gap (ignored/zeroed where the topology has no such
    segment); m_free + m_strip + m_gap must be even.  m_thick: elements across
    the strip thickness b.  nz: layers along z (even, so z = L/2 is a node
    section).  interface_ratio (>= 1): largest/smallest element size, smallest
    at the core-strip interface (core radial edges, strip thickness) and at the
    strip corners (along the face).  z_ratio (>= 1): same along z over the
    clamped half, smallest at z = 0; z_free_ratio (>= 1): same over the free
    half, smallest at z = L (1: uniform).  Past the transition the end layers
    carry most of the axial error, mostly at the clamp (its face keeps the
    swollen section while the rod shrinks; docs/measurements.md, 2026-12-24).
    interface_power (>= 1): the same places graded by the fixed power map of
    `graded_spacing` instead (element sizes ~ h**power at the corners, so the
    corner elements shrink faster than h); > 1 needs interface_ratio = 1.
    """
    m_free: int
    m_strip: int
    m_gap: int
    m_thick: int
    nz: int
    interface_ratio: float = 1.0
    z_ratio: float = 1.0
    interface_power: float = 1.0
    z_free_ratio: float = 1.0


def mesh_resolution(level: int, *, has_offset: bool = False, interface_ratio: float = 1.0,
                    z_ratio: float = 1.0, length_ratio: Optional[float] = None,
                    axial: int = 1, interface_power: float = 1.0, z_free_ratio: float = 1.0) -> MeshResolution:
    """Counts of refinement level ``level`` (1, 2, 3, ...).

    | level l | m_free               | m_strip | m_thick | m_gap        | nz    |
    |---------|----------------------|---------|---------|--------------|-------|
    | l       | 2 l (+ m_gap if gap) | 2 l     | 2 l     | 2 ceil(l/2)  | 10 l  |

    m_free = m_strip + m_gap always, so the core blocks are exactly
    (O, P_{k-1}, V_k, P_k).  With has_free_face=False the m_free entry is
    dropped by the topology.

    Each level refines every direction by the same factor (l), so observables
    can be extrapolated in h ~ 1/l.  With b = c = a/2 the strip and free-face
    elements are square and M_k = P_k.  nz = 10 l gives layers of about the
    in-plane element size at L = 5a (a = 200 um, L = 1 mm).  length_ratio = L/a
    keeps that layer size a/(2 l) for any length: nz = 2 round(l L/a) (= 10 l at
    L = 5a), so long rods do not get needle elements (stress test: L/a = 50 on 10
    layers gave a wrong twist), and at least 4, so that the mid-length observables
    have node layers at L/4, L/2 and 3L/4 (with 2 layers a rod of L = a could not
    report its middle twist rate).  axial multiplies nz only (layers a/(2 l axial)): the
    axial discretisation of a strongly twisted rod, refined on its own.
    """
    if isinstance(level, bool) or int(level) != level or level < 1:
        raise ValueError(f"level must be an integer >= 1, got {level!r}")
    if isinstance(axial, bool) or int(axial) != axial or axial < 1:
        raise ValueError(f"axial must be an integer >= 1, got {axial!r}")
    lv = int(level)
    m_gap = 2 * math.ceil(lv / 2)
    if length_ratio is None:
        nz = 10 * lv
    elif not (math.isfinite(length_ratio) and length_ratio > 0):
        raise ValueError(f"length_ratio = {length_ratio!r} must be finite and > 0 (L/a)")
    else:
        nz = 2 * max(2, math.floor(lv * length_ratio + 0.5))   # round: L/a = 5 +- h keeps nz (FD)
    nz *= int(axial)
    return MeshResolution(m_free=2 * lv + (m_gap if has_offset else 0), m_strip=2 * lv, m_gap=m_gap,
                          m_thick=2 * lv, nz=nz,
                          interface_ratio=float(interface_ratio), z_ratio=float(z_ratio),
                          interface_power=float(interface_power), z_free_ratio=float(z_free_ratio))


# ----------------------------------------------------------------------------- validation

def _concrete(x) -> float | None:
    """float(x) if x is a concrete value, None inside a trace."""
    if isinstance(x, jax.core.Tracer):
        return None
    return float(np.asarray(x))


def make_design(edge, strip_aspect=1.0, strip_fraction=0.5, offset=0.0, length=None) -> ActuatorDesign:
    """Validated `ActuatorDesign` of float64 JAX scalars (metres).

    Defaults are the paper's b = c = a/2, offset 0; length is required.
    """
    if length is None:
        raise ValueError("length: the rod length L (m) is required")
    d = ActuatorDesign(*(jnp.asarray(v, dtype=jnp.float64) for v in
                         (edge, strip_aspect, strip_fraction, offset, length)))
    validate_design(d)
    return d


def validate_design(design: ActuatorDesign, topology: "SectionTopology | ActuatorTopology | None" = None) -> None:
    """Raise ValueError naming the parameter, its value and the allowed range.

    Checks concrete values only (inside jit nothing can be checked; validate the
    design before tracing).  With a topology, also checks that the design
    matches its variant (gap present / absent, free face segment present / absent).
    """
    v = {name: _concrete(getattr(design, name)) for name in ActuatorDesign._fields}
    def bad(name, rng):
        raise ValueError(f"{name} = {v[name]!r} is outside the allowed range {rng}")
    if v["edge"] is not None and not (0.0 < v["edge"] < math.inf):
        bad("edge", "0 < edge (m) < inf")
    if v["strip_aspect"] is not None and not (0.0 < v["strip_aspect"] < math.inf):
        bad("strip_aspect", "0 < b/c < inf")
    if v["strip_fraction"] is not None and not (0.0 < v["strip_fraction"] <= 1.0):
        bad("strip_fraction", "0 < c/a <= 1")
    if v["length"] is not None and not (0.0 < v["length"] < math.inf):
        bad("length", "0 < length (m) < inf")
    if v["offset"] is not None and not (0.0 <= v["offset"] < math.inf):
        bad("offset", "0 <= offset (m) < inf")
    if None in (v["edge"], v["strip_fraction"], v["offset"]):
        return
    a, c, off = v["edge"], v["strip_fraction"] * v["edge"], v["offset"]
    free = a - c - off                    # free face segment length
    tol = 1e-12 * a
    if free < -tol:
        raise ValueError(f"offset = {off!r} is outside the allowed range 0 <= offset <= edge*(1 - strip_fraction) "
                         f"= {a - c!r} (offset + c <= a)")
    if topology is None:
        return
    if topology.has_offset and not off > 0.0:
        raise ValueError(f"offset = {off!r}: a topology with has_offset=True needs offset > 0 "
                         "(use has_offset=False for offset = 0)")
    if not topology.has_offset and off != 0.0:
        raise ValueError(f"offset = {off!r}: a topology with has_offset=False needs offset = 0")
    if topology.has_free_face and not free > tol:
        raise ValueError(f"strip_fraction = {v['strip_fraction']!r}: offset + c = a leaves no free face segment; "
                         "use has_free_face=False, or strip_fraction < 1 - offset/edge")
    if not topology.has_free_face and abs(free) > tol:
        raise ValueError(f"strip_fraction = {v['strip_fraction']!r}: a topology with has_free_face=False needs "
                         f"strip_fraction = 1 - offset/edge = {1.0 - off / a!r}")


def _validate_resolution(res: MeshResolution, has_offset: bool, has_free_face: bool) -> MeshResolution:
    if not isinstance(res, MeshResolution):
        raise ValueError(f"resolution must be a refinement level (int >= 1) or a MeshResolution, got {res!r}")
    def count(name, value, low):
        if isinstance(value, bool) or int(value) != value or value < low:
            raise ValueError(f"resolution.{name} = {value!r} must be an integer >= {low}")
        return int(value)
    m_free = count("m_free", res.m_free, 1) if has_free_face else 0
    m_gap = count("m_gap", res.m_gap, 1) if has_offset else 0
    m_strip, m_thick = count("m_strip", res.m_strip, 1), count("m_thick", res.m_thick, 1)
    nz = count("nz", res.nz, 2)
    if nz % 2:
        raise ValueError(f"resolution.nz = {nz} must be even (a node section at z = L/2 is needed)")
    if (m_free + m_strip + m_gap) % 2:
        raise ValueError(f"resolution: m_free + m_strip + m_gap = {m_free} + {m_strip} + {m_gap} must be even "
                         "(each face is split at its middle node between two core blocks)")
    for name in ("interface_ratio", "z_ratio", "interface_power", "z_free_ratio"):
        r = float(getattr(res, name))
        if not (1.0 <= r < math.inf):
            raise ValueError(f"resolution.{name} = {r!r} must be in [1, inf)")
    if res.interface_ratio > 1.0 and res.interface_power > 1.0:
        raise ValueError(f"resolution: interface_ratio = {res.interface_ratio!r} and interface_power = "
                         f"{res.interface_power!r}: choose one section grading (the other must be 1)")
    return MeshResolution(m_free, m_strip, m_gap, m_thick, nz,
                          float(res.interface_ratio), float(res.z_ratio), float(res.interface_power),
                          float(res.z_free_ratio))


# ----------------------------------------------------------------------------- topology

def _key_eq(self, other):
    return type(self) is type(other) and self.key == other.key


@dataclass(frozen=True, eq=False)
class SectionTopology:
    """Static quad mesh of the cross-section (hashable by its defining key).

    weights [nsec, nctrl]: section node = weights @ control points.
    quads [nq, 4]: counter-clockwise node ids.  phase [nq]: GEL / ELASTOMER.
    strip_index [nq]: strip k of an elastomer quad, -1 in the core.
    core_loop [nloop]: core boundary nodes, counter-clockwise (closed implicitly).
    strip_loops [n, 2 (m_thick + m_strip)]: each strip's boundary, counter-clockwise,
        starting at P_k.
    """
    n: int
    resolution: MeshResolution
    chirality: int
    has_offset: bool
    has_free_face: bool
    weights: np.ndarray = field(repr=False)
    quads: np.ndarray = field(repr=False)
    phase: np.ndarray = field(repr=False)
    strip_index: np.ndarray = field(repr=False)
    core_loop: np.ndarray = field(repr=False)
    strip_loops: np.ndarray = field(repr=False)

    @property
    def key(self):
        return (self.n, self.resolution, self.chirality, self.has_offset, self.has_free_face)

    __eq__ = _key_eq

    def __hash__(self):
        return hash(self.key)

    @property
    def nnodes(self) -> int:
        return self.weights.shape[0]

    @property
    def ncells(self) -> int:
        return self.quads.shape[0]


@dataclass(frozen=True, eq=False)
class ActuatorTopology:
    """Static hex8 mesh of the rod: the section extruded into nz layers.

    cells [ne, 8]: VTK-ordered hexahedra with positive Jacobian.
    phase [ne], strip_index [ne], layer [ne]: labels of each cell (layer j
    spans z_fraction[j]..z_fraction[j+1]).  z_fraction [nz + 1]: node layer
    positions over L.  clamped, free_end, mid_section: node ids at z = 0, L, L/2.
    strip_cells: tuple of n arrays of cell ids, one per strip.
    """
    section: SectionTopology
    cells: np.ndarray = field(repr=False)
    phase: np.ndarray = field(repr=False)
    strip_index: np.ndarray = field(repr=False)
    layer: np.ndarray = field(repr=False)
    z_fraction: np.ndarray = field(repr=False)
    clamped: np.ndarray = field(repr=False)
    free_end: np.ndarray = field(repr=False)
    mid_section: np.ndarray = field(repr=False)
    strip_cells: tuple = field(repr=False)

    @property
    def key(self):
        return self.section.key

    __eq__ = _key_eq

    def __hash__(self):
        return hash(self.key)

    n = property(lambda self: self.section.n)
    resolution = property(lambda self: self.section.resolution)
    chirality = property(lambda self: self.section.chirality)
    has_offset = property(lambda self: self.section.has_offset)
    has_free_face = property(lambda self: self.section.has_free_face)
    nsec = property(lambda self: self.section.nnodes)
    nz = property(lambda self: self.section.resolution.nz)

    @property
    def nnodes(self) -> int:
        return self.nsec * (self.nz + 1)

    @property
    def ncells(self) -> int:
        return self.cells.shape[0]

    def layer_nodes(self, j: int) -> np.ndarray:
        """Node ids [nsec] of node layer j (0 = clamped end, nz = free end)."""
        return np.arange(self.nsec) + j * self.nsec


class _Ctrl(NamedTuple):
    """Indices of the control points (see `control_points`)."""
    O: int
    V: np.ndarray
    P: np.ndarray
    S: np.ndarray
    Pp: np.ndarray
    Sp: np.ndarray
    count: int


def _control_layout(n: int, has_offset: bool, has_free_face: bool) -> _Ctrl:
    k = np.arange(n)
    V = 1 + k
    nxt = 1 + n
    if has_free_face:
        P, nxt = nxt + k, nxt + n
    else:
        P = V
    if has_offset:
        S, nxt = nxt + k, nxt + n
    else:
        S = V[(k + 1) % n]
    Pp, Sp = nxt + k, nxt + n + k
    return _Ctrl(0, V, P, S, Pp, Sp, nxt + 2 * n)


def _check_flags(n, chirality, has_offset, has_free_face):
    if isinstance(n, bool) or int(n) != n or not 3 <= n <= 8:
        raise ValueError(f"n = {n!r} is outside the allowed range: an integer in 3..8")
    if chirality not in (1, -1):
        raise ValueError(f"chirality = {chirality!r} must be +1 or -1")
    for name, flag in (("has_offset", has_offset), ("has_free_face", has_free_face)):
        if not isinstance(flag, (bool, np.bool_)):
            raise ValueError(f"{name} = {flag!r} must be a bool")


def build_section_topology(n: int, resolution: int | MeshResolution = 1, *, chirality: int = 1,
                           has_offset: bool = False, has_free_face: bool = True) -> SectionTopology:
    """Quad mesh of the cross-section (see the module docstring for the layout).

    n: number of faces (3..8).  resolution: refinement level or explicit counts.
    chirality: +1 (GEOMETRY.md pinwheel) or -1 (its mirror image x -> -x).
    has_offset: the design has a gap offset > 0 between strip and vertex.
    has_free_face: the design has offset + c < a (False: strips fill the face).
    """
    _check_flags(n, chirality, has_offset, has_free_face)
    n = int(n)
    if not isinstance(resolution, MeshResolution):
        resolution = mesh_resolution(resolution, has_offset=bool(has_offset))
    res = _validate_resolution(resolution, bool(has_offset), bool(has_free_face))
    ctrl = _control_layout(n, has_offset, has_free_face)
    r, pw = res.interface_ratio, res.interface_power
    b = BlockBuilder(ctrl.count)
    O = b.control(ctrl.O)

    # Face k: V_k -> P_k -> S_k -> V_{k+1}; u = index-based parameter (0..m_face).
    seg_t = []
    # Fine at every strip corner on the face: P_k, S_k, and (without a gap) V_k, where strip k-1
    # ends flush with this face; a gap's far end V_{k+1} is a plain convex gel corner.
    if res.m_free:
        seg_t.append(graded_spacing(res.m_free, r, "end" if res.m_gap else "both", pw))
    seg_t.append(graded_spacing(res.m_strip, r, "both", pw))
    if res.m_gap:
        seg_t.append(graded_spacing(res.m_gap, r, "start", pw))
    u_parts, u0 = [np.zeros(1)], 0
    for t in seg_t:
        u_parts.append(u0 + t[1:] * (len(t) - 1))
        u0 += len(t) - 1
    u_face = np.concatenate(u_parts)
    m_face = len(u_face) - 1
    half = m_face // 2
    faces = []
    for k in range(n):
        pts = [ctrl.V[k]] + ([ctrl.P[k]] if res.m_free else []) + [ctrl.S[k]] + \
              ([ctrl.V[(k + 1) % n]] if res.m_gap else [])
        ids = [np.array([b.control(pts[0])])]
        for (c0, c1), t in zip(zip(pts[:-1], pts[1:]), seg_t):
            ids.append(b.segment(b.control(c0), b.control(c1), t)[1:])
        faces.append(np.concatenate(ids))

    def param(u):                 # normalise a slice of face parameters to [0, 1]
        return (u - u[0]) / (u[-1] - u[0])

    t_rad = graded_spacing(half, r, "end", pw)                       # fine at the face
    radial = [b.segment(O, faces[k][half], t_rad) for k in range(n)]
    for k in range(n):
        km = (k - 1) % n
        b.block(bottom=(radial[km], t_rad),
                top=(faces[k][half::-1], param(u_face[half::-1])),
                left=(radial[k], t_rad),
                right=(faces[km][half:], param(u_face[half:])),
                tag=-1)

    t_thick = graded_spacing(res.m_thick, r, "start", pw)            # fine at the bonded face
    t_strip = seg_t[1 if res.m_free else 0]
    i0 = res.m_free
    loops = []
    for k in range(n):
        P, S = faces[k][i0], faces[k][i0 + res.m_strip]
        Pp, Sp = b.control(ctrl.Pp[k]), b.control(ctrl.Sp[k])
        bottom = b.segment(P, Pp, t_thick)
        top = b.segment(S, Sp, t_thick)
        outer = b.segment(Pp, Sp, t_strip)
        bonded = faces[k][i0:i0 + res.m_strip + 1]
        b.block(bottom=(bottom, t_thick), top=(top, t_thick),
                left=(bonded, t_strip), right=(outer, t_strip), tag=k)
        loops.append(np.concatenate([bottom[:-1], outer[:-1], top[::-1][:-1], bonded[::-1][:-1]]))

    W, quads, tags = b.result()
    if chirality == -1:
        quads = quads[:, [0, 3, 2, 1]]            # the reflection x -> -x flips orientation
        loops = [lp[::-1] for lp in loops]
        core_loop = np.concatenate([f[:-1] for f in faces])[::-1]
    else:
        core_loop = np.concatenate([f[:-1] for f in faces])
    arrays = dict(weights=W, quads=quads, phase=np.where(tags >= 0, ELASTOMER, GEL).astype(np.int64),
                  strip_index=tags, core_loop=core_loop, strip_loops=np.array(loops))
    for a in arrays.values():
        a.setflags(write=False)
    return SectionTopology(n=n, resolution=res, chirality=int(chirality), has_offset=bool(has_offset),
                           has_free_face=bool(has_free_face), **arrays)


def _z_fraction(nz: int, ratio: float, free_ratio: float) -> np.ndarray:
    half = nz // 2
    lower = 0.5 * graded_spacing(half, ratio, "start")
    upper = 0.5 + 0.5 * graded_spacing(half, free_ratio, "end")
    return np.concatenate([lower, upper[1:]])


def build_topology(n: int, resolution: int | MeshResolution = 1, *, chirality: int = 1,
                   has_offset: bool = False, has_free_face: bool = True) -> ActuatorTopology:
    """Hex8 mesh topology of the rod: `build_section_topology` extruded in nz layers."""
    return extrude_section(build_section_topology(n, resolution, chirality=chirality, has_offset=has_offset,
                                                  has_free_face=has_free_face))


def extrude_section(sec: SectionTopology) -> ActuatorTopology:
    """The rod's hex8 topology: the section topology extruded in its resolution's nz layers."""
    nz, nsec, nq = sec.resolution.nz, sec.nnodes, sec.ncells
    j = np.arange(nz)
    lower = sec.quads[None, :, :] + (j * nsec)[:, None, None]            # [nz, nq, 4]
    cells = np.concatenate([lower, lower + nsec], axis=-1).reshape(-1, 8)
    phase = np.tile(sec.phase, nz)
    strip_index = np.tile(sec.strip_index, nz)
    layer = np.repeat(j, nq)
    arrays = dict(cells=cells, phase=phase, strip_index=strip_index, layer=layer,
                  z_fraction=_z_fraction(nz, sec.resolution.z_ratio, sec.resolution.z_free_ratio),
                  clamped=np.arange(nsec), free_end=np.arange(nsec) + nz * nsec,
                  mid_section=np.arange(nsec) + (nz // 2) * nsec)
    for a in arrays.values():
        a.setflags(write=False)
    strip_cells = tuple(np.flatnonzero(strip_index == k) for k in range(sec.n))
    return ActuatorTopology(section=sec, strip_cells=strip_cells, **arrays)


# ----------------------------------------------------------------------------- coordinates

def control_points(topology: SectionTopology | ActuatorTopology, design: ActuatorDesign) -> jax.Array:
    """Control points [nctrl, 2] (m): O, V_k, P_k, S_k, and the outer strip corners.

    Smooth in the design: a, c = strip_fraction a, b = strip_aspect c, h = a/(2 tan(pi/n)).
    Without a free face segment P_k is V_k (c is a - offset by construction);
    without a gap S_k is V_{k+1}.
    """
    sec = topology.section if isinstance(topology, ActuatorTopology) else topology
    n = sec.n
    lay = _control_layout(n, sec.has_offset, sec.has_free_face)
    a = jnp.asarray(design.edge, dtype=jnp.float64)
    c = jnp.asarray(design.strip_fraction, dtype=jnp.float64) * a
    bb = jnp.asarray(design.strip_aspect, dtype=jnp.float64) * c
    off = jnp.asarray(design.offset, dtype=jnp.float64)
    phi = 2.0 * np.pi * np.arange(n) / n
    nrm = np.stack([np.cos(phi), np.sin(phi)], axis=-1)            # outward face normals [n, 2]
    tan = np.stack([-np.sin(phi), np.cos(phi)], axis=-1)           # counter-clockwise tangents
    h = a / (2.0 * np.tan(np.pi / n))
    V = h * nrm - 0.5 * a * tan
    P = h * nrm + (0.5 * a - off - c) * tan
    S = h * nrm + (0.5 * a - off) * tan
    if not sec.has_free_face:
        P = V
    if not sec.has_offset:
        S = jnp.roll(V, -1, axis=0)
    parts = [jnp.zeros((1, 2)), V]
    if sec.has_free_face:
        parts.append(P)
    if sec.has_offset:
        parts.append(S)
    parts += [P + bb * nrm, S + bb * nrm]
    pts = jnp.concatenate(parts, axis=0)
    assert pts.shape[0] == lay.count
    return pts * jnp.array([float(sec.chirality), 1.0])


def section_coordinates(topology: SectionTopology | ActuatorTopology, design: ActuatorDesign) -> jax.Array:
    """Section node coordinates [nsec, 2] (m), a linear map of `control_points`."""
    sec = topology.section if isinstance(topology, ActuatorTopology) else topology
    validate_design(design, sec)
    return jnp.asarray(sec.weights) @ control_points(sec, design)


def node_coordinates(topology: ActuatorTopology, design: ActuatorDesign) -> jax.Array:
    """Reference node coordinates [nnodes, 3] (m) of the rod; node i + j*nsec is
    section node i at z = length * z_fraction[j]."""
    xy = section_coordinates(topology.section, design)
    z = jnp.asarray(design.length, dtype=jnp.float64) * jnp.asarray(topology.z_fraction)
    nl, ns = z.shape[0], xy.shape[0]
    return jnp.concatenate([jnp.tile(xy, (nl, 1)), jnp.repeat(z, ns)[:, None]], axis=1)
