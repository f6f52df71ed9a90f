"""The 3-D mesh ladder before the limit point only: 290 -> T_end (default 306 K) on refinement levels.

    python benchmarks/pre_transition_ladder.py [--levels 1 2 3] [--T-end 306] [--at 300]
        [--grading G | --grading-per-level K | --grading-power P] [--nz NZ] [--symmetry K]
        [--out DIR] [--md FILE]

The paper's square (a = 200 um, b = c = a/2, L = 1 mm, pH 2, truncated mixing, mu_e/NkT = 1), the
solver settings of `twistopt simulate`.  Up to ~306 K the path is smooth (NUMERICS.md 1: the limit
point is near 307.4 K), so the twist there is a mesh-convergence observable that the snaps past it
do not scramble; `error_vs_time.py` runs the whole 290 -> 320 K ramp.

Mesh families: uniform (default); --grading G: `mesh.grading` = G on every level (largest/smallest
section element, smallest at the strip corners and bonded faces); --grading-per-level K: grading
K l on level l, so the corner elements shrink faster than h (not a family of similar meshes, so its
Richardson line is no extrapolation; measured: it gave rate 0.5 where fixed grading gave 1.0);
--grading-power P: `mesh.grading_power` = P on every level (the fixed map t = s**P, corner elements
~ h**P: one family over the levels).  --nz NZ fixes the axial layer count
(a section-only ladder: before the transition the axial layers barely change the twist).
--nested: mesh sequencing on the uniform meshes -- the first level ramps 290 -> T_end, every
finer level starts from the previous level's state at T_end carried onto it (`full3d.prolong`) and
only settles there (before the limit point the state at T_end is unique, so it is the state the
level's own ramp reaches); its recorded time is cumulative (all levels up to it: its value needs
them), and its displacement is kept beside its json (DIR/<setting>.u.npy) so a rerun reuses it.
--symmetry K: solve on the K-fold symmetric states (`model.symmetry` = K: K times fewer unknowns;
before the transition every state keeps the section's n-fold symmetry, so the states are
the whole rod's); every recorded state's stability in the whole rod is checked (the inertia of the
full tangent from its Fourier blocks, `full3d.whole_rod_stability`, counted in the time) and a state unstable there would be released
(`model.release_symmetry`), which the row records.
Writes DIR/<setting>.json per level (history, DOFs, wall time incl. compilation) and prints the
Richardson table (observed rate from the three finest levels) of the twist at each --at
temperature and at T_end.
"""
from __future__ import annotations

import os
os.environ.setdefault("TWISTOPT_COMPILATION_CACHE", "off")   # reported times include compilation

import argparse
import json
import time
from pathlib import Path

import numpy as np

import twistopt  # noqa: F401  (float64)
from twistopt.convergence import richardson


def grading_of(level, grading, per_level):
    return per_level * level if per_level else grading


def build_model(level, grading=1.0, nz=None, power=1.0, axial_grading=1.0, symmetry=1):
    """The ladder's 3-D model of one level (axial_grading: `mesh.axial_grading`, for axial_ladder.py;
    symmetry: `model.symmetry`)."""
    import dataclasses

    from error_vs_time import _spec        # the same pinned problem (mu_e/NkT = 1) as the whole-ramp ladder
    from twistopt.mesh.actuator import mesh_resolution
    from twistopt.models.full3d import build_full3d

    res = mesh_resolution(level, interface_ratio=grading, interface_power=power, z_ratio=axial_grading,
                          z_free_ratio=axial_grading)
    if nz is not None:
        res = res._replace(nz=nz)
    return build_full3d(dataclasses.replace(_spec(quick=False), symmetry=symmetry), resolution=res)


