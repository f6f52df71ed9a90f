"""Run time against error for the 3-D and the reduced model (NUMERICS.md 3).

    python benchmarks/error_vs_time.py [--quick] [--out DIR]

For each model, a ladder of meshes (refinement level l, element size h ~ 1/l in every
direction) and of step controls (solver.max_step_K) is run on the paper's square
actuator (a = 200 um, b = c = a/2, pH 2, truncated mixing, mu_e/NkT = 1).  Observables:
  * twist and strip moment at T_obs = 300 K (before the transition: cheap and smooth);
  * full mode only: the max twist over 290 -> 320 K (through the limit point), and the
    twist, strip moment (and, reduced, stretch) at 320 K.
The reference is a Richardson extrapolation from the three finest levels: the observed
rate p solves (q1 - q2)/(q2 - q3) = (h1^p - h2^p)/(h2^p - h3^p) (bracketed root in
p in [0.2, 8]; if there is none -- non-monotone data -- the rate is reported as
undetermined and p = 2 is ASSUMED, flagged in the output), q_ext = q3 + (q3 - q2)/((h2/h3)^p - 1),
error bar |q_ext - q3|.  Error of a setting = |q - q_ext| / |q_ext|.  Printed: tables,
the rates, the Pareto front (time, error) and the cheapest setting reaching 1 % and
0.1 %; written to DIR: error_vs_time.json (raw numbers) and error_vs_time_*.png.

Quick mode (tiny, for a loaded machine): 3-D rod L = 2a, in-plane counts l = 2, 3, 4
(l elements across a strip), nz = 4 l, ramp 290 -> 300 K; reduced sections l = 2, 3, 4.
The step ladder is run on the middle level.  Times are first-call wall times INCLUDING JIT compilation (quick) or warm second
runs on the built model (full; still including the per-call re-JIT of the predictor JVP,
see docs/benchmarks.md).  Full mode: the 3-D model at mesh_resolution(l), l = 1, 2, 3 on
L = 1 mm, 290 -> 320 K; needs a quiet machine and about an hour.
"""
from __future__ import annotations

import os
os.environ.setdefault("TWISTOPT_COMPILATION_CACHE", "off")   # reported times include compilation

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

import twistopt  # noqa: F401  (float64)

T_OBS = 300.0
T_PRE = 306.0     # full mode: still before the limit point near 307.4 K (NUMERICS.md 1)


from twistopt.convergence import pareto, richardson  # noqa: E402


# ----------------------------------------------------------------------------- runs

def _spec(quick):
    from twistopt.config import load_config
    from twistopt.models.full3d import spec_from_config

    # mu_e/NkT = 1: the benchmark problem of NUMERICS.md (not the calibrated default)
    over = ["mesh.refinement=1", "material.elastomer_shear_ratio=1.0"] + (["geometry.length_mm=0.4"] if quick else [])
    return spec_from_config(load_config(None, over))


