"""Static set-up and sparse assembly of the reduced (cross-section) model.

Design: a `ReducedModel` is built once per section topology (numpy, static):
the element DOF maps, the free/pinned partition, the upper-triangle CSR
pattern of the free-free tangent with, for every element-matrix entry, its
slot in the CSR data array (entries outside go to a dump slot, explicit zeros
are kept, so the symbolic analysis of `twistopt.solve.linear` is reused for
every Newton step, temperature and design), and the analysed linear solver.
Everything that changes (node coordinates, material, temperature) is a
dynamic argument of the jitted functions; index arrays are passed as
arguments, not closed over.

Unknowns are dimensionless so that one residual norm is meaningful:
z = [u / ell (3 per node), tau ell, lambda_z - 1], energy E / (sigma ell^2), with
ell a length (the edge a) and sigma a stress scale (NkT) passed in `Scales`.
Pinned DOFs (rigid motions, GEOMETRY.md): the three displacements of the node
at the section centre and u_y of the node farthest along +x (rotation about
z).  p -> R_z p and p -> p + t e_z are exact symmetries of F~; in-plane
translations are not once tau != 0 (they move the twist axis), but for an
n-fold symmetric section (n >= 2) symmetry puts the axis at the centre, so
pinning the centre node is exact there.  With `prescribe_tau` the twist rate
is a given value, not an unknown (torsion tests).  With `helical` the rod may
also bend and shear uniformly (reduced_section's helical kinematics): four
more globals z = (k_x ell, k_y ell, v_x, v_y), and u_z of the nodes farthest
along +x and +y pinned (the section's tilts, now rigid motions).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import jax
import jax.numpy as jnp

from twistopt.solve import linear
from twistopt.models import reduced_section as rs


#: |K| ell at or below which a rod counts as untwisted (round-off; the helix radius of `rod_frame`).
UNTWISTED = 1e-10


class Scales(NamedTuple):
    """Non-dimensionalisation: ell (m), sigma (Pa). Treated as constants (no gradient)."""
    ell: Any
    sigma: Any


class Load(NamedTuple):
    """Dynamic inputs of one equilibrium: X [nnodes, 2] (m), material, scales, tau (rad/m,
    used only when the model prescribes tau)."""
    X: Any
    material: rs.SectionMaterial
    scales: Scales
    tau: Any = 0.0


def _upper_pattern(edof_groups, fmap):
    """CSR (upper triangle, diagonal first) of the free-free block and, per group of element
    DOF maps [ne_g, k_g], the slot of every element-matrix entry [ne_g, k_g^2]."""
    nfree = int(fmap.max()) + 1
    rs_, cs_ = [], []
    for edofs in edof_groups:
        loc = fmap[edofs]                                        # [ne, k]
        rs_.append(np.broadcast_to(loc[:, :, None], loc.shape + (loc.shape[1],)).reshape(-1))
        cs_.append(np.broadcast_to(loc[:, None, :], loc.shape + (loc.shape[1],)).reshape(-1))
    r, c = np.concatenate(rs_), np.concatenate(cs_)
    keep = (r >= 0) & (c >= 0) & (r <= c)
    keys = r[keep].astype(np.int64) * nfree + c[keep]
    uniq, inv = np.unique(keys, return_inverse=True)
    rows, cols = uniq // nfree, uniq % nfree
    indptr = np.zeros(nfree + 1, dtype=np.int64)
    np.add.at(indptr, rows + 1, 1)
    indptr = np.cumsum(indptr)
    if np.any(np.diff(indptr) < 1) or np.any(cols[indptr[:-1]] != np.arange(nfree)):
        raise ValueError("free-free pattern lacks a diagonal entry (a node in no element?)")
    slots = np.full(r.size, uniq.size, dtype=np.int64)          # dump slot = nnz
    slots[keep] = inv
    out, start = [], 0
    for edofs in edof_groups:
        size = edofs.shape[0] * edofs.shape[1] ** 2
        out.append(slots[start:start + size].reshape(edofs.shape[0], edofs.shape[1] ** 2))
        start += size
    return indptr.astype(np.int32), cols.astype(np.int32), out


@dataclass(frozen=True, eq=False)
class ReducedModel:
    """Static reduced model of one section topology (build with `build_reduced_model`).

    cells [ne, 4] counter-clockwise quads; phase [ne] (0 gel, 1 elastomer);
    strip_index [ne] (-1 core); nstrips; energies (static callables);
    prescribe_tau; regularised: the gel carries the nodal field sbar (DOFs 3 nn .. 4 nn - 1;
    reduced_section's gradient-regularised gel); helical: the helical kinematics (curvature and
    shear unknowns); pinned: pinned global DOF ids; free: free global DOF ids.  DOF order:
    u (3 per node), [sbar - 1 (1 per node)], [k_x ell, k_y ell, v_x, v_y], tau ell, lambda_z - 1.
    """
    cells: np.ndarray = field(repr=False)
    phase: np.ndarray = field(repr=False)
    strip_index: np.ndarray = field(repr=False)
    nstrips: int
    nnodes: int
    energies: rs.SectionEnergies = field(repr=False)
    prescribe_tau: bool
    regularised: bool
    pinned: np.ndarray = field(repr=False)
    free: np.ndarray = field(repr=False)
    indptr: np.ndarray = field(repr=False)
    indices: np.ndarray = field(repr=False)
    solver: Any = field(repr=False)
    fns: dict = field(repr=False)
    args: dict = field(repr=False)
    helical: bool = False

    @property
    def ndof(self) -> int:
        return (4 if self.regularised else 3) * self.nnodes + 2 + (4 if self.helical else 0)

    @property
    def helical_dofs(self) -> np.ndarray:
        """Global ids of (k_x ell, k_y ell, v_x, v_y) (empty unless helical)."""
        return np.arange(self.ndof - 6, self.ndof - 2) if self.helical else np.zeros(0, dtype=np.int64)

    @property
    def nfree(self) -> int:
        return self.free.size


def _pinned_dofs(X, helical=False):
    """Centre node (u_x, u_y, u_z) and u_y of the node farthest along +x; helical: also u_z of
    that node and of the node farthest along +y."""
    X = np.asarray(X, dtype=np.float64)
    size = np.ptp(X, axis=0).max()
    centre = int(np.argmin(np.hypot(X[:, 0], X[:, 1])))
    if np.hypot(*X[centre]) > 1e-9 * size:
        raise ValueError(f"X: the section needs a node at its symmetry centre (0, 0); the nearest "
                         f"is at {X[centre].tolist()}")
    far = np.flatnonzero(X[:, 0] >= X[:, 0].max() - 1e-9 * size)
    gauge = int(far[np.argmin(np.abs(X[far, 1]))])
    pins = [3 * centre, 3 * centre + 1, 3 * centre + 2, 3 * gauge + 1]
    if helical:
        up = np.flatnonzero(X[:, 1] >= X[:, 1].max() - 1e-9 * size)
        tilt_y = int(up[np.argmin(np.abs(X[up, 0]))])
        pins += [3 * gauge + 2, 3 * tilt_y + 2]
    return np.array(pins)


def build_reduced_model(cells, phase, strip_index, X_sample, energies: rs.SectionEnergies, *,
                        prescribe_tau: bool = False, regularised: bool = False,
                        helical: bool = False, backend: str = "auto") -> ReducedModel:
    """Set up the reduced model of a section mesh (static; once per topology).

    cells [ne, 4] (int, counter-clockwise); phase [ne] (0 gel, 1 elastomer);
    strip_index [ne] (-1 in the core, else 0..nstrips-1); X_sample [nnodes, 2] (m):
    coordinates of one design, used only to pick the pinned nodes and check the
    orientation.  regularised: add the gel's nodal field sbar (its energy needs
    SectionMaterial.reg_penalty / reg_gradient and a GelState with lam0); the sbar of nodes in
    no gel element is pinned.  helical: the helical kinematics (uniform bending and shear, see
    reduced_section).  backend: linear solver of twistopt.solve.linear.
    """
    cells = np.asarray(cells, dtype=np.int64)
    phase = np.asarray(phase, dtype=np.int64)
    strip_index = np.asarray(strip_index, dtype=np.int64)
    X_sample = np.asarray(X_sample, dtype=np.float64)
    if cells.ndim != 2 or cells.shape[1] != 4:
        raise ValueError(f"cells must have shape [ne, 4], got {cells.shape}")
    ne = cells.shape[0]
    if phase.shape != (ne,) or not np.all(np.isin(phase, (0, 1))):
        raise ValueError(f"phase must have shape ({ne},) with values in {{0, 1}}")
    if strip_index.shape != (ne,) or strip_index.min() < -1:
        raise ValueError(f"strip_index must have shape ({ne},) with values >= -1")
    if X_sample.ndim != 2 or X_sample.shape[1] != 2 or cells.max() >= X_sample.shape[0]:
        raise ValueError(f"X_sample must have shape [nnodes >= {cells.max() + 1}, 2], got {X_sample.shape}")
    det = rs.quad_jacobians_numpy(X_sample, cells)
    if np.any(det <= 0):
        bad = int(np.flatnonzero((det <= 0).any(axis=1))[0])
        raise ValueError(f"cells: quad {bad} is inverted or not counter-clockwise "
                         f"(det J min {det[bad].min():.3e})")
    nn = X_sample.shape[0]
    ndof = (4 if regularised else 3) * nn + 2 + (4 if helical else 0)
    globals_ = [ndof - 2, ndof - 1] + (list(range(ndof - 6, ndof - 2)) if helical else [])
    edofs = np.concatenate([(3 * cells[:, :, None] + np.arange(3)).reshape(ne, 12),
                            np.broadcast_to(globals_, (ne, len(globals_)))], axis=1)
    if helical and prescribe_tau:
        raise ValueError("helical with prescribe_tau: under the helical kinematics a rotation of the section mixes "
                         "the twist rate with the curvature, so a prescribed tau has no gauge-free meaning")
    pinned = _pinned_dofs(X_sample, helical)
    if helical and np.unique(pinned).size != pinned.size:
        raise ValueError("helical: the section's tilt gauge nodes coincide (a section without nodes off both axes?)")
    if prescribe_tau:
        pinned = np.append(pinned, ndof - 2)
    if regularised:
        if not np.any(phase == 0):
            raise ValueError("regularised: the section has no gel element")
        in_gel = np.zeros(nn, dtype=bool)
        in_gel[cells[phase == 0].ravel()] = True
        pinned = np.append(pinned, 3 * nn + np.flatnonzero(~in_gel))
    fmap = np.full(ndof, -1, dtype=np.int64)
    free = np.setdiff1d(np.arange(ndof), pinned)
    fmap[free] = np.arange(free.size)
    groups = {}
    for name, ph in (("gel", 0), ("elastomer", 1)):
        ids = np.flatnonzero(phase == ph)
        groups[name] = ids
    gel_edofs = edofs[groups["gel"]]
    if regularised:
        gel_edofs = np.concatenate([gel_edofs, 3 * nn + cells[groups["gel"]]], axis=1)
    indptr, indices, (slots_gel, slots_el) = _upper_pattern([gel_edofs, edofs[groups["elastomer"]]], fmap)
    nstrips = int(strip_index.max()) + 1 if strip_index.max() >= 0 else 0
    args = dict(
        cells=jnp.asarray(cells), free=jnp.asarray(free),
        gel=jnp.asarray(groups["gel"]), elastomer=jnp.asarray(groups["elastomer"]),
        edofs_gel=jnp.asarray(gel_edofs), edofs_elastomer=jnp.asarray(edofs[groups["elastomer"]]),
        slots_gel=jnp.asarray(slots_gel), slots_elastomer=jnp.asarray(slots_el),
        owner=jnp.asarray(np.where(strip_index >= 0, strip_index, nstrips)))
    present = tuple(g for g in ("gel", "elastomer") if groups[g].size)
    fns = _make_functions(energies, ndof, nn, bool(prescribe_tau), int(indices.size), nstrips,
                          present, bool(regularised), bool(helical))
    solver = linear.analyse(indptr, indices, backend)
    return ReducedModel(cells, phase, strip_index, nstrips, nn, energies, bool(prescribe_tau),
                        bool(regularised), pinned, free, indptr, indices, solver, fns, args, bool(helical))


def _make_functions(energies, ndof, nn, prescribe_tau, nnz, nstrips, present, regularised=False,
                    helical=False):
    """Jitted pure functions of (x_free, Load, index args); closes over static sizes only."""
    kernels = {name: rs.element_energy(energies, name == "elastomer")
               for name in ("gel", "elastomer")}
    resultants = {name: rs.element_resultants(energies, name == "elastomer")
                  for name in ("gel", "elastomer")}
    tangents = {name: rs.element_residual_and_tangent(energies, name == "elastomer")
                for name in ("gel", "elastomer")}

    def full_vector(x, q, A):
        sc = jax.lax.stop_gradient(q.scales)
        z = jnp.zeros(ndof, dtype=x.dtype).at[A["free"]].set(x)
        if prescribe_tau:
            z = z.at[ndof - 2].set(q.tau * sc.ell)
        return z

    def geometry(q, A):
        dNdX, dA = rs.quad_geometry(q.X, A["cells"])
        return dNdX, dA

    ng = 6 if helical else 2                                       # global unknowns per element vector

    def element_vectors(z, A, name):
        return z[A["edofs_" + name]]                 # [e, 12 + ng] (+ 4 sbar: the regularised gel)

    def sbar(ze, name):
        """The regularised gel's nodal field sbar_e = 1 + z (None where there is none)."""
        return 1.0 + ze[..., 12 + ng:16 + ng] if (regularised and name == "gel") else None

    def kv_of(ze, ell):
        """The helical (k_x, k_y, v_x, v_y) of an element vector (None: twist kinematics)."""
        if not helical:
            return None
        return jnp.stack([ze[14] / ell, ze[15] / ell, ze[16], ze[17]])

    def helical_globals(z, ell):
        """(k_x [rad/m], k_y, v_x, v_y) of a full vector (None: twist kinematics)."""
        if not helical:
            return None
        return jnp.stack([z[ndof - 6] / ell, z[ndof - 5] / ell, z[ndof - 4], z[ndof - 3]])

    def global_scaling(ell):
        """d(physical globals)/d(z): tau, lam, [k_x, k_y, v_x, v_y]."""
        return jnp.stack([1.0 / ell, 1.0] + ([1.0 / ell, 1.0 / ell, 1.0, 1.0] if helical else []))

    def local_energy(kernel, q, X3e, dNdX_e, dA_e, name):
        sc = jax.lax.stop_gradient(q.scales)

        def f(ze):
            x_e = X3e + sc.ell * ze[:12].reshape(4, 3)
            return kernel(x_e, dNdX_e, dA_e, ze[12] / sc.ell, 1.0 + ze[13], q.material,
                          sbar(ze, name), kv_of(ze, sc.ell)) / (sc.sigma * sc.ell ** 2)
        return f

    def group_terms(z, q, A, name, what):
        ids = A[name]
        dNdX, dA = geometry(q, A)
        X3 = jnp.concatenate([q.X, jnp.zeros((q.X.shape[0], 1), q.X.dtype)], axis=1)
        X3e = X3[A["cells"][ids]]
        ze = element_vectors(z, A, name)
        sc = jax.lax.stop_gradient(q.scales)

        def one(ze_, X3e_, dNdX_, dA_):
            f = local_energy(kernels[name], q, X3e_, dNdX_, dA_, name)
            if what == "energy":
                return f(ze_)
            if what == "hessian":          # the dense element Hessian: the tests' reference
                return jax.hessian(f)(ze_)
            # (dE/dz, d2E/dz2) from the Gauss-point stresses and material tangents, in the
            # dimensionless unknowns: x_e = X + ell z_u, tau = z_tau / ell, lam = 1 + z_lam
            r, K = tangents[name](X3e_ + sc.ell * ze_[:12].reshape(4, 3), dNdX_, dA_, ze_[12] / sc.ell,
                                  1.0 + ze_[13], q.material, sbar(ze_, name), kv_of(ze_, sc.ell))
            d = jnp.concatenate([jnp.full(12, sc.ell), global_scaling(sc.ell),
                                 jnp.ones(ze_.shape[0] - 12 - ng)])
            e_scale = 1.0 / (sc.sigma * sc.ell ** 2)
            K = K * d[:, None] * d[None, :] * e_scale
            return K if what == "tangent" else (r * d * e_scale, K)
        return jax.vmap(one)(ze, X3e, dNdX[ids], dA[ids])

    def energy_full(z, q, A):
        return sum(jnp.sum(group_terms(z, q, A, g, "energy")) for g in present)

    def energy(x, q, A):
        return energy_full(full_vector(x, q, A), q, A)

    def energy_with_floor(x, q, A):
        """Energy plus a constant of the size of the summands' magnitude (for Newton only).

        Newton's line search tolerates 16 eps |E| of round-off; the element sum carries an
        absolute round-off of ~eps x (stress x area) even where E itself is tiny (small
        strains), so the constant 10 (area / ell^2) makes that guard see it.  It changes
        no minimiser and no gradient.
        """
        sc = jax.lax.stop_gradient(q.scales)
        _, dA = geometry(q, A)
        return energy(x, q, A) + 10.0 * jax.lax.stop_gradient(jnp.sum(dA)) / sc.ell ** 2

    def residual(x, q, A):
        return jax.grad(energy)(x, q, A)

    def csr_data(H, A, g):
        """Element matrices [e, k, k] of group g summed into the upper-triangle CSR data [nnz]."""
        return jax.ops.segment_sum(H.reshape(-1), A["slots_" + g].reshape(-1), num_segments=nnz + 1)[:nnz]

    def tangent_data(x, q, A, what="tangent"):
        z = full_vector(x, q, A)
        return sum(csr_data(group_terms(z, q, A, g, what), A, g) for g in present)

    def residual_and_tangent(x, q, A):
        """(r, K data) in one pass over the Gauss points: the element residuals from the same
        stresses as the tangents (equal to jax.grad of the energy, tests)."""
        z = full_vector(x, q, A)
        r = jnp.zeros(ndof, dtype=x.dtype)
        data = jnp.zeros(nnz, dtype=x.dtype)
        for g in present:
            re, H = group_terms(z, q, A, g, "residual_and_tangent")
            r = r + jax.ops.segment_sum(re.reshape(-1), A["edofs_" + g].reshape(-1), num_segments=ndof)
            data = data + csr_data(H, A, g)
        return r[A["free"]], data

    def linearised_residual(x, q, dq, A):
        """r(x, q) + dr/dq . dq (the load-stepping predictor's right-hand side)."""
        r, dr = jax.jvp(lambda qq: residual(x, qq, A), (q,), (dq,))
        return r + dr

    def rod_frame(z, q, A):
        """The rod of a full vector z, in terms no rigid motion changes (Kirchhoff-Cosserat, about the
        line of the section's area centroid pc): K, v in the pins' frame; the centroid line's tangent
        t = vc / |vc|, vc = v + K x pc; the twist rate tau_c = K . t; the line's stretch lam_c = |vc|;
        the bending curvature |K - (K . t) t|; the radius of the helix the centroid traces about the
        axis K / |K| (0 where it is on the axis; the centroid's offset from the z axis when |K| ell <=
        UNTWISTED).  For the twist kinematics of a state that keeps a rotational symmetry, pc = 0 and
        t = e_z: tau_c = tau, lam_c = lam."""
        sc = jax.lax.stop_gradient(q.scales)
        kv = helical_globals(z, sc.ell) if helical else jnp.zeros(4, dtype=z.dtype)
        K = jnp.stack([kv[0], kv[1], z[ndof - 2] / sc.ell])
        v = jnp.stack([kv[2], kv[3], 1.0 + z[ndof - 1]])
        _, dA = geometry(q, A)
        p = jnp.concatenate([q.X, jnp.zeros((nn, 1), q.X.dtype)], axis=1) + sc.ell * z[:3 * nn].reshape(nn, 3)
        pq = jnp.einsum("qa,eai->eqi", jnp.asarray(rs._N_GAUSS), p[A["cells"]])
        pc = jnp.einsum("eq,eqi->i", dA, pq) / jnp.sum(dA)
        vc = v + jnp.cross(K, pc)
        lam_c = jnp.sqrt(jnp.sum(vc ** 2))
        t = vc / lam_c
        tau_c = jnp.dot(K, t)
        nK = jnp.sqrt(jnp.sum(K ** 2))
        turned = nK * sc.ell > UNTWISTED
        khat = K / jnp.where(turned, nK, 1.0)
        radius = jnp.where(turned, jnp.linalg.norm(vc - jnp.dot(vc, khat) * khat) / jnp.where(turned, nK, 1.0),
                           jnp.linalg.norm(pc[:2]))
        return dict(K=K, v=v, kv=kv, centroid=pc, tangent=t, tau=tau_c, lam=lam_c,
                    bending=jnp.linalg.norm(K - tau_c * t), radius=radius)

    def observables(x, q, A):
        """Physical (u [nn,3] m, tau rad/m, lam, element moments [ne] N m, per-owner moments,
        section resultants [6]: force N and moment N m about the centre of all section tractions,
        `reduced_section.element_resultants`), from one pass over the Gauss-point stresses.
        Helical: tau, lam and the element moments are `rod_frame`'s twist rate, stretch and torques
        about the centroid line (gauge-free); the resultants are in the section frame of the pins."""
        return observe(x, q, A)[:6]

    def _helix_of(f):
        return dict(curvature=f["kv"][:2], shear=f["kv"][2:], bending_curvature=f["bending"],
                    centreline_radius=f["radius"])

    def observe(x, q, A):
        """`observables` and `helix` of one state, with one `rod_frame`: (u, tau, lam, element
        moments, per-owner moments, resultants, helix dict)."""
        z = full_vector(x, q, A)
        sc = jax.lax.stop_gradient(q.scales)
        u = sc.ell * z[:3 * nn].reshape(nn, 3)
        tau, lam = z[ndof - 2] / sc.ell, 1.0 + z[ndof - 1]
        kv = helical_globals(z, sc.ell)
        dNdX, dA = geometry(q, A)
        x3 = jnp.concatenate([q.X, jnp.zeros((nn, 1), q.X.dtype)], axis=1) + u
        r = jnp.zeros((A["cells"].shape[0], 6), dtype=x.dtype)
        for g in present:
            ids = A[g]
            sb = sbar(element_vectors(z, A, g), g)
            rg = jax.vmap(resultants[g], in_axes=(0, 0, 0, None, None, None, 0 if sb is not None else None, None))(
                x3[A["cells"][ids]], dNdX[ids], dA[ids], tau, lam, q.material, sb, kv)
            r = r.at[ids].set(rg)
        f = rod_frame(z, q, A)
        if helical:
            tau, lam = f["tau"], f["lam"]
            m = (r[:, 3:] - jnp.cross(f["centroid"], r[:, :3])) @ f["tangent"]   # torque about the centroid line
        else:
            m = r[:, 5]
        owner = jax.ops.segment_sum(m, A["owner"], num_segments=nstrips + 1)
        return u, tau, lam, m, owner, jnp.sum(r, axis=0), _helix_of(f)

    def helix(x, q, A):
        """The rod of a state (`rod_frame`): dict(curvature (k_x, k_y) rad/m and shear (v_x, v_y) in
        the pins' section frame (gauge-dependent; zeros for the twist kinematics), bending_curvature
        rad/m and centreline_radius m (gauge-free))."""
        return _helix_of(rod_frame(full_vector(x, q, A), q, A))

    def element_tau_derivative(x, q, A):
        """dE_e/dtau of every element (N m): an independent route to the element moment.
        Helical: the derivative along (dK, dv) = (t, -t x pc), the torque about the centroid line."""
        z = full_vector(x, q, A)
        sc = jax.lax.stop_gradient(q.scales)
        out = jnp.zeros(A["cells"].shape[0], dtype=x.dtype)
        dNdX, dA = geometry(q, A)
        X3 = jnp.concatenate([q.X, jnp.zeros((nn, 1), q.X.dtype)], axis=1)
        tau0, lam0 = z[ndof - 2] / sc.ell, 1.0 + z[ndof - 1]
        kv0 = helical_globals(z, sc.ell)
        if helical:
            f = rod_frame(z, q, A)
            t, pc = f["tangent"], f["centroid"]
            dv = -jnp.cross(t, pc)
            tangent = (t[2], dv[2], jnp.stack([t[0], t[1], dv[0], dv[1]]))
        for g in present:
            ids = A[g]
            ze = element_vectors(z, A, g)

            def one(ze_, X3e_, dNdX_, dA_, g=g):
                x_e = X3e_ + sc.ell * ze_[:12].reshape(4, 3)
                if not helical:
                    return jax.grad(kernels[g], argnums=3)(x_e, dNdX_, dA_, tau0, lam0, q.material, sbar(ze_, g))
                f = lambda t, l, k: kernels[g](x_e, dNdX_, dA_, t, l, q.material, sbar(ze_, g), k)  # noqa: E731
                return jax.jvp(f, (tau0, lam0, kv0), tangent)[1]
            out = out.at[ids].set(jax.vmap(one)(ze, X3[A["cells"][ids]], dNdX[ids], dA[ids]))
        return out

    return dict(energy=jax.jit(energy), energy_with_floor=jax.jit(energy_with_floor),
                residual=jax.jit(residual),
                tangent_data=jax.jit(tangent_data),
                hessian_data=jax.jit(lambda x, q, A: tangent_data(x, q, A, "hessian")),
                residual_and_tangent=jax.jit(residual_and_tangent),
                linearised_residual=jax.jit(linearised_residual),
                observables=jax.jit(observables),
                helix=jax.jit(helix),
                observe=jax.jit(observe),
                element_tau_derivative=jax.jit(element_tau_derivative),
                full_vector=jax.jit(full_vector))
