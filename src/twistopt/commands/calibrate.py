"""``twistopt calibrate``: mu_e/NkT such that the paper's square twists 4.837 rad at most.

Writes calibration.json (value, sensitivity, mesh, every evaluation) to --out and, unless
--no-package-data, to src/twistopt/data/calibration.json. The config is not edited: the
value goes into configs/default.toml by hand (the integrator's decision).
"""
from __future__ import annotations

import time
from pathlib import Path

from twistopt.commands.common import config_from_args, progress
from twistopt.commands.simulate import software
from twistopt.config import ConfigError
from twistopt.io.files import prepare_output_dir, write_json_atomic

PACKAGE_DATA = Path(__file__).resolve().parents[1] / "data" / "calibration.json"


def run(args) -> int:
    cfg = config_from_args(args)
    from twistopt.studies.calibration import calibrate, check_settings

    try:
        check_settings(args.target, args.rtol, args.max_evaluations,
                       names=("--target", "--rtol", "--max-evaluations"))
    except ValueError as err:
        raise ConfigError(str(err)) from None
    out = prepare_output_dir(args.out)

    t0 = time.perf_counter()

    def on_evaluation(rec, evals):
        print(f"evaluation {len(evals)}: mu_e/NkT = {rec['shear_ratio']:.6g}  max twist = "
              f"{rec['max_twist_rad']:.5f} rad  ({rec['runtime_s']:.0f} s, {rec['dofs']} DOFs)", flush=True)
        write_json_atomic(out / "evaluations.json", evals)   # partial progress survives a kill

    previous = ()
    if args.resume:
        import json

        try:
            previous = json.loads(Path(args.resume).read_text())
        except (OSError, ValueError) as err:
            raise ConfigError(f"--resume: cannot read {args.resume!r}: {err}") from None
        if not isinstance(previous, list) or not all(isinstance(r, dict) and "log_shear_ratio" in r for r in previous):
            raise ConfigError(f"--resume: {args.resume!r} is not an evaluations.json of twistopt calibrate")
    res = calibrate(cfg, target=args.target, max_evaluations=args.max_evaluations, rtol=args.rtol,
                    on_evaluation=on_evaluation, previous=previous, progress=progress)
    res.update(mesh=dict(refinement=cfg.mesh.refinement, grading=cfg.mesh.grading,
                         grading_power=cfg.mesh.grading_power,
                         dofs=res["evaluations"][-1]["dofs"],
                         elements=res["evaluations"][-1]["elements"],
                         mesh_converged=False,
                         note="linear hexahedra at this refinement; NUMERICS.md 3: the twist converges slowly "
                              "from below, so the value will move on a finer mesh"),
               runtime_s=time.perf_counter() - t0,
               evaluation_wall_time_s=sum(e["runtime_s"] for e in res["evaluations"]), config=cfg.to_dict(),
               software=software())
    write_json_atomic(out / "calibration.json", res)
    if not args.no_package_data:
        write_json_atomic(PACKAGE_DATA, res)
    print(f"mu_e/NkT = {res['elastomer_shear_ratio']:.6g} (converged: {res['converged']}), "
          f"d(max twist)/d log ratio = {res['sensitivity_rad_per_log_ratio']:.4g} rad; "
          f"{len(res['evaluations'])} ramps, {res['runtime_s']:.0f} s -> {out / 'calibration.json'}")
    if res["jump"] is not None:
        print(f"warning: {res['jump']['message']}")
    return 0