def run_full3d(level, max_step, quick, warm):
    from twistopt.config import Solver
    from twistopt.mesh.actuator import MeshResolution, mesh_resolution
    from twistopt.models.full3d import build_full3d, run_ramp

    spec = _spec(quick)
    res = MeshResolution(level, level, 2, level, 4 * level) if quick else mesh_resolution(level)
    T_end = T_OBS if quick else 320.0
    s = Solver()                           # the settings `twistopt simulate` uses by default
    opts = dict(step=min(s.step_K, max_step), max_step=max_step, min_step=s.min_step_K, rtol=s.rtol,
                max_newton=s.max_newton)
    from twistopt.solve import SolveFailure

    t0 = time.perf_counter()
    model = build_full3d(spec, resolution=res)
    try:
        r = run_ramp(model, 290.0, T_end, **opts)
        first = seconds = time.perf_counter() - t0
        if warm:
            t1 = time.perf_counter()
            r = run_ramp(model, 290.0, T_end, **opts)
            seconds = time.perf_counter() - t1
        hist, message, newton, snaps = r.history, r.message, r.newton_iterations, r.snaps
    except SolveFailure as fail:           # kept: the path walked and why it stopped
        first = seconds = time.perf_counter() - t0
        r, hist, message, newton, snaps = None, fail.path or [], str(fail).splitlines()[0], None, []
    T = np.array([h["T"] for h in hist])
    tw = np.array([h["twist"] for h in hist])
    sm = np.array([h["strip_moment"] for h in hist])
    reached = float(T[-1]) if T.size else 290.0

    def at(Tq, q):                         # None where the ramp did not get there
        return float(np.interp(Tq, T, q)) if reached >= Tq else None

    out = dict(model="full3d", level=level, max_step_K=max_step, elastomer_shear_ratio=spec.elastomer_shear_ratio,
               dofs=model.dofs, seconds=seconds,
               first_call_s=first, newton=newton, converged=r is not None, message=message, T_reached=reached,
               twist_obs=at(T_OBS, tw), moment_obs=at(T_OBS, sm),
               obs_interpolated=bool(not np.any(np.isclose(T, T_OBS))))
    if not quick:
        done = r is not None
        out["max_twist"] = float(tw[np.argmax(np.abs(tw))]) if done else None
        out["twist_pre"], out["moment_pre"] = at(T_PRE, tw), at(T_PRE, sm)
        out["twist_end"] = float(tw[-1]) if done else None
        out["moment_end"] = float(sm[-1]) if done else None
        out["history"] = dict(T=T.tolist(), twist=tw.tolist(), strip_moment=sm.tolist())
        out["snaps"] = [dict(s) for s in snaps]
        if r is None:
            return out
        # issue 3's per-level costs, timed warm at the ramp's end state (scaling.py's timer)
        import jax.numpy as jnp
        from scaling import _time_system, factor_time
        u_p = jnp.zeros(model.system.partition.n_prescribed)
        c = _time_system(model.system, model.X, u_p, model.mats(model.materials(T_end)), r.x_free, 3, scipy=False)
        out.update(elements=model.elements, assembly_s=c["assembly"],
                   assembly_elements_per_s=model.elements / c["assembly"],
                   factor_s=factor_time(c),
                   negative_eigenvalues_end=c.get("negative_eigenvalues"))
    return out


def run_reduced(level, max_step, quick, warm):
    from twistopt.mesh import actuator
    from twistopt.models import reduced as R

    spec = _spec(quick)
    d = spec.design
    T = np.array([290.0, T_OBS]) if quick else np.arange(290.0, 320.0 + 1e-9, 1.0)
    t0 = time.perf_counter()
    am = R.make_reduced_model(actuator.build_section_topology(4, level), sample_design=d)
    res = R.solve_ramp(am, d, temperatures=T, max_step=max_step, on_failure="stop")
    first = time.perf_counter() - t0
    seconds = first
    if warm:
        t1 = time.perf_counter()
        res = R.solve_ramp(am, d, temperatures=T, max_step=max_step, on_failure="stop")
        seconds = time.perf_counter() - t1
    i = int(np.flatnonzero(np.isclose(res.T, T_OBS))[0])
    out = dict(model="reduced", level=level, max_step_K=max_step, dofs=int(am.model.nfree), seconds=seconds,
               first_call_s=first, newton=int(res.newton_iterations.sum()), message=res.message,
               twist_obs=float(res.theta[i]), moment_obs=float(np.mean(res.strip_moment[i])),
               stretch_obs=float(res.lambda_z[i]))
    if not quick:
        out["max_twist"] = float(res.theta[np.argmax(np.abs(res.theta))])
        # the uniform state stays untwisted before ~306 K: past the transition is where it has an error
        if np.isclose(res.T[-1], T[-1]):
            out.update(twist_end=float(res.theta[-1]), moment_end=float(np.mean(res.strip_moment[-1])),
                       stretch_end=float(res.lambda_z[-1]))
    return out


