"""Past the transition: the 3-D twist against the axial layers, uniform and graded towards both ends.

    python benchmarks/axial_ladder.py [--level 2] [--T 320] [--nz 40 80 160] [--gradings 1 8]
        [--out DIR] [--md FILE]

The problem of `error_vs_time.py` (the paper's square, mu_e/NkT = 1, pH 2).  One ramp 290 -> T on
the level's default mesh (nz = 10 l) picks the branch (past the transition the branch depends on the
snaps' path, docs/measurements.md); every (grading, nz) row then settles at T from the previous row of
its family carried onto its mesh (`full3d.prolong`), the first row of each family from the ramp.
Coarse to fine only: a fine state sampled on coarser layers can cut the helix's chord below the gel's
dense limit (infinite energy).  `mesh.axial_grading` = g: geometric layers over each half, g times
thinner at the clamped and the free face than at mid-length.

Each row: DOFs, the end layers' size, Newton iterations, its own seconds and the cumulative seconds
of its family (the ramp included; wall time with compilation), the twist and the total potential
energy (lower is closer to the exact minimiser in the energy norm).  Per family, the Richardson
extrapolation in h = 1/nz from its three finest rows (observed rate); each row's error is taken
against the extrapolation with the smallest error bar (|extrapolated - finest row|): past the
transition the graded family's twist oscillates about its limit as nz grows (measured: 80 / 160 / 320
gave rate 0.34), so its own extrapolation is no reference although its energy is the lowest.  States are kept in DIR
(<name>.u.npy beside <name>.json), so a rerun reuses them.
"""
from __future__ import annotations

import os
os.environ.setdefault("TWISTOPT_COMPILATION_CACHE", "off")   # reported times include compilation

import argparse
import io
import json
import time
from pathlib import Path

import numpy as np

import twistopt  # noqa: F401  (float64)
from pre_transition_ladder import build_model as ladder_model    # the same pinned problem and mesh family
from twistopt.convergence import richardson
from twistopt.io.files import write_bytes_atomic, write_json_atomic


def build_model(level, nz=None, grading=1.0):
    return ladder_model(level, nz=nz, axial_grading=grading)


def energy(model, u_free, T):
    import jax.numpy as jnp

    part = model.system.partition
    return float(model.system.energy(jnp.asarray(u_free), jnp.zeros(part.n_prescribed), model.X,
                                     model.mats(model.materials(T))))


def _save(path: Path, row: dict, u) -> None:
    """The state, then its json (each atomically: a json present means its state is complete)."""
    buf = io.BytesIO()
    np.save(buf, np.asarray(u))
    write_bytes_atomic(path.with_name(path.name + ".u.npy"), buf.getvalue())
    write_json_atomic(path.with_name(path.name + ".json"), row)


def _load(path: Path):
    """(row, u, None) of a saved row (its model is not kept), or None."""
    js, us = path.with_name(path.name + ".json"), path.with_name(path.name + ".u.npy")
    if js.exists() and us.exists():
        return json.loads(js.read_text()), np.load(us), None
    return None


def ramp(level, T, out: Path):
    """The branch-picking ramp 290 -> T on the level's default mesh -> (row, u, model)."""
    from twistopt.config import Solver
    from twistopt.models.full3d import run_ramp

    name = out / f"ramp_l{level}_T{T:g}"
    got = _load(name)
    if got is not None:
        return got
    s = Solver()
    t0 = time.perf_counter()
    model = build_model(level)
    r = run_ramp(model, 290.0, T, step=s.step_K, max_step=s.max_step_K, min_step=s.min_step_K, rtol=s.rtol,
                 max_newton=s.max_newton)
    if not r.converged:
        raise SystemExit(f"axial_ladder: the ramp on level {level} stopped at {r.history[-1]['T']:.6g} K: {r.message}")
    row = dict(kind="ramp", level=level, grading=1.0, nz=model.topology.nz, dofs=model.dofs,
               seconds=time.perf_counter() - t0, newton=r.work["iterations"], snaps=len(r.snaps),
               twist=r.history[-1]["twist"], energy=energy(model, r.x_free, T))
    _save(name, row, r.u)
    return row, np.asarray(r.u), model


