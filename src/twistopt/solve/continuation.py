"""Load ramps that pass limit points: adaptive stepping, then a deliberate snap.

At a limit point of the equilibrium path (the gel's volume transition, NUMERICS.md 1)
no nearby equilibrium exists past the critical load, so adaptive stepping stalls with
ever smaller steps. `ramp` then leaves the branch on purpose: from the last converged
state it minimises the energy at lam + snap_step with the globalised Newton (Armijo
line search on the energy, tangent shifted positive definite where indefinite), which
lands on the lower-energy state of the next branch, records the snap, and resumes
stepping. If none of the minimisations converges and the caller gave a curvature step,
a last one at lam + snap_step adds negative-curvature steps (Newton policy "curvature")
with a larger budget: a minimisation that sits near a saddle of the energy creeps with
the shifted steps alone. If that does not converge either, Newton with descent-only shifts
polishes the attempt that ended nearest equilibrium (a pure minimisation also creeps beside
a minimum with a very soft mode, `_polish`). If that fails too, the original `SolveFailure`
is re-raised with every snap attempt added to what was tried.  A caller may give the snaps'
pure minimisations a path extrapolation (`newton`'s option ``extrapolate``; the 3-D model's
follows rotations about the rod's axis).
"""
from __future__ import annotations

import math
from typing import Callable, NamedTuple, Optional

import numpy as np

from .newton import newton
from .stepping import EquilibriumProblem, SolveFailure, add_timings, count_newton, inertia_at, load_path


#: Fractions of snap_step tried in turn by a snap (the first minimisation that converges wins).
SNAP_LADDER = (1.0, 0.2, 0.04)


class Snap(NamedTuple):
    load_before: float
    load_after: float
    iterations: int
    negative_eigenvalues: Optional[int]


class RampResult(NamedTuple):
    x: np.ndarray
    load: float
    snaps: list
    timings: dict


def ramp(problem: EquilibriumProblem, solver, x0, lam0: float, lam1: float, *, step: float,
         min_step: float, max_step: float, force_scale: Optional[float], rtol: float = 1e-8,
         max_newton: int = 30, snap_step: float = 0.25, snap_iterations: int = 300,
         callback: Optional[Callable] = None, on_snap: Optional[Callable] = None,
         newton_options: Optional[dict] = None, retry_unpredicted: bool = False,
         work: Optional[dict] = None, timings: Optional[dict] = None,
         curvature_step: Optional[float] = None, curvature_iterations: int = 3000,
         polish_iterations: int = 50, polish_saddles: bool = False,
         snap_extrapolate: Optional[Callable] = None) -> RampResult:
    """Follow equilibria from (x0, lam0) to lam1, snapping past limit points.

    callback(lam, x, newton_result) after every converged state (snaps included);
    on_snap(Snap) after each snap, before its callback.
    newton_options: extra options of the stepping's Newton (default indefinite = "positive":
    pure minimisation); a snap always minimises (indefinite = "positive").
    retry_unpredicted, work, timings: `stepping.load_path`'s options (work and timings also
    count the snaps' Newton, and keep the work of paths that ended in a snap).
    curvature_step: the first negative-curvature step [state units] of the last snap attempt
    (None: no such attempt); curvature_iterations: its Newton budget.
    polish_iterations: when every snap minimisation fails, Newton with descent-only shifts gets this
    many iterations from the attempt that ended nearest equilibrium (0: none); see `_polish`.
    polish_saddles: accept a polished state with negative eigenvalues (a caller that leaves saddles
    itself, e.g. the reduced ramp); else such a state is refused.
    snap_extrapolate: path extrapolation of the snaps' pure minimisations (`newton`'s option
    `extrapolate`; None: none).
    """
    if not (snap_step > 0 and math.isfinite(snap_step)):
        raise ValueError(f"snap_step must be finite and > 0, got {snap_step}")
    sign = 1.0 if lam1 >= lam0 else -1.0
    last = dict(lam=float(lam0), x=np.array(x0, dtype=np.float64))
    snaps: list = []
    timings = {} if timings is None else timings
    opts = {"indefinite": "positive", **(newton_options or {}), "rtol": rtol, "max_iter": max_newton}

    def record(lam, x, res):
        last.update(lam=float(lam), x=np.array(x))
        if callback is not None:
            callback(lam, x, res)

    while sign * (lam1 - last["lam"]) > 1e-12 * max(abs(lam1 - lam0), 1.0):
        try:
            path = load_path(problem, solver, last["x"], last["lam"], lam1, step=step, min_step=min_step,
                             max_step=max_step, force_scale=force_scale, callback=record,
                             newton_options=opts, retry_unpredicted=retry_unpredicted, work=work,
                             timings=timings)
            last.update(lam=float(path.load), x=np.array(path.x))
        except SolveFailure as fail:
            # Snap: minimise the energy a little further on.  If the minimisation does not
            # converge there, try closer to the last equilibrium (snap_step / 5, / 25) before
            # giving up: a short snap lands in a nearer basin.  Last, if the caller gave a
            # curvature step, the full snap_step once more with negative-curvature steps.
            tries = [(frac, dict(max_iter=snap_iterations, indefinite="positive", extrapolate=snap_extrapolate))
                     for frac in SNAP_LADDER]
            if curvature_step is not None:
                tries.append((1.0, dict(max_iter=curvature_iterations, indefinite="curvature",
                                        curvature_step=curvature_step)))
            attempts, results = [], []        # what each attempt did; (load, NewtonResult) of each
            for frac, how in tries:
                lam_new = last["lam"] + sign * min(snap_step * frac, abs(lam1 - last["lam"]))
                q = problem.load(lam_new)
                res = newton(lambda z: problem.energy(z, q), lambda z: problem.residual_and_tangent(z, q),
                             solver, last["x"], rtol=rtol, force_scale=force_scale, **how)
                count_newton(work, res)
                add_timings(timings, res.timings)
                results.append((lam_new, res))
                attempts.append(f"energy minimisation at load {lam_new:.6g}: {res.message}"
                                if how["indefinite"] == "positive" else
                                f"energy minimisation with negative-curvature steps at load {lam_new:.6g}: "
                                f"{res.message} ({res.curvature_steps} curvature steps)")
                if res.converged:
                    break
            if not res.converged and polish_iterations > 0:
                res, lam_new, note = _polish(problem, solver, results, rtol=rtol, force_scale=force_scale,
                                             max_iter=polish_iterations, saddles=polish_saddles)
                count_newton(work, res)
                add_timings(timings, res.timings)
                attempts.append(note)
            if not res.converged:
                raise SolveFailure(
                    f"{fail} | snap from the last equilibrium at {last['lam']:.6g}: " + " | ".join(attempts),
                    load=fail.load, step=fail.step, residual_history=fail.residual_history,
                    tried=list(fail.tried) + [f"snap by {a}" for a in attempts]) from None
            snap = Snap(last["lam"], lam_new, res.iterations, res.negative_eigenvalues)
            snaps.append(snap)
            if on_snap is not None:
                on_snap(snap)
            record(lam_new, res.x, res)
    return RampResult(last["x"], last["lam"], snaps, timings)


