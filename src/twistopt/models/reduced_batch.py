"""The reduced model's temperature ramp as one jit-compiled, vmap-able JAX function.

Why: `reduced.solve_ramp` follows the path on the host (sparse factorisation, adaptive
steps, Python control flow): every Newton iteration pays dispatches and host round trips,
and designs can only be looped over.  A section is small (the level-1 square has 145 free
DOFs), so dense Cholesky factors cost less than those round trips; with them the whole ramp
-- every step, every Newton iteration, every snap -- is one XLA program, run design after
design or `jax.vmap`-ed over designs of one topology (issue 4, "Batched evaluation").

Method: the algorithm of `solve_ramp` (`solve.continuation.ramp`), written with lax loops:
- between output temperatures, adaptive steps (start `step`, x1.5 after a step that took
  <= 4 Newton iterations, /2 after a failed one, up to `max_step`); each step is tried from
  the quadratic predictor, then the tangent predictor K dx = -(r + dr/dT dT)
  (`stepping.load_path`'s default: no unpredicted retry); an attempt whose Newton needs more
  than `step_iterations` fails;
- below `min_step` a snap: energy minimisation from the last equilibrium at T + 0.25 K
  (then 0.05, 0.01 K: `continuation.SNAP_LADDER`) with `snap_iterations`, and last at 0.25 K
  again with `last_snap_iterations` (the host ramp's last attempts take negative-curvature
  steps and then polish with descent-only shifts, which this Newton takes throughout: what it
  lacks is budget, see LAST_SNAP_ITERATIONS);
- Newton on the energy as `solve.newton` ("shift"): the Newton step when it is a descent
  direction, else that of K + sigma I (the smallest x10 sigma that factors); Armijo
  backtracking on the energy (non-finite = inverted elements = reject, 16 eps |E| round-off
  allowance), a full step that halves ||r|| accepted as in `solve.newton`;
  converged when ||r|| <= rtol (dimensionless unknowns, force scale 1, as solve_ramp; or
  within 10 rtol once it stops halving) at a positive definite K;
- a converged saddle (the untwisted symmetric state past the twisting bifurcation, which
  the symmetric gradient cannot leave) is pushed along its softest mode with the sign
  convention of `reduced.leave_unstable_state` (tau takes the section's chirality) and
  minimised again; a push whose minimisation runs out of budget is retried from the saddle
  with the next push of `reduced.SEED_LADDER` (amplitudes 1, 0.1, 0.01, 0.3 with 400, 400,
  400, 1,500 iterations, as the host ramp);
- a ramp that cannot go on (all snap attempts failed) is marked failed from there: later
  outputs have converged = False and repeat the last converged output (never NaN);
  `failure_message` says where and with what residual.
Not differentiated through (while loops): gradients come from `reduced_gradient.reduced_outputs`
warm-started at the returned states `x`.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import jax
import jax.numpy as jnp
from threadpoolctl import threadpool_limits

from twistopt.models import reduced as R
from twistopt.models import reduced_diagnostics as RD
from twistopt.solve.continuation import SNAP_LADDER

#: The snap attempts' steps as fractions of snap_step: the host ramp's ladder, then the full step
#: once more with the last snap's budget.
SNAP_FRACTIONS = tuple(SNAP_LADDER) + (1.0,)

RTOL = R.NEWTON_OPTIONS["rtol"]
#: A residual within this factor of rtol that stopped halving for 3 iterations is converged
#: (the round-off floor; `solve.newton`'s stagnation rule).
STAGNATION = 10.0
#: Saddles (bifurcation seeds) allowed per minimisation before it is declared failed.
MAX_SEEDS = 3
#: Sections with at most this many free DOFs run the ramp with one BLAS thread.  The dense
#: Cholesky factors go to OpenBLAS, whose threads spin after each call and take the cores from
#: XLA's own threads evaluating the element kernels: on 2 cores one BLAS thread made the
#: level-1 ramps 1.3-2x faster (145, 217, 235 DOFs) and the level-2 square (481 DOFs) 10 %
#: slower (measured 2026-12-17; benchmarks/reduced_speed.py times both in one run).
SINGLE_BLAS_THREAD_MAX_DOFS = 300
#: Newton budget of the last snap attempt (the full snap step once more, after the ladder's
#: attempts with `snap_iterations` failed).  The random design rand2-4 (`twistopt stress --random 12
#: --seed 2`: n = 8, pH 11.9, exact mixing, refinement-2 section) stalls at 309.43 K; Newton with
#: descent-only shifts converges at 309.68 K in 441 iterations (/work/s21/exp/r24_try.py), past the
#: 400 of a plain snap, and the compiled ramp failed there.
LAST_SNAP_ITERATIONS = 1500


class BatchRamp(NamedTuple):
    """Arrays of a ramp (leading batch axis when batched): T [nT] K, theta [nT] rad,
    tau [nT] rad/m, lambda_z [nT], strip_moment [nT, nstrips] N m, core_moment [nT] N m,
    newton_iterations [nT] (summed over the steps to each T, failed attempts included),
    steps [nT] and snaps [nT] (accepted steps and snaps to each T), converged [nT] bool,
    residual [nT] (||r|| of the last Newton iterate to each T), x [nT, nfree] (the states,
    warm starts for gradients), asymmetry [nT] (`reduced_diagnostics.section_asymmetry` of each state,
    measured on the host after the run; None inside the compiled program)."""
    T: Any
    theta: Any
    tau: Any
    lambda_z: Any
    strip_moment: Any
    core_moment: Any
    newton_iterations: Any
    steps: Any
    snaps: Any
    converged: Any
    residual: Any
    x: Any
    asymmetry: Any = None


def _run_if(pred, fn, default, *operands):
    """fn(*operands) where pred, else default -- as a while loop of at most one trip, not
    lax.cond: under vmap a cond becomes a select that evaluates both branches for every design,
    while this loop runs only if some design of the batch needs fn (the rare, costly branches:
    indefinite tangents, saddle eigenvectors).  The operands pass an optimization barrier with
    the loop's predicate: without it XLA's loop-invariant code motion hoists fn out of the
    vmapped loop (whose predicate is no longer a constant after one trip), and the eigh and the
    LU ran at every Newton iteration of a batch (a batch of one design took 6x the plain ramp)."""
    def body(c):
        _, ops = jax.lax.optimization_barrier((c[0], operands))
        return jnp.zeros_like(c[0]), fn(*ops)

    return jax.lax.while_loop(lambda c: c[0], body, (pred, default))[1]


def _dense_tangent(data, rows, cols, n):
    """Full symmetric K from the upper-triangle CSR data of the model's pattern."""
    U = jnp.zeros((n, n), data.dtype).at[rows, cols].add(data)
    return U + U.T - jnp.diag(jnp.diag(U))


