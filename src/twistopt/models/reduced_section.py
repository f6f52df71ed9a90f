"""Kinematics and energy of one cross-section of a uniformly twisted, stretched prism.

Design (GEOMETRY.md "Reduced model for long actuators"): far from the ends
y(X, Y, Z) = Q(tau Z) p(X, Y) + lambda_z Z e_z, so with frame indifference the
energy per unit length is int_A W(F~) dA with

    F~ = [dp/dX, dp/dY, tau e_z x p + lambda_z e_z].

p is interpolated on bilinear quads (the hex8 element's section: 2x2 Gauss
points, the 2x2x2 rule with the Z direction integrated exactly).  Each kernel
is written for one element and vmapped; the two global unknowns (tau,
lambda_z) enter every element.  Gel elements integrate their energy density
pointwise; elastomer elements integrate the isochoric part pointwise and the
volumetric part on the element mean dilatation (no locking), as in 3-D.
The z-moment (an observable) comes from autodiff of the element energy with
respect to its Gauss-point F~; Newton's residual and tangent come from the
materials' closed-form stresses and tangents in one pass
(`element_residual_and_tangent`), tested against jax.grad / jax.hessian.

Units: X, p in m, tau in rad/m, energies per unit length in J/m, moments N m.
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import numpy as np
import jax
import jax.numpy as jnp

from twistopt.fem import quad4
from twistopt.tensor import cofactor3, det3, det3_hessian

#: Reference quad corners (counter-clockwise) [4, 2], 2x2 Gauss points and weights (`fem.quad4`).
QUAD_CORNERS = quad4.CORNERS
QUAD_GAUSS = quad4.GAUSS_POINTS
QUAD_WEIGHTS = quad4.GAUSS_WEIGHTS
_N_GAUSS = quad4.N_GAUSS                                                             # [q, a]
_DN_GAUSS = quad4.DN_GAUSS                                                           # [q, a, j]
_EZ = np.array([0.0, 0.0, 1.0])


class SectionEnergies(NamedTuple):
    """Static energy callables (per unit reference volume, Pa).

    gel(F [3,3], gel_state) ; elastomer_isochoric(F [3,3], mu) ; elastomer_volumetric(J, kappa);
    gel_stress_and_tangent, elastomer_isochoric_stress_and_tangent: optional closed forms of
    (d/dF, d^2/dF^2) of those two, (F, state) -> ([3,3], [3,3,3,3]) (None: jax.grad and
    jax.hessian of the energy).
    """
    gel: Callable
    elastomer_isochoric: Callable
    elastomer_volumetric: Callable
    gel_stress_and_tangent: Any = None
    elastomer_isochoric_stress_and_tangent: Any = None


class SectionMaterial(NamedTuple):
    """Dynamic material PyTree: gel state (materials.gel.GelState), mu_e, kappa_e in Pa; the
    gel's gradient regularisation (`regularisation_density`): penalty H [Pa] and gradient
    coefficient k_grad [Pa m^2] (used only by a regularised model)."""
    gel: Any
    mu_e: Any
    kappa_e: Any
    reg_penalty: Any = 0.0
    reg_gradient: Any = 0.0


def default_energies(mixing: str = "truncated") -> SectionEnergies:
    """The project's gel (`reference_energy`) and elastomer energies for a mixing law."""
    from twistopt.materials import elastomer, gel
    if mixing not in ("truncated", "exact"):
        raise ValueError(f"mixing must be 'truncated' or 'exact', got {mixing!r}")
    return SectionEnergies(lambda F, s: gel.reference_energy(F, s, mixing),
                           elastomer.isochoric_energy, elastomer.volumetric_energy,
                           lambda F, s: gel.reference_stress_and_tangent(F, s, mixing),
                           elastomer.isochoric_stress_and_tangent)


