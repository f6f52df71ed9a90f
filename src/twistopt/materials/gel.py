"""PNIPAM gel free energy of MODEL.md: network + Flory-Huggins mixing + Donnan ions.

Design:
- Every function is a pure point kernel: scalars (or broadcastable arrays) J, T, pH, or one
  3x3 deformation gradient F. Parameters travel as a `GelParams` PyTree of float scalars, so
  they are dynamic values (differentiable, never recompile); `mixing` is a static string.
- The Donnan ratio r(J) is the root of one scalar equation, solved by Newton on u = ln r
  from an upper bound (the residual is convex and increasing in u, so the iterates fall
  monotonically onto the root; a fixed, unrolled number of steps). Its derivatives come from the implicit function theorem in
  a `jax.custom_jvp` whose rule calls the custom-JVP'd root again, so every order of
  derivative is implicit; the iterations are never differentiated.
- The ionic energy (kT/v) G(J) has its own custom JVP built on the envelope theorem
  (dG/dr = 0 at the root): dG/dJ = -v Pi_ion / kT, and the parameter derivatives are the
  partials at fixed r.
- `dry_energy` is +inf for inadmissible states (J <= 1 with exact mixing, J <= 0 always) and
  its gradient there is exactly 0, never NaN: the kernels are evaluated at a safe J (the
  "double where" of jax-md's safe masks). The FE line search rejects any step whose energy
  is not finite.
- Units: SI (m, Pa, K); bath concentrations in mol/L, turned into number densities by
  x 1000 x AVOGADRO before they meet v.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from twistopt.tensor import TangentTerms, cofactor3, det3, tangent_from_terms
import numpy as np

BOLTZMANN = 1.380649e-23  # J/K
AVOGADRO = 6.02214076e23  # 1/mol
LITRES_PER_M3 = 1.0e3  # mol/L -> mol/m^3
MIXING_FORMS = ("exact", "truncated")
_LN10 = math.log(10.0)


# ----------------------------------------------------------------------------- parameters
class GelParams(NamedTuple):
    """Gel constants (MODEL.md defaults). A JAX PyTree of float scalars.

    Nv: N v, chains per dry volume times the water-molecule volume [-].
    v: volume of one water molecule [m^3].
    A0, B0, A1, B1: chi = (A0 + B0 T) + (A1 + B1 T) phi, B in [1/K] (Afroze et al. 2000).
    f: v x acid groups per dry volume [-]. pKa: acid dissociation constant [-].
    c_salt: bath salt concentration [mol/L].
    """

    Nv: float = 0.01
    v: float = 1e-28
    A0: float = -12.947
    B0: float = 0.04496
    A1: float = 17.92
    B1: float = -0.0569
    f: float = 0.05
    pKa: float = 4.3
    c_salt: float = 1e-3

    def validate(self) -> "GelParams":
        """Raise ValueError for non-physical values; return self. Traced values are skipped."""
        for name, (lo, hi, lo_open, hi_open) in _PARAM_RANGES.items():
            _check_range(name, getattr(self, name), lo, hi, lo_open, hi_open)
        return self


# name -> (low, high, low bound open, high bound open)
_PARAM_RANGES = {
    "Nv": (0.0, math.inf, True, True),
    "v": (0.0, math.inf, True, True),
    "A0": (-math.inf, math.inf, True, True),
    "B0": (-math.inf, math.inf, True, True),
    "A1": (-math.inf, math.inf, True, True),
    "B1": (-math.inf, math.inf, True, True),
    "f": (0.0, 1.0, False, False),
    "pKa": (0.0, 14.0, False, False),
    "c_salt": (0.0, math.inf, True, True),
}


def make_gel_params(**kw) -> GelParams:
    """GelParams with MODEL.md defaults overridden by `kw`, validated (ValueError if bad)."""
    unknown = sorted(set(kw) - set(GelParams._fields))
    if unknown:
        raise ValueError(f"unknown gel parameter(s) {unknown}; allowed: {list(GelParams._fields)}")
    return GelParams(**{k: float(v) for k, v in kw.items()}).validate()


def _is_traced(x) -> bool:
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(x))


def _check_range(name, value, lo, hi, lo_open=False, hi_open=False, unit=""):
    """ValueError naming `name`, the value and the allowed range, unless all values fit."""
    if _is_traced(value):
        return
    a = np.asarray(value, dtype=float)
    ok = np.isfinite(a)
    ok &= (a > lo) if lo_open else (a >= lo)
    ok &= (a < hi) if hi_open else (a <= hi)
    if not np.all(ok):
        bad = a[~ok].ravel()[0] if a.ndim else float(a)
        rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        raise ValueError(f"{name} = {bad!r}{unit} is out of range; allowed: {rng}{unit}")


def check_temperature(T, name: str = "T") -> None:
    """ValueError unless every (concrete) temperature is finite and > 0 K."""
    _check_range(name, T, 0.0, math.inf, True, True, " K")


def check_ph(pH, name: str = "pH") -> None:
    """ValueError unless every (concrete) pH is in [0, 14]."""
    _check_range(name, pH, 0.0, 14.0)


def check_mixing(mixing) -> str:
    """The mixing form, or ValueError if it is not one of MIXING_FORMS."""
    if not isinstance(mixing, str) or mixing not in MIXING_FORMS:
        raise ValueError(f"mixing = {mixing!r} is not allowed; allowed: {list(MIXING_FORMS)}")
    return mixing


# ----------------------------------------------------------------------------- mixing
def chi(T, phi, p: GelParams):
    """Flory-Huggins chi(T, phi) = (A0 + B0 T) + (A1 + B1 T) phi [-]."""
    return (p.A0 + p.B0 * T) + (p.A1 + p.B1 * T) * phi


def mixing_energy(J, T, p: GelParams, mixing: str):
    """W_mix per dry volume [Pa]. Raw formula: needs J > 1 (exact) or J > 0 (truncated)."""
    check_mixing(mixing)
    kT_v = BOLTZMANN * T / p.v
    phi = 1.0 / J
    c = chi(T, phi, p)
    if mixing == "exact":
        # (J-1) ln(1 - 1/J) with log1p: accurate for large J, where 1/J is small
        bracket = (J - 1.0) * jnp.log1p(-phi) + c * (J - 1.0) * phi
    else:  # [paper, Eq. 3]: ln(1 - 1/J) -> -(1/J + 1/(2J^2) + 1/(3J^3))
        bracket = (J - 1.0) * (c * phi - phi - 0.5 * phi**2 - phi**3 / 3.0)
    return kT_v * bracket


def mixing_chemical_potential(phi, T, p: GelParams, mixing: str):
    """mu_mix = (v/kT) dW_mix/dJ as a function of phi = 1/J [-] (MODEL.md closed forms)."""
    check_mixing(mixing)
    c0 = p.A0 + p.B0 * T
    c1 = p.A1 + p.B1 * T
    if mixing == "exact":
        return jnp.log1p(-phi) + phi + (c0 - c1) * phi**2 + 2.0 * c1 * phi**3
    return (c0 - c1 - 0.5) * phi**2 + (2.0 * c1 - 1.0 / 3.0) * phi**3 - phi**4


# ----------------------------------------------------------------------------- Donnan
def _bath(pH, c_salt, v):
    """q = v x bath co-ion number density c0 = v (c_salt + c_H0) [-]."""
    c_h0 = jnp.exp(-_LN10 * pH)
    q = (c_salt + c_h0) * LITRES_PER_M3 * AVOGADRO * v
    return q


def _donnan_residual(u, J, f, pKa, c_salt, pH, v):
    """v x [c0 (r - 1/r)(1 + r s) - (f/(vJ))] with r = e^u, s = c_H0/Ka. Convex, rising in u."""
    q = _bath(pH, c_salt, v)
    s = jnp.exp(_LN10 * (pKa - pH))
    # r - 1/r = 2 sinh u and (r - 1/r) r s = s (r^2 - 1): no cancellation near r = 1
    return 2.0 * q * jnp.sinh(u) + q * s * jnp.expm1(2.0 * u) - f / J


# Newton steps, a fixed count (fori_loop). The start is within ln 2 of
# the root and the iteration contracts like e -> e - (1 - exp(-k e))/k, k in (0, 2]:
# 0.69 -> 0.3 -> 0.08 -> 6e-3 -> 4e-5 -> 1e-9 -> 1e-18, so 10 steps leave a wide margin.
_DONNAN_NEWTON_STEPS = 10


@jax.custom_jvp
def _donnan_log_ratio(J, f, pKa, c_salt, pH, v):
    """u = ln r >= 0, the Donnan root; all arguments broadcast, floats."""
    J, f, pKa, c_salt, pH, v = jnp.broadcast_arrays(J, f, pKa, c_salt, pH, v)
    q = _bath(pH, c_salt, v)
    s = jnp.exp(_LN10 * (pKa - pH))
    # Each term of the residual alone bounds the root from above (both are >= 0 for u >= 0);
    # the smaller bound lies within ln 2 of the root.
    u = jnp.minimum(jnp.arcsinh(f / (2.0 * q * J)), 0.5 * jnp.log1p(f / (q * s * J)))
    def newton(_, u):
        h = _donnan_residual(u, J, f, pKa, c_salt, pH, v)
        dh = 2.0 * q * jnp.cosh(u) + 2.0 * q * s * jnp.exp(2.0 * u)
        return jnp.maximum(u - h / dh, 0.0)  # r >= 1; convexity keeps the iterates >= root

    return jax.lax.fori_loop(0, _DONNAN_NEWTON_STEPS, newton, u)


@_donnan_log_ratio.defjvp
def _donnan_log_ratio_jvp(primals, tangents):
    # Implicit function theorem on h(u, theta) = 0. `u` comes from the custom-JVP'd function
    # itself so that differentiating this rule again is implicit too (Hessians).
    u = _donnan_log_ratio(*primals)
    _, dh_du = jax.jvp(lambda w: _donnan_residual(w, *primals), (u,), (jnp.ones_like(u),))
    _, dh = jax.jvp(lambda *a: _donnan_residual(u, *a), primals, tangents)
    return u, -dh / dh_du


def _as_float(*xs):
    return tuple(jnp.asarray(x, dtype=float) for x in xs)


def donnan_log_ratio(J, pH, p: GelParams):
    """ln r of the Donnan ratio r >= 1 [-]; J > 0 from the dry state, pH in [0, 14]."""
    J, pH, f, pKa, c_salt, v = _as_float(J, pH, p.f, p.pKa, p.c_salt, p.v)
    return _donnan_log_ratio(J, f, pKa, c_salt, pH, v)


def donnan_ratio(J, pH, p: GelParams):
    """Donnan ratio r >= 1: c0 (r - 1/r) = (f/(vJ)) Ka/(Ka + r c_H0). Differentiable."""
    return jnp.exp(donnan_log_ratio(J, pH, p))


def reduced_ionic_pressure(J, pH, p: GelParams):
    """v Pi_ion / kT = v c0 (r + 1/r - 2) [-] (independent of T)."""
    u = donnan_log_ratio(J, pH, p)
    q = _bath(jnp.asarray(pH, dtype=float), p.c_salt, p.v)
    return q * 4.0 * jnp.sinh(0.5 * u) ** 2  # r + 1/r - 2 without cancellation near r = 1


def ionic_pressure(J, T, pH, p: GelParams):
    """Ideal Donnan pressure Pi_ion = k T c0 (r + 1/r - 2) [Pa]."""
    return BOLTZMANN * T / p.v * reduced_ionic_pressure(J, pH, p)


def _ionic_G_at(u, J, f, pKa, c_salt, pH, v):
    """G at a given u = ln r (not necessarily the root) [-]."""
    q = _bath(pH, c_salt, v)
    ln_s = _LN10 * (pKa - pH)
    # 1 - alpha = r s / (1 + r s): ln(1 - alpha) = -softplus(-(u + ln s)), stable at any pH
    ln_1m_alpha = -jnp.logaddexp(0.0, -(u + ln_s))
    # -J v (c_H + c_+ + c_-) + (J - 1) v (c_H0 + c_+0 + c_-0) = -J q (r + 1/r - 2) - 2 q
    return f * ln_1m_alpha - J * q * 4.0 * jnp.sinh(0.5 * u) ** 2 - 2.0 * q


@jax.custom_jvp
def _ionic_G(J, f, pKa, c_salt, pH, v):
    return _ionic_G_at(_donnan_log_ratio(J, f, pKa, c_salt, pH, v), J, f, pKa, c_salt, pH, v)


@_ionic_G.defjvp
def _ionic_G_jvp(primals, tangents):
    # Envelope theorem: dG/du = 0 at the Donnan root, so dG = (partial at fixed u). For J this
    # is MODEL.md's identity dG/dJ = -v Pi_ion/kT, written out; the others are autodiff
    # partials at fixed u. u is the custom-JVP'd root, so this rule differentiates again.
    J, f, pKa, c_salt, pH, v = primals
    dJ, *dtheta = tangents
    u = _donnan_log_ratio(*primals)
    G = _ionic_G_at(u, *primals)
    dG_dJ = -_bath(pH, c_salt, v) * 4.0 * jnp.sinh(0.5 * u) ** 2
    _, dG_theta = jax.jvp(lambda *th: _ionic_G_at(u, J, *th), tuple(primals[1:]), tuple(dtheta))
    return G, dG_dJ * dJ + dG_theta


def ionic_energy(J, T, pH, p: GelParams):
    """W_ion = (kT/v) G(J) per dry volume [Pa]; d/dJ = -Pi_ion. Needs J > 0."""
    J, pH, f, pKa, c_salt, v = _as_float(J, pH, p.f, p.pKa, p.c_salt, p.v)
    J, f, pKa, c_salt, pH, v = jnp.broadcast_arrays(J, f, pKa, c_salt, pH, v)
    return BOLTZMANN * T / p.v * _ionic_G(J, f, pKa, c_salt, pH, v)


# ----------------------------------------------------------------------------- energy
def admissible_jacobian_bound(mixing: str) -> float:
    """J must exceed this: 1 for exact mixing (ln(1 - 1/J)), 0 for truncated (ln J)."""
    return 1.0 if check_mixing(mixing) == "exact" else 0.0


def dry_energy(F, T, pH, p: GelParams, mixing: str):
    """W = W_el + W_mix + W_ion per unit DRY volume [Pa]; F (3, 3) from the dry state.

    Returns +inf where J <= 1 (exact) or J <= 0 (truncated); the gradient there is 0.
    """
    J_min = admissible_jacobian_bound(mixing)
    F = jnp.asarray(F, dtype=float)
    J = det3(F)
    ok = J > J_min
    J_safe = jnp.where(ok, J, J_min + 1.0)  # kernels never see an inadmissible J
    NkT = p.Nv * BOLTZMANN * T / p.v
    I1 = jnp.sum(F * F)
    W = 0.5 * NkT * (I1 - 3.0 - 2.0 * jnp.log(J_safe))
    W = W + mixing_energy(J_safe, T, p, mixing) + ionic_energy(J_safe, T, pH, p)
    return jnp.where(ok, W, jnp.inf)


class GelState(NamedTuple):
    """Dynamic state of a gel point: current T [K], pH, reference stretch lam0 (dry ->
    reference, from `swelling.reference_stretch` at T0 = 290 K) and the GelParams."""

    T: float
    pH: float
    lam0: float
    params: GelParams


def reference_energy(Fp, state: GelState, mixing: str):
    """W(lam0 Fp) / lam0^3: energy per unit REFERENCE volume [Pa]; Fp (3, 3) from the
    free-swollen reference. This is what the FE core integrates."""
    lam0 = state.lam0
    return dry_energy(lam0 * jnp.asarray(Fp, dtype=float), state.T, state.pH,
                      state.params, mixing) / lam0**3


def _volumetric_energy(J, T, pH, p: GelParams, mixing: str):
    """h(J) = -NkT ln J + W_mix(J) + W_ion(J) per dry volume [Pa]: the part of W that depends
    on J alone (W = NkT/2 (|F|^2 - 3) + h(J))."""
    NkT = p.Nv * BOLTZMANN * T / p.v
    return -NkT * jnp.log(J) + mixing_energy(J, T, p, mixing) + ionic_energy(J, T, pH, p)


def _volumetric_derivatives(J, T, pH, p: GelParams, mixing: str):
    """(h'(J), h''(J)) of `_volumetric_energy` [Pa] from ONE Donnan root.

    The ionic part in closed form: G' = -v Pi_ion/kT = -q (r + 1/r - 2) (envelope theorem)
    and G'' = -2 q sinh(u) du/dJ with du/dJ = -(f/J^2) / (dh_D/du) from the Donnan residual
    h_D(u, J) = 0 (implicit function theorem); network and mixing parts by autodiff (no
    root in them).  Autodiff of h itself would solve the root once per derivative order
    and per custom-JVP rule (several solves per point: see benchmarks/gel_tangent.py).
    """
    J, pH, f, pKa, c_salt, v = _as_float(J, pH, p.f, p.pKa, p.c_salt, p.v)
    NkT = p.Nv * BOLTZMANN * T / p.v
    kT_v = BOLTZMANN * T / p.v
    q = _bath(pH, c_salt, v)
    s = jnp.exp(_LN10 * (pKa - pH))
    u = donnan_log_ratio(J, pH, p)
    du_dJ = -(f / J**2) / (2.0 * q * jnp.cosh(u) + 2.0 * q * s * jnp.exp(2.0 * u))
    dG = -q * 4.0 * jnp.sinh(0.5 * u) ** 2
    d2G = -2.0 * q * jnp.sinh(u) * du_dJ
    mix = lambda j: mixing_energy(j, T, p, mixing)  # noqa: E731
    dh = -NkT / J + jax.grad(mix)(J) + kT_v * dG
    d2h = NkT / J**2 + jax.grad(jax.grad(mix))(J) + kT_v * d2G
    return dh, d2h


def reference_stress_and_tangent_terms(Fp, state: GelState, mixing: str):
    """(P, TangentTerms): the first Piola stress dW_ref/dFp [Pa] (3, 3) of `reference_energy`
    and its tangent d^2W_ref/dFp^2 as `tensor.TangentTerms` [Pa], from the structure
    W = NkT/2 |F|^2 + h(J) (F = lam0 Fp):

        dW/dF = NkT F + h'(J) cof F,
        d^2W/dF^2 = NkT I (x) I + h''(J) cof F (x) cof F + h'(J) d^2J/dF^2,

    with h', h'' from one Donnan root (`_volumetric_derivatives`).  In Fp (cof F = lam0^2
    cof Fp, d^2J/dF^2 linear in F): P = dW/dF / lam0^2, ii = NkT / lam0, cc = h'' lam0^3,
    h = h', no cf term.  All zero where J is inadmissible (W = inf, whose gradient is 0 too).
    """
    lam0, p, T = state.lam0, state.params, state.T
    F = lam0 * jnp.asarray(Fp, dtype=float)
    J = det3(F)
    ok = J > admissible_jacobian_bound(mixing)
    J_safe = jnp.where(ok, J, admissible_jacobian_bound(mixing) + 1.0)
    dh, d2h = _volumetric_derivatives(J_safe, T, state.pH, p, mixing)
    NkT = p.Nv * BOLTZMANN * T / p.v
    P = (NkT * F + dh * cofactor3(F)) / lam0**2
    mask = lambda x: jnp.where(ok, x, 0.0)  # noqa: E731
    return mask(P), TangentTerms(ii=mask(NkT / lam0), cc=mask(d2h * lam0**3), h=mask(dh))


def reference_stress_and_tangent(Fp, state: GelState, mixing: str):
    """(P, A): `reference_stress_and_tangent_terms` with the tangent written out as the
    (3, 3, 3, 3) array d^2W_ref/dFp^2 [Pa].  Equal to jax.grad / jax.hessian of
    `reference_energy` (tests)."""
    Fp = jnp.asarray(Fp, dtype=float)
    P, t = reference_stress_and_tangent_terms(Fp, state, mixing)
    return P, tangent_from_terms(Fp, t)


def reference_tangent(Fp, state: GelState, mixing: str):
    """d^2 W_ref / dFp^2 [Pa] (3, 3, 3, 3) of `reference_energy`
    (`reference_stress_and_tangent`'s A)."""
    return reference_stress_and_tangent(Fp, state, mixing)[1]


def first_piola(Fp, state: GelState, mixing: str):
    """First Piola stress w.r.t. the reference [Pa], (3, 3), by autodiff."""
    return jax.grad(reference_energy)(jnp.asarray(Fp, dtype=float), state, mixing)


def cauchy_stress(Fp, state: GelState, mixing: str):
    """Cauchy stress sigma = P Fp^T / det Fp [Pa], (3, 3), by autodiff."""
    Fp = jnp.asarray(Fp, dtype=float)
    return first_piola(Fp, state, mixing) @ Fp.T / det3(Fp)


def cauchy_stress_closed_form(F, T, pH, p: GelParams, mixing: str):
    """MODEL.md: sigma = (NkT/J)(b - I) - Pi_osm I, Pi_osm = -(kT/v) mu_mix + Pi_ion [Pa];
    F (3, 3) from the dry state. For the tests."""
    F = jnp.asarray(F, dtype=float)
    J = det3(F)
    kT_v = BOLTZMANN * T / p.v
    pi_osm = -kT_v * mixing_chemical_potential(1.0 / J, T, p, mixing) + ionic_pressure(J, T, pH, p)
    eye = jnp.eye(3)
    return p.Nv * kT_v / J * (F @ F.T - eye) - pi_osm * eye
