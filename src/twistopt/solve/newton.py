"""Newton's method on an energy, with an Armijo line search and a shift fallback.

Design: works on callables of a flat state x [n] only --
``energy(x) -> float`` and ``residual_and_tangent(x) -> (r [n], K data)``,
r = dE/dx, K data on the pattern of an analysed linear solver (solve.linear),
optionally a cheaper ``residual(x) -> r`` for the convergence check (then the
tangent is assembled only when another step is needed).  Each iteration:
stop if ||r|| <= max(rtol * force_scale, atol); factor K, dx = -K^{-1} r; if dx is not a descent direction (K
indefinite), shift the diagonal, K + sigma I, until it is (from a decade below
the last shift that worked); backtrack on the
energy until Armijo holds, rejecting non-finite energies (inverted elements);
a full step that fails Armijo is still taken if it halves ||r|| (energy
round-off near the solution).  Policy "curvature" adds negative-curvature steps:
near a saddle the shifted step moves along the unstable modes only by
(g . v) / (lambda + sigma), which vanishes with the gradient there (a 3-D snap
crept for 1000 iterations at |r| ~ 1e-7 with 2 negative pivots), so each
indefinite iteration also tries x + t d along a direction of negative curvature
d (a few inverse iterations with the shifted factor) and keeps the lower energy.
Option ``extrapolate`` lengthens long minimisations that walk a curved valley in short
steps of nearly constant direction (the 3-D snaps): from time to time the path through
recent iterates is extrapolated, each extrapolated state corrected by a few Newton
iterations and the lowest corrected energy kept if it is below the current one.
Failures are returned as values (converged=False, message, history), never
raised and never NaN.  The last factor is returned so that callers (load
stepping predictors, adjoints) can reuse it; it belongs to the last
iterate before x, not to x itself (factor_at_x says which).
"""
from __future__ import annotations

import time
from typing import Any, Callable, NamedTuple, Optional

import numpy as np

INDEFINITE_POLICIES = ("shift", "positive", "curvature", "none")
#: Inverse iterations with the shifted factor that turn the shifted step into a direction of
#: negative curvature of the unshifted tangent (policy "curvature").
CURVATURE_ITERATIONS = 5
#: Path extrapolation (option `extrapolate`): iterations between the iterates the path is fitted
#: through, Newton corrections of each extrapolated state, the cosine two successive spans must
#: exceed, and the largest jump (in spans).  Tuned on the snaps of the square a = 100 um, L/a = 10,
#: pH 5 (refinement 1), its first seven snaps with `full3d.cylindrical_path`: every = 20 and 2
#: corrections took 1,802 Newton iterations (corrections included) against 3,145 without
#: (39.4 s against 64.8 s), every = 10 and 3 corrections 1,834 (41.8 s).
EXTRAPOLATE_EVERY = 20
EXTRAPOLATE_CORRECTIONS = 2
EXTRAPOLATE_COSINE = 0.99
EXTRAPOLATE_MAX_SPANS = 512


class NewtonResult(NamedTuple):
    """Outcome of `newton`.

    x: final state [n]; converged: bool; iterations: Newton steps taken;
    residual_history: ||r|| at every iterate (list of floats, first = x0);
    energy: E(x); negative_eigenvalues: of the last factored (unshifted)
    tangent (None if unknown or none factored); message: one line saying what happened;
    factor: last factor (or None); factor_at_x: True if factor is K(x);
    shifted_steps: steps that used the diagonal-shift fallback;
    curvature_steps: steps taken along a direction of negative curvature (policy "curvature");
    extrapolations: path-extrapolation jumps taken (option `extrapolate`; their Newton corrections
    are counted in iterations);
    timings: seconds spent in "residual", "assembly" (residual and tangent),
    "factor", "solve", "energy".
    """
    x: np.ndarray
    converged: bool
    iterations: int
    residual_history: list
    energy: float
    negative_eigenvalues: Optional[int]
    message: str
    factor: Any = None
    factor_at_x: bool = False
    shifted_steps: int = 0
    timings: dict = {}
    curvature_steps: int = 0
    extrapolations: int = 0