def quad_geometry(X, cells):
    """Shape gradients and quadrature weights of every quad.

    X [nnodes, 2] (m, JAX, differentiable); cells [ne, 4] (counter-clockwise).
    Returns dNdX [ne, 4q, 4a, 2] (1/m) and dA [ne, 4q] = w_q det J_q (m^2).
    """
    Xe = X[cells]                                                   # [e, a, 2]
    jac = jnp.einsum("qaj,eai->eqij", _DN_GAUSS, Xe)
    det = jac[..., 0, 0] * jac[..., 1, 1] - jac[..., 0, 1] * jac[..., 1, 0]
    inv = jnp.stack([jnp.stack([jac[..., 1, 1], -jac[..., 0, 1]], -1),
                     jnp.stack([-jac[..., 1, 0], jac[..., 0, 0]], -1)], -2) / det[..., None, None]
    dNdX = jnp.einsum("qaj,eqji->eqai", _DN_GAUSS, inv)
    return dNdX, det * QUAD_WEIGHTS


def quad_jacobians_numpy(X, cells) -> np.ndarray:
    """det J [ne, 8] at the 4 Gauss points and the 4 corners (numpy, set-up checks)."""
    X, cells = np.asarray(X, dtype=np.float64), np.asarray(cells)
    dN = quad4.shape_gradients(np.concatenate([QUAD_GAUSS, QUAD_CORNERS]))     # [8, 4, 2]
    jac = np.einsum("qaj,eai->eqij", dN, X[cells])
    return jac[..., 0, 0] * jac[..., 1, 1] - jac[..., 0, 1] * jac[..., 1, 0]


def gauss_kinematics(x_e, dNdX_e, tau, lam, kv=None):
    """F~ [4q, 3, 3] and p [4q, 3] at the Gauss points of one element.

    x_e [4, 3]: current positions p of the element's nodes (m);
    dNdX_e [4q, 4a, 2]; tau (rad/m); lam (axial stretch); kv: None (GEOMETRY.md's kinematics,
    twist about z) or the helical rod's (k_x, k_y [rad/m], v_x, v_y): F~'s third column is then
    K x p + v with K = (k_x, k_y, tau), v = (v_x, v_y, lam) (the helical kinematics, below).
    """
    # broadcast multiply-adds, not einsum: XLA runs these tiny contractions (4 terms) as fused
    # loops, while dot_generals under the element vmap cost a call each
    grad = sum(x_e[a][None, :, None] * dNdX_e[:, a, None, :] for a in range(4))     # [q, 3, 2]
    p = sum(jnp.asarray(_N_GAUSS)[:, a, None] * x_e[a][None, :] for a in range(4))  # [q, 3]
    third = tau * jnp.stack([-p[:, 1], p[:, 0], jnp.zeros_like(p[:, 0])], -1) + lam * _EZ
    if kv is not None:      # + (k_x e_x + k_y e_y) x p + v_x e_x + v_y e_y
        kx, ky, vx, vy = kv[0], kv[1], kv[2], kv[3]
        third = third + jnp.stack([ky * p[:, 2] + vx, -kx * p[:, 2] + vy, kx * p[:, 1] - ky * p[:, 0]], -1)
    return jnp.concatenate([grad, third[:, :, None]], axis=2), p


# The helical kinematics (model option): a free prismatic rod's uniform states are the helices
# y = R(Z) p + r(Z), R' = R K^, r' = R v, i.e. F~ = [p_X, p_Y, K x p + v].  GEOMETRY.md's
# kinematics is K = (0, 0, tau), v = (0, 0, lam); it is exact where the state keeps a rotational
# symmetry of the section (the bending moment and shear force then vanish by symmetry), and holds
# them as reactions where the state broke it (`element_resultants`).  The helical model adds
# (k_x, k_y, v_x, v_y) as unknowns, and with them three more rigid motions to fix: rotations of the
# section about x and y (p -> Q p, K -> Q K, v -> Q v) and in-plane translations (p -> p + c,
# v -> v - K x c), fixed by the centre node's pins.
# The model pins u_z of the nodes farthest along +x and +y (the tilts).


