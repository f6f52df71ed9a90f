"""Element kernels: energy, residual and tangent of one element group.

Design: kernels are written for one quadrature point (W(F, mat)) and lifted
over [ne, nq] with vmap.  The energy is the primary object (the residual as
jax.grad of it is the reference).  Newton's pass takes, per Gauss point, the
stress P = dW/dF and the material tangent A = d2W/dF2 from one call (the
group's closed form, else jax.grad / jax.hessian of the point energy) and
builds r_e[a i] = sum_q dV_q P_iJ dN_a/dX_J and
K_e[a i, b k] = sum_q dV_q dN_a/dX_J A_iJkL dN_b/dX_L (one side first) -- never
a dense Hessian of the element energy.  Mean dilatation adds
U''(theta) V_e g g^T and folds U'(theta) cof F and U'(theta) d2J/dF2 into P
and A, with g = d theta / d u_e.

A group whose material gives its tangent as `tensor.TangentTerms` (isotropic structure:
ii I(x)I + cc C(x)C + cf (C(x)F + F(x)C) + h d2J/dF2) never forms A: with n_a = dN_a/dX,
p_a = cof(F) n_a, f_a = F n_a and d2J/dF2 : n_a (x) n_b = (p_a (x) p_b - p_b (x) p_a) / J,

    K_e[a i, b k] = sum_q dV_q [ii delta_ik n_a.n_b + cc p_ai p_bk + cf (p_ai f_bk + f_ai p_bk)
                                + (h/J) eps_ikm (p_a x p_b)_m],

about half the multiply-adds of the general contraction and none of its [ne, nq, 81] array.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .groups import ElementGroup
from .hex8 import element_geometry
from .kinematics import cofactor3, det3, det3_hessian
from twistopt.tensor import LEVI_CIVITA, TangentTerms

_EYE = jnp.eye(3)


def _points(fn):
    """Lift fn(F, mat) from one point to [ne, nq] points (mat broadcast)."""
    return jax.vmap(jax.vmap(fn, (0, None)), (0, None))


def deformation_gradients(u, X, conn):
    """F at all Gauss points: u, X [nnodes, 3], conn [ne, 8] -> (F [ne, nq, 3, 3], dNdX, dV)."""
    dNdX, dV = element_geometry(X, conn)
    F = _EYE + jnp.einsum("eai,eqaJ->eqiJ", u[conn], dNdX)
    return F, dNdX, dV


def _mean_dilatation(F, dV):
    """theta_e = (1/V_e) sum_q dV_q J_q; returns (theta [ne], V_e [ne], J [ne, nq])."""
    J = det3(F)
    Ve = dV.sum(axis=1)
    return (dV * J).sum(axis=1) / Ve, Ve, J


def group_energy(group: ElementGroup, u, X, mat, conn):
    """Stored energy of one group (J): scalar."""
    F, _, dV = deformation_gradients(u, X, conn)
    e = jnp.sum(dV * _points(group.energy)(F, mat))
    if group.formulation == "mean_dilatation":
        theta, Ve, _ = _mean_dilatation(F, dV)
        e = e + jnp.sum(Ve * jax.vmap(group.volumetric, (0, None))(theta, mat))
    return e


def group_element_energies(group: ElementGroup, u, X, mat, conn):
    """Per-element stored energy [ne] (J), e.g. for post-processing."""
    F, _, dV = deformation_gradients(u, X, conn)
    e = jnp.sum(dV * _points(group.energy)(F, mat), axis=1)
    if group.formulation == "mean_dilatation":
        theta, Ve, _ = _mean_dilatation(F, dV)
        e = e + Ve * jax.vmap(group.volumetric, (0, None))(theta, mat)
    return e


def _contract(dNdX, dV, A):
    """K[e,a,i,b,k] = sum_q dV dN_aJ A_iJkL dN_bL for dNdX [ne,nq,8,3], A [ne,nq,3,3,3,3].

    One side first, t[e,q,a,i,k,L] = sum_J dV dN_aJ A_iJkL, then the other.
    Both contractions are unrolled into broadcast multiply-adds: XLA fuses
    them into loops that run ~3x faster on CPU than einsum's batched tiny
    dot_generals (measured in benchmarks/assembly_throughput.py).
    """
    # The barrier materialises the inputs: otherwise XLA fuses the (costly)
    # material tangent into every one of the unrolled loops and recomputes it.
    dNdX, dV, A = jax.lax.optimization_barrier((dNdX, dV, A))
    dw = dNdX * dV[..., None, None]
    t = sum(dw[:, :, :, None, None, None, J] * A[:, :, None, :, J, :, :] for J in range(3))
    nq = dNdX.shape[1]
    return sum(t[:, q, :, :, None, :, L] * dNdX[:, q, None, None, :, None, L]
               for q in range(nq) for L in range(3))


def _outer_sum(Lv, Rv):
    """sum_q Lv[e,q,:] (x) Rv[e,q,:] -> [e, m, m] for Lv, Rv [e, nq, m], unrolled over q
    (broadcast multiply-adds: XLA fuses them into one loop, as in `_contract`)."""
    return sum(Lv[:, q, :, None] * Rv[:, q, None, :] for q in range(Lv.shape[1]))


def _contract_terms(dNdX, dV, F, t: TangentTerms):
    """K[e,a,i,b,k] [ne, 24, 24] of a structured tangent (module docstring); dNdX [ne,nq,8,3],
    dV [ne,nq], F [ne,nq,3,3], t's coefficients [ne,nq].  Equal to `_contract` of
    `tensor.tangent_from_terms` (tests).

    The h term is written as (h/J) eps_ikm (p_a x p_b)_m (= (h/J)(p_ai p_bk - p_ak p_bi)): three
    [ne, 8, 8] sums and no transposed copy of a [ne, 24, 24] array.  J = 0 exactly (only in
    states whose energy is inf) drops the h term rather than dividing by zero.
    """
    ne, nq = dV.shape
    J = det3(F)
    hJ = jnp.where(J != 0.0, t.h / jnp.where(J != 0.0, J, 1.0), 0.0)
    p = jnp.einsum("eqiJ,eqaJ->eqai", cofactor3(F), dNdX)
    f = None if t.cf is None else jnp.einsum("eqiJ,eqaJ->eqai", F, dNdX)
    wf = None if t.cf is None else dV * t.cf
    # The barriers materialise first the point values, then the partial sums: without them
    # XLA fuses producers into consumers and recomputes them, e.g. the [ne, 8, 8] sums once
    # per (i, k) (level-3 gel group: 24-38 ms without, 11 ms with; /tmp/s19/proto2.py).
    dNdX, p, f, w0, wc, wh, wf = jax.lax.optimization_barrier((dNdX, p, f, dV * t.ii, dV * t.cc, dV * hJ, wf))
    P = p.reshape(ne, nq, 24)
    K = _outer_sum(wc[..., None] * P, P)
    if f is not None:
        Fv = f.reshape(ne, nq, 24)
        K = K + _outer_sum(wf[..., None] * P, Fv) + _outer_sum(wf[..., None] * Fv, P)
    nn = sum(w0[:, q, None, None] * dNdX[:, q, :, None, j] * dNdX[:, q, None, :, j]
             for q in range(nq) for j in range(3))
    cross = [sum(wh[:, q, None, None] * (p[:, q, :, None, (m + 1) % 3] * p[:, q, None, :, (m + 2) % 3]
                                         - p[:, q, :, None, (m + 2) % 3] * p[:, q, None, :, (m + 1) % 3])
                 for q in range(nq)) for m in range(3)]
    K, nn, cross = jax.lax.optimization_barrier((K, nn, cross))
    eps = jnp.asarray(LEVI_CIVITA)
    B = nn[:, :, None, :, None] * _EYE[None, None, :, None, :] + sum(
        cross[m][:, :, None, :, None] * eps[None, None, :, None, :, m] for m in range(3))
    return K + B.reshape(ne, 24, 24)


def _point_stress_and_tangent(group: ElementGroup):
    """(F, mat) -> (P, A) at one point: the group's closed form if it has one, else autodiff."""
    if group.stress_and_tangent is not None:
        return group.stress_and_tangent
    tangent = group.tangent or jax.hessian(group.energy)
    return lambda F, mat: (jax.grad(group.energy)(F, mat), tangent(F, mat))


