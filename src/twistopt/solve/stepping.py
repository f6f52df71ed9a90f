"""Adaptive load stepping over a scalar load parameter, with a tangent predictor.

Design: generic over callables.  An `EquilibriumProblem` bundles
``energy(x, q)``, ``residual(x, q)``, ``residual_and_tangent(x, q)`` (JAX
functions of the state x [n] and a load PyTree q) and ``load(lam) -> q``
(lam: temperature, angle, pH, ...).  `load_path` walks lam from lam0 to lam1:
predict, solve with `newton`, grow the step after easy solves, cut it on
failure, and raise `SolveFailure` below the step floor.

Predictor "tangent": the linearised step to the new load,
    K(x) dx = -(r(x, q) + dr/dq(x, q) . (q_new - q)),
with dr/dq . dq a JAX JVP (for moved Dirichlet values this is exactly
K_fp du_p; for a temperature step it is dr/dT dT), reusing the last Newton
factor.  Without it the first iterate of a large boundary rotation inverts
the elements under the face.  "quadratic" adds to it the previous step's
predictor error scaled by (dlam / dlam_prev)^2 (the default) -- the error of a first-order
predictor is c dlam^2 with c varying slowly along the path, so this removes
its leading term and typically saves one Newton iteration per step.
"secant" extrapolates the last two converged states; "none" starts from the
last state.  A start that fails falls back to the next simpler predicted one
(quadratic -> tangent); the unpredicted start (the last state) is a fallback only
with retry_unpredicted=True.  Off by default because it rarely rescues a step that
the halved step does not, and costs a full Newton budget each time it fails
(measured 2026-12-17: 3 of 22 rescues for 228 of 925 Newton iterations on the reduced
square's ramp; 63 -> 47 s on the level-1 3-D square, the same twist).
"""
from __future__ import annotations

import math
import time
from typing import Callable, NamedTuple, Optional

import numpy as np
import jax

from .newton import NewtonResult, newton

PREDICTORS = ("quadratic", "tangent", "secant", "none")


class SolveFailure(RuntimeError):
    """Load stepping gave up.  Carries load, step, residual_history, tried, and path: the
    converged states a model recorded along its ramp before the failure (a list of the
    model's observables; set by the model that records them, None here)."""

    def __init__(self, message, *, load, step, residual_history, tried, path=None):
        super().__init__(message)
        self.load, self.step = load, step
        self.residual_history, self.tried = residual_history, tried
        self.path = path


class EquilibriumProblem(NamedTuple):
    """Callables of one equilibrium problem (build with `equilibrium_problem`)."""
    energy: Callable
    residual: Callable
    residual_and_tangent: Callable
    load: Callable
    linearised_residual: Callable   # (x, q, dq) -> r(x, q) + dr/dq . dq


def equilibrium_problem(energy, residual, residual_and_tangent, load,
                        linearised_residual: Optional[Callable] = None) -> EquilibriumProblem:
    """Bundle the callables.

    linearised_residual(x, q, dq): pass a function compiled once per model (models do) so
    that a new problem (a new ramp, a new design) does not recompile it; without it the JVP
    of ``residual`` is jitted here, once per problem.
    """
    if linearised_residual is None:
        def lin(x, q, dq):
            r, dr = jax.jvp(lambda qq: residual(x, qq), (q,), (dq,))
            return r + dr
        linearised_residual = jax.jit(lin)
    return EquilibriumProblem(energy, residual, residual_and_tangent, load, linearised_residual)


class StepRecord(NamedTuple):
    load: float
    iterations: int
    residual_history: list
    energy: float
    negative_eigenvalues: Optional[int]
    predictor: str


class PathResult(NamedTuple):
    """x: final state; load: final lam; steps: StepRecord per converged step;
    newton: last NewtonResult; timings: summed Newton timings plus "predictor"."""
    x: np.ndarray
    load: float
    steps: list
    newton: NewtonResult
    timings: dict