def pointwise_energy(Fq, dA, W, mat):
    """sum_q dA_q W(F_q, mat) (J/m). Fq [q, 3, 3], dA [q]."""
    return jnp.sum(dA * jax.vmap(W, in_axes=(0, None))(Fq, mat))


def mean_dilatation_energy(Fq, dA, W_iso, U, mu, kappa):
    """sum_q dA_q W_iso(F_q) + A_e U(theta_e), theta_e = (1/A_e) sum_q dA_q J_q (J/m)."""
    area = jnp.sum(dA)
    theta = jnp.sum(dA * det3(Fq)) / area
    return jnp.sum(dA * jax.vmap(W_iso, in_axes=(0, None))(Fq, mu)) + area * U(theta, kappa)


# ------------------------------------------------------------ gradient-regularised gel
# NUMERICS.md 2: past ~308 K the gel's mixing energy is non-convex, so where strips hold gel
# swollen the local model can split into swollen and collapsed regions whose size is set by
# the mesh.  The regularised gel adds a Cahn-Hilliard energy on the polymer fraction
# phi = 1 / (lam0^3 J) (J from the free-swollen reference), in micromorphic form: a nodal
# field phibar tied to phi by a penalty,
#     psi = H/2 (phi - phibar)^2 + k_grad/2 |grad_X phibar|^2     [Pa, per reference volume],
# with k_grad = NkT l^2 (l: the stated length) and H = beta NkT.  Homogeneous states
# (phibar = phi, no gradient) are unchanged; H above the gel's non-convexity in phi
# makes the local problem convex at fixed phibar, so no pattern finer than ~l / sqrt(beta)
# forms.  The unknown is sbar = lam0^3 phibar (1 in the reference state).


def regularisation_density(J, sbar, grad_sbar, mat):
    """psi(J, sbar, grad sbar) [Pa]: the penalty and gradient energies above in sbar = lam0^3 phibar
    (J: the reference Jacobian; grad_sbar [2] in 1/m)."""
    c = 1.0 / mat.gel.lam0 ** 6
    J_safe = jnp.where(J > 0.0, J, 1.0)
    return 0.5 * c * (mat.reg_penalty * (1.0 / J_safe - sbar) ** 2
                      + mat.reg_gradient * jnp.sum(grad_sbar ** 2))


def _penalty_derivatives(J, sbar, mat):
    """(g_J, g_JJ, g_Js, g_s, g_ss) of g(J, sbar) = H c/2 (1/J - sbar)^2, c = 1/lam0^6."""
    hc = mat.reg_penalty / mat.gel.lam0 ** 6
    J = jnp.where(J > 0.0, J, 1.0)
    d = 1.0 / J - sbar
    return -hc * d / J ** 2, hc * (1.0 / J ** 4 + 2.0 * d / J ** 3), hc / J ** 2, -hc * d, hc


def element_energy_of_F(energies: SectionEnergies, elastomer: bool):
    """(Fq [q,3,3], dA [q], mat: SectionMaterial, sbar_e [4] | None, dNdX_e) -> element energy
    per unit length (J/m); sbar_e: the regularised gel's nodal field (None: not regularised)."""
    if elastomer:
        return lambda Fq, dA, mat, sbar_e=None, dNdX_e=None: mean_dilatation_energy(
            Fq, dA, energies.elastomer_isochoric, energies.elastomer_volumetric,
            mat.mu_e, mat.kappa_e)

    def gel(Fq, dA, mat, sbar_e=None, dNdX_e=None):
        e = pointwise_energy(Fq, dA, energies.gel, mat.gel)
        if sbar_e is None:
            return e
        s_q = jnp.asarray(_N_GAUSS) @ sbar_e
        grad_q = jnp.einsum("a,qaj->qj", sbar_e, dNdX_e)
        psi = jax.vmap(regularisation_density, (0, 0, 0, None))(det3(Fq), s_q, grad_q, mat)
        return e + jnp.sum(dA * psi)
    return gel


