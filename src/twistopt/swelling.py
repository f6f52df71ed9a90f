"""Free (stress-free, homogeneous) swelling F = lam I of the gel (MODEL.md).

Design:
- g(lam, T, pH) = Nv (1/lam - 1/lam^3) + mu_mix(lam^-3, T) - v Pi_ion(lam^3)/kT is linear in
  T, so the equilibrium curve T(lam) = -g(lam, 0)/(dg/dT) is explicit. Everything uses it:
  1. T(lam) on a fixed log grid of lam in (lam_lo, lam_max]; lam_lo sits just above the
     stretch where dg/dT = 0, below which T(lam) -> +inf on the collapsed side;
  2. the extrema of T(lam) (turning points of the sampled curve, refined by golden-section
     search) are inserted into the grid, so T(lam) is monotone between consecutive nodes;
  3. at a temperature T the heating branch is the LARGEST root of g(., T) and the cooling
     branch the SMALLEST (both are stable: dg/dlam = -(dg/dT) T'(lam) > 0 there, and they
     are exactly the branches followed by a monotone ramp through an S-shaped curve). The
     nodes bracket the root, bisection on g finishes it to round-off.
- A local maximum of T(lam) is the heating jump, a local minimum the cooling jump.
- Derivatives: the root is returned through a custom JVP (implicit function theorem on g),
  so d lam / d(T, pH, params) never goes through the iterations.
- Failures are values inside jit (`SwellingSolution.ok`), RuntimeError at the edge (the
  public functions, when called with concrete values). Stretches are from the DRY state.
- Known model weaknesses (MODEL.md): above the transition the Afroze chi collapses the gel
  to phi ~ 0.75-0.8, wetter than real gels; the ionic parameters are placeholders, so the
  pH trends are qualitative.
"""
from __future__ import annotations

from functools import partial
from typing import NamedTuple, Optional, Tuple

import jax
import jax.numpy as jnp
import numpy as np

from twistopt.materials import gel
from twistopt.materials.gel import GelParams

LAM_MAX = 20.0  # top of the grid; at 290 K the default gel swells to lam ~ 3
N_GRID = 600  # log grid nodes; extrema are refined, so this only has to resolve the shape
BISECT_ITERS = 64  # halvings of a grid cell (width < 1 %): far below round-off
GOLDEN_ITERS = 80  # golden-section steps: 0.618^80 ~ 2e-17 of a two-cell bracket
MAX_EXTREMA = 4  # at most two loops of T(lam); the Afroze chi gives at most one
RESIDUAL_TOL = 1e-10  # |g| accepted at a root; g's terms are O(1e-3 .. 1)
BRANCHES = ("heating", "cooling")
_T_PIVOT = 300.0  # T where g is evaluated to extrapolate its linear T-dependence [K]


class SwellingSolution(NamedTuple):
    """lam: stretch from dry [-]; residual: g at lam [-]; ok: bracket found and |g| small."""

    lam: jax.Array
    residual: jax.Array
    ok: jax.Array


def free_swelling_residual(lam, T, pH, p: GelParams, mixing: str):
    """g(lam, T, pH) [-] (MODEL.md), lam from the dry state; g = 0 at free swelling."""
    lam = jnp.asarray(lam, dtype=float)
    J = lam**3
    return (p.Nv * (1.0 / lam - 1.0 / J) + gel.mixing_chemical_potential(1.0 / J, T, p, mixing)
            - gel.reduced_ionic_pressure(J, pH, p))


def _residual_and_slope_in_T(lam, pH, p, mixing):
    """(g at T_PIVOT, dg/dT) [-, 1/K]; dg/dT by autodiff (exact: g is linear in T)."""
    T = jnp.full_like(jnp.asarray(lam, dtype=float), _T_PIVOT)
    return jax.jvp(lambda t: free_swelling_residual(lam, t, pH, p, mixing), (T,),
                   (jnp.ones_like(T),))