def analyse(rows, observables, ladder_step=None):
    """Per observable: Richardson reference from the mesh ladder (run at ladder_step, default the
    finest step), errors of every row against it."""
    out = {}
    levels = sorted({r["level"] for r in rows})
    ladder_step = min(r["max_step_K"] for r in rows) if ladder_step is None else ladder_step
    for key in observables:
        base = {r["level"]: r[key] for r in rows if r["max_step_K"] == ladder_step and r.get(key) is not None}
        if len(levels) < 3 or any(l not in base for l in levels[-3:]):
            out[key] = dict(missing=True, note="a level of the mesh ladder did not reach this observable")
            continue
        q = [base[l] for l in levels[-3:]]
        if max(abs(v) for v in q) == 0.0:
            out[key] = dict(value=0.0, degenerate=True,
                            note="identically zero on every level (untwisted branch): no error to measure")
            continue
        if min(q) < 0.0 < max(q):
            # a sign change is not asymptotic convergence: past the transition the 3-D levels can end on
            # opposite branches (refinement 1 at +4.6 rad, 2 and 3 at -3.2 rad), and Richardson through
            # them returns a number with no meaning
            lv = levels[-3:]
            out[key] = dict(branches=True, note=(
                f"the three finest levels do not share a sign ({', '.join(f'level {l}: {v:+.4e}' for l, v in zip(lv, q))}"
                f"): another branch, not extrapolated; the two finest differ by {abs(q[2] - q[1]) / abs(q[2]):.1e} "
                f"relative"))
            continue
        rich = richardson(q, [1.0 / l for l in levels[-3:]])
        errs = [abs(r[key] - rich["value"]) / abs(rich["value"]) if r.get(key) is not None else math.inf
                for r in rows]
        pts = [(r["seconds"], e) for r, e in zip(rows, errs)]
        front = pareto(pts)

        def cheapest(tol):
            ok = [i for i, e in enumerate(errs) if e <= tol]
            if not ok:
                return None
            i = min(ok, key=lambda j: rows[j]["seconds"])
            return dict(level=rows[i]["level"], max_step_K=rows[i]["max_step_K"], seconds=rows[i]["seconds"],
                        error=errs[i])

        out[key] = dict(rich, errors=errs, pareto=front, cheapest_1pct=cheapest(1e-2), cheapest_01pct=cheapest(1e-3))
    return out


def table(rows, analysis, model):
    keys = [k for k in ("twist_obs", "moment_obs", "stretch_obs", "twist_pre", "moment_pre", "max_twist", "twist_end",
                      "moment_end", "stretch_end")
            if k in rows[0]]
    head = "| level | max_step [K] | DOFs | time [s] | Newton | " + " | ".join(
        f"{k} | err" for k in keys) + " |"
    lines = [f"**{model}**", "", head, "|" + "---|" * (5 + 2 * len(keys))]
    for i, r in enumerate(rows):
        cells = []
        for k in keys:
            a = analysis.get(k)
            err = "-" if a is None or "errors" not in a else f"{a['errors'][i]:.2e}"
            cells.append(("-" if r[k] is None else f"{r[k]:.6e}") + f" | {err}")
        lines.append(f"| {r['level']} | {r['max_step_K']:g} | {r['dofs']} | {r['seconds']:.1f} | {r['newton']} | "
                     + " | ".join(cells) + " |")
    lines.append("")
    if "assembly_s" in rows[0] or any("assembly_s" in r for r in rows):
        lines += ["Per level (warm, at the ramp's end state): elements, assembly of residual + tangent, PARDISO "
                  "numeric factorisation; the ramp's Newton iterations, snaps and where it stopped.", "",
                  "| level | max_step [K] | DOFs | elements | assembly [s] | elements/s | factor [s] | Newton | snaps "
                  "| reached [K] |", "|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            c = (f"{r['elements']} | {r['assembly_s']:.3f} | {r['assembly_elements_per_s']:.3g} | {r['factor_s']:.3f}"
                 if "assembly_s" in r else "- | - | - | -")
            lines.append(f"| {r['level']} | {r['max_step_K']:g} | {r['dofs']} | {c} | {r['newton']} | "
                         f"{len(r['snaps']) if 'snaps' in r else '-'} | {r.get('T_reached', float('nan')):.2f} |")
        lines.append("")
    for k in keys:
        a = analysis.get(k)
        if a is None:
            continue
        if a.get("degenerate") or a.get("missing") or a.get("branches"):
            lines.append(f"- {k}: {a['note']}")
            continue
        rate = f"{a['rate']:.2f}" + (" (ASSUMED: the data bracket no rate)" if a["rate_assumed"] else " (observed)")
        c1, c2 = a["cheapest_1pct"], a["cheapest_01pct"]
        fmt = lambda c: "none" if c is None else f"level {c['level']}, max_step {c['max_step_K']:g} K ({c['seconds']:.1f} s, err {c['error']:.1e})"  # noqa: E731
        lines.append(f"- {k}: extrapolated {a['value']:.6e} +- {a['error_bar']:.1e}, rate {rate}; "
                     f"Pareto front: {[(rows[i]['level'], rows[i]['max_step_K']) for i in a['pareto']]}; "
                     f"cheapest to 1 %: {fmt(c1)}; to 0.1 %: {fmt(c2)}")
    return "\n".join(lines)