def settle(level, T, nz, grading, source, out: Path):
    """One row: settle at T on (level, nz, grading) from source = (its row, its u, its model or
    None) -> (row, u, model)."""
    from twistopt.config import Solver
    from twistopt.models.full3d import prolong, run_ramp

    name = out / f"l{level}_g{grading:g}_nz{nz}_T{T:g}"
    got = _load(name)
    if got is not None:
        return got
    src_row, u_src, coarse = source
    if coarse is None:                      # a reused row: its mesh is rebuilt, untimed
        coarse = build_model(level, src_row["nz"], src_row["grading"])
    s = Solver()
    t0 = time.perf_counter()
    model = build_model(level, nz, grading)
    r = run_ramp(model, T, T, x0=prolong(coarse, u_src, model), settle_start=True, twist0=src_row["twist"],
                 rtol=s.rtol, max_newton=s.max_newton)
    if not r.converged:
        raise SystemExit(f"axial_ladder: level {level}, nz {nz}, grading {grading:g} did not settle at {T:g} K: "
                         f"{r.message}")
    own = time.perf_counter() - t0
    dz = np.diff(np.asarray(model.topology.z_fraction))
    row = dict(kind="settle", level=level, grading=grading, nz=nz, dofs=model.dofs, seconds=own,
               cumulative=src_row.get("cumulative", src_row["seconds"]) + own, newton=r.work["iterations"],
               end_layers=[float(dz[0]), float(dz[-1])], twist=r.history[-1]["twist"],
               negative_eigenvalues=r.history[-1]["negative_eigenvalues"], energy=energy(model, r.x_free, T))
    _save(name, row, r.u)
    return row, np.asarray(r.u), model


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--level", type=int, default=2)
    ap.add_argument("--T", type=float, default=320.0)
    ap.add_argument("--nz", type=int, nargs="+", default=[40, 80, 160], help="axial layer counts, increasing")
    ap.add_argument("--gradings", type=float, nargs="+", default=[1.0, 8.0], help="mesh.axial_grading families")
    ap.add_argument("--out", default="benchmarks/out/axial_ladder")
    ap.add_argument("--md", default=None, help="also write the table as markdown to this file")
    a = ap.parse_args(argv)
    if a.nz != sorted(set(a.nz)) or any(n % 2 or n < 4 for n in a.nz):
        raise SystemExit(f"--nz {a.nz}: even counts >= 4, increasing (each row starts from the one before)")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    start = ramp(a.level, a.T, out)
    print(f"ramp 290 -> {a.T:g} K, level {a.level}, nz {start[0]['nz']}: {start[0]['dofs']} DOFs, "
          f"{start[0]['seconds']:.1f} s, {start[0]['snaps']} snaps, twist {start[0]['twist']:.6e}", flush=True)
    families = {}
    for g in a.gradings:
        src, rows = start, []
        for nz in a.nz:
            src = settle(a.level, a.T, nz, g, src, out)
            rows.append(src[0])
            r = src[0]
            print(f"grading {g:g} nz {nz}: {r['dofs']} DOFs, {r['newton']} Newton, {r['seconds']:.1f} s "
                  f"(cumulative {r['cumulative']:.1f} s), twist {r['twist']:.9e}, energy {r['energy']:.9e}", flush=True)
        families[g] = rows
    ext = {g: richardson([r["twist"] for r in rows], [1.0 / r["nz"] for r in rows])
           for g, rows in families.items() if len(rows) >= 3}
    best = min(ext, key=lambda g: ext[g]["error_bar"]) if ext else None
    ref = ext[best]["value"] if ext else None
    md = [f"Axial ladder past the transition (`benchmarks/axial_ladder.py --level {a.level} --T {a.T:g} --nz "
          f"{' '.join(map(str, a.nz))} --gradings {' '.join(f'{g:g}' for g in a.gradings)}`): the paper's square, "
          f"mu_e/NkT = 1, pH 2; one ramp 290 -> {a.T:g} K on level {a.level} (nz {start[0]['nz']}, "
          f"{start[0]['seconds']:.1f} s, twist {start[0]['twist']:.6f} rad) picks the branch, each row settles "
          "from the row above it (the first from the ramp); cumulative time includes the ramp; wall time "
          "with compilation." + (f" Errors against the grading-{best:g} extrapolation {ref:.6f} rad (the one "
                                 "with the smallest error bar)." if ref is not None else ""), "",
          "| axial grading | nz | DOFs | end layers | Newton | time [s] | cumulative [s] | twist [rad] | "
          "error | energy [J] |", "|" + "---|" * 10]
    for g, rows in families.items():
        for r in rows:
            err = f"{abs(r['twist'] - ref) / abs(ref):.2%}" if ref is not None else "-"
            md.append(f"| {g:g} | {r['nz']} | {r['dofs']} | L/{1 / r['end_layers'][0]:.0f} | {r['newton']} | "
                      f"{r['seconds']:.1f} | {r['cumulative']:.1f} | {r['twist']:.6f} | {err} | {r['energy']:.6e} |")
    md.append("")
    for g, R in ext.items():
        line = (f"grading {g:g}: twist extrapolated from nz {', '.join(str(r['nz']) for r in families[g][-3:])} "
                f"{R['value']:.6f} +- {R['error_bar']:.1e} rad, rate {R['rate']:.2f}"
                f"{' (ASSUMED)' if R['rate_assumed'] else ' (observed)'}")
        print(line)
        md.append(f"- {line}")
    print("\n".join(md))
    if a.md:
        Path(a.md).write_text("\n".join(md) + "\n")


if __name__ == "__main__":
    main()