def curve_temperature(lam, pH, p: GelParams, mixing: str):
    """T(lam) [K], the temperature at which F = lam I is a free-swelling state.

    Exact because g is linear in T (one Newton step from T_PIVOT); meaningful where
    dg/dT > 0, i.e. lam > lower_stretch(p).
    """
    g0, b = _residual_and_slope_in_T(lam, pH, p, mixing)
    return _T_PIVOT - g0 / b


def lower_stretch(p: GelParams):
    """Lower end of the swelling domain [-]: just above max(1, lam_b), where dg/dT(lam_b) = 0.

    dg/dT = phi^2 (B0 - B1 + 2 B1 phi) for both mixing forms (the T-coefficient of
    mu_mix); with B1 < 0 it changes sign at phi* = (B1 - B0)/(2 B1), lam_b = phi*^(-1/3).
    """
    B1_safe = jnp.where(p.B1 < 0.0, p.B1, -1.0)
    phi_star = (B1_safe - p.B0) / (2.0 * B1_safe)
    has_zero = (p.B1 < 0.0) & (phi_star > 0.0) & (phi_star < 1.0)
    lam_b = jnp.where(has_zero, jnp.clip(phi_star, 1e-3, 1.0) ** (-1.0 / 3.0), 1.0)
    return lam_b * (1.0 + 1e-7)


# ----------------------------------------------------------------------------- root finding
# Value-only solvers on purpose: the result gets its derivative from the implicit function
# theorem, so the iterations need none, and a derivative-free loop body keeps the jitted
# graph (nested custom JVPs of the Donnan root) small and quick to compile.
def _bisect(fun, lo, hi, iters: int = BISECT_ITERS):
    """Root of scalar `fun` in [lo, hi], fun(lo) and fun(hi) of opposite signs (or zero).

    Plain bisection, fixed iteration count: 64 halvings of a grid cell reach round-off.
    """
    neg_lo = fun(lo) <= 0.0
    a = jnp.where(neg_lo, lo, hi)  # fun(a) <= 0 <= fun(b)
    b = jnp.where(neg_lo, hi, lo)

    def body(_, ab):
        a, b = ab
        m = 0.5 * (a + b)
        left = fun(m) <= 0.0
        return jnp.where(left, m, a), jnp.where(left, b, m)

    a, b = jax.lax.fori_loop(0, iters, body, (a, b))
    return 0.5 * (a + b)


_GOLD = 0.5 * (3.0 - 5.0**0.5)


def _golden_max(fun, lo, hi, iters: int = GOLDEN_ITERS):
    """Maximiser of a unimodal scalar `fun` on [lo, hi] (golden section, fixed iterations).

    The location is good to ~sqrt(eps) relative; the maximum value to ~eps.
    """
    c = lo + _GOLD * (hi - lo)
    d = hi - _GOLD * (hi - lo)

    def body(_, st):
        a, b, c, d, fc, fd = st
        left = fc >= fd  # the maximum is in [a, d]
        a2, b2 = jnp.where(left, a, c), jnp.where(left, d, b)
        c2 = jnp.where(left, a2 + _GOLD * (b2 - a2), d)
        d2 = jnp.where(left, c, b2 - _GOLD * (b2 - a2))
        x_new = jnp.where(left, c2, d2)
        f_new = fun(x_new)
        fc2 = jnp.where(left, f_new, fd)
        fd2 = jnp.where(left, fc, f_new)
        return a2, b2, c2, d2, fc2, fd2

    a, b, c, d, fc, fd = jax.lax.fori_loop(0, iters, body, (lo, hi, c, d, fun(c), fun(d)))
    return jnp.where(fc >= fd, c, d)


class _Curve(NamedTuple):
    """T(lam) sampled for one pH: grid nodes with the refined extrema inserted."""

    lam: jax.Array  # (N_GRID + MAX_EXTREMA,) sorted nodes [-]
    T: jax.Array  # T(lam) at the nodes [K]
    grid_lam: jax.Array  # (N_GRID,) the plain log grid [-]
    grid_T: jax.Array  # T(lam) on it [K]
    ext_lam: jax.Array  # (MAX_EXTREMA,) refined extrema (padding: grid_lam[0]) [-]
    ext_kind: jax.Array  # +1 local max, -1 local min, 0 padding
    ok: jax.Array  # dg/dT > 0 on the whole grid, all finite, extrema not truncated