class Controls(NamedTuple):
    """Step controls of a ramp, dynamic (changing them does not recompile): as
    `reduced.solve_ramp` -- step, min_step, max_step, snap_step [K]; Newton budgets per
    step, per snap and for the last snap attempt."""
    step: Any = 1.0
    min_step: Any = 1e-2
    max_step: Any = 2.0
    step_iterations: Any = R.RAMP_STEP_ITERATIONS
    snap_step: Any = R.SNAP_STEP_K
    snap_iterations: Any = R.SNAP_ITERATIONS
    last_snap_iterations: Any = LAST_SNAP_ITERATIONS


def controls(**kw) -> Controls:
    """Checked `Controls` (one-line ValueError naming the bad value)."""
    c = Controls(**kw)
    for name in ("step", "min_step", "max_step", "snap_step"):
        v = float(getattr(c, name))
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0 K, got {v}")
    if not c.min_step <= c.step <= c.max_step:
        raise ValueError(f"need min_step <= step <= max_step, got {c.min_step}, {c.step}, {c.max_step}")
    for name in ("step_iterations", "snap_iterations", "last_snap_iterations"):
        v = getattr(c, name)
        if int(v) != v or int(v) < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {v}")
    return Controls(*(jnp.asarray(v, jnp.float64) for v in c[:3]), jnp.asarray(c.step_iterations, jnp.int32),
                    jnp.asarray(c.snap_step, jnp.float64), jnp.asarray(c.snap_iterations, jnp.int32),
                    jnp.asarray(c.last_snap_iterations, jnp.int32))