def _polish(problem: EquilibriumProblem, solver, results, *, rtol, force_scale, max_iter, saddles=False):
    """Newton with shifts only where the step is not a descent direction ("shift"), from the snap
    attempt (results: (load, NewtonResult) of each) that ended with the smallest residual, kept only if
    it lands on a stable state (or, with `saddles`, on any equilibrium).

    A pure minimisation (policy "positive") shifts the tangent whenever the iterate's tangent is
    indefinite.  Beside a stable minimum with a very soft mode the iterates keep crossing into the
    indefinite region, and every shifted step shortens the soft component: the random reduced design
    rand2-4 (n = 8, pH 11.9, exact mixing) crept for 3,000 iterations at |r| ~ 3e-5 at 309.68 K, where
    this polish converged in 11 iterations to a state whose lowest tangent eigenvalue is +8e-5
    (/work/s21/exp/r24_chain.py, from the 3,000-iteration pure minimisation at 309.68 K; from the
    ramp's curvature attempt it lands on a saddle with one negative eigenvalue, which the reduced
    ramp leaves along its softest mode).  A state with negative eigenvalues (a saddle) is refused
    unless `saddles` (the caller leaves saddles itself); the returned result carries the inertia of
    K at the state.  The inertia is unknown with the scipy fallback (None), then accepted as the
    stepping accepts its states.  Returns (NewtonResult, load, attempt note)."""
    def last_residual(r):
        h = r.residual_history
        return h[-1] if h and math.isfinite(h[-1]) else math.inf
    lam, start = min(results, key=lambda item: last_residual(item[1]))
    rn = last_residual(start)
    q = problem.load(lam)
    res = newton(lambda z: problem.energy(z, q), lambda z: problem.residual_and_tangent(z, q), solver, start.x,
                 rtol=rtol, force_scale=force_scale, max_iter=max_iter, indefinite="shift")
    what = f"Newton with descent-only shifts from the nearest attempt (|r| = {rn:.3e}) at load {lam:.6g}: "
    if not res.converged:
        return res, lam, what + res.message
    neg = inertia_at(problem, solver, res.x, q)
    if neg and not saddles:
        return res._replace(converged=False), lam, what + f"{res.message}, but a saddle ({neg} negative eigenvalues)"
    return res._replace(negative_eigenvalues=neg), lam, what + res.message
