"""Closed-form 3x3 determinant, cofactor and inverse (batched over leading axes).

Why: jnp.linalg.det/inv go through an LU factorisation, which on CPU is
~25x slower for 3x3 blocks and makes the autodiff Hessian of an energy
slow.  These polynomials are exact, differentiable to any order, and vmap
cleanly.  Energy callables should use `det3` for J = det F. (Layer 0: materials and fem both use it.)
"""
from __future__ import annotations

from typing import Any, NamedTuple, Optional

import jax.numpy as jnp


def det3(F):
    """det of [..., 3, 3] -> [...]."""
    return (F[..., 0, 0] * (F[..., 1, 1] * F[..., 2, 2] - F[..., 1, 2] * F[..., 2, 1])
            - F[..., 0, 1] * (F[..., 1, 0] * F[..., 2, 2] - F[..., 1, 2] * F[..., 2, 0])
            + F[..., 0, 2] * (F[..., 1, 0] * F[..., 2, 1] - F[..., 1, 1] * F[..., 2, 0]))


def cofactor3(F):
    """Cofactor matrix cof F = det(F) F^{-T} of [..., 3, 3] (also d det / dF)."""
    c = [[F[..., (i + 1) % 3, (j + 1) % 3] * F[..., (i + 2) % 3, (j + 2) % 3]
          - F[..., (i + 1) % 3, (j + 2) % 3] * F[..., (i + 2) % 3, (j + 1) % 3]
          for j in range(3)] for i in range(3)]
    return jnp.stack([jnp.stack(row, axis=-1) for row in c], axis=-2)


def inv3(F):
    """Inverse of [..., 3, 3] (no singularity check: callers validate the mesh)."""
    return jnp.swapaxes(cofactor3(F), -1, -2) / det3(F)[..., None, None]


def _levi_civita():
    import numpy as np
    e = np.zeros((3, 3, 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        e[i, j, k], e[i, k, j] = 1.0, -1.0
    return e


#: The permutation symbol eps_ijk [3, 3, 3] (numpy; shared with fem.kernels' h-term contraction).
LEVI_CIVITA = _levi_civita()


def det3_hessian(F):
    """d^2 det F / dF_iJ dF_kL = eps_ikm eps_JLN F_mN of [..., 3, 3] -> [..., 3, 3, 3, 3]."""
    e = jnp.asarray(LEVI_CIVITA)
    return jnp.einsum("ikm,JLN,...mN->...iJkL", e, e, F)


class TangentTerms(NamedTuple):
    """Scalar coefficients of a point tangent with the structure of isotropic hyperelasticity,

        d^2W/dF^2 = ii I(x)I + cc C(x)C + cf (C(x)F + F(x)C) + h d^2J/dF^2,   C = cof F,

    ((X(x)Y)_iJkL = X_iJ Y_kL, (I(x)I)_iJkL = delta_ik delta_JL).  cf = None: that term is
    absent (a static fact, so the FE contraction skips it)."""
    ii: Any
    cc: Any
    h: Any
    cf: Optional[Any] = None


def tangent_from_terms(F, t: TangentTerms):
    """The [3, 3, 3, 3] tangent that TangentTerms t describe at F [3, 3]."""
    C = cofactor3(F)
    eye = jnp.eye(3)
    outer = lambda X, Y: jnp.einsum("iJ,kL->iJkL", X, Y)  # noqa: E731
    A = t.ii * jnp.einsum("ik,JL->iJkL", eye, eye) + t.cc * outer(C, C) + t.h * det3_hessian(F)
    if t.cf is not None:
        A = A + t.cf * (outer(C, F) + outer(F, C))
    return A
