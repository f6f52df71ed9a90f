"""The clamped-end correction l_c measured from 3-D study cases against the reduced model.

    python benchmarks/end_correction.py FULL3D_RESULTS REDUCED_RESULTS [--T 306 308 310 315 320]

FULL3D_RESULTS / REDUCED_RESULTS: results folders of `twistopt study` (one sub-folder per
study, `--set model.kind=reduced` for the second).  For every converged 3-D case it takes a
reduced case of the same section (n, b/c, c/a, offset/a, chirality), material and load; the
reduced twist rate is scale-free as tau a, so any a will do.  At each T it prints

    l_c = L/a - theta_3D / (tau_reduced a)

the length (in units of a) by which the clamped and free ends shorten the uniformly twisting
rod (GEOMETRY.md's theta = tau (L - l_c a)); "(other sign)" where the 3-D rod twists the other way
(past the transition both senses are equilibria: l_c of the magnitudes); "-" where the reduced state is untwisted
(tau = 0: the reduced model's uniform state twists only past its bifurcation, while the 3-D
rod's free end twists from the start) or the 3-D case did not reach T.  A constant l_c over
L/a and T would make the reduced theta exact; its spread is the error of any one value.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np

SECTION_KEYS = ("polygon", "strip_aspect", "strip_fraction", "chirality")


def _history(case: Path):
    with open(case / "history.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    col = lambda k: np.array([float(r[k]) if r[k] not in ("", None) else math.nan for r in rows])  # noqa: E731
    return col("temperature_K"), col("twist_rad"), col("twist_rate_rad_per_m")


def _same_section(g, h) -> bool:
    return (all(g[k] == h[k] for k in SECTION_KEYS)
            and math.isclose(g["offset_um"] / g["edge_um"], h["offset_um"] / h["edge_um"], abs_tol=1e-12))


def _cases(results: Path):
    for res in sorted(Path(results).glob("*/cases/*/result.json")):
        r = json.loads(res.read_text())
        if r.get("converged"):
            yield res.parent, r


def _value_at(T, y, t):
    """y at t by linear interpolation on the recorded path (nan outside it)."""
    return float(np.interp(t, T, y)) if T[0] <= t <= T[-1] else math.nan


def end_corrections(full_results: Path, reduced_results: Path, temperatures) -> list[dict]:
    reduced = list(_cases(reduced_results))
    rows, seen = [], set()
    for case, r in _cases(full_results):
        if r.get("model") != "full3d" or r.get("blocked_at") or r.get("reused_from"):
            continue
        cfg = r["config"]
        g = cfg["geometry"]
        a, L = 1e-6 * g["edge_um"], 1e-3 * g["length_mm"]
        key = (tuple(g[k] for k in SECTION_KEYS), round(L / a, 9), json.dumps(cfg["load"], sort_keys=True),
               json.dumps(cfg["material"], sort_keys=True), json.dumps(cfg["mesh"], sort_keys=True))
        if key in seen:
            continue
        seen.add(key)
        match = next(((c, q) for c, q in reduced if _same_section(g, q["config"]["geometry"])
                      and q["config"]["load"] == cfg["load"] and q["config"]["material"] == cfg["material"]), None)
        if match is None:
            continue
        T3, th3, _ = _history(case)
        Tr, _, taur = _history(match[0])
        ar = 1e-6 * match[1]["config"]["geometry"]["edge_um"]
        lc = {}
        for t in temperatures:
            tau_a = _value_at(Tr, taur, t) * ar
            theta = _value_at(T3, th3, t)
            if abs(tau_a) > 1e-9 and math.isfinite(theta):
                # opposite signs: the 3-D rod is on the other branch; l_c of the magnitudes, marked
                lc[t] = (L / a - abs(theta / tau_a), theta * tau_a < 0)
            else:
                lc[t] = (math.nan, False)
        rows.append(dict(case=f"{case.parent.parent.name}/{case.name}", n=g["polygon"], b_c=g["strip_aspect"],
                         c_a=g["strip_fraction"], L_a=L / a, refinement=cfg["mesh"]["refinement"],
                         reduced=f"{match[0].parent.parent.name}/{match[0].name}", l_c=lc))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("full3d", type=Path)
    ap.add_argument("reduced", type=Path)
    ap.add_argument("--T", type=float, nargs="+", default=[306.0, 308.0, 310.0, 315.0, 320.0])
    args = ap.parse_args(argv)
    rows = end_corrections(args.full3d, args.reduced, args.T)
    print("| 3-D case | n | b/c | c/a | L/a | refinement | " + " | ".join(f"l_c at {t:g} K" for t in args.T) + " |")
    print("|---|---|---|---|---|---|" + "---|" * len(args.T))
    for r in sorted(rows, key=lambda r: (r["n"], r["b_c"], r["c_a"], r["L_a"])):
        cells = " | ".join("-" if math.isnan(v) else f"{v:+.2f}" + (" (other sign)" if other else "")
                           for v, other in r["l_c"].values())
        print(f"| {r['case']} | {r['n']} | {r['b_c']:g} | {r['c_a']:g} | {r['L_a']:.3g} | {r['refinement']} | {cells} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
