"""Richardson extrapolation and Pareto fronts for mesh and step ladders (NUMERICS.md 3).

Design: pure numpy on plain sequences.  From three values q at element sizes h (coarse to
fine) the observed rate p solves (q1 - q2)/(q2 - q3) = (h1^p - h2^p)/(h2^p - h3^p); a
bracketed bisection in [lo, hi] finds it, and when the data bracket no rate (non-monotone,
or outside the bracket) the rate is reported as undetermined and p = 2 is ASSUMED and
flagged.  q_ext = q3 + (q3 - q2)/((h2/h3)^p - 1), error bar |q_ext - q3|.  For data of the
form q = q* + C h^p (any three sizes) both p and q* are recovered exactly.
"""
from __future__ import annotations

import math

import numpy as np


def observed_rate(q, h, lo=0.2, hi=8.0):
    """Observed convergence rate p from three values q [3] at sizes h [3] (h1 > h2 > h3); None if
    the data bracket no rate in [lo, hi]."""
    q1, q2, q3 = q
    h1, h2, h3 = h
    if q2 == q3 or q1 == q2:
        return None
    target = (q1 - q2) / (q2 - q3)

    def f(p):
        return (h1 ** p - h2 ** p) / (h2 ** p - h3 ** p) - target

    a, b = lo, hi
    fa, fb = f(a), f(b)
    if not (np.isfinite(fa) and np.isfinite(fb)) or fa * fb > 0:
        return None
    for _ in range(200):
        m = 0.5 * (a + b)
        fm = f(m)
        if fa * fm <= 0:
            b, fb = m, fm
        else:
            a, fa = m, fm
    return 0.5 * (a + b)


def richardson(q, h):
    """dict(value, rate, rate_assumed, error_bar) from the three finest (q, h)."""
    q, h = np.asarray(q, float)[-3:], np.asarray(h, float)[-3:]
    p = observed_rate(q, h)
    assumed = p is None
    p = 2.0 if assumed else p
    r = h[1] / h[2]
    ext = q[2] + (q[2] - q[1]) / (r ** p - 1.0)
    return dict(value=float(ext), rate=float(p), rate_assumed=assumed, error_bar=float(abs(ext - q[2])))


def pareto(points):
    """Indices of the non-dominated (time, error) points, by increasing time."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front