def element_energy(energies: SectionEnergies, elastomer: bool):
    """(x_e [4,3], dNdX_e, dA_e, tau, lam, mat, sbar_e=None, kv=None) -> element energy per unit
    length (J/m); kv: the helical kinematics' (k_x, k_y, v_x, v_y) (`gauss_kinematics`)."""
    e_of_F = element_energy_of_F(energies, elastomer)

    def energy(x_e, dNdX_e, dA_e, tau, lam, mat, sbar_e=None, kv=None):
        Fq, _ = gauss_kinematics(x_e, dNdX_e, tau, lam, kv)
        return e_of_F(Fq, dA_e, mat, sbar_e, dNdX_e)
    return energy


def element_resultants(energies: SectionEnergies, elastomer: bool):
    """(x_e, dNdX_e, dA_e, tau, lam, mat, sbar_e=None, kv=None) -> [6]: the force (N) and the moment about
    the section centre (N m) of the element's section tractions t = P e_z, (sum_q t_q dA_q,
    sum_q p_q x t_q dA_q), where dE_e/dF_q = dA_q P_q is the first Piola stress at Gauss point q
    (including the mean-dilatation pressure and the regularisation's penalty stress) from autodiff.

    The z-moment int (y x P e_z) . e_z dA is the element's torque (the strip and core moments).  The in-plane
    components are what the kinematics of GEOMETRY.md (twist about z, no curvature) leaves as
    reactions: the bending moments M_x, M_y are dE/dk_x, dE/dk_y of a uniform curvature
    K = (k_x, k_y, tau) of the helical rod F~ = [p_X, p_Y, K x p + v] at K = (0, 0, tau), and the
    shear forces V_x, V_y are dE/dv_x, dE/dv_y.  A free rod in a uniform state has all of them
    zero; a state with the section's n-fold symmetry has them zero by symmetry, a state that broke
    it need not (tests).  Under the helical kinematics (kv) they are dE/dK, dE/dv there, so a
    helical equilibrium has them zero.
    """
    e_of_F = element_energy_of_F(energies, elastomer)

    def resultants(x_e, dNdX_e, dA_e, tau, lam, mat, sbar_e=None, kv=None):
        Fq, p = gauss_kinematics(x_e, dNdX_e, tau, lam, kv)
        t = jax.grad(e_of_F)(Fq, dA_e, mat, sbar_e, dNdX_e)[:, :, 2]     # [q, 3]: dA_q P_q e_z
        return jnp.concatenate([jnp.sum(t, axis=0), jnp.sum(jnp.cross(p, t), axis=0)])
    return resultants



def _cross_matrix(K):
    """[K]_x [3, 3]: (K x w)_i = [K]_x[i, k] w_k."""
    zero = jnp.zeros_like(K[0])
    return jnp.stack([jnp.stack([zero, -K[2], K[1]]), jnp.stack([K[2], zero, -K[0]]),
                      jnp.stack([-K[1], K[0], zero])])


#: (e_j x e_k)_i = eps_ijk as matrices [j][i, k]: d^2 F~_i2 / dK_j dp_k.
_EPS = np.array([[[0, 0, 0], [0, 0, -1], [0, 1, 0]],
                 [[0, 0, 1], [0, 0, 0], [-1, 0, 0]],
                 [[0, -1, 0], [1, 0, 0], [0, 0, 0]]], dtype=np.float64)