def _build_curve(pH, p, mixing, n_grid, lam_max) -> _Curve:
    T_of = lambda l: curve_temperature(l, pH, p, mixing)  # noqa: E731
    lam = jnp.exp(jnp.linspace(jnp.log(lower_stretch(p)), jnp.log(lam_max), n_grid))
    lam = jax.lax.stop_gradient(lam)
    _, slope = _residual_and_slope_in_T(lam, pH, p, mixing)
    T = T_of(lam)
    rising = T[1:] > T[:-1]  # per cell
    turn = rising[:-1] != rising[1:]  # node i + 1 is a grid extremum
    n_turn = jnp.sum(turn)
    idx = jnp.nonzero(turn, size=MAX_EXTREMA, fill_value=0)[0] + 1
    valid = jnp.arange(MAX_EXTREMA) < n_turn
    sign = jnp.where(rising[idx - 1], 1.0, -1.0)  # +1: local max of T

    def refine(i, sgn):
        return _golden_max(lambda l: sgn * T_of(l), lam[i - 1], lam[i + 1])

    ext = jax.vmap(refine)(idx, sign)
    ext = jax.lax.stop_gradient(jnp.where(valid, ext, lam[0]))
    kind = jnp.where(valid, sign.astype(int), 0)
    nodes = jnp.concatenate([lam, ext])
    order = jnp.argsort(nodes)
    T_nodes = jnp.concatenate([T, T_of(ext)])[order]
    ok = jnp.all(slope > 0.0) & jnp.all(jnp.isfinite(T)) & (n_turn <= MAX_EXTREMA)
    return _Curve(nodes[order], T_nodes, lam, T, ext, kind, ok)


def _root_on_curve(curve: _Curve, T, pH, p, mixing, branch) -> SwellingSolution:
    """Largest (heating) or smallest (cooling) root of g(., T); no derivative attached."""
    lam, Tn = curve.lam, curve.T
    brackets = ((Tn[:-1] - T) * (Tn[1:] - T) <= 0.0) & (lam[1:] > lam[:-1])
    n = brackets.shape[0]
    if branch == "heating":
        k = n - 1 - jnp.argmax(brackets[::-1])
    else:
        k = jnp.argmax(brackets)
    g = lambda l: free_swelling_residual(l, T, pH, p, mixing)  # noqa: E731
    root = jax.lax.stop_gradient(_bisect(g, lam[k], lam[k + 1]))
    res = g(root)
    ok = curve.ok & jnp.any(brackets) & (jnp.abs(res) <= RESIDUAL_TOL)
    return SwellingSolution(root, res, ok)


@partial(jax.custom_jvp, nondiff_argnums=(0,))
def _implicit_stretch(mixing, lam, T, pH, p):
    return lam


@_implicit_stretch.defjvp
def _implicit_stretch_jvp(mixing, primals, tangents):
    # g(lam(theta), theta) = 0  =>  dlam = -(dg/dtheta . dtheta) / (dg/dlam). `lam` passes
    # through the custom function again so that second derivatives are implicit too.
    lam, T, pH, p = primals
    _, dT, dpH, dp = tangents
    lam = _implicit_stretch(mixing, lam, T, pH, p)
    return lam, _ift_tangent(mixing, lam, T, pH, p, dT, dpH, dp)


@partial(jax.jit, static_argnums=0)  # jitted: eager gradients would dispatch op by op
def _ift_tangent(mixing, lam, T, pH, p, dT, dpH, dp):
    _, dg_dlam = jax.jvp(lambda l: free_swelling_residual(l, T, pH, p, mixing), (lam,),
                         (jnp.ones_like(lam),))
    _, dg = jax.jvp(lambda t, h, q: free_swelling_residual(lam, t, h, q, mixing),
                    (T, pH, p), (dT, dpH, dp))
    return -dg / dg_dlam


def _check_branch(branch):
    if branch not in BRANCHES:
        raise ValueError(f"branch = {branch!r} is not allowed; allowed: {list(BRANCHES)}")


