"""The design optimisation: polygon counts by enumeration, a box-constrained continuous
optimisation per n, a minimum-strip-moment constraint by augmented Lagrangian, and a
checkpoint after every iteration.

Design: for each n in `settings.polygons` an evaluator (`objectives.ReducedEvaluator` or
any object with evaluate/state/restore) maps the unit box z to the objective J (to
maximise) and the strip moment |M|.  The inner problem minimises

    F(z) = -J(z)/J_ref + PHR(g(z); lam, rho),   g = 1 - |M(z)| / M_min  (<= 0 feasible),

PHR(g) = (rho/2) max(0, g + lam/rho)^2 - lam^2/(2 rho) (Powell-Hestenes-Rockafellar), with
L-BFGS-B or adam (`optimizers`); after each inner run lam <- max(0, lam + rho g), until
g <= constraint_tol.  Without a moment constraint there is one inner run.  The start
point is the paper's design (b = c = a/2, offset 0, L = 5a) clipped into the box, so the
per-n result is never worse than the paper's design under the same constraints.

After every iteration: one progress line, history.csv rewritten atomically, and
checkpoint.json rewritten atomically (finished n results, the running n's optimiser
state, multiplier, scale, evaluator warm state and history).  `optimise(...)` on a folder
holding a checkpoint of the same problem resumes where it stopped and loses nothing:
the resumed run performs the same iterations as an uninterrupted one.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from typing import Callable, Optional

import numpy as np

from twistopt.design.optimizers import METHODS, make_optimizer
from twistopt.design.space import DesignSpace
from twistopt.io.files import prepare_output_dir, write_csv_atomic, write_json_atomic

CHECKPOINT = "checkpoint.json"
HISTORY = "history.csv"
HISTORY_COLUMNS = ("polygon", "outer", "iteration", "evaluations", "merit", "objective", "twist_rad",
                   "twist_rate_rad_per_m", "strip_moment_Nm", "constraint", "multiplier",
                   "edge_um", "strip_aspect", "strip_fraction", "offset_um", "length_mm")


@dataclass(frozen=True)
class DesignSettings:
    """Optimiser settings (validated at construction; SI for the moment)."""
    polygons: tuple = (3, 4, 5, 6)
    method: str = "lbfgsb"
    max_iterations: int = 8
    tol: float = 1e-5
    learning_rate: float = 0.05
    min_strip_moment: float = 0.0       # [N m]; 0 = no moment constraint
    penalty: float = 10.0
    outer_iterations: int = 4
    constraint_tol: float = 1e-3

    def __post_init__(self):
        ps = tuple(int(p) for p in self.polygons)
        if not ps or any(p < 3 or p > 8 for p in ps) or len(set(ps)) != len(ps):
            raise ValueError(f"polygons = {self.polygons!r} must be distinct integers in 3..8")
        object.__setattr__(self, "polygons", ps)
        if self.method not in METHODS:
            raise ValueError(f"method = {self.method!r} is not available (allowed: {', '.join(METHODS)})")
        for name, lo in (("max_iterations", 1), ("outer_iterations", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or v < lo:
                raise ValueError(f"{name} = {v!r} must be an integer >= {lo}")
        for name in ("tol", "learning_rate", "penalty", "constraint_tol"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} = {v!r} must be finite and > 0")
        if not (np.isfinite(self.min_strip_moment) and self.min_strip_moment >= 0):
            raise ValueError(f"min_strip_moment = {self.min_strip_moment!r} N m must be finite and >= 0")


class Interrupted(RuntimeError):
    """Raised by an on_iteration hook to stop a run (the checkpoint is already written)."""


def paper_start(space: DesignSpace) -> np.ndarray:
    """z of the paper's design (b/c = 1, c/a = 1/2, offset 0, L/a = 5), clipped into the box."""
    return space.z_of_ratios(strip_aspect=1.0, strip_fraction=0.5, offset_ratio=0.0, length_ratio=5.0)