def run(level, T_end, grading=1.0, nz=None, power=1.0, one_step=False, nested_from=None, symmetry=1):
    """One ladder run -> (row, model, displacement [nn, 3]); one_step: the whole ramp as one
    temperature step (step = max_step = T_end - 290 K; the stepper still cuts it if Newton fails):
    before the limit point the path is smooth and its end state unique, so the step control changes
    the cost, not the state.  nested_from = (coarse level, its model or None (rebuilt, untimed), its
    displacement at T_end, its twist, its cumulative seconds): settle at T_end from that state carried
    onto this mesh instead."""
    from twistopt.config import Solver
    from twistopt.models.full3d import prolong, run_ramp

    s = Solver()
    if nested_from is not None:
        coarse_level, coarse, u_coarse, twist_coarse, before = nested_from
        if coarse is None:                  # a reused level: its model was not kept
            coarse = build_model(coarse_level, grading, nz, power, symmetry=symmetry)
    t0 = time.perf_counter()
    model = build_model(level, grading, nz, power, symmetry=symmetry)
    step, max_step = (T_end - 290.0, T_end - 290.0) if one_step else (s.step_K, s.max_step_K)
    if nested_from is None:
        r = run_ramp(model, 290.0, T_end, step=step, max_step=max_step, min_step=s.min_step_K, rtol=s.rtol,
                     max_newton=s.max_newton)
        before = 0.0
    else:
        r = run_ramp(model, T_end, T_end, x0=prolong(coarse, u_coarse, model), settle_start=True,
                     twist0=twist_coarse, rtol=s.rtol, max_newton=s.max_newton)
    own = time.perf_counter() - t0
    T = [h["T"] for h in r.history]
    tw = [h["twist"] for h in r.history]
    sm = [h["strip_moment"] for h in r.history]
    row = dict(level=level, grading=grading, grading_power=power, nz=model.topology.section.resolution.nz, one_step=one_step,
               nested=nested_from is not None, steps=len(T) - 1, dofs=model.dofs, elements=model.elements,
               seconds=before + own, level_seconds=own, newton=r.work["iterations"], snaps=len(r.snaps), T=T,
               twist=tw, strip_moment=sm, negative_eigenvalues=r.history[-1]["negative_eigenvalues"],
               load_average=os.getloadavg()[0], symmetry=symmetry, unknowns=int(r.x_free.size),
               symmetry_changes=r.symmetry_changes,
               whole_rod_negative_eigenvalues=r.history[-1].get("whole_rod_negative_eigenvalues"))
    return row, model, np.asarray(r.u)