def build_ramp(am: R.ActuatorReduced, temperatures, *, rtol: float = RTOL, moments: bool = True,
               seed_ladder=R.SEED_LADDER):
    """(ramp, parts): ramp(design [5], material [4], pH, Controls) -> BatchRamp for one
    topology and one output temperature grid (static), not yet jitted; parts: its building
    blocks (energy, minimise) for tests.  `make_ramp` jits it.

    temperatures: [nT] K, monotonic, the first = the model's T0 (state x = 0 there).
    moments=False skips the moment integrals (a twist-only scene).
    seed_ladder: the pushes that leave a saddle, ((fraction of the amplitude, Newton budget), ...)
    in order (`reduced.SEED_LADDER`, the host ramp's): a push whose minimisation runs out of
    budget is retried from the saddle with the next.
    """
    if am.model.helical:
        raise ValueError("the compiled batch ramp takes the twist kinematics only (reduced_kinematics = 'twist'); "
                         "run the helical kinematics with reduced.solve_ramp")
    T = np.asarray(temperatures, dtype=np.float64)
    if T.ndim != 1 or T.size < 2 or abs(T[0] - am.settings.T0) > 1e-12:
        raise ValueError(f"temperatures must be a 1-D array of >= 2 values starting at T0 = "
                         f"{am.settings.T0} K, got {T[:3]}...")
    dT = np.diff(T)
    if not (np.all(dT > 0) or np.all(dT < 0)):
        raise ValueError("temperatures must be strictly increasing or strictly decreasing")
    sgn = float(np.sign(dT[0]))
    m, A, fns = am.model, am.model.args, am.model.fns
    n = m.nfree
    rows = jnp.asarray(np.repeat(np.arange(n), np.diff(m.indptr)))
    cols = jnp.asarray(m.indices)
    itau = int(np.searchsorted(m.free, m.ndof - 2))
    has_tau = itau < n and int(m.free[itau]) == m.ndof - 2
    chirality = float(am.topology.chirality)
    eps = float(np.finfo(np.float64).eps)
    seed_scales = np.array([float(f) for f, _ in seed_ladder])
    seed_budgets = np.array([int(b) for _, b in seed_ladder], dtype=np.int32)
    if seed_scales.size < 1 or not np.all(seed_scales > 0) or not np.all(seed_budgets >= 1):
        raise ValueError(f"seed_ladder must be ((fraction > 0, budget >= 1), ...), got {seed_ladder}")

    def energy(x, q):
        E = fns["energy_with_floor"](x, q, A)
        return jnp.where(jnp.isfinite(E), E, jnp.inf)

    def push(x_sad, w, q, k0):
        """The first push x_sad + f_k w of the ladder (k >= k0) that inverts no element
        -> (start, k, found)."""
        trials = x_sad[None, :] + jnp.asarray(seed_scales)[:, None] * w[None, :]
        ok = jax.vmap(lambda t: jnp.isfinite(energy(t, q)))(trials) & (jnp.arange(seed_scales.size) >= k0)
        k = jnp.argmax(ok)
        return trials[k], k.astype(jnp.int32), ok[k]

    def seed(x, q, K):
        """A saddle's softest mode of K, scaled and signed as `reduced.leave_unstable_state`
        (|tau ell| ~ 1e-3, tau with the chirality), and the first push along it."""
        v = jnp.linalg.eigh(K)[1][:, 0]
        if has_tau:
            s = chirality * jnp.where(v[itau] != 0.0, jnp.sign(v[itau]), 1.0)
            amp = 1e-3 / jnp.maximum(jnp.abs(v[itau]), 1e-3)
        else:
            s, amp = chirality, 1e-2
        w = s * amp * v
        return (w, *push(x, w, q, 0))

    def direction(K, r, pure):
        """(dx, K positive definite, Cholesky factor of K) as `solve.newton` with the "shift"
        policy: the Newton step (Cholesky; LU where K is indefinite) when it is a descent
        direction -- and only where K is positive definite if pure ("positive" policy, to
        leave a saddle) -- else the step of K + sigma I, sigma raised x10 from 1e-6 max|K_ii| until
        it factors."""
        L = jnp.linalg.cholesky(K)
        spd = jnp.all(jnp.isfinite(L))

        def indefinite(K, r, pure):
            dx = -jnp.linalg.solve(K, r)
            ok = ~pure & jnp.all(jnp.isfinite(dx)) & (jnp.dot(dx, r) < 0.0)
            d = jnp.max(jnp.abs(jnp.diag(K)))

            def shift_cond(c):
                Ls, sigma, k = c
                return ~ok & ~jnp.all(jnp.isfinite(Ls)) & (k < 16)

            def shift_body(c):
                _, sigma, k = c
                return jnp.linalg.cholesky(K + 10.0 * sigma * jnp.eye(n)), 10.0 * sigma, k + 1

            Ls, _, _ = jax.lax.while_loop(shift_cond, shift_body, (jnp.full_like(K, jnp.nan), 1e-7 * d, 0))
            dx_s = -jax.scipy.linalg.cho_solve((Ls, True), r)
            return jnp.where(ok, dx, jnp.where(jnp.isfinite(dx_s), dx_s, 0.0))

        dx_spd = -jax.scipy.linalg.cho_solve((L, True), r)
        dx = _run_if(~spd, indefinite, jnp.where(spd, dx_spd, 0.0), K, r, pure)
        return dx, spd, L

    def minimise(x0, q, budget, active):
        """Newton on the energy from x0 at Load q, at most budget steps (as `solve.newton`: the
        residual is checked once more after the last) -> (x, steps, ||r||, ok, Cholesky factor
        of K(x) when ok); does nothing when not active."""
        def body(s):
            x, it = s["x"], s["it"]
            r, data = fns["residual_and_tangent"](x, q, A)
            rn = jnp.linalg.norm(r)
            K = _dense_tangent(data, rows, cols, n)
            dx, spd, L = direction(K, r, s["nseed"] > 0)
            # converged, or stagnated within STAGNATION x rtol over three iterations (the
            # round-off floor of the assembled residual; `solve.newton`'s rule)
            small = (rn <= rtol) | ((it - s["it0"] >= 3) & (rn <= STAGNATION * rtol)
                                    & (rn > 0.5 * jnp.min(s["hist"])))
            done = small & spd
            saddle = small & ~spd & (s["nseed"] < MAX_SEEDS)
            at_limit = it >= s["limit"]
            # a push that ran out of budget: the next push of the ladder from the same saddle
            retry = ~done & ~saddle & at_limit & (s["nseed"] > 0) & (s["k"] + 1 < seed_scales.size)
            w, x_seed, k_seed, found = _run_if(
                saddle, lambda x, K: seed(x, q, K), (s["w"], x, s["k"], jnp.asarray(False)), x, K)
            x_re, k_re, found_re = _run_if(retry, lambda xs, w, k: push(xs, w, q, k + 1),
                                           (x, s["k"], jnp.asarray(False)), s["x_sad"], s["w"], s["k"])
            seed_now = (saddle & found) | (retry & found_re)
            # E(x) is the last line search's accepted value; recomputed only after a seed or a
            # step taken because it halved ||r|| (whose energy was not evaluated)
            E0 = _run_if(~s["E_ok"], lambda x: energy(x, q), s["E"], x)
            slope = jnp.dot(r, dx)

            def ls_cond(c):
                a, k, Ea = c
                return ~(Ea <= E0 + 1e-4 * a * slope + 16.0 * eps * jnp.abs(E0)) & (k < 30)

            def ls_body(c):
                a, k, _ = c
                return 0.5 * a, k + 1, energy(x + 0.5 * a * dx, q)

            E1 = energy(x + dx, q)
            armijo1 = E1 <= E0 + 1e-4 * slope + 16.0 * eps * jnp.abs(E0)
            # a full step that fails Armijo but halves ||r|| is taken (`solve.newton`: the energy
            # change near the solution sinks below the energy's round-off)
            halves = _run_if(~armijo1 & jnp.isfinite(E1),
                             lambda y: jnp.linalg.norm(fns["residual"](y, q, A)) <= 0.5 * rn,
                             jnp.asarray(False), x + dx)
            a, k, Ea = jax.lax.while_loop(ls_cond, ls_body, (1.0, 0, jnp.where(halves, -jnp.inf, E1)))
            moved = (jnp.isfinite(Ea) & (k < 30)) | halves
            stepping = ~done & ~saddle & ~seed_now & ~at_limit & moved
            x_new = jnp.where(saddle & found, x_seed, jnp.where(retry & found_re, x_re,
                                                               x + jnp.where(stepping, a, 0.0) * dx))
            k_new = jnp.where(saddle, k_seed, jnp.where(retry, k_re, s["k"]))
            # leaving a saddle is a new minimisation with its own budget and history
            # (solve_ramp's leave_unstable_state: the rung's budget of the ladder, pure minimisation)
            return dict(x=x_new, it=it + (stepping | seed_now).astype(jnp.int32), rn=rn,
                        E=jnp.where(stepping, Ea, E0), E_ok=~seed_now & ~(stepping & halves),
                        hist=jnp.where(seed_now, jnp.inf, jnp.concatenate([s["hist"][1:], rn[None]])),
                        it0=jnp.where(seed_now, it + 1, s["it0"]),
                        limit=jnp.where(seed_now, it + 1 + jnp.asarray(seed_budgets)[k_new], s["limit"]),
                        nseed=s["nseed"] + (saddle & found).astype(jnp.int32),
                        x_sad=jnp.where(saddle, x, s["x_sad"]), w=w, k=k_new,
                        finished=~stepping & ~seed_now, done=done, L=L)

        def cond(s):
            return ~s["finished"]

        init = dict(x=x0, it=jnp.int32(0), rn=jnp.asarray(jnp.inf), E=jnp.asarray(jnp.inf), E_ok=jnp.asarray(False),
                    hist=jnp.full(3, jnp.inf),
                    it0=jnp.int32(0), limit=jnp.asarray(budget, jnp.int32), nseed=jnp.int32(0),
                    x_sad=x0, w=jnp.zeros(n), k=jnp.int32(0),
                    finished=~active, done=jnp.asarray(False), L=jnp.zeros((n, n)))
        s = jax.lax.while_loop(cond, body, init)
        return s["x"], s["it"], s["rn"], active & s["done"], s["L"]

    def interval(q0, c: Controls, x, T, L, alive, T_b):
        """`continuation.ramp` from the equilibrium (x, T) (L: Cholesky factor of K there) to
        T_b: adaptive steps, each tried from the quadratic, then the tangent predictor
        (as `stepping.load_path`), then snaps past a limit point.
        Returns (x, T, L, alive, Newton iterations, snaps, accepted steps, last ||r||)."""
        zero = jnp.zeros(n)
        ladder = jnp.asarray(SNAP_FRACTIONS) * c.snap_step
        budgets = jnp.stack([c.snap_iterations] * len(SNAP_LADDER) + [c.last_snap_iterations]).astype(jnp.int32)

        def cond(s):
            return s["alive"] & (sgn * (T_b - s["T"]) > 1e-9)

        def body(s):
            x, T = s["x"], s["T"]
            snapping = s["mode"] > 0
            attempt = jnp.maximum(s["mode"] - 1, 0)         # which snap attempt (while snapping)
            dT = jnp.where(snapping, ladder[attempt], s["h"])
            Tn = T + sgn * jnp.minimum(dT, sgn * (T_b - T))
            qn = R.at_temperature(q0, Tn)
            # tangent predictor K dx = -(r + dr/dT dT) with K(x)'s factor; the quadratic one adds
            # the last steps' predictor errors (normalised by dT^2, extrapolated linearly)
            r, drdT = jax.jvp(lambda t: fns["residual"](x, R.at_temperature(q0, t), A), (T,), (1.0,))
            x_lin = x - jax.scipy.linalg.cho_solve((s["L"], True), r + (Tn - T) * drdT)
            ratio = (Tn - T) / s["e1_dT"]
            corr = ratio ** 2 * s["e1"] + jnp.where(
                s["e2_ok"], ratio ** 2 * s["e1"] - ((Tn - T) / s["e2_dT"]) ** 2 * s["e2"], zero)
            start = jnp.where(snapping, x,
                              jnp.where(s["start"] == 0, x_lin + corr, x_lin))
            start = jnp.where(jnp.isfinite(energy(start, qn)), start, x)
            x1, it1, rn1, ok, L1 = minimise(start, qn, jnp.where(snapping, budgets[attempt], c.step_iterations),
                                            s["alive"])
            h_cut = 0.5 * jnp.minimum(s["h"], sgn * (T_b - T))
            retry = ~ok & ~snapping & (s["start"] < 1)      # quadratic -> tangent, then cut
            cut = ~ok & ~snapping & ~retry
            to_snap = cut & (h_cut < c.min_step)
            mode = jnp.where(ok, 0, jnp.where(snapping, s["mode"] + 1, jnp.where(to_snap, 1, 0)))
            h = jnp.where(ok, jnp.where(snapping, c.step,
                                        jnp.where(it1 <= 4, jnp.minimum(1.5 * s["h"], c.max_step), s["h"])),
                          jnp.where(cut & ~to_snap, h_cut, s["h"]))
            keep_err = ok & ~snapping            # a snap or a cut starts the predictor afresh
            return dict(
                x=jnp.where(ok, x1, x), T=jnp.where(ok, Tn, T), h=h, L=jnp.where(ok, L1, s["L"]),
                mode=mode, alive=s["alive"] & (mode <= len(SNAP_FRACTIONS)),
                start=jnp.where(retry, s["start"] + 1, jnp.where(keep_err, 0, 1)),
                e1=jnp.where(keep_err, x1 - x_lin, jnp.where(retry, s["e1"], zero)),
                e1_dT=jnp.where(keep_err, Tn - T, s["e1_dT"]),
                e2=jnp.where(keep_err, s["e1"], jnp.where(retry, s["e2"], zero)),
                e2_dT=jnp.where(keep_err, s["e1_dT"], s["e2_dT"]),
                e2_ok=jnp.where(keep_err, s["e1_ok"], jnp.where(retry, s["e2_ok"], False)),
                e1_ok=jnp.where(keep_err, True, jnp.where(retry, s["e1_ok"], False)),
                its=s["its"] + it1, nsnap=s["nsnap"] + (ok & snapping).astype(jnp.int32),
                nstep=s["nstep"] + ok.astype(jnp.int32), rn=rn1)

        s = dict(x=x, T=T, h=jnp.asarray(c.step, jnp.float64), L=L, mode=jnp.int32(0), alive=alive, start=jnp.int32(1),
                 e1=zero, e1_dT=jnp.asarray(1.0), e2=zero, e2_dT=jnp.asarray(1.0), e2_ok=False,
                 e1_ok=False, its=jnp.int32(0), nsnap=jnp.int32(0), nstep=jnp.int32(0),
                 rn=jnp.asarray(0.0))
        s = jax.lax.while_loop(cond, body, s)
        return s["x"], s["T"], s["L"], s["alive"], s["its"], s["nsnap"], s["nstep"], s["rn"]

    def observe(x, q):
        if moments:
            s = R.observe(am, x, q)
            return s.tau, s.lambda_z, s.strip_moment, s.core_moment
        z = fns["full_vector"](x, q, A)
        return z[m.ndof - 2] / q.scales.ell, 1.0 + z[m.ndof - 1], jnp.zeros(m.nstrips), jnp.asarray(0.0)

    def ramp(design, material, pH, c: Controls):
        design = R.as_design(design)
        q0 = R.section_load(am, design, R.as_material(material), T[0], pH)
        x0 = jnp.zeros(n)
        _, data = fns["residual_and_tangent"](x0, q0, A)
        L0 = jnp.linalg.cholesky(_dense_tangent(data, rows, cols, n))

        def scan_step(carry, T_b):
            x, T_, L, alive, its, nsnap, nstep, rn = interval(q0, c, *carry, T_b)
            return (x, T_, L, alive), (observe(x, R.at_temperature(q0, T_b)), its, nstep, nsnap, alive, rn, x)

        init = (x0, jnp.asarray(T[0]), L0, jnp.all(jnp.isfinite(L0)))
        _, (obs, its, nstep, nsnap, ok, rn, xs) = jax.lax.scan(scan_step, init, jnp.asarray(T[1:]))
        cat = lambda a0, a: jnp.concatenate([jnp.asarray(a0)[None], a])  # noqa: E731
        tau, lam, sm, cm = (cat(o0, o) for o0, o in zip(observe(x0, q0), obs))
        zero = jnp.int32(0)
        ok = cat(True, ok)
        # outputs after a failure repeat the last converged output (flagged, never NaN)
        last = jax.lax.cummax(jnp.where(ok, jnp.arange(T.size), 0))
        tau, lam, sm, cm, xs = (v[last] for v in (tau, lam, sm, cm, cat(x0, xs)))
        return BatchRamp(jnp.asarray(T), R.twist_angle(am, tau, design), tau, lam, sm, cm,
                         cat(zero, its), cat(zero, nstep), cat(zero, nsnap), ok,
                         cat(jnp.asarray(0.0), rn), xs)

    return ramp, dict(energy=energy, minimise=minimise)