def inertia_at(problem: EquilibriumProblem, solver, x, q) -> Optional[int]:
    """Negative pivots of K(x) itself (None where the backend does not report them: the scipy
    fallback).  A NewtonResult's inertia belongs to its last factor, the iterate before x."""
    _, data = problem.residual_and_tangent(x, q)
    return solver.factor(np.asarray(data)).negative_eigenvalues


def add_timings(t: dict, more: dict) -> None:
    """Add the seconds of `more` to the timings dict t, key by key (in place)."""
    for k, v in more.items():
        t[k] = t.get(k, 0.0) + v


#: Keys of a Newton work record (`count_newton`).
WORK_KEYS = ("attempts", "failed_attempts", "iterations", "failed_iterations")


def work_record() -> dict:
    """An empty Newton work record (every key of WORK_KEYS at 0)."""
    return dict.fromkeys(WORK_KEYS, 0)


def count_newton(work: Optional[dict], res: NewtonResult) -> None:
    """Add one Newton solve to the work record `work` (in place; None: nothing): attempts and
    iterations, and of those the ones of solves that did not converge (the price of a step cut
    or a snap, which per-step iteration counts leave out)."""
    if work is None:
        return
    for k in WORK_KEYS:
        work.setdefault(k, 0)
    work["attempts"] += 1
    work["iterations"] += int(res.iterations)
    if not res.converged:
        work["failed_attempts"] += 1
        work["failed_iterations"] += int(res.iterations)