def _timed(timings, key, fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    timings[key] = timings.get(key, 0.0) + time.perf_counter() - t0
    return out


def newton(energy: Callable, residual_and_tangent: Callable, solver, x0, *,
           residual: Optional[Callable] = None,
           rtol: float = 1e-8, atol: float = 0.0, force_scale: Optional[float] = None,
           max_iter: int = 30, max_backtracks: int = 30, armijo: float = 1e-4,
           indefinite: str = "shift", max_shifts: int = 12, stagnation: float = 10.0,
           curvature_step: Optional[float] = None, extrapolate: Optional[Callable] = None,
           extrapolate_every: int = EXTRAPOLATE_EVERY,
           extrapolate_corrections: int = EXTRAPOLATE_CORRECTIONS, _measure_last: bool = True) -> NewtonResult:
    """Minimise energy(x) from x0 by Newton's method.

    solver: an analysed linear solver (solve.linear.analyse) for K's pattern.
    residual: optional cheap r(x) used for the convergence check.
    force_scale: N; converged when ||r|| <= max(rtol * force_scale, atol);
        None means ||r(x0)||.
    indefinite: "shift" shifts K only when dx is not a descent direction;
        "positive" also whenever the factor reports negative eigenvalues (pure
        minimisation, e.g. to leave an unstable branch); "curvature" as "positive",
        and every shifted iteration also tries a step along a direction of negative
        curvature, first max |t d| = curvature_step (state units; required), doubled
        while the energy falls, else halved, the lower-energy candidate taken;
        "none" never shifts (the step then fails if it is not a descent direction).
    stagnation: round-off floor.  A residual within stagnation x tol that has stopped
        decreasing (three iterations without halving) is accepted as converged, and the
        message says so: on large meshes the assembled residual has a round-off floor of
        ~eps x (sum of |element forces|), which a tight rtol can sit just below (measured:
        |r| stuck at 3.0e-10 against a tolerance of 1.6e-10, 2,940 DOFs).  1 disables it.
    extrapolate: path extrapolation for long minimisations (None: off), extrapolate(xa, xb, xc, s) ->
        the state s spacings beyond xc on a path through xa, xb, xc (`quadratic_path`, or a model's
        rotation-aware one).  Every `extrapolate_every` iterations, if the last two such spans of
        iterates point the same way (cosine > EXTRAPOLATE_COSINE), the states s = 2, 4, 8, ... spans
        ahead are each corrected by `extrapolate_corrections` Newton iterations (same policy) while
        the corrected energy keeps falling, and the lowest is taken if it is below E(x): a descent
        method still, only with longer steps (see `_jump`).  After a search in vain the spans
        double (up to 8 x).  The corrections count in the result's iterations but not against
        max_iter (a search must not starve a minimisation that converges without it: saddle pushes
        of the square at L/a = 10, pH 2, that converge in ~930 plain iterations ran out of 1,000
        when they did); `extrapolations` counts the jumps taken.
    """
    if indefinite not in INDEFINITE_POLICIES:
        raise ValueError(f"indefinite must be one of {INDEFINITE_POLICIES}, got {indefinite!r}")
    if not (rtol >= 0 and atol >= 0 and (rtol > 0 or atol > 0)):
        raise ValueError(f"rtol, atol must be >= 0 and not both 0, got {rtol}, {atol}")
    if max_iter < 0:
        raise ValueError(f"max_iter must be >= 0, got {max_iter}")
    if indefinite == "curvature" and not (curvature_step is not None and curvature_step > 0
                                          and np.isfinite(curvature_step)):
        raise ValueError(f"indefinite = 'curvature' needs a finite curvature_step > 0, got {curvature_step}")
    timings: dict = {}
    x = np.array(x0, dtype=np.float64)
    E = float(_timed(timings, "energy", energy, x))
    hist: list = []
    factor, neg, shifted, curved = None, None, 0, 0
    last_sigma = 0.0          # the last shift that gave a descent step (warm start of the next)
    if extrapolate is not None and not (extrapolate_every >= 1 and extrapolate_corrections >= 1):
        raise ValueError(f"extrapolate_every and extrapolate_corrections must be >= 1, got "
                         f"{extrapolate_every}, {extrapolate_corrections}")
    path: list = []           # iterates `span` iterations apart since the last search
    span, since = extrapolate_every, 0
    extra, jumps = 0, 0       # Newton iterations spent correcting extrapolated states; jumps taken

    def result(converged, msg, at_x=False):
        return NewtonResult(x, converged, (len(hist) - 1 if hist else 0) + extra, hist, E, neg, msg,
                            factor, at_x, shifted, timings, curved, jumps)

    if not np.isfinite(E):
        return result(False, f"initial state has non-finite energy {E} (inverted elements?)")
    scale = None if force_scale is None else float(force_scale)

    def correct(z, n):        # n Newton iterations from an extrapolated state z (option extrapolate)
        res = _newton(energy, residual_and_tangent, solver, z, residual=residual, rtol=rtol, atol=atol,
                      force_scale=scale, max_iter=n, max_backtracks=max_backtracks, armijo=armijo,
                      indefinite=indefinite, max_shifts=max_shifts, stagnation=stagnation,
                      curvature_step=curvature_step, _measure_last=False)
        for key, v in res.timings.items():
            timings[key] = timings.get(key, 0.0) + v
        return res

    def _halves_residual(xt, rn):
        rt = (residual(xt) if residual is not None else residual_and_tangent(xt)[0])
        rt = float(np.linalg.norm(np.asarray(rt)))
        return np.isfinite(rt) and rt <= 0.5 * rn
    for it in range(max_iter + 1):
        if it == max_iter and not _measure_last:     # a correction: only the last iterate's energy is wanted
            return result(False, f"{max_iter} correction iterations")._replace(iterations=it)
        data = None
        if residual is not None:
            r = _timed(timings, "residual", lambda: np.asarray(residual(x)))
        else:
            r, data = _timed(timings, "assembly",
                             lambda: tuple(map(np.asarray, residual_and_tangent(x))))
        rn = float(np.linalg.norm(r))
        hist.append(rn)
        if not np.isfinite(rn):
            return result(False, f"non-finite residual at iteration {it}")
        if scale is None:
            scale = rn
        tol = max(rtol * scale, atol)
        if rn <= tol:
            return result(True, f"converged in {it + extra} iterations: |r| = {rn:.3e} <= {tol:.3e}")
        if it >= 3 and rn <= stagnation * tol and rn > 0.5 * min(hist[-4:-1]):
            return result(True, f"converged at the round-off floor in {it + extra} iterations: |r| = {rn:.3e} "
                                f"stagnated within {rn / tol:.2f} x the tolerance {tol:.3e}")
        if it == max_iter:
            break
        if data is None:
            r, data = _timed(timings, "assembly",
                             lambda: tuple(map(np.asarray, residual_and_tangent(x))))
        try:
            factor = _timed(timings, "factor", solver.factor, data)
            neg = factor.negative_eigenvalues
            dx = -_timed(timings, "solve", factor.solve, r)
        except Exception as err:          # report, do not swallow: it ends Newton
            return result(False, f"linear solve failed at iteration {it}: {err}")
        slope = float(r @ dx)
        pure = indefinite in ("positive", "curvature")
        want_shift = not (np.isfinite(slope) and slope < 0) or (pure and neg is not None and neg > 0)
        if want_shift and indefinite != "none":
            dmax = float(np.max(np.abs(data[solver.diagonal]))) or 1.0
            # start a decade below the last successful shift: along one minimisation the needed
            # shift changes slowly, and each try is a factorisation (a cold start from 1e-6 dmax
            # took ~5 per iteration through the 3-D square's snaps; /tmp/s19/ramp_prof.py)
            sigma = max(1e-6 * dmax, 0.1 * last_sigma)
            for _ in range(max_shifts):
                shifted_data = data.copy()
                shifted_data[solver.diagonal] += sigma
                try:
                    factor = _timed(timings, "factor", solver.factor, shifted_data)
                    neg_s = factor.negative_eigenvalues
                    dx = -_timed(timings, "solve", factor.solve, r)
                    slope = float(r @ dx)
                except Exception:
                    slope, neg_s = np.nan, None
                if np.isfinite(slope) and slope < 0 and not (pure and neg_s is not None and neg_s > 0):
                    last_sigma = sigma
                    break
                sigma *= 10.0
            else:
                return result(False, f"iteration {it}: no descent direction after {max_shifts} "
                                     f"diagonal shifts up to {sigma / 10:.3e}")
            shifted += 1
        elif want_shift:
            return result(False, f"iteration {it}: Newton step is not a descent direction "
                                 f"(r.dx = {slope:.3e}, negative eigenvalues: {neg})")
        alpha, tried = 1.0, []
        round_off = 16 * np.finfo(float).eps * abs(E)
        for k in range(max_backtracks):
            xt = x + alpha * dx
            Et = float(_timed(timings, "energy", energy, xt))
            tried.append(Et)
            if np.isfinite(Et) and Et <= E + armijo * alpha * slope + round_off:
                break
            if k == 0 and np.isfinite(Et) and _halves_residual(xt, rn):
                # Near the solution the energy change can sink below the energy's
                # round-off (it is a sum of O(1) terms that cancel); the full
                # Newton step is then judged by the residual instead.
                break
            alpha *= 0.5
        else:
            if not (indefinite == "curvature" and want_shift):
                return result(False, f"line search failed at iteration {it}: no finite energy "
                                     f"decrease after {max_backtracks} backtracks (E = {E:.6e}, "
                                     f"r.dx = {slope:.3e}, last trial E = {tried[-1]})")
            xt, Et = x, E
        if indefinite == "curvature" and want_shift:
            xc, Ec = _timed(timings, "curvature", _curvature_step, energy, solver, factor, data, r, dx, x, E,
                            curvature_step, max_backtracks)
            if Ec < Et:
                xt, Et = xc, Ec
                curved += 1
            elif xt is x:
                return result(False, f"line search failed at iteration {it}: no finite energy decrease "
                                     f"after {max_backtracks} backtracks along the shifted step or a "
                                     f"direction of negative curvature (E = {E:.6e})")
        x, E = xt, Et
        since += 1
        if extrapolate is not None and since % span == 0:
            path.append(x.copy())
            if len(path) >= 3:
                best, used = _jump(extrapolate, path[-3:], E, extrapolate_corrections, correct)
                extra += used
                if best is not None:
                    x, E, jumps = np.array(best.x), float(best.energy), jumps + 1
                    factor, neg = best.factor, best.negative_eigenvalues
                    path, span, since = [x.copy()], extrapolate_every, 0
                elif used:          # searched in vain: wait twice as long before the next search
                    path, span, since = [x.copy()], min(2 * span, 8 * extrapolate_every), 0
    return result(False, f"not converged after {max_iter} iterations: |r| = {hist[-1]:.3e} > "
                         f"{max(rtol * scale, atol):.3e}")


_newton = newton      # the corrections' own reference: a caller that wraps `newton` (benchmarks) records
                      # each minimisation once, with its corrections inside it


def quadratic_path(xa, xb, xc, s):
    """The state s spacings beyond xc on the parabola through xa, xb, xc (equally spaced)."""
    return xc + s * (3.0 * xc - 4.0 * xb + xa) / 2.0 + 0.5 * s * s * (xc - 2.0 * xb + xa)


def _jump(extrapolate, spans, E, corrections, correct):
    """Path extrapolation of a long minimisation from the iterates `spans` (the last is the current
    one, energy E): (the corrected NewtonResult of lowest energy below E or None, the Newton
    iterations spent).  Nothing is tried where the last two spans do not point the same way.

    Measured on the snaps of the square at L/a = 10 (pH 5, refinement 1; /work/s22/exp/snapdbg4.py):
    the tangent is positive definite throughout, almost every step is a full Newton step whose
    energy drop matches the quadratic model, yet the iterates move with a nearly constant direction
    and step length along a gently curved valley (successive 10-iteration spans at cosine 0.997 to
    0.9999) for hundreds of iterations.  An extrapolated state leaves the valley floor, so it is
    judged after a few Newton corrections, which bring it back (judged uncorrected, no jump of even
    one span lowered the energy)."""
    xa, xb, xc = spans
    d1, d0 = xb - xa, xc - xb
    n1, n0 = float(np.linalg.norm(d1)), float(np.linalg.norm(d0))
    if not (n1 > 0 and n0 > 0 and float(d1 @ d0) > EXTRAPOLATE_COSINE * n1 * n0):
        return None, 0
    best, used, s = None, 0, 2.0
    while s <= EXTRAPOLATE_MAX_SPANS:
        trial = np.asarray(extrapolate(xa, xb, xc, s), dtype=np.float64)
        if not np.all(np.isfinite(trial)):
            break
        res = correct(trial, corrections)
        used += res.iterations
        if not (np.isfinite(res.energy) and res.energy < (E if best is None else best.energy)):
            break
        best, s = res, 2.0 * s
    return best, used


def _curvature_step(energy, solver, factor, data, r, dx, x, E, step, max_tries):
    """(x + t d, E there) along a direction d of negative curvature of the unshifted tangent
    (data), or (x, E) if none is found or no trial lowers the energy.  d: the shifted step
    after CURVATURE_ITERATIONS inverse iterations with the shifted (positive definite) factor,
    which amplify the tangent's lowest modes; its sign makes it a descent direction."""
    from twistopt.solve.linear import symmetric_matrix

    d = np.array(dx, dtype=np.float64)
    try:
        for _ in range(CURVATURE_ITERATIONS):
            d = d / np.linalg.norm(d)
            d = np.asarray(factor.solve(d))
    except Exception:
        return x, E
    d = d / np.max(np.abs(d))
    if not np.all(np.isfinite(d)):
        return x, E
    K = symmetric_matrix(solver.indptr, solver.indices, data)
    if not float(d @ (K @ d)) < 0.0:
        return x, E
    if float(r @ d) > 0.0:
        d = -d
    best, t = (x, E), float(step)
    Et = float(energy(x + t * d))
    grow = np.isfinite(Et) and Et < E
    for _ in range(max_tries):
        if np.isfinite(Et) and Et < best[1]:
            best = (x + t * d, Et)
        elif grow or best[1] < E:
            break
        t = 2.0 * t if grow else 0.5 * t
        Et = float(energy(x + t * d))
    return best
