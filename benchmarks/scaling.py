"""Scaling against DOFs: assembly, factorisation (PARDISO and scipy), one Newton step, memory.

    python benchmarks/scaling.py [--quick] [--out DIR] [--repeat 3]

Meshes: the gel/elastomer actuator (the paper's square, a = 200 um, L = 1 mm; quick:
in-plane counts l = 1, 2, 3 and nz = 4 l; full: mesh_resolution(l), l = 1..4) and the
neo-Hookean unit cube of models.cube (quick: n = 4, 6, 8; full: 8, 12, 16, 24).  At a
non-trivial state (actuator: a small smooth displacement at T = 300 K; cube: the top
face turned by 5 degrees) it times, best of --repeat warm calls:
  assembly  = residual + tangent (system.residual_and_tangent),
  residual  = residual alone,
  pardiso   = numeric factorisation (symbolic analysis done once, reused),
  scipy     = scipy splu of the full matrix (cannot reuse an analysis),
  solve     = one PARDISO back-substitution,
  energy    = one energy evaluation (what a line-search trial costs),
  newton    = one full Newton step = assembly + pardiso + solve + energy,
and the split of the Newton step (percent).  Then the profile of a real ramp
(RampResult.timings of 290 -> 300 K, two calls on one built model): on small meshes
compilation, not arithmetic, dominates.  Exponents: least-squares slope of
log(time) on log(DOFs).  Peak memory: resource.getrusage(RUSAGE_SELF).ru_maxrss after
each size (the process high-water mark, so it only grows; it includes JAX's compile
caches).  Writes DIR/scaling.json, DIR/scaling.md and DIR/scaling.png.
"""
from __future__ import annotations

import os
os.environ.setdefault("TWISTOPT_COMPILATION_CACHE", "off")   # reported times include compilation

import argparse
import json
import resource
import time
from pathlib import Path

import numpy as np

import twistopt  # noqa: F401  (float64)


def best(fn, repeat):
    fn()
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return min(ts)


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def factor_time(timings) -> float:
    """The factorisation time the solver would use: PARDISO's where it ran, else SuperLU's
    (`_time_system(scipy=False)` leaves no "scipy" entry)."""
    return timings["pardiso"] if "pardiso" in timings else timings["scipy"]


