"""The whole rod's stability check at a symmetric state: one factorisation of its tangent against
the Fourier blocks of the turn (`models.full3d.whole_rod_stability`).

    python benchmarks/stability_check.py [--levels 2 3 4] [--k 4 2] [--repeat 3] [--md FILE]

The problem of `error_vs_time.py` (the paper's square, pH 2) on each level's default mesh, at its
reference state (290 K, the mesh's own equilibrium; the factorisation's cost is the pattern's, and
the values only move the pivoting) and at that state perturbed by a random k-fold symmetric field
of 1e-2 a, whose tangent is indefinite: both counts must agree there too.  A ramp on k-fold states
checks every recorded state this way (history's `whole_rod_negative_eigenvalues`).  Times are the
best of --repeat, one process, single-threaded when run as the suite runs it: "whole" is
PARDISO's numerical factorisation of the whole rod's K_ff; "blocks" the projections
B_m^T K B_m (sparse products mapped once per topology) and the factorisations of every block.  The
assembly of K_ff, the same for both, is listed apart.  Set-up (the blocks' maps and symbolic
analyses, once per model) is listed too.
"""
from __future__ import annotations

import os
os.environ.setdefault("TWISTOPT_COMPILATION_CACHE", "off")

import argparse
import dataclasses
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

import twistopt  # noqa: F401  (float64)
from error_vs_time import _spec
from twistopt.io.files import write_text_atomic


def measure(level: int, k: int, repeat: int) -> dict:
    from twistopt.mesh.actuator import mesh_resolution
    from twistopt.models.full3d import _whole_rod_blocks, _whole_rod_tangent, build_full3d, whole_rod_stability

    model = build_full3d(dataclasses.replace(_spec(False), symmetry=k), resolution=mesh_resolution(level))
    base = model.system.base
    t0 = time.perf_counter()
    _whole_rod_blocks(base, model.X, k, model.whole_rod_solver)       # the set-up build_full3d did
    setup = time.perf_counter() - t0
    u_p = jnp.zeros(model.system.partition.n_prescribed)
    q = model.mats(model.materials(model.spec.T_reference))
    rng = np.random.default_rng(0)
    out = dict(level=level, k=k, dofs=base.partition.n_free, blocks=[bt.block.B.shape[1] for bt, _ in
                                                                     model.whole_rod_blocks], setup_s=setup)
    for name, x in (("reference", np.zeros(model.dofs)),
                    ("perturbed", 1e-2 * model.spec.edge * rng.standard_normal(model.dofs))):
        data = _whole_rod_tangent(model, x, u_p, q)          # compiles on the first call
        t_asm, t_whole, t_blocks = [], [], []
        for _ in range(repeat):
            t0 = time.perf_counter()
            data = _whole_rod_tangent(model, x, u_p, q)
            t_asm.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            whole = model.whole_rod_solver.factor(data).negative_eigenvalues
            t_whole.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            by_block = [sol.factor(bt.tangent_map @ data).negative_eigenvalues for bt, sol in model.whole_rod_blocks]
            t_blocks.append(time.perf_counter() - t0)
        st = whole_rod_stability(model, x, u_p, q)
        out[name] = dict(assemble_s=min(t_asm), whole_s=min(t_whole), blocks_s=min(t_blocks), whole_negative=whole,
                         block_negative=by_block, stability_negative=st.negative)
    return out


def _agree(s: dict) -> bool:
    """The whole factorisation's count = the blocks' sum = `whole_rod_stability`'s."""
    return s["whole_negative"] == sum(s["block_negative"]) == s["stability_negative"]


def table(rows) -> str:
    lines = ["| level | k | whole-rod DOFs | block sizes | state | negative (whole / blocks) | assembly [s] | "
             "whole factor [s] | blocks [s] | speed-up | set-up [s] |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        for name in ("reference", "perturbed"):
            s = r[name]
            agree = "" if _agree(s) else " DIFFER"
            lines.append(f"| {r['level']} | {r['k']} | {r['dofs']:,} | {' + '.join(f'{b:,}' for b in r['blocks'])} | "
                         f"{name} | {s['whole_negative']} / {' + '.join(map(str, s['block_negative']))}{agree} | "
                         f"{s['assemble_s']:.3f} | {s['whole_s']:.3f} | {s['blocks_s']:.3f} | "
                         f"{s['whole_s'] / s['blocks_s']:.2f}x | {r['setup_s']:.2f} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, nargs="+", default=[2, 3, 4])
    ap.add_argument("--k", type=int, nargs="+", default=[4, 2])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--md", type=Path, default=None)
    args = ap.parse_args(argv)
    rows = []
    for level in args.levels:
        for k in args.k:
            rows.append(measure(level, k, args.repeat))
            print(f"level {level}, k = {k}: done", flush=True)
    text = table(rows)
    print(text)
    bad = [r for r in rows for s in ("reference", "perturbed") if not _agree(r[s])]
    if args.md is not None:
        write_text_atomic(args.md, text + "\n")
    if bad:
        print(f"the blocks' inertia differs from the whole factorisation's in {len(bad)} row(s)")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