def plot(path, rows, analysis, key, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = analysis.get(key)
    if a is None or "errors" not in a:
        return None
    fig, ax = plt.subplots(figsize=(5, 3.6))
    t = np.array([r["seconds"] for r in rows])
    e = np.maximum(np.array(a["errors"]), 1e-16)
    ax.loglog(t, e, "o")
    for r, ti, ei in zip(rows, t, e):
        ax.annotate(f"l{r['level']} s{r['max_step_K']:g}", (ti, ei), fontsize=6)
    f = a["pareto"]
    ax.loglog(t[f], e[f], "-", color="k", lw=0.8, label="Pareto front")
    for tol in (1e-2, 1e-3):
        ax.axhline(tol, ls=":", color="grey")
    ax.set_xlabel("run time [s]")
    ax.set_ylabel(f"relative error of {key}")
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return str(path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default="benchmarks/out/error_vs_time")
    ap.add_argument("--models", nargs="+", default=["full3d", "reduced"], choices=["full3d", "reduced"])
    ap.add_argument("--levels", nargs="+", type=int, help="mesh ladder (default 2 3 4 quick, 1 2 3 full)")
    ap.add_argument("--steps", nargs="+", type=float,
                    help="max_step_K ladder; the mesh ladder runs at the LAST (default 10 5 2.5 quick, 2 1 0.5 full)")
    ap.add_argument("--step-level", type=int, help="level of the step ladder (default: the middle level)")
    ap.add_argument("--warm", action="store_true", help="time a second run on the built model")
    ap.add_argument("--reuse", action="store_true",
                    help="keep rows already in OUT/rows.jsonl (an interrupted ladder resumes)")
    ap.add_argument("--report-only", action="store_true",
                    help="tabulate the rows already in OUT/rows.jsonl (with --reuse semantics), run nothing")
    a = ap.parse_args(argv)
    a.reuse = a.reuse or a.report_only
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    levels = a.levels or ([2, 3, 4] if a.quick else [1, 2, 3])
    steps = a.steps or ([10.0, 5.0, 2.5] if a.quick else [2.0, 1.0, 0.5])
    step_level = a.step_level or levels[len(levels) // 2]
    rows_file = out / "rows.jsonl"
    done = {}
    if a.reuse and rows_file.exists():
        for line in rows_file.read_text().splitlines():
            r = json.loads(line)
            done[(r["model"], r["level"], r["max_step_K"])] = r
    elif rows_file.exists():
        rows_file.unlink()
    load0 = os.getloadavg()[0]
    report = dict(quick=a.quick, load_average_start=load0, T_obs=T_OBS, models={})
    texts = []
    for model in a.models:
        run = run_full3d if model == "full3d" else run_reduced
        plan = [(lv, steps[-1]) for lv in levels] + [(step_level, st) for st in steps[:-1]]
        rows = []
        for lv, st in plan:                                # mesh ladder at the finest step, then the step ladder
            key = (model, lv, st)
            if key not in done and a.report_only:
                continue
            if key not in done:
                r = run(lv, st, a.quick, a.warm)
                r["load_average"] = os.getloadavg()[0]
                with rows_file.open("a") as f:             # one line per finished run: resumable
                    f.write(json.dumps(r, default=float) + "\n")
                done[key] = r
            rows.append(done[key])
            brief = {k: v for k, v in rows[-1].items() if k not in ("history", "snaps")}
            print(f"{model} level {lv} step {st:g}: {brief}", flush=True)
        obs = ["twist_obs", "moment_obs"] + (["stretch_obs"] if model == "reduced" else []) + \
              ([] if a.quick else ["max_twist"] + (["twist_pre", "moment_pre", "twist_end", "moment_end"]
                                                if model == "full3d" else ["twist_end", "moment_end", "stretch_end"]))
        if not rows:
            continue
        an = analyse(rows, obs, steps[-1])
        report["models"][model] = dict(rows=rows, analysis=an)
        texts.append(table(rows, an, model))
        for k in obs:
            plot(out / f"error_vs_time_{model}_{k}.png", rows, an, k, f"{model}: {k} ({'quick' if a.quick else 'full'})")
    report["load_average_end"] = os.getloadavg()[0]
    (out / "error_vs_time.json").write_text(json.dumps(report, indent=1, default=float))
    text = "\n\n".join(texts)
    (out / "error_vs_time.md").write_text(text + "\n")
    print(text)
    return report


if __name__ == "__main__":
    main()