def group_residuals_and_tangents(group: ElementGroup, u, X, mat, conn):
    """(element residuals [ne, 24] (N), element stiffness matrices [ne, 24, 24] (N/m)) from one
    evaluation of the Gauss-point stresses and tangents: r_e[a i] = sum_q dV_q P_iJ dN_a/dX_J
    (+ V_e U'(theta) g_ai under mean dilatation), local dof = 3*a + i.  Equal to jax.grad of
    `group_energy` and to `group_tangents` (tests)."""
    F, dNdX, dV = jax.lax.optimization_barrier(deformation_gradients(u, X, conn))
    structured = group.stress_and_tangent_terms is not None
    P, A = _points(group.stress_and_tangent_terms if structured else _point_stress_and_tangent(group))(F, mat)
    g = None
    if group.formulation == "mean_dilatation":
        theta, Ve, _ = _mean_dilatation(F, dV)
        dU = jax.vmap(jax.grad(group.volumetric), (0, None))(theta, mat)
        d2U = jax.vmap(jax.grad(jax.grad(group.volumetric)), (0, None))(theta, mat)
        dJ = cofactor3(F)
        if structured:   # U'(theta) d2J/dF2 joins the h term
            A = A._replace(h=A.h + dU[:, None])
        else:
            A = A + dU[:, None, None, None, None, None] * det3_hessian(F)
        P = P + dU[:, None, None, None] * dJ
        g = jnp.einsum("eqaJ,eqiJ->eai", dNdX * dV[..., None, None], dJ) / Ve[:, None, None]
    ne = F.shape[0]
    r = jnp.einsum("eqaJ,eqiJ->eai", dNdX * dV[..., None, None], P).reshape(ne, 24)
    K = _contract_terms(dNdX, dV, F, A) if structured else _contract(dNdX, dV, A).reshape(ne, 24, 24)
    if g is not None:
        g = g.reshape(ne, 24)
        K = K + (Ve * d2U)[:, None, None] * g[:, :, None] * g[:, None, :]
    return r, K


def group_tangents(group: ElementGroup, u, X, mat, conn):
    """Element stiffness matrices [ne, 24, 24] (N/m), local dof = 3*a + i
    (`group_residuals_and_tangents`' K; XLA drops the unused residual)."""
    return group_residuals_and_tangents(group, u, X, mat, conn)[1]