def make_ramp(am: R.ActuatorReduced, temperatures, **options):
    """The jitted ramp(design [5], material [4], pH, Controls) -> BatchRamp of `build_ramp`
    (options as there); `ramp_batch` maps or vmaps it over designs."""
    return jax.jit(build_ramp(am, temperatures, **options)[0])


def blas_threads(am: R.ActuatorReduced):
    """The BLAS thread limit of this section's compiled ramp: 1 for small sections, else None
    (the library's default); see SINGLE_BLAS_THREAD_MAX_DOFS."""
    return 1 if am.model.nfree <= SINGLE_BLAS_THREAD_MAX_DOFS else None


def ramp_batch(am: R.ActuatorReduced, designs, material=R.MaterialVector(), pH=2.0, temperatures=None,
               ramp=None, *, method: str = "loop", moments: bool = True, blas="auto",
               **control_options) -> BatchRamp:
    """Ramps of a batch of designs [k, 5] of one topology (material and pH shared).

    ramp: a function from `make_ramp` for `temperatures` (pass it to reuse the compiled
    program).  method: "loop" runs the compiled ramp design after design; "vmap" batches
    them into one program.  On this project's 2-core CPU "loop" is faster: the adaptive
    loops of a vmapped batch run until the slowest design of each step is done and the rare
    branches (indefinite tangents, saddles) run for all designs once one needs them
    (benchmarks/reduced_speed.py measures both).  blas: the BLAS thread limit while the ramps
    run ("auto" = `blas_threads(am)`, None = the library's default, or a count; the limit is
    scoped to this call and undone after it).  Returns numpy arrays, leading batch axis.
    """
    if method not in ("loop", "vmap"):
        raise ValueError(f"method must be 'loop' or 'vmap', got {method!r}")
    T = np.arange(290.0, 320.0 + 1e-9, 1.0) if temperatures is None else np.asarray(temperatures, float)
    f = ramp if ramp is not None else make_ramp(am, T, moments=moments)
    D = np.asarray(designs, dtype=np.float64)
    if D.ndim != 2 or D.shape[1] != 5:
        raise ValueError(f"designs must have shape [k, 5] = {R.DESIGN_NAMES}, got {D.shape}")
    mv, ph, c = R.as_material_vector(material), jnp.asarray(pH, jnp.float64), controls(**control_options)
    limit = blas_threads(am) if blas == "auto" else blas
    arrays = len(BatchRamp._fields) - 1                       # all but the host's asymmetry
    with threadpool_limits(limits=limit, user_api="blas"):     # np.asarray waits for the results
        if method == "vmap":
            out = jax.vmap(f, in_axes=(0, None, None, None))(jnp.asarray(D), mv, ph, c)
            out = [np.asarray(v) for v in out[:arrays]]
        else:
            rows = [[np.asarray(v) for v in f(jnp.asarray(d), mv, ph, c)[:arrays]] for d in D]
            out = [np.stack([r[i] for r in rows]) for i in range(arrays)]
    res = BatchRamp(*out)
    return res._replace(asymmetry=state_asymmetry(am, D, res.x, R.as_material(mv), pH, T))


