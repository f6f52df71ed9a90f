"""Calibration of the one free stiffness, mu_e/NkT, to the paper's square actuator.

Design: the target is the maximum |twist| of the full 3-D ramp 290 -> 320 K of the config's
actuator (STUDIES.md: a = 200 um, b = c = a/2, L = 1 mm, pH 2, truncated mixing), 4.837 rad.
The unknown is x = log(mu_e/NkT); g(x) = max twist(x) - target is found by a secant
iteration that switches to regula falsi (Illinois) once a sign change brackets the root.
Every evaluation is one full 3-D ramp (`models.full3d.simulate`), so the evaluation count is
the budget; each is recorded (ratio, max twist, runtime, DOFs, snaps). The sensitivity
d(max twist)/d log(mu ratio) is the secant slope of the two evaluations closest to the root.
"""
from __future__ import annotations

import dataclasses
import math
import time
from typing import Callable, Optional

import numpy as np

PAPER_MAX_TWIST_RAD = 4.837


def max_twist(cfg, shear_ratio: float, progress: Optional[Callable] = None) -> dict:
    """One 3-D ramp of cfg's actuator with mu_e/NkT = shear_ratio; returns a plain record."""
    from twistopt.models.full3d import simulate, spec_from_config

    spec = dataclasses.replace(spec_from_config(cfg), elastomer_shear_ratio=float(shear_ratio))
    s = cfg.solver
    t0 = time.perf_counter()
    res = simulate(spec, cfg.load.T_start_K, cfg.load.T_end_K, linear=s.linear, progress=progress,
                   step=s.step_K, min_step=s.min_step_K, max_step=s.max_step_K, rtol=s.rtol,
                   max_newton=s.max_newton, moments=False)     # a twist-only scene
    tw = np.array([h["twist"] for h in res["history"]])
    k = int(np.argmax(np.abs(tw)))
    return dict(shear_ratio=float(shear_ratio), log_shear_ratio=math.log(shear_ratio),
                max_twist_rad=float(abs(tw[k])), T_at_max_K=float(res["history"][k]["T"]),
                final_twist_rad=float(tw[-1]), runtime_s=time.perf_counter() - t0,
                dofs=res["model"].dofs, elements=res["model"].elements,
                snaps=res["snaps"], steps=len(res["history"]))


def check_settings(target: float, rtol: float, max_evaluations: int, names=("target", "rtol", "max_evaluations")):
    """ValueError naming the setting, its value and the allowed range; before any file or ramp."""
    if not (math.isfinite(target) and 0 < target <= 1e3):
        raise ValueError(f"{names[0]} = {target!r} is out of range; allowed: > 0 and <= 1000 rad")
    if not (math.isfinite(rtol) and 0 < rtol < 1):
        raise ValueError(f"{names[1]} = {rtol!r} is out of range; allowed: > 0 and < 1 (relative, on the twist)")
    if not 2 <= max_evaluations <= 100:
        raise ValueError(f"{names[2]} = {max_evaluations!r} is out of range; allowed: 2 .. 100 ramps")


def calibrate(cfg, *, target: float = PAPER_MAX_TWIST_RAD, x0: Optional[float] = None, dx: float = 0.25,
              rtol: float = 2e-3, max_evaluations: int = 6, evaluate: Callable = None,
              on_evaluation: Optional[Callable] = None, previous=(), progress: Optional[Callable] = None) -> dict:
    """Find mu_e/NkT with max twist = target [rad] (relative tolerance rtol on the twist).

    x0: starting log ratio (default: the config's); dx: first secant step in log ratio.
    evaluate(cfg, ratio) -> record (default `max_twist`; injectable for tests).
    previous: records of an interrupted run of the same config (evaluations.json); an
    evaluation at one of their ratios is taken from them instead of re-run (marked reused).
    Returns a dict with the value, the sensitivity, every evaluation and whether it converged.
    """
    check_settings(target, rtol, max_evaluations)
    evaluate = evaluate or max_twist
    x0 = math.log(cfg.material.elastomer_shear_ratio) if x0 is None else float(x0)
    evals: list = []

    memo = {round(float(r["log_shear_ratio"]), 12): r for r in previous}

    def g(x):
        old = memo.get(round(x, 12))
        rec = dict(old, reused=True) if old is not None else evaluate(cfg, math.exp(x), progress)
        rec = dict(rec, residual_rad=rec["max_twist_rad"] - target)
        evals.append(rec)
        if on_evaluation is not None:
            on_evaluation(rec, evals)
        return rec["residual_rad"]

    pts = [(x0, g(x0))]
    # the first step goes the way that reduces |g| if the twist falls as mu_e rises, as measured
    # in the paper's range (calibration.json's sensitivity -8.2 rad per log ratio; the graded
    # table of docs/measurements.md): too little twist -> a softer elastomer.  The second
    # evaluation's slope corrects it if not.
    pts.append((x0 + (-dx if pts[0][1] < 0 else dx), None))
    pts[-1] = (pts[-1][0], g(pts[-1][0]))
    while abs(evals[-1]["residual_rad"]) > rtol * target and len(evals) < max_evaluations:
        # Brackets are neighbours in x with a sign change.  The twist need not be monotone in
        # mu_e (the branch past the transition changes), so the pair of smallest residuals need
        # not be neighbours: regula falsi on such a pair kept returning to one point (measured on
        # the graded mesh: 0.8142 three times).  Take the neighbouring pair nearest the root.
        brackets = _sign_brackets(pts)
        if brackets:        # regula falsi inside the bracket, kept off its ends
            (xp, gp), (xq, gq) = min(brackets, key=lambda pq: abs(pq[0][1]) + abs(pq[1][1]))
            xn = xp - gp * (xp - xq) / (gp - gq)
            lo, hi = min(xp, xq), max(xp, xq)
            xn = min(max(xn, lo + 0.1 * (hi - lo)), hi - 0.1 * (hi - lo))
        else:               # secant on the last two, extrapolation capped at 4 steps
            (xa, ga), (xb, gb) = pts[-2], pts[-1]
            if gb == ga:
                break
            xn = xb - gb * (xb - xa) / (gb - ga)
            xn = min(max(xn, xb - 4 * abs(xb - xa)), xb + 4 * abs(xb - xa))
        pts.append((xn, g(xn)))
    best = min(evals, key=lambda e: abs(e["residual_rad"]))
    by_distance = sorted(evals, key=lambda e: abs(e["log_shear_ratio"] - best["log_shear_ratio"]))
    e1, e2 = by_distance[0], by_distance[1]
    sens = (e1["max_twist_rad"] - e2["max_twist_rad"]) / (e1["log_shear_ratio"] - e2["log_shear_ratio"])
    converged = abs(best["residual_rad"]) <= rtol * target
    bracket = _tightest_bracket(evals)
    if converged:
        value, value_kind = best["shear_ratio"], "evaluated"
    elif bracket:
        # interpolate inside the tightest bracket of neighbours.  The secant of the two closest
        # evaluations can lie on one side of a jump and extrapolate across it (measured on
        # refinement 2: it gave 0.889, where the twist is 4.67 rad, for a target between 0.8774
        # and 0.8791)
        p, q = bracket
        xp, gp, xq, gq = p["log_shear_ratio"], p["residual_rad"], q["log_shear_ratio"], q["residual_rad"]
        value = math.exp(xp - gp * (xq - xp) / (gq - gp))
        value_kind = "linear interpolation in log ratio inside the tightest bracket of the target (not evaluated)"
    else:               # linear interpolation of the two closest evaluations
        value = math.exp(e1["log_shear_ratio"] - e1["residual_rad"] / sens if sens != 0 else e1["log_shear_ratio"])
        value_kind = "linear interpolation in log ratio of the two evaluations closest to the target (not evaluated)"
    jump = None if converged else _jump(evals, target, rtol)
    return dict(elastomer_shear_ratio=value,
                best_evaluated_ratio=best["shear_ratio"], best_evaluated_twist_rad=best["max_twist_rad"],
                converged=converged, value_kind=value_kind, target_max_twist_rad=target, rtol=rtol,
                sensitivity_rad_per_log_ratio=sens,
                sensitivity_note="d(max twist)/d log(mu_e/NkT), secant of the two evaluations closest "
                                 "to the root", jump=jump, evaluations=evals)