def _time_system(system, X, u_p, mats, x, repeat, scipy=True):
    import jax
    import jax.numpy as jnp

    from twistopt.solve import analyse, pardiso_available

    xj = jnp.asarray(x)
    rt = lambda: jax.block_until_ready(system.residual_and_tangent(xj, u_p, X, mats))  # noqa: E731
    r_only = lambda: jax.block_until_ready(system.residual(xj, u_p, X, mats))  # noqa: E731
    en = lambda: float(system.energy(xj, u_p, X, mats))  # noqa: E731
    t_asm, t_res, t_en = best(rt, repeat), best(r_only, repeat), best(en, repeat)
    r, data = system.residual_and_tangent(xj, u_p, X, mats)
    data, r = np.asarray(data), np.asarray(r)
    out = dict(assembly=t_asm, residual=t_res, energy=t_en)
    if pardiso_available():
        ps = analyse(system.ff.indptr, system.ff.indices, "pardiso")
        out["pardiso"] = best(lambda: ps.factor(data), repeat)
        fac = ps.factor(data)
        out["solve"] = best(lambda: fac.solve(r), repeat)
        out["negative_eigenvalues"] = fac.negative_eigenvalues
        ps.release()
    if scipy or "pardiso" not in out:      # SuperLU alone took minutes on a 30k-DOF tangent
        ss = analyse(system.ff.indptr, system.ff.indices, "scipy")
        out["scipy"] = best(lambda: ss.factor(data), max(1, repeat // 2))
    if "pardiso" not in out:
        fac = ss.factor(data)
        out["solve"] = best(lambda: fac.solve(r), repeat)
    fast = factor_time(out)
    out["newton"] = t_asm + fast + out["solve"] + t_en
    out["split_pct"] = {k: 100.0 * v / out["newton"] for k, v in
                        (("assembly", t_asm), ("factor", fast), ("solve", out["solve"]), ("energy", t_en))}
    out["nnz_upper"] = int(system.ff.nnz)
    return out


def actuator_case(level, quick, repeat):
    import jax.numpy as jnp

    from twistopt.config import load_config
    from twistopt.mesh.actuator import MeshResolution, mesh_resolution
    from twistopt.models.full3d import build_full3d, spec_from_config

    spec = spec_from_config(load_config(None, ["mesh.refinement=1"]))
    res = MeshResolution(level, level, 2, level, 4 * level) if quick else mesh_resolution(level)
    t0 = time.perf_counter()
    model = build_full3d(spec, resolution=res)
    setup = time.perf_counter() - t0
    X = model.X
    # a smooth, small state: twist-like in-plane field growing along z (0.1 % of a)
    Xn = np.asarray(X)
    z = Xn[:, 2] / spec.length
    u = np.stack([-Xn[:, 1] * 0.01 * z, Xn[:, 0] * 0.01 * z, 1e-3 * spec.edge * z], 1)
    x = u.reshape(-1)[model.system.partition.free]
    u_p = jnp.zeros(model.system.partition.n_prescribed)
    mats = model.mats(model.materials(300.0))
    out = _time_system(model.system, X, u_p, mats, x, repeat)
    out.update(mesh="actuator", level=level, dofs=model.dofs, elements=model.elements, setup_s=setup,
               peak_mb=peak_mb())
    return out


def cube_case(n, repeat):
    import math

    import jax.numpy as jnp

    from twistopt.models.cube import build_cube

    t0 = time.perf_counter()
    cube = build_cube(n)
    setup = time.perf_counter() - t0
    u_p = cube.load(math.radians(5.0))
    mats = ({"mu": jnp.float64(1.0), "lam": jnp.float64(10.0)},)
    x = np.zeros(cube.system.partition.n_free)
    out = _time_system(cube.system, cube.X, u_p, mats, x, repeat)
    out.update(mesh="cube", level=n, dofs=int(cube.system.partition.n_free), elements=n ** 3, setup_s=setup,
               peak_mb=peak_mb())
    return out


def ramp_profile(level, quick):
    """Where the time of a real ramp goes: RampResult.timings of 290 -> 300 K, twice on one model."""
    from twistopt.config import load_config
    from twistopt.mesh.actuator import MeshResolution, mesh_resolution
    from twistopt.models.full3d import build_full3d, run_ramp, spec_from_config

    spec = spec_from_config(load_config(None, ["mesh.refinement=1"]))
    res = MeshResolution(level, level, 2, level, 4 * level) if quick else mesh_resolution(level)
    model = build_full3d(spec, resolution=res)
    out = dict(level=level, dofs=model.dofs, calls=[])
    for _ in range(2):
        t0 = time.perf_counter()
        r = run_ramp(model, 290.0, 300.0, step=2.5, max_step=2.5)
        wall = time.perf_counter() - t0
        out["calls"].append(dict(wall_s=wall, newton=r.newton_iterations, timings=dict(r.timings),
                                 other_s=wall - sum(r.timings.values())))
    return out


def profile_table(p):
    keys = sorted({k for c in p["calls"] for k in c["timings"]})
    lines = [f"Ramp 290 -> 300 K (4 steps of 2.5 K) on the actuator, level {p['level']} ({p['dofs']} DOFs): "
             "seconds per phase (Newton timings of solve.stepping / solve.newton; 'other' = observables, "
             "callbacks, Python)", "",
             "| call | wall [s] | Newton its | " + " | ".join(keys) + " | other |", "|" + "---|" * (4 + len(keys))]
    for i, c in enumerate(p["calls"]):
        lines.append(f"| {'first' if i == 0 else 'second (same model)'} | {c['wall_s']:.2f} | {c['newton']} | "
                     + " | ".join(f"{c['timings'].get(k, 0.0):.2f}" for k in keys) + f" | {c['other_s']:.2f} |")
    return "\n".join(lines)


KEYS = ("assembly", "residual", "pardiso", "scipy", "solve", "energy", "newton")


def exponents(rows):
    out = {}
    d = np.log([r["dofs"] for r in rows])
    for k in KEYS:
        if all(k in r and r[k] > 0 for r in rows) and len(rows) >= 2:
            out[k] = float(np.polyfit(d, np.log([r[k] for r in rows]), 1)[0])
    return out


def table(rows, exps, mesh):
    lines = [f"**{mesh}**", "",
             "| size | DOFs | nnz(K upper) | " + " | ".join(f"{k} [s]" for k in KEYS)
             + " | Newton split asm/fac/solve/energy [%] | peak RSS [MB] |",
             "|" + "---|" * (5 + len(KEYS))]
    for r in rows:
        sp = r["split_pct"]
        lines.append(f"| {r['level']} | {r['dofs']} | {r['nnz_upper']} | "
                     + " | ".join(f"{r[k]:.4f}" if k in r else "-" for k in KEYS)
                     + f" | {sp['assembly']:.0f}/{sp['factor']:.0f}/{sp['solve']:.0f}/{sp['energy']:.0f} | "
                     f"{r['peak_mb']:.0f} |")
    lines.append("| fitted exponent (time ~ DOFs^p) | | | " + " | ".join(
        f"{exps[k]:.2f}" if k in exps else "-" for k in KEYS) + " | | |")
    return "\n".join(lines)


def plot(path, groups):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(groups), figsize=(5 * len(groups), 3.8), squeeze=False)
    for ax, (mesh, rows) in zip(axes[0], groups.items()):
        d = [r["dofs"] for r in rows]
        for k in ("assembly", "pardiso", "scipy", "newton"):
            if all(k in r for r in rows):
                ax.loglog(d, [r[k] for r in rows], "o-", label=k)
        ax.set_xlabel("free DOFs")
        ax.set_ylabel("time [s]")
        ax.set_title(mesh)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, which="both")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default="benchmarks/out/scaling")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    load0 = os.getloadavg()[0]
    groups = {"actuator": [], "cube": []}
    for lv in ([1, 2, 3] if a.quick else [1, 2, 3, 4]):
        groups["actuator"].append(actuator_case(lv, a.quick, a.repeat))
        print(f"actuator {lv}: {groups['actuator'][-1]}", flush=True)
    for n in ([4, 6, 8] if a.quick else [8, 12, 16, 24]):
        groups["cube"].append(cube_case(n, a.repeat))
        print(f"cube {n}: {groups['cube'][-1]}", flush=True)
    exps = {m: exponents(rows) for m, rows in groups.items()}
    prof = ramp_profile(2, a.quick)
    text = "\n\n".join([table(rows, exps[m], m) for m, rows in groups.items()] + [profile_table(prof)])
    report = dict(quick=a.quick, load_average_start=load0, load_average_end=os.getloadavg()[0],
                  groups=groups, exponents=exps, ramp_profile=prof)
    (out / "scaling.json").write_text(json.dumps(report, indent=1, default=float))
    (out / "scaling.md").write_text(text + "\n")
    plot(out / "scaling.png", groups)
    print(text)
    return report


if __name__ == "__main__":
    main()