def _fingerprint(space, settings, extra) -> str:
    blob = json.dumps(dict(space=asdict(space), settings=asdict(settings), extra=extra), sort_keys=True,
                      default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _row(n, outer, it, evals, merit, ev, g, lam):
    d = ev.design
    return [n, outer, it, evals, float(merit), ev.objective, ev.twist, ev.twist_rate, ev.strip_moment,
            float(g), float(lam), d[0] * 1e6, d[1], d[2], d[3] * 1e6, d[4] * 1e3]


class _Problem:
    """The merit function of one inner run, with an evaluation cache keyed by z."""

    def __init__(self, evaluator, scale, m_min, lam, rho):   # attributes are set per inner run
        self.ev, self.scale, self.m_min, self.lam, self.rho = evaluator, scale, m_min, lam, rho
        self.cache: dict = {}
        self.failures: list = []
        self.last_merit = 0.0

    def constraint(self, e):
        return 1.0 - e.moment_magnitude / self.m_min if self.m_min > 0 else -1.0

    def merit(self, e):
        f = -e.objective / self.scale
        g = np.zeros_like(e.objective_grad) - e.objective_grad / self.scale
        if self.m_min > 0:
            c = self.constraint(e)
            t = max(0.0, c + self.lam / self.rho)
            f += 0.5 * self.rho * t * t - self.lam ** 2 / (2 * self.rho)
            g = g + self.rho * t * (-e.moment_grad / self.m_min)
        return f, g

    def __call__(self, z):
        key = np.asarray(z, np.float64).tobytes()
        if key in self.cache:        # e.g. the optimiser's first call at the start point
            f, g = self.merit(self.cache[key])
            self.last_merit = float(f)
            return f, g
        try:
            e = self.ev.evaluate(z)
        except RuntimeError as err:
            # A trial point where the model finds no equilibrium (e.g. a line-search step far
            # from the warm state): a merit far above any reached value and no slope, so the
            # line search rejects it and backtracks.  Recorded, never silent.
            self.failures.append(f"z = {np.asarray(z).tolist()}: {str(err).splitlines()[0]}")
            return 1e6 + abs(self.last_merit), np.zeros(np.size(z))
        self.cache[np.asarray(z, np.float64).tobytes()] = e
        f, g = self.merit(e)
        self.last_merit = float(f)
        return f, g

    def at(self, z):
        """The evaluation at an accepted z (cached; else evaluated without moving the warm state)."""
        key = np.asarray(z, np.float64).tobytes()
        if key not in self.cache:
            self.cache[key] = self.ev.evaluate(np.asarray(z, np.float64), update_warm=False)
        return self.cache[key]


def optimise(make_evaluator: Callable[[int], object], space: DesignSpace, settings: DesignSettings,
             out_dir=None, *, progress: Optional[Callable[[str], None]] = None,
             on_iteration: Optional[Callable[[dict], None]] = None, fingerprint_extra=None) -> dict:
    """Run (or resume) the enumeration over n; returns dict(per_n=[...], best=..., history=[...]).

    make_evaluator(n) -> evaluator; out_dir: folder for checkpoint.json and history.csv
    (None: no files, no resume); on_iteration(row_dict) is called after each checkpoint
    (raise `Interrupted` there to stop a run; a later call resumes).
    """
    out = prepare_output_dir(out_dir) if out_dir is not None else None
    fp = _fingerprint(space, settings, fingerprint_extra)
    ck = dict(fingerprint=fp, done=[], history=[], current=None)
    if out is not None and (out / CHECKPOINT).exists():
        old = json.loads((out / CHECKPOINT).read_text())
        if old.get("fingerprint") != fp:
            raise ValueError(f"{out / CHECKPOINT}: checkpoint of a different problem (fingerprint "
                             f"{old.get('fingerprint')!r}, this run {fp!r}); use a fresh --out folder")
        ck = old

    def save():
        if out is None:
            return
        write_csv_atomic(out / HISTORY, HISTORY_COLUMNS, ck["history"])
        write_json_atomic(out / CHECKPOINT, ck)

    # One merit object and one optimiser for the whole run: its jitted update is compiled
    # once; the evaluator, scale and multiplier of the merit change per n / outer iteration.
    prob = _Problem(None, 1.0, float(settings.min_strip_moment), 0.0, settings.penalty)
    opts = dict(tol=settings.tol)
    if settings.method == "adam":
        opts["learning_rate"] = settings.learning_rate
    k = len(space.free)
    opt = make_optimizer(settings.method, prob, np.zeros(k), np.ones(k), **opts)
    done_n = {r["polygon"] for r in ck["done"]}
    for n in settings.polygons:
        if n in done_n:
            continue
        ck["done"].append(_optimise_one(n, make_evaluator(n), space, settings, ck, save, progress,
                                        on_iteration, prob, opt))
        ck["current"] = None
        save()
    feasible = [r for r in ck["done"] if r["constraint_satisfied"]]
    pool = feasible if feasible else ck["done"]
    best = max(pool, key=lambda r: r["objective"]) if feasible else min(pool, key=lambda r: r["constraint"])
    return dict(per_n=ck["done"], best=best, history=ck["history"], any_feasible=bool(feasible))


def _optimise_one(n, evaluator, space, settings, ck, save, progress, on_iteration, prob, opt) -> dict:
    m_min = float(settings.min_strip_moment)
    z0 = paper_start(space)
    start_eval = None                 # (z0 key, Evaluation): reused by the first inner run
    cur = ck.get("current")
    if cur is not None and cur["polygon"] == n:       # resume this n
        evaluator.restore(cur["evaluator"])
        start = dict(cur["start"])
        outer, lam, scale = cur["outer"], cur["multiplier"], cur["scale"]
        blob, it0 = cur["optimizer"], cur["iteration"]
        z0 = np.asarray(cur.get("z0", z0), dtype=np.float64)
        evals0 = int(cur.get("evaluations", 0))
    else:
        e0 = evaluator.evaluate(z0)
        start_eval = (np.asarray(z0, np.float64).tobytes(), e0)
        start = dict(objective=e0.objective, strip_moment=e0.strip_moment, twist=e0.twist,
                     design=np.asarray(e0.design).tolist())
        scale = max(abs(e0.objective), 1e-300)
        outer, lam, blob, it0, evals0 = 0, 0.0, None, 0, 0
    rho = settings.penalty
    while True:
        prob.ev, prob.scale, prob.lam, prob.rho, prob.cache = evaluator, scale, lam, rho, {}
        if start_eval is not None:
            prob.cache[start_eval[0]] = start_eval[1]
            start_eval = None
        prob.failures, prob.last_merit = [], 0.0
        opt.counter["evaluations"] = 0
        if blob is None:
            z, state = opt.init(z0)
            it0 = 0
        else:
            z, state = opt.load(blob, z0)
            opt.counter["evaluations"] = evals0
        converged = opt.converged(z, state) if it0 else False
        it = it0
        while it < settings.max_iterations and not converged:
            z, state = opt.step(z, state)
            it += 1
            e = prob.at(z)
            g = prob.constraint(e)
            merit = opt.value(state)
            converged = opt.converged(z, state) or opt.failed(state)
            row = _row(n, outer, it, opt.counter.get("evaluations", 0), merit, e, g, lam)
            ck["history"].append(row)
            ck["current"] = dict(polygon=n, outer=outer, iteration=it, multiplier=lam, scale=scale,
                                 start=start, optimizer=opt.dump(z, state), evaluator=evaluator.state(),
                                 z0=np.asarray(z0).tolist(), evaluations=opt.counter.get("evaluations", 0))
            save()
            if progress is not None:
                progress(f"n = {n}  outer {outer}  it {it:3d}  objective {e.objective:+.6g}  "
                         f"|M| {e.moment_magnitude:.4e} N m  constraint {g:+.3e}  "
                         f"z = [{', '.join(f'{v:.4f}' for v in np.asarray(z))}]")
            if on_iteration is not None:
                on_iteration(dict(zip(HISTORY_COLUMNS, row)))
        e = prob.at(z)
        g = prob.constraint(e)
        result = dict(polygon=n, z=np.asarray(z).tolist(), design=np.asarray(e.design).tolist(),
                      objective=e.objective, twist_rad=e.twist, twist_rate_rad_per_m=e.twist_rate,
                      strip_moment_Nm=e.strip_moment, constraint=float(g),
                      constraint_satisfied=bool(m_min <= 0 or g <= settings.constraint_tol),
                      min_strip_moment_Nm=m_min, multiplier=lam, outer_iterations=outer + 1,
                      iterations=it, converged=bool(converged), start=start,
                      failed_evaluations=list(prob.failures),
                      model=getattr(evaluator, "model_kind", "custom"))
        if m_min <= 0 or outer + 1 >= settings.outer_iterations or (g <= settings.constraint_tol and
                                                                       (lam == 0.0 or converged)):
            return result
        lam = max(0.0, lam + rho * g)
        outer += 1
        z0, blob = np.asarray(z), None        # warm-start the next inner run at the last point
        ck["current"] = dict(polygon=n, outer=outer, iteration=0, multiplier=lam, scale=scale, start=start,
                             optimizer=None, evaluator=evaluator.state(), z0=np.asarray(z0).tolist())
        save()