# Separately jitted pieces: the curve (the costly compile) is shared by every temperature
# array shape, by both branches and by `transition_temperatures`.
_curve_jit = jax.jit(_build_curve, static_argnums=(2, 3, 4))


@partial(jax.jit, static_argnums=(4, 5))
def _roots_on_curve(curve, T, pH, p, mixing, branch):
    """Roots at temperatures T (n,) on one curve (scalar pH)."""
    return jax.vmap(lambda t: _root_on_curve(curve, t, pH, p, mixing, branch))(T)


@partial(jax.jit, static_argnums=(3, 4, 5, 6))
def _roots_paired(T, pH, p, mixing, branch, n_grid, lam_max):
    """Roots at (T_i, pH_i) pairs, (n,) each, one curve per pair."""
    def one(t, h):
        return _root_on_curve(_build_curve(h, p, mixing, n_grid, lam_max), t, h, p, mixing,
                              branch)
    return jax.vmap(one)(T, pH)


def solve_free_swelling(T, pH, p: GelParams, mixing: str, branch: str = "heating", *,
                        n_grid: int = N_GRID, lam_max: float = LAM_MAX) -> SwellingSolution:
    """Free-swelling stretch on `branch` at temperatures T [K] and pH (broadcast together).

    jit/vmap/grad-able; failures are `ok == False` values (no exception). lam is
    differentiable w.r.t. T, pH and params (implicit); residual and ok are not.
    """
    gel.check_mixing(mixing)
    _check_branch(branch)
    sg = jax.lax.stop_gradient
    T = jnp.asarray(T, dtype=float)
    pH = jnp.asarray(pH, dtype=float)
    Tb, pHb = jnp.broadcast_arrays(T, pH)
    if pH.ndim == 0:  # one curve for all temperatures
        curve = _curve_jit(sg(pH), sg(p), mixing, n_grid, lam_max)
        sol = _roots_on_curve(curve, sg(Tb).ravel(), sg(pH), sg(p), mixing, branch)
    else:
        sol = _roots_paired(sg(Tb).ravel(), sg(pHb).ravel(), sg(p), mixing, branch, n_grid,
                            lam_max)
    sol = jax.tree_util.tree_map(lambda x: x.reshape(Tb.shape), sol)
    lam = _implicit_stretch(mixing, sg(sol.lam), Tb, pHb, p)
    return SwellingSolution(lam, sol.residual, sol.ok)


def _raise_if_failed(sol: SwellingSolution, T, pH, what: str, lam_max: float):
    """RuntimeError with the first failing point, if the solution is concrete and failed."""
    if gel._is_traced(sol):
        return
    ok = np.asarray(sol.ok)
    if ok.all():
        return
    Tb, pHb = np.broadcast_arrays(np.asarray(T, float), np.asarray(pH, float))
    i = np.flatnonzero(~ok.ravel())[0]
    raise RuntimeError(
        f"{what}: no free-swelling root found at T = {Tb.ravel()[i]:g} K, pH = "
        f"{pHb.ravel()[i]:g} ({(~ok).sum()} of {ok.size} points failed; residual g = "
        f"{np.asarray(sol.residual).ravel()[i]:.3g}, tolerance {RESIDUAL_TOL:g}); tried: "
        f"bracketing on a log grid of lam in (lower_stretch, {lam_max:g}] plus bisection. "
        f"The root may lie beyond lam_max or dg/dT may be <= 0 for these params.")


def _validate(T, pH, p, mixing, branch):
    gel.check_temperature(T)
    gel.check_ph(pH)
    gel.check_mixing(mixing)
    _check_branch(branch)
    if not isinstance(p, GelParams):
        raise ValueError(f"p must be a GelParams, got {type(p).__name__}")
    p.validate()