def twist_at(row, T):
    """The row's twist interpolated at T; nan where its path does not reach T (a nested level holds
    its end state only)."""
    if not row["T"][0] - 1e-9 <= T <= row["T"][-1] + 1e-9:
        return float("nan")
    return float(np.interp(T, row["T"], row["twist"]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--T-end", type=float, default=306.0)
    ap.add_argument("--at", type=float, nargs="+", default=[300.0], help="temperatures read off the path [K]")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--grading", type=float, default=1.0, help="mesh.grading on every level (1: uniform)")
    g.add_argument("--grading-per-level", type=float, default=None, help="grading K l on level l")
    g.add_argument("--grading-power", type=float, default=1.0, help="mesh.grading_power on every level")
    ap.add_argument("--nz", type=int, default=None, help="axial layers on every level (default: 10 l)")
    ap.add_argument("--one-step", action="store_true",
                    help="the ramp as one temperature step (default: the solver settings of `twistopt simulate`)")
    ap.add_argument("--nested", action="store_true",
                    help="mesh sequencing: each level after the first settles from the previous one's state")
    ap.add_argument("--symmetry", type=int, default=1, help="model.symmetry: solve on the K-fold symmetric states")
    ap.add_argument("--out", default="benchmarks/out/pre_transition")
    ap.add_argument("--md", default=None, help="also write the tables as markdown to this file")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    family = (f"grading {a.grading_per_level:g} l" if a.grading_per_level else
              f"grading power {a.grading_power:g}" if a.grading_power != 1.0 else
              "uniform" if a.grading == 1.0 else f"grading {a.grading:g}") + \
        (f", nz = {a.nz}" if a.nz is not None else ", nz = 10 l") + (", one step" if a.one_step else "") + \
        (", nested" if a.nested else "") + (f", {a.symmetry}-fold" if a.symmetry > 1 else "")
    if a.nested and (a.one_step or a.grading != 1.0 or a.grading_per_level or a.grading_power != 1.0
                     or a.levels != sorted(set(a.levels))):
        raise SystemExit("--nested: uniform meshes, the ramp's own step control, levels increasing")
    rows, md = [], []
    prev = None                 # nested: the last level's `run(nested_from=...)` tuple
    for lv in a.levels:
        gr = grading_of(lv, a.grading, a.grading_per_level)
        pw = f"_p{a.grading_power:g}" if a.grading_power != 1.0 else ""
        f = out / (f"l{lv}_g{gr:g}{pw}_nz{a.nz if a.nz is not None else 10 * lv}_T{a.T_end:g}"
                   f"{'_onestep' if a.one_step else ''}{'_nested' if a.nested else ''}"
                   f"{f'_k{a.symmetry}' if a.symmetry > 1 else ''}.json")
        fu = f.with_suffix(".u.npy")
        if f.exists() and (not a.nested or fu.exists()):
            rows.append(json.loads(f.read_text()))
            if a.nested:                    # its model is built only if the next level runs
                prev = (lv, None, np.load(fu), rows[-1]["twist"][-1], rows[-1]["seconds"])
        else:
            row, model, u = run(lv, a.T_end, gr, a.nz, a.grading_power, a.one_step,
                                nested_from=prev if a.nested else None, symmetry=a.symmetry)
            row["cumulative"] = a.nested        # seconds include the coarser levels this one started from
            rows.append(row)
            if a.nested:
                prev = (lv, model, u, row["twist"][-1], row["seconds"])
                tmp = fu.with_name(fu.name + ".tmp")
                with open(tmp, "wb") as fh:
                    np.save(fh, u)
                tmp.replace(fu)
            tmp = f.with_suffix(".tmp")
            tmp.write_text(json.dumps(rows[-1]))
            tmp.replace(f)
        r = rows[-1]
        at = ", ".join(f"twist({t:g} K) = {twist_at(r, t):.6e}" for t in a.at)
        print(f"level {lv} (grading {gr:g}, power {r.get('grading_power', 1.0):g}, nz {r['nz']}): {r['dofs']} DOFs, {r['seconds']:.1f} s, "
              f"{r['newton']} Newton, {r['snaps']} snaps, {at}, twist({a.T_end:g} K) = {r['twist'][-1]:.6e}",
              flush=True)
    cols = [f"twist {t:g} K [rad]" for t in a.at] + [f"twist {a.T_end:g} K [rad]", f"strip moment {a.T_end:g} K [N m]"]
    md += [f"Mesh ladder before the limit point (`benchmarks/pre_transition_ladder.py --levels "
           f"{' '.join(str(r['level']) for r in rows)} --T-end {a.T_end:g}"
           f"{' --at ' + ' '.join(f'{t:g}' for t in a.at)}"
           f"{f' --grading-per-level {a.grading_per_level:g}' if a.grading_per_level else ''}"
           f"{f' --grading {a.grading:g}' if a.grading != 1.0 else ''}"
           f"{f' --grading-power {a.grading_power:g}' if a.grading_power != 1.0 else ''}{f' --nz {a.nz}' if a.nz else ''}"
           f"{' --one-step' if a.one_step else ''}{' --nested' if a.nested else ''}"
           f"{f' --symmetry {a.symmetry}' if a.symmetry > 1 else ''}`; "
           f"mesh family: {family}): the paper's square, mu_e/NkT = 1, 290 -> {a.T_end:g} K, solver settings of "
           f"`twistopt simulate`{' but one temperature step' if a.one_step else ''}"
           f"{'; each level after the first settled from the previous one (time: cumulative)' if a.nested else ''}"
           f"; wall time includes compilation; 1-min load average at the end of each run in the last column.", "",
           "| level | grading | power | nz | DOFs | elements | time [s] | Newton | " + " | ".join(cols) + " | load |",
           "|" + "---|" * (9 + len(cols))]
    for r in rows:
        vals = [f"{twist_at(r, t):.6e}" for t in a.at] + [f"{r['twist'][-1]:.6e}",
                                                                          f"{r['strip_moment'][-1]:.4e}"]
        md.append(f"| {r['level']} | {r['grading']:g} | {r.get('grading_power', 1.0):g} | {r['nz']} | {r['dofs']} | {r['elements']} | "
                  f"{r['seconds']:.1f} | {r['newton']} | " + " | ".join(vals) + f" | {r['load_average']:.1f} |")
    md.append("")
    if len(rows) >= 3:
        fine = rows[-3:]
        h = [1.0 / r["level"] for r in fine]
        series = [(f"twist at {t:g} K", [twist_at(r, t) for r in rows]) for t in a.at]
        series += [(f"twist at {a.T_end:g} K", [r["twist"][-1] for r in rows]),
                   (f"strip moment at {a.T_end:g} K", [r["strip_moment"][-1] for r in rows])]
        for name, q in series:
            if not np.all(np.isfinite(q[-3:])):
                continue                # a nested level's path holds only its end state
            R = richardson(q[-3:], h)
            errs = ", ".join(f"l{r['level']} {abs(v - R['value']) / abs(R['value']):.1%}" for r, v in zip(rows, q))
            line = (f"{name}: extrapolated from levels {', '.join(str(r['level']) for r in fine)} "
                    f"{R['value']:.6e} +- {R['error_bar']:.1e}, rate {R['rate']:.2f}"
                    f"{' (ASSUMED)' if R['rate_assumed'] else ' (observed)'}; errors {errs}")
            print(line)
            md.append(f"- {line}")
    if a.md:
        Path(a.md).write_text("\n".join(md) + "\n")


if __name__ == "__main__":
    main()