#: A bracket narrower than this (in log ratio) whose ends differ by more than JUMP_FRACTION of the
#: target, or (by more than 2 rtol of it) with a secant JUMP_STEEPNESS times steeper than the median
#: of the other neighbouring evaluations', is a jump of the max twist (a change of branch or of the
#: sequence of snaps), not a slope the search can follow.  Measured on refinement 2: smooth secants
#: -5.3 .. -7.8 rad per log ratio, and 0.19 rad (4 % of the target) between 0.8774 and 0.8791, -101.
JUMP_WIDTH = 1e-2
JUMP_FRACTION = 0.1
JUMP_STEEPNESS = 5.0


def _sign_brackets(points):
    """Neighbours in x of the points (x, g, ...) whose residuals g change sign: [(p, q), ...]."""
    ordered = sorted(points, key=lambda p: p[0])
    return [(p, q) for p, q in zip(ordered, ordered[1:]) if p[1] * q[1] < 0]


def _secant(p, q) -> float:
    return (q["max_twist_rad"] - p["max_twist_rad"]) / (q["log_shear_ratio"] - p["log_shear_ratio"])


def _tightest_bracket(evals):
    """(p, q): the neighbouring evaluations (in log ratio) whose residuals change sign with the
    smallest gap between them, or None."""
    brackets = _sign_brackets([(e["log_shear_ratio"], e["residual_rad"], e) for e in evals])
    if not brackets:
        return None
    (_, _, p), (_, _, q) = min(brackets, key=lambda pq: pq[1][0] - pq[0][0])
    return p, q


def _jump(evals, target, rtol=2e-3):
    """dict(ratios, twists, message) of the tightest sign-changing bracket if it is a jump, else None."""
    bracket = _tightest_bracket(evals)
    if bracket is None:
        return None
    p, q = bracket
    step = abs(q["max_twist_rad"] - p["max_twist_rad"])
    if q["log_shear_ratio"] - p["log_shear_ratio"] > JUMP_WIDTH or step <= 2 * rtol * target:
        return None
    ordered = sorted(evals, key=lambda e: e["log_shear_ratio"])
    others = [abs(_secant(a, b)) for a, b in zip(ordered, ordered[1:])
              if a is not p and b["log_shear_ratio"] > a["log_shear_ratio"]]
    steep = len(others) >= 2 and abs(_secant(p, q)) > JUMP_STEEPNESS * float(np.median(others))
    if step < JUMP_FRACTION * target and not steep:
        return None
    return dict(ratios=[p["shear_ratio"], q["shear_ratio"]], twists_rad=[p["max_twist_rad"], q["max_twist_rad"]],
                message=f"the max twist jumps from {p['max_twist_rad']:.4g} to {q['max_twist_rad']:.4g} rad between "
                        f"mu_e/NkT = {p['shear_ratio']:.6g} and {q['shear_ratio']:.6g} (a change of branch or of the "
                        f"snaps, secant {_secant(p, q):.3g} rad per log ratio): no ratio matches the target "
                        f"{target:g} rad to {rtol:g} on this mesh")