def state_asymmetry(am: R.ActuatorReduced, designs, xs, material, pH, T) -> np.ndarray:
    """`reduced_diagnostics.section_asymmetry` [k, nT] of the states xs [k, nT, nfree] of designs [k, 5]
    at the temperatures T [nT] (as the host ramp measures them, on the physical displacements)."""
    out = np.zeros(xs.shape[:2])
    for b, d in enumerate(np.asarray(designs)):
        design = R.as_design(d)
        rot, X = RD.symmetry_frame(am, design)
        q0 = R.section_load(am, design, material, T[0], pH)
        for k, x in enumerate(xs[b]):
            u = R.observe(am, x, R.at_temperature(q0, float(T[k]))).u
            out[b, k] = RD.section_asymmetry(am, u, rot, X)
    return out


def ramp_one(am: R.ActuatorReduced, design, material=R.MaterialVector(), pH=2.0, temperatures=None,
             ramp=None, *, moments: bool = True, blas="auto", **control_options) -> BatchRamp:
    """One design's ramp as numpy arrays (no batch axis); arguments as `ramp_batch`."""
    out = ramp_batch(am, np.asarray(R.as_design_vector(design))[None], material, pH, temperatures, ramp,
                     moments=moments, blas=blas, **control_options)
    return BatchRamp(*(v[0] for v in out))