def kinematics_jacobian(x_e, dNdX_e, tau, kv=None):
    """B_q = dF~_q/dz [4q, 3, 3, 14] for z = (x_e [4,3] flattened, tau, lam), in closed form:
    dF~_iJ/dx_ak = delta_ik dN_a/dX_J (J < 2) and N_a [K]_x[i, k] (J = 2, K = (0, 0, tau));
    dF~_i2/dtau = (e_z x p)_i; dF~_22/dlam = 1.  With the helical kv: [4q, 3, 3, 18] for
    z = (x_e, tau, lam, k_x, k_y, v_x, v_y), K = (k_x, k_y, tau): dF~_i2/dk_j = (e_j x p)_i,
    dF~_i2/dv_j = delta_ij."""
    nq = dNdX_e.shape[0]
    eye = jnp.eye(3)
    K = jnp.stack([jnp.zeros_like(tau), jnp.zeros_like(tau), tau]) if kv is None else jnp.stack([kv[0], kv[1], tau])
    Bu = jnp.einsum("ik,qaJ->qiJak", eye, dNdX_e)                             # [q, 3, 2, 4, 3]
    Bz = jnp.einsum("ik,qa->qiak", _cross_matrix(K), jnp.asarray(_N_GAUSS))[:, :, None]
    Bu = jnp.concatenate([Bu, Bz], axis=2).reshape(nq, 3, 3, 12)
    p = jnp.asarray(_N_GAUSS) @ x_e
    cols = [jnp.einsum("ik,qk->qi", jnp.asarray(_EPS[2]), p), jnp.broadcast_to(_EZ, (nq, 3))]   # tau, lam
    if kv is not None:
        cols += [jnp.einsum("ik,qk->qi", jnp.asarray(_EPS[0]), p), jnp.einsum("ik,qk->qi", jnp.asarray(_EPS[1]), p),
                 jnp.broadcast_to(eye[0], (nq, 3)), jnp.broadcast_to(eye[1], (nq, 3))]
    Bg = jnp.zeros((nq, 3, 3, len(cols)), x_e.dtype).at[:, :, 2, :].set(jnp.stack(cols, axis=-1))
    return jnp.concatenate([Bu, Bg], axis=-1)


