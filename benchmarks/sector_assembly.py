"""The k-fold symmetric states' assembly: one element per orbit of the turn (`fem.sector`) against the
whole rod's residual and tangent projected (P^T r, P^T K P), in a kept symmetric ramp.

    python benchmarks/sector_assembly.py [--levels 2 3] [--k 4] [--T 320] [--repeat 5] [--md FILE]

The problem of `error_vs_time.py` (the paper's square, mu_e/NkT = 1, pH 2) on each level's default
mesh with model.symmetry = k kept to T (`release_symmetry=False`, `symmetric_ladder.py`'s rows), solved
once with each assembly, each in its own process (wall time with compilation, single-threaded as the
suite runs it).  Both must reach the same state: the same end twist to round-off.  The per-call
times of one Newton iteration's assembly at the reference state are listed too (best of --repeat):
"sector" the residual and tangent straight into P^T K P, "whole" the whole rod's residual and K_ff
data and their projections.
"""
from __future__ import annotations

import os
os.environ.setdefault("TWISTOPT_COMPILATION_CACHE", "off")   # reported times include compilation

import argparse
import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import twistopt  # noqa: F401  (float64)
from error_vs_time import _spec
from twistopt.io.files import write_text_atomic


def _model(level: int, k: int, sector: bool):
    from twistopt.fem.cyclic import symmetric_system
    from twistopt.mesh.actuator import mesh_resolution
    from twistopt.models.full3d import build_full3d

    model = build_full3d(dataclasses.replace(_spec(False), symmetry=k, release_symmetry=False),
                         resolution=mesh_resolution(level))
    if not sector:
        model = dataclasses.replace(model, system=symmetric_system(model.system.base, np.asarray(model.X), k,
                                                                   sector=False))
    return model


def one(level: int, k: int, T: float, sector: bool, repeat: int) -> dict:
    """One kept ramp 290 -> T with the given assembly, and its per-call assembly time."""
    import jax.numpy as jnp
    from twistopt.config import Solver
    from twistopt.models.full3d import run_ramp

    t0 = time.perf_counter()
    model = _model(level, k, sector)
    s = Solver()
    r = run_ramp(model, 290.0, T, step=s.step_K, min_step=s.min_step_K, max_step=s.max_step_K, rtol=s.rtol,
                 max_newton=s.max_newton)
    seconds = time.perf_counter() - t0
    z = np.zeros(model.dofs)
    u_p = jnp.zeros(model.system.partition.n_prescribed)
    q = model.mats(model.materials(model.spec.T_reference))
    calls = []
    for _ in range(repeat):
        t1 = time.perf_counter()
        model.system.residual_and_tangent(z, u_p, model.X, q)
        calls.append(time.perf_counter() - t1)
    h = r.history
    return dict(level=level, k=k, T=T, sector=sector, unknowns=model.dofs,
                elements=sum(g.n_elements for g in model.system.base.groups),
                representatives=(sum(sg.conn.shape[0] for sg in model.system.sector.sectors)
                                 if model.system.sector is not None else None),
                seconds=seconds, steps=len(h) - 1, newton=r.work["iterations"], twist=float(h[-1]["twist"]),
                assembly_s=min(calls), converged=r.converged)


def _run_one(level, k, T, sector, repeat) -> dict:
    out = subprocess.run([sys.executable, __file__, "--one", str(level), str(k), str(T), str(int(sector)),
                          "--repeat", str(repeat)], capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"level {level}, sector {sector}: exit {out.returncode}: {out.stderr.strip()[-400:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def table(rows) -> str:
    lines = ["| level | unknowns | elements (sector) | assembly | assembly per call [ms] | ramp [s] | steps | "
             "Newton | twist at T [rad] |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['level']} | {r['unknowns']:,} | {r['elements']:,} ({r['representatives'] or '-'}) | "
                     f"{'sector' if r['sector'] else 'whole, projected'} | {1e3 * r['assembly_s']:.1f} | "
                     f"{r['seconds']:.1f} | {r['steps']} | {r['newton']} | {r['twist']:+.12f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, nargs="+", default=[2, 3])
    ap.add_argument("--k", type=int, default=4)
    ap.add_argument("--T", type=float, default=320.0)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--md", type=Path)
    ap.add_argument("--one", nargs=4, metavar=("LEVEL", "K", "T", "SECTOR"))
    args = ap.parse_args(argv)
    if args.one:
        level, k, T, sector = args.one
        print(json.dumps(one(int(level), int(k), float(T), bool(int(sector)), args.repeat)))
        return 0
    rows, bad = [], []
    for level in args.levels:
        pair = [_run_one(level, args.k, args.T, sector, args.repeat) for sector in (True, False)]
        rows.extend(pair)
        a, b = pair
        print(f"level {level}: sector {a['seconds']:.1f} s, whole {b['seconds']:.1f} s "
              f"({b['seconds'] / a['seconds']:.2f}x); per call {1e3 * a['assembly_s']:.1f} / {1e3 * b['assembly_s']:.1f} ms; "
              f"twist {a['twist']:+.12f} / {b['twist']:+.12f}", flush=True)
        if not (a["converged"] and b["converged"]) or abs(a["twist"] - b["twist"]) > 1e-9 * max(abs(b["twist"]), 1e-3):
            bad.append(level)
    text = table(rows)
    print(text)
    if args.md:
        write_text_atomic(args.md, text + "\n")
    if bad:
        print(f"FAILED: the two assemblies end on different states on level(s) {bad}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