def scene_key(am: R.ActuatorReduced, design) -> tuple:
    """The dimensionless scene of a design (GEOMETRY.md, scale invariance): (b/c, c/a,
    offset/a, l/a) with l the gel's gradient length.  Designs with one key and one topology,
    material and pH have the same dimensionless states on every ramp; L does not enter the
    section at all (theta = tau (L - l_c a))."""
    d = np.asarray(R.as_design_vector(design), dtype=float)
    a = d[0]
    return float(d[1]), float(d[2]), float(d[3] / a), float(am.settings.gradient_length / a)


def rescaled(res: BatchRamp, am: R.ActuatorReduced, design_from, design_to) -> BatchRamp:
    """The ramp of design_to from the ramp `res` of design_from, one dimensionless scene
    (`scene_key` equal; raises ValueError otherwise): the states x are the same, tau scales as
    1/a, the moments as a^3, theta = tau (L - l_c a)."""
    if scene_key(am, design_from) != scene_key(am, design_to):
        raise ValueError(f"rescaled: designs {scene_key(am, design_from)} and {scene_key(am, design_to)} "
                         "(b/c, c/a, offset/a, l/a) are not one dimensionless scene")
    a0, a1 = (float(np.asarray(R.as_design_vector(d))[0]) for d in (design_from, design_to))
    tau = np.asarray(res.tau) * (a0 / a1)
    m3 = (a1 / a0) ** 3
    return res._replace(tau=tau, theta=np.asarray(R.twist_angle(am, tau, design_to)),
                        strip_moment=np.asarray(res.strip_moment) * m3, core_moment=np.asarray(res.core_moment) * m3)


def failure_message(res: BatchRamp) -> str:
    """One line per failed ramp of a batch: the first output temperature not reached and the
    last residual; empty if every ramp converged."""
    conv, T, rn = (np.atleast_2d(v) for v in (res.converged, res.T, res.residual))
    lines = []
    for b in range(conv.shape[0]):
        if conv[b].all():
            continue
        k = int(np.argmin(conv[b]))
        lines.append(f"design {b}: no equilibrium reached on the way to T = {T[b, k]:.6g} K: adaptive steps "
                     f"failed and every snap ({', '.join(f'{f * R.SNAP_STEP_K:g}' for f in SNAP_LADDER)} K on, "
                     f"then {R.SNAP_STEP_K:g} K with the last snap's budget) "
                     f"did not converge (last ||r|| = {rn[b, k]:.3e}, rtol {RTOL:g}); outputs up to "
                     f"T = {T[b, k - 1]:.6g} K are valid")
    return "\n".join(lines)