def element_residual_and_tangent(energies: SectionEnergies, elastomer: bool):
    """(x_e [4,3], dNdX_e, dA_e, tau, lam, mat, sbar_e=None, kv=None) -> (dE_e/dz [14], d2E_e/dz2 [14, 14])
    for z = (x_e, tau, lam) (with the helical kv: z = (x_e, tau, lam, k_x, k_y, v_x, v_y) [18]; with
    sbar_e: z continued by sbar_e [4]), from one evaluation of the Gauss-point stresses P_q and material
    tangents A_q (the energies' closed forms, else jax.grad / jax.hessian of the point energy):

        r = sum_q dA_q B_q^T P_q,    K = sum_q dA_q B_q^T A_q B_q + P_q : d2F~_q/dz2,

    B_q = `kinematics_jacobian`; F~ is bilinear in (K, p), so the geometric term only
    couples the curvatures with the displacements: d2F~_i2/dK_j dx_ak = N_a (e_j x e_k)_i.  Mean
    dilatation folds U'(theta) cof F and U'(theta) d2J/dF2 into P_q and A_q and adds
    A_e U''(theta) g g^T, g = d theta/dz.  Not a dense Hessian of the element energy; equal
    to jax.grad / jax.hessian of `element_energy` (tests).  The regularisation's penalty
    g(J, sbar) folds g_J cof F and g_JJ cof (x) cof + g_J d2J/dF2 into P_q and A_q; its sbar
    rows are sum_q dA_q [g_s N + k c grad N . grad sbar], [g_ss N N^T + k c grad N grad N^T]
    and the coupling g_Js (cof : B) N^T (k c = k_grad / lam0^6).
    """
    def point(W, closed):
        return closed if closed is not None else (lambda F, m: (jax.grad(W)(F, m), jax.hessian(W)(F, m)))

    def kernel(x_e, dNdX_e, dA_e, tau, lam, mat, sbar_e=None, kv=None):
        Fq, _ = gauss_kinematics(x_e, dNdX_e, tau, lam, kv)
        nq = Fq.shape[0]
        nz = 14 if kv is None else 18
        B = kinematics_jacobian(x_e, dNdX_e, tau, kv).reshape(nq, 9, nz)
        if elastomer:
            area = jnp.sum(dA_e)
            theta = jnp.sum(dA_e * det3(Fq)) / area
            dU = jax.grad(energies.elastomer_volumetric)(theta, mat.kappa_e)
            d2U = jax.grad(jax.grad(energies.elastomer_volumetric))(theta, mat.kappa_e)
            cof = cofactor3(Fq)
            P, A = jax.vmap(point(energies.elastomer_isochoric, energies.elastomer_isochoric_stress_and_tangent),
                            (0, None))(Fq, mat.mu_e)
            P, A = P + dU * cof, A + dU * det3_hessian(Fq)
        else:
            P, A = jax.vmap(point(energies.gel, energies.gel_stress_and_tangent), (0, None))(Fq, mat.gel)
            if sbar_e is not None:
                N = jnp.asarray(_N_GAUSS)
                gJ, gJJ, gJs, gs, gss = _penalty_derivatives(det3(Fq), N @ sbar_e, mat)
                cof = cofactor3(Fq)
                P = P + gJ[:, None, None] * cof
                A = (A + gJJ[:, None, None, None, None] * jnp.einsum("qij,qkl->qijkl", cof, cof)
                     + gJ[:, None, None, None, None] * det3_hessian(Fq))
        # The barriers materialise the point values and A B: without them XLA fuses the
        # material law into each of the unrolled multiply-adds below and recomputes it (as in
        # fem.kernels).  The contractions are unrolled for the same reason as gauss_kinematics'.
        P, A, B = jax.lax.optimization_barrier((P, A, B))
        Pw = P.reshape(nq, 9) * dA_e[:, None]
        r = sum(Pw[:, j, None] * B[:, j, :] for j in range(9)).sum(axis=0)
        Aw = A.reshape(nq, 9, 9) * dA_e[:, None, None]
        AB = jax.lax.optimization_barrier(sum(Aw[:, :, l, None] * B[:, None, l, :] for l in range(9)))
        K = sum(B[q, j, :, None] * AB[q, j, None, :] for q in range(nq) for j in range(9))
        Pz = Pw.reshape(nq, 3, 3)[:, :, 2]                                     # [q, i]
        # the curvatures' rows of the geometric term (tau: z index 12; k_x, k_y: 14, 15)
        for j, row in ((2, 12),) + (((0, 14), (1, 15)) if kv is not None else ()):
            WtP = sum(Pz[:, i, None] * jnp.asarray(_EPS[j])[i][None, :] for i in range(3))   # [q, k]
            g = sum(jnp.asarray(_N_GAUSS)[q][:, None] * WtP[q][None, :] for q in range(nq)).reshape(12)
            K = K.at[row, :12].add(g).at[:12, row].add(g)
        if elastomer:
            cw = cof.reshape(nq, 9) * dA_e[:, None]
            gth = sum(cw[:, j, None] * B[:, j, :] for j in range(9)).sum(axis=0) / area
            K = K + area * d2U * gth[:, None] * gth[None, :]
        if sbar_e is None or elastomer:
            return r, K
        kc = mat.reg_gradient / mat.gel.lam0 ** 6
        grad_s = jnp.einsum("a,qaj->qj", sbar_e, dNdX_e)
        r_s = (jnp.einsum("q,qa->a", dA_e * gs, N)
               + kc * jnp.einsum("q,qaj,qj->a", dA_e, dNdX_e, grad_s))
        K_ss = (jnp.einsum("q,qa,qb->ab", dA_e * gss, N, N)
                + kc * jnp.einsum("q,qaj,qbj->ab", dA_e, dNdX_e, dNdX_e))
        K_zs = jnp.einsum("q,qj,qjm,qb->mb", dA_e * gJs, cof.reshape(nq, 9), B, N)
        r = jnp.concatenate([r, r_s])
        K = jnp.block([[K, K_zs], [K_zs.T, K_ss]])
        return r, K
    return kernel