def swelling_curve(temperatures, pH, p: GelParams, mixing: str, branch: str = "heating", *,
                   n_grid: int = N_GRID, lam_max: float = LAM_MAX):
    """Stretches from dry [-] on the heating or cooling branch; temperatures [K] and pH
    broadcast together. Differentiable w.r.t. params where the branch is smooth.

    Heating starts swollen and stays on the swollen branch until it ceases to exist (the
    local maximum of T(lam)), then it is on the collapsed one; cooling the reverse.
    Raises ValueError for bad input, RuntimeError if no root is found (concrete inputs).
    """
    _validate(temperatures, pH, p, mixing, branch)
    sol = solve_free_swelling(temperatures, pH, p, mixing, branch, n_grid=n_grid,
                              lam_max=lam_max)
    _raise_if_failed(sol, temperatures, pH, "swelling_curve", lam_max)
    return sol.lam


def reference_stretch(T0, pH, p: GelParams, mixing: str, *, branch: str = "heating",
                      n_grid: int = N_GRID, lam_max: float = LAM_MAX):
    """lam0 [-]: the stable free-swelling stretch at (T0 [K], pH), from the dry state.

    The swollen (heating-branch) root by default; below the cooling jump (e.g. at 290 K)
    it is the only root. Differentiable w.r.t. T0, pH and params (implicit).
    """
    return swelling_curve(T0, pH, p, mixing, branch, n_grid=n_grid, lam_max=lam_max)


# ----------------------------------------------------------------------------- transitions
class TransitionArrays(NamedTuple):
    """Transition data for one pH as arrays (jit/vmap-able). NaN marks 'not applicable'
    (jumps and equal-energy for a continuous transition, steepest for a discontinuous one).

    heating_jump_lam: (before, after) stretches at the heating jump; same for cooling.
    """

    discontinuous: jax.Array
    heating_jump_K: jax.Array
    cooling_jump_K: jax.Array
    equal_energy_K: jax.Array
    steepest_K: jax.Array
    heating_jump_lam: jax.Array
    cooling_jump_lam: jax.Array
    ok: jax.Array


class Transitions(NamedTuple):
    """Volume phase transition at one pH. Temperatures in K; None where not applicable.

    kind: "discontinuous" (T(lam) has a local max and min) or "continuous".
    heating_jump_K / cooling_jump_K: local max / min of T(lam); equal_energy_K: swollen and
    collapsed free-swelling states have equal W(lam I) per dry volume (between the two);
    steepest_K: where |d lam/dT| is largest (continuous only); *_lam: (before, after).
    """

    kind: str
    heating_jump_K: Optional[float]
    cooling_jump_K: Optional[float]
    equal_energy_K: Optional[float]
    steepest_K: Optional[float]
    heating_jump_lam: Optional[Tuple[float, float]]
    cooling_jump_lam: Optional[Tuple[float, float]]


def _free_energy(lam, T, pH, p, mixing):
    """W(lam I) / (kT/v) [-]: free-swelling free energy per dry volume, dimensionless."""
    F = lam * jnp.eye(3)
    return gel.dry_energy(F, T, pH, p, mixing) / (gel.BOLTZMANN * T / p.v)


def transition_temperatures(pH, p: GelParams, mixing: str, *, n_grid: int = N_GRID,
                            lam_max: float = LAM_MAX) -> TransitionArrays:
    """Transitions at one (scalar) pH as a TransitionArrays; jit/vmap-able over pH.

    Not differentiable (outputs carry no derivative). A jump temperature's derivative is
    the envelope dT/dtheta at the fixed fold stretch: differentiate
    curve_temperature(heating_jump_lam[0], pH, params, mixing) w.r.t. params.
    """
    gel.check_mixing(mixing)
    sg = jax.lax.stop_gradient
    pH, p = sg(jnp.asarray(pH, dtype=float)), sg(p)
    return _transitions_on_curve(_curve_jit(pH, p, mixing, n_grid, lam_max), pH, p, mixing)


