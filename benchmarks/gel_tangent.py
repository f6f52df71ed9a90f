"""3-D assembly throughput with the materials' closed-form stresses and tangents against autodiff.

    python benchmarks/gel_tangent.py [--levels 1 2 3] [--repeat 5]

For the square actuator (default config, mu_e/NkT = 1) at each refinement level: the warm
time of one residual + tangent assembly at a strained state (the converged 300 K state of
a short ramp, so every gel point is off its reference): "terms" is the default (the groups'
`stress_and_tangent_terms`: the stress and the tangent's isotropic structure as
`tensor.TangentTerms`, contracted without forming the [3,3,3,3] array; residual and tangent
from one pass over the Gauss points); "array" gives the same closed forms as [3,3,3,3]
arrays (`materials.gel.reference_stress_and_tangent`,
`materials.elastomer.isochoric_stress_and_tangent`) to the general contraction; "hessian"
drops both (point tangents by jax.hessian of the point energies).  Elements/s of each, and the
largest difference of the default's tangent from the hessian's, relative to its size.
"""
from __future__ import annotations

import os
os.environ.setdefault("TWISTOPT_COMPILATION_CACHE", "off")
import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parent))
import twistopt  # noqa: F401,E402
from twistopt.config import load_config  # noqa: E402
from twistopt.fem import build_system  # noqa: E402
from twistopt.models import full3d  # noqa: E402
from twistopt.materials import elastomer as elast, gel  # noqa: E402
from scaling import best  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--levels", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args(argv)
    print("| level | elements | DOFs | terms [s] | elements/s | array [s] | elements/s | jax.hessian [s] | "
          "elements/s | terms / hessian speed-up | max rel. diff |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for lev in a.levels:
        cfg = load_config(None, [f"mesh.refinement={lev}", "material.elastomer_shear_ratio=1.0",
                                 "load.T_end_K=300.0"])
        spec = full3d.spec_from_config(cfg)
        model = full3d.build_full3d(spec)
        res = full3d.run_ramp(model, 290.0, 300.0)
        x = jnp.asarray(res.x_free)
        u_p = jnp.zeros(model.system.partition.n_prescribed)
        mats = model.mats(model.materials(300.0))
        gel_group, rubber = model.system.groups
        arrays = [dataclasses.replace(gel_group, stress_and_tangent_terms=None,
                                      stress_and_tangent=lambda F, st: gel.reference_stress_and_tangent(F, st, spec.mixing)),
                  dataclasses.replace(rubber, stress_and_tangent_terms=None,
                                      stress_and_tangent=lambda F, p: elast.isochoric_stress_and_tangent(F, p.mu))]
        plain = [dataclasses.replace(g, tangent=None, stress_and_tangent=None, stress_and_tangent_terms=None)
                 for g in model.system.groups]
        out = {}
        for name, system in (("terms", model.system),
                             ("array", build_system(arrays, model.system.partition, model.X)),
                             ("hessian", build_system(plain, model.system.partition, model.X))):
            rt = lambda: jax.block_until_ready(system.residual_and_tangent(x, u_p, model.X, mats))  # noqa: E731
            rt()
            out[name] = (best(rt, a.repeat), np.asarray(system.residual_and_tangent(x, u_p, model.X, mats)[1]))
        ne = model.elements
        diff = np.max(np.abs(out["terms"][1] - out["hessian"][1])) / np.max(np.abs(out["hessian"][1]))
        t = {k: v[0] for k, v in out.items()}
        print(f"| {lev} | {ne} | {model.dofs} | {t['terms']:.4f} | {ne / t['terms']:.3g} | {t['array']:.4f} | "
              f"{ne / t['array']:.3g} | {t['hessian']:.4f} | {ne / t['hessian']:.3g} | {t['hessian'] / t['terms']:.2f} | "
              f"{diff:.1e} |", flush=True)


if __name__ == "__main__":
    main()
