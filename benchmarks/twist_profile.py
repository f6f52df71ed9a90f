"""Where along a 3-D rod the twist is made, and whether the rod bends (issue 4).

    python benchmarks/twist_profile.py [--polygon 4] [--length 10] [--axial 1] [--T-end 320]
                                       [--set KEY=VALUE ...] [--every 2]

Heats the default config's actuator (L = length x a, `mesh.axial_refinement` = axial, any further
--set overrides) with `full3d.simulate` to T_end and prints, for every `every`-th node layer: the
layer's area-weighted rotation (unwrapped along z), the local twist rate (central difference of the
rotations of the neighbouring layers, per reference length), and the lateral offset of the layer's
area-weighted centroid from the axis (the rod bends once its section has no rotational symmetry
left).  Compare the plateau with the reduced model's tau (`reduced_vs_full3d.py`).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

import twistopt  # noqa: F401
from twistopt.config import load_config
from twistopt.models import full3d as F, observables as obs


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--polygon", type=int, default=4)
    ap.add_argument("--length", type=float, default=10.0, help="L/a")
    ap.add_argument("--axial", type=int, default=1, help="mesh.axial_refinement")
    ap.add_argument("--T-end", type=float, default=320.0)
    ap.add_argument("--set", action="append", default=[], help="further config overrides KEY=VALUE")
    ap.add_argument("--every", type=int, default=2, help="print every k-th node layer")
    a = ap.parse_args(argv)
    base = load_config(overrides=[f"geometry.polygon={a.polygon}"] + a.set)
    edge = base.geometry.edge_um * 1e-6
    cfg = load_config(overrides=[f"geometry.polygon={a.polygon}", f"geometry.length_mm={a.length * edge * 1e3!r}",
                                 f"mesh.axial_refinement={a.axial}"] + a.set)
    spec = F.spec_from_config(cfg)
    t0 = time.perf_counter()
    res = F.simulate(spec, cfg.load.T_start_K, a.T_end)
    model = res["model"]
    X = np.asarray(model.X)
    x = X + np.asarray(res["u"])
    top = model.topology
    nsec = int(top.section.weights.shape[0])
    nl = X.shape[0] // nsec
    area = np.asarray(obs.section_node_areas(X[np.asarray(top.free_end)], top.section.quads))
    w = area / area.sum()
    Z = X.reshape(nl, nsec, 3)[:, 0, 2]
    centroid = np.einsum("i,lij->lj", w, x.reshape(nl, nsec, 3))
    angle = np.asarray(obs.unwrap_angles(obs.layer_rotations(X, x, nsec, area)))
    h = res["history"][-1]
    print(f"n = {a.polygon}, L/a = {a.length:g}, axial x{a.axial}, {model.dofs} DOFs, {time.perf_counter() - t0:.1f} s: "
          f"{res['message']}")
    print(f"warnings: {res['warnings']}")
    print(f"T {h['T']:.3f} K: end twist {h['twist']:+.5f} rad, middle-half rate {h['twist_rate']:+.2f} rad/m, "
          f"end deflection {h['end_deflection'] / edge:.4f} a, strip moments {np.array2string(np.asarray(h['strip_moments']), precision=4)} N m")
    print("   Z/a   rotation[rad]  rate[rad/mm]  offset/a   (x/a, y/a)      z_current/a")
    for j in range(0, nl, a.every):
        lo, hi = max(j - 1, 0), min(j + 1, nl - 1)
        rate = (angle[hi] - angle[lo]) / (Z[hi] - Z[lo]) * 1e-3
        c = centroid[j] / edge
        print(f"{Z[j] / edge:6.2f} {angle[j]:+14.4f} {rate:+13.3f} {np.hypot(c[0], c[1]):9.4f}  ({c[0]:+.4f}, {c[1]:+.4f}) "
              f"{c[2]:10.4f}")


if __name__ == "__main__":
    main()