@partial(jax.jit, static_argnums=(3,))
def _transitions_on_curve(curve: _Curve, pH, p, mixing) -> TransitionArrays:
    T_of = lambda l: curve_temperature(l, pH, p, mixing)  # noqa: E731
    is_max, is_min = curve.ext_kind == 1, curve.ext_kind == -1
    discontinuous = jnp.any(is_max) & jnp.any(is_min)
    # one loop is expected; with more, the first fold met on heating / on cooling
    lam_heat = curve.ext_lam[jnp.argmax(jnp.where(is_max, curve.ext_lam, -jnp.inf))]
    lam_cool = curve.ext_lam[jnp.argmin(jnp.where(is_min, curve.ext_lam, jnp.inf))]
    T_heat, T_cool = T_of(lam_heat), T_of(lam_cool)

    def root(T, branch):
        return _root_on_curve(curve, T, pH, p, mixing, branch)

    after_heat, after_cool = root(T_heat, "cooling"), root(T_cool, "heating")

    def delta_w(T):  # swollen minus collapsed free energy, both free-swelling states at T
        return (_free_energy(root(T, "heating").lam, T, pH, p, mixing)
                - _free_energy(root(T, "cooling").lam, T, pH, p, mixing))

    lo = jnp.where(discontinuous, T_cool, 300.0)
    hi = jnp.where(discontinuous, T_heat, 301.0)
    T_eq = _bisect(delta_w, lo, hi)
    eq_ok = (delta_w(lo) <= 0.0) & (delta_w(hi) >= 0.0)

    # steepest point (continuous): the maximum of T'(lam) < 0, bracketed by the cell of
    # steepest sampled slope and its neighbours, then golden section on T' (autodiff)
    lam_g, T_g = curve.grid_lam, curve.grid_T
    slope = (T_g[1:] - T_g[:-1]) / (lam_g[1:] - lam_g[:-1])
    i = jnp.argmax(slope)
    steep_ok = (i >= 1) & (i <= slope.shape[0] - 2)
    i = jnp.clip(i, 1, slope.shape[0] - 2)
    lam_s = _golden_max(jax.grad(T_of), lam_g[i - 1], lam_g[i + 2])
    T_steep = T_of(lam_s)

    nan = jnp.nan
    ok = curve.ok & jnp.where(discontinuous, after_heat.ok & after_cool.ok & eq_ok, steep_ok)
    return TransitionArrays(
        discontinuous=discontinuous,
        heating_jump_K=jnp.where(discontinuous, T_heat, nan),
        cooling_jump_K=jnp.where(discontinuous, T_cool, nan),
        equal_energy_K=jnp.where(discontinuous, T_eq, nan),
        steepest_K=jnp.where(discontinuous, nan, T_steep),
        heating_jump_lam=jnp.where(discontinuous, jnp.stack([lam_heat, after_heat.lam]), nan),
        cooling_jump_lam=jnp.where(discontinuous, jnp.stack([lam_cool, after_cool.lam]), nan),
        ok=ok)


def transitions(pH, p: GelParams, mixing: str, *, n_grid: int = N_GRID,
                lam_max: float = LAM_MAX) -> Transitions:
    """The volume phase transition at one pH (Python values; None where not applicable).

    Raises ValueError for bad input, RuntimeError if the curve could not be analysed.
    """
    _validate(300.0, pH, p, mixing, "heating")
    if np.ndim(pH) != 0:
        raise ValueError(f"pH must be a scalar here (got shape {np.shape(pH)}); "
                         "vmap transition_temperatures over pH instead")
    t = jax.device_get(transition_temperatures(pH, p, mixing, n_grid=n_grid, lam_max=lam_max))
    if not bool(t.ok):
        raise RuntimeError(
            f"transitions: could not analyse T(lam) at pH = {float(pH):g} (discontinuous = "
            f"{bool(t.discontinuous)}); tried: extrema of T(lam) on a log grid of lam in "
            f"(lower_stretch, {lam_max:g}], {n_grid} nodes, refined by golden section.")
    if bool(t.discontinuous):
        return Transitions("discontinuous", float(t.heating_jump_K), float(t.cooling_jump_K),
                           float(t.equal_energy_K), None,
                           tuple(float(x) for x in t.heating_jump_lam),
                           tuple(float(x) for x in t.cooling_jump_lam))
    return Transitions("continuous", None, None, None, float(t.steepest_K), None, None)
