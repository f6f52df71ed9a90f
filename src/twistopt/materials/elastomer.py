"""Nearly incompressible neo-Hookean elastomer of MODEL.md ("Elastomer").

Design:
- W = W_iso(F) + U(J): the isochoric part mu/2 (J^(-2/3) I1 - 3) is the paper's incompressible
  neo-Hookean energy (Eq. 7 with J = 1); U(J) = kappa/2 (ln J)^2 is a bulk penalty, convex
  near J = 1 with U(1) = U'(1) = 0, and it blows up at J -> 0+ so compression never inverts
  an element.
- The two parts are separate pure point kernels: the FE core evaluates W_iso at Gauss points
  and U on the element mean dilatation (mean dilatation / F-bar), so no locking.
- Inadmissible states (J <= 0) give +inf with a zero, never NaN, gradient (safe double where,
  as in `gel.dry_energy`).
- Units: F dimensionless, mu and kappa in Pa, energies per reference volume in Pa. The
  elastomer is stress free in the gel's free-swollen reference configuration (F = I there).
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from twistopt.tensor import TangentTerms, cofactor3, det3, tangent_from_terms

default_bulk_ratio = 1.0e3  # kappa / mu; MODEL.md asks for >= 1e3


def _safe_jacobian(J):
    ok = J > 0.0
    return ok, jnp.where(ok, J, 1.0)


def isochoric_energy(F, mu):
    """mu/2 (J^(-2/3) I1 - 3) [Pa]; F (3, 3). +inf for det F <= 0."""
    F = jnp.asarray(F, dtype=float)
    ok, J = _safe_jacobian(det3(F))
    W = 0.5 * mu * (jnp.exp(-2.0 / 3.0 * jnp.log(J)) * jnp.sum(F * F) - 3.0)
    return jnp.where(ok, W, jnp.inf)


def isochoric_stress_and_tangent_terms(F, mu):
    """(P, TangentTerms): dW_iso/dF [Pa] (3, 3) of `isochoric_energy` and its tangent as
    `tensor.TangentTerms` [Pa]. With W = mu/2 (a(J) I1 - 3), a = J^(-2/3), C = cof F:
        P = mu/2 (a' I1 C + 2 a F),
        A = mu/2 [a'' I1 C(x)C + a' I1 d2J/dF2 + 2 a' (C(x)F + F(x)C) + 2 a I(x)I],
    so ii = mu a, cc = mu/2 a'' I1, h = mu/2 a' I1, cf = mu a'.  All 0 for det F <= 0."""
    F = jnp.asarray(F, dtype=float)
    ok, J = _safe_jacobian(det3(F))
    a = jnp.exp(-2.0 / 3.0 * jnp.log(J))
    da, d2a = -2.0 / 3.0 * a / J, 10.0 / 9.0 * a / J ** 2
    I1 = jnp.sum(F * F)
    P = 0.5 * mu * (da * I1 * cofactor3(F) + 2.0 * a * F)
    mask = lambda x: jnp.where(ok, x, 0.0)  # noqa: E731
    return mask(P), TangentTerms(ii=mask(mu * a), cc=mask(0.5 * mu * d2a * I1),
                                 h=mask(0.5 * mu * da * I1), cf=mask(mu * da))


def isochoric_stress_and_tangent(F, mu):
    """(P, A): `isochoric_stress_and_tangent_terms` with the tangent written out as the
    (3, 3, 3, 3) array d^2 W_iso / dF^2 [Pa] (equal to jax.grad / jax.hessian, tests)."""
    F = jnp.asarray(F, dtype=float)
    P, t = isochoric_stress_and_tangent_terms(F, mu)
    return P, tangent_from_terms(F, t)


def isochoric_tangent(F, mu):
    """d^2 W_iso / dF^2 [Pa] (3, 3, 3, 3) of `isochoric_energy` (`isochoric_stress_and_tangent`'s A)."""
    return isochoric_stress_and_tangent(F, mu)[1]


def volumetric_energy(J, kappa):
    """kappa/2 (ln J)^2 [Pa]; J scalar or array. +inf for J <= 0."""
    J = jnp.asarray(J, dtype=float)
    ok, J_safe = _safe_jacobian(J)
    return jnp.where(ok, 0.5 * kappa * jnp.log(J_safe) ** 2, jnp.inf)


def energy(F, mu, kappa):
    """W_iso(F) + U(det F) [Pa], the pointwise (locking-prone) total; F (3, 3)."""
    F = jnp.asarray(F, dtype=float)
    return isochoric_energy(F, mu) + volumetric_energy(det3(F), kappa)


def cauchy_stress(F, mu, kappa):
    """sigma = (1/J) dW/dF F^T [Pa], (3, 3), by autodiff of `energy`."""
    F = jnp.asarray(F, dtype=float)
    return jax.grad(energy)(F, mu, kappa) @ F.T / det3(F)


class ElastomerParams(NamedTuple):
    """mu: shear modulus [Pa]; kappa: bulk modulus of the penalty [Pa]. A JAX PyTree."""

    mu: float
    kappa: float


def make_elastomer_params(mu: float, bulk_ratio: float = default_bulk_ratio) -> ElastomerParams:
    """Validated ElastomerParams: mu > 0 Pa, bulk_ratio = kappa/mu >= 1e3 (ValueError)."""
    mu = float(mu)
    bulk_ratio = float(bulk_ratio)
    if not (mu > 0.0 and mu < float("inf")):
        raise ValueError(f"mu = {mu!r} Pa is out of range; allowed: (0, inf) Pa")
    if not (bulk_ratio >= default_bulk_ratio and bulk_ratio < float("inf")):
        raise ValueError(f"bulk_ratio = {bulk_ratio!r} is out of range; allowed: "
                         f"[{default_bulk_ratio:g}, inf) (kappa/mu)")
    return ElastomerParams(mu=mu, kappa=bulk_ratio * mu)