def load_path(problem: EquilibriumProblem, solver, x0, lam0: float, lam1: float, *,
              step: float, min_step: Optional[float] = None, max_step: Optional[float] = None,
              grow: float = 1.5, cut: float = 0.5, easy_iterations: int = 4,
              predictor: str = "quadratic", force_scale: Optional[float] = None,
              callback: Optional[Callable] = None, newton_options: Optional[dict] = None,
              retry_unpredicted: bool = False, work: Optional[dict] = None,
              timings: Optional[dict] = None) -> PathResult:
    """Follow equilibria from (x0, lam0) to lam1; x0 must be in equilibrium at lam0.

    step, min_step, max_step: load increments (same units as lam, > 0).
    force_scale: Newton's residual scale; None uses, per step, the norm of the
        linearised out-of-balance force of the increment, |r + dr/dq dq|.
    callback(lam, x, newton_result) is called after every converged step.
    retry_unpredicted: after the predicted starts fail, also try from the last state before
        cutting the step (module docstring).
    work: optional dict the Newton work is added to as it is done (`count_newton`), failed
        attempts included -- so that it survives a SolveFailure or a callback's exception.
    timings: optional dict the seconds are added to in the same way (the result's .timings is it).
    """
    if predictor not in PREDICTORS:
        raise ValueError(f"predictor must be one of {PREDICTORS}, got {predictor!r}")
    span = abs(lam1 - lam0)
    if not (step > 0 and math.isfinite(step)):
        raise ValueError(f"step must be finite and > 0, got {step}")
    max_step = span if max_step is None else max_step
    min_step = step * 1e-4 if min_step is None else min_step
    if not (0 < min_step <= step <= max(max_step, step)):
        raise ValueError(f"need 0 < min_step <= step, got min_step={min_step}, step={step}")
    if not (0 < cut < 1 and grow >= 1):
        raise ValueError(f"need 0 < cut < 1 and grow >= 1, got cut={cut}, grow={grow}")
    opts = dict(newton_options or {})
    sign = 1.0 if lam1 >= lam0 else -1.0
    x, lam = np.array(x0, dtype=np.float64), float(lam0)
    q = problem.load(lam)
    prev = None                      # (lam, x) of the converged state before this one
    factor = None
    pred_error = None                # (dlam, x_converged - x_linear) of the last step
    older_error = None               # the same, one step earlier
    timings = {} if timings is None else timings
    steps: list = []
    last = None
    dlam = min(step, max_step)
    tried, hist = [], []             # attempts since the last converged step
    while sign * (lam1 - lam) > 1e-12 * max(span, 1.0):
        lam_new = lam + sign * dlam
        if sign * (lam1 - lam_new) < 1e-9 * dlam:
            lam_new = lam1
        q_new = problem.load(lam_new)
        t0 = time.perf_counter()
        dq = jax.tree_util.tree_map(lambda a, b: a - b, q_new, q)
        b = np.asarray(problem.linearised_residual(x, q, dq))
        scale = force_scale if force_scale is not None else float(np.linalg.norm(b))
        starts = []
        if predictor in ("tangent", "quadratic"):
            if factor is None:
                _, data = problem.residual_and_tangent(x, q)
                factor = solver.factor(np.asarray(data))
            try:
                x_lin = x - factor.solve(b)
            except Exception:        # superseded factor: refactor at x
                _, data = problem.residual_and_tangent(x, q)
                factor = solver.factor(np.asarray(data))
                x_lin = x - factor.solve(b)
            if predictor == "quadratic" and pred_error is not None:
                ratio = (lam_new - lam) / pred_error[0]
                corr = ratio**2 * pred_error[1]
                if older_error is not None:
                    # extrapolate the (dlam^2-normalised) error linearly along the path
                    r2 = (lam_new - lam) / older_error[0]
                    corr = corr + (ratio**2 * pred_error[1] - r2**2 * older_error[1])
                starts.append(("quadratic", x_lin + corr))
            starts.append(("tangent", x_lin))
        elif predictor == "secant" and prev is not None:
            starts.append(("secant", x + (x - prev[1]) * (lam_new - lam) / (lam - prev[0])))
        if not starts or retry_unpredicted:
            starts.append(("none", x))
        timings["predictor"] = timings.get("predictor", 0.0) + time.perf_counter() - t0
        res = None
        x_lin_start = dict(starts).get("tangent")
        for name, xs in starts:
            res = newton(lambda z: problem.energy(z, q_new),
                         lambda z: problem.residual_and_tangent(z, q_new),
                         solver, xs, residual=lambda z: problem.residual(z, q_new),
                         force_scale=scale or None, **opts)
            add_timings(timings, res.timings)
            count_newton(work, res)
            tried.append(f"{name} predictor at lam={lam_new:.6g}: {res.message}")
            hist.append(res.residual_history)
            if res.converged:
                break
        if res.converged:
            tried, hist = [], []
            older_error = pred_error
            pred_error = None if x_lin_start is None else (lam_new - lam, res.x - x_lin_start)
            prev = (lam, x)
            x, lam, q, last = res.x, lam_new, q_new, res
            factor = res.factor          # K at (nearly) x: good enough for the predictor
            steps.append(StepRecord(lam, res.iterations, res.residual_history, res.energy,
                                    res.negative_eigenvalues, name))
            if callback is not None:
                callback(lam, x, res)
            if res.iterations <= easy_iterations:
                dlam = min(dlam * grow, max_step)
        else:
            factor, pred_error, older_error = None, None, None
            dlam *= cut
            if dlam < min_step:
                raise SolveFailure(
                    f"load stepping failed at lam={lam:.6g} -> {lam_new:.6g}: step "
                    f"{dlam / cut:.3e} cut below the floor {min_step:.3e}; tried: "
                    + " | ".join(tried), load=lam, step=dlam / cut,
                    residual_history=hist, tried=tried)
    if last is None:   # lam0 == lam1: nothing to do, but report the state honestly
        last = newton(lambda z: problem.energy(z, q),
                      lambda z: problem.residual_and_tangent(z, q),
                      solver, x, force_scale=force_scale, **opts)
        count_newton(work, last)
    return PathResult(x, lam, steps, last, timings)
