"""``twistopt optimise CONFIG --out DIR``: maximise the twist over the geometry and n.

Parse, build, call: [design] -> DesignSpace + DesignSettings, one reduced-model evaluator
per polygon count, `design.driver.optimise` (checkpoint.json + history.csv in DIR after
every iteration; a rerun on the same DIR resumes), then the best design re-run with the
full 3-D model (the verification), best.json, convergence.png and the best design's
fields (best.vtu).  Bad [design] values raise ConfigError (one line, exit 2).
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from twistopt.commands.common import config_from_args, progress
from twistopt.config import ConfigError
from twistopt.io.files import prepare_output_dir, write_json_atomic


def space_and_settings(cfg):
    """(DesignSpace, DesignSettings) of a config's [design] section (ConfigError on bad values)."""
    from twistopt.design.driver import DesignSettings
    from twistopt.design.space import DesignSpace

    ds = cfg.design
    polys = []
    for p in ds.polygons:
        if not float(p).is_integer() or not 3 <= p <= 8:
            raise ConfigError(f"config: design.polygons = {list(ds.polygons)!r} is out of range "
                              "(allowed: integers 3..8)")
        polys.append(int(p))
    try:
        space = DesignSpace(strip_aspect=(ds.strip_aspect_min, ds.strip_aspect_max),
                            strip_fraction=(ds.strip_fraction_min, ds.strip_fraction_max),
                            offset_ratio=(ds.offset_ratio_min, ds.offset_ratio_max),
                            length_ratio=(ds.length_ratio_min, ds.length_ratio_max),
                            core_area=ds.core_area_um2 * 1e-12)
        settings = DesignSettings(polygons=tuple(polys), method=ds.method, max_iterations=ds.max_iterations,
                                  learning_rate=ds.learning_rate, min_strip_moment=ds.min_strip_moment_Nm,
                                  outer_iterations=ds.outer_iterations)
    except ValueError as err:
        raise ConfigError(f"config: [design] {err}") from None
    if not space.free:
        raise ConfigError("config: [design] every bound pair is fixed (min = max); nothing to optimise")
    return space, settings


def reduced_inputs(cfg):
    """(MaterialVector, Settings) of the reduced model from [material] and [load]."""
    from twistopt.models import reduced as R
    from twistopt.models.full3d import spec_from_config

    m = cfg.material
    return (R.MaterialVector(m.elastomer_shear_ratio, m.Nv, m.f, m.pKa),
            R.settings_from_spec(spec_from_config(cfg)))


def design_in_config_units(d) -> dict:
    d = [float(v) for v in d]
    return dict(edge_um=d[0] * 1e6, strip_aspect=d[1], strip_fraction=d[2], offset_um=d[3] * 1e6,
                length_mm=d[4] * 1e3)


def verify_full3d(cfg, n, d, out):
    """The 3-D model at the optimum: max/final twist and strip moment; best.vtu.

    The ramp stops after design.verify_budget_s seconds of wall clock (0 = no budget); a
    stopped verification says so (reached_T_end = false, the temperature it reached and
    the twist there) instead of holding the optimisation's answer hostage to the 3-D
    model's slow passage through the gel transition."""
    from twistopt.mesh.export import actuator_fields, write_vtu
    from twistopt.models.full3d import simulate, spec_from_config
    from twistopt.solve import SolveFailure

    d = [float(v) for v in d]
    ds = cfg.design
    spec = dataclasses.replace(spec_from_config(cfg), polygon=int(n), edge=d[0], strip_aspect=d[1],
                               strip_fraction=d[2], offset=d[3], length=d[4], refinement=ds.verify_refinement)
    s = cfg.solver
    t0 = time.perf_counter()
    budget = float(ds.verify_budget_s)
    over = (lambda o: time.perf_counter() - t0 > budget) if budget > 0 else None
    try:
        res = simulate(spec, cfg.load.T_start_K, cfg.load.T_end_K, linear=s.linear, progress=progress,
                       step=s.step_K, min_step=s.min_step_K, max_step=s.max_step_K, rtol=s.rtol,
                       max_newton=s.max_newton, stop_when=over)
    except (SolveFailure, ValueError) as fail:
        return dict(model="full3d", converged=False, reached_T_end=False, message=str(fail).splitlines()[0],
                    refinement=ds.verify_refinement, runtime_s=time.perf_counter() - t0)
    model, hist = res["model"], res["history"]
    tw = np.array([h["twist"] for h in hist])
    sm = np.array([h["strip_moment"] for h in hist])
    reached = abs(hist[-1]["T"] - cfg.load.T_end_K) < 1e-9
    message = res["message"] if reached else (f"stopped at T = {hist[-1]['T']:.4f} K after the verification budget of "
                                           f"{budget:g} s (design.verify_budget_s)")
    X = np.asarray(model.X)
    cells = np.asarray(model.topology.cells)
    pd, cd = actuator_fields(X, X + res["u"], cells, np.asarray(model.topology.phase))
    write_vtu(out / "best.vtu", X, cells, pd, cd)
    return dict(model="full3d", converged=True, reached_T_end=bool(reached), T_reached_K=float(hist[-1]["T"]),
                message=message, refinement=ds.verify_refinement, dofs=model.dofs,
                final_twist_rad=float(tw[-1]), max_twist_rad=float(tw[np.argmax(np.abs(tw))]),
                final_strip_moment_Nm=float(sm[-1]), max_strip_moment_Nm=float(sm[np.argmax(np.abs(sm))]),
                snaps=res["snaps"], warnings=res["warnings"], runtime_s=time.perf_counter() - t0,
                fields="best.vtu")


def plot_convergence(path, history):
    from twistopt.design.driver import HISTORY_COLUMNS
    from twistopt.io.plots import plot_lines

    i_n, i_obj = HISTORY_COLUMNS.index("polygon"), HISTORY_COLUMNS.index("objective")
    ys, xs = {}, {}
    for k, row in enumerate(history):
        lab = f"n = {row[i_n]}"
        ys.setdefault(lab, []).append(row[i_obj])
    for lab, y in ys.items():
        xs[lab] = np.arange(1, len(y) + 1)
    plot_lines(path, lambda lab: xs[lab], ys, "iteration", "objective (reduced model)")


def run(args) -> int:
    cfg = config_from_args(args)
    space, settings = space_and_settings(cfg)
    if not 290.0 < cfg.load.T_end_K <= 400.0 or cfg.load.T_start_K != cfg.load.T_reference_K:
        raise ConfigError(f"config: load.T_end_K = {cfg.load.T_end_K!r} must be in (290, 400] K and "
                          f"load.T_start_K = T_reference_K for optimise (a heating ramp from the reference)")
    if cfg.model.reduced_kinematics != "twist":       # before the output folder exists
        raise ConfigError(f"config: model.reduced_kinematics = {cfg.model.reduced_kinematics!r}: the design "
                          "objective takes the twist kinematics only (allowed: 'twist')")
    out = prepare_output_dir(args.out)
    from twistopt.design.driver import optimise
    from twistopt.design.objectives import ReducedEvaluator

    material, rsettings = reduced_inputs(cfg)
    ds = cfg.design
    t0 = time.perf_counter()

    def make(n):
        return ReducedEvaluator(n, space, objective=ds.objective, material=material, pH=cfg.load.ph,
                                T_end=cfg.load.T_end_K, refinement=ds.section_refinement,
                                grading=ds.section_grading, grading_power=ds.section_grading_power,
                                chirality=cfg.geometry.chirality, settings=rsettings)

    extra = {k: v for k, v in cfg.to_dict().items() if k not in ("output", "sweep")}
    extra["design"] = {k: v for k, v in extra["design"].items() if k not in ("verify_full3d", "verify_refinement", "verify_budget_s")}
    try:
        res = optimise(make, space, settings, out, progress=progress, fingerprint_extra=extra)
    except RuntimeError as err:    # a reduced-model solve failed: a numerical failure (exit 1, one line)
        raise FloatingPointError(f"optimise: {str(err).splitlines()[0]} (checkpoint kept in {out})") from None
    best = res["best"]
    paper = next((r["start"] for r in res["per_n"] if r["polygon"] == 4), None)
    result = dict(
        model="reduced (inner), full3d (verification)", objective_name=ds.objective,
        objective=best["objective"], polygon=best["polygon"], design=design_in_config_units(best["design"]),
        constraint=dict(min_strip_moment_Nm=settings.min_strip_moment, satisfied=best["constraint_satisfied"],
                        strip_moment_Nm=best["strip_moment_Nm"]),
        per_n=[dict(r, design=design_in_config_units(r["design"]),
                    start=dict(r["start"], design=design_in_config_units(r["start"]["design"])))
               for r in res["per_n"]],
        paper_design=dict(polygon=4, description="b = c = a/2, offset 0, L = 5a (clipped into the bounds)",
                          objective=None if paper is None else paper["objective"]),
        improvement_over_paper=None if paper is None else best["objective"] - paper["objective"],
        any_feasible=res["any_feasible"], iterations=len(res["history"]), config=cfg.to_dict())
    if cfg.output.plot:
        plot_convergence(out / "convergence.png", res["history"])
    if ds.verify_full3d:
        result["verification"] = verify_full3d(cfg, best["polygon"], best["design"], out)
    result["runtime_s"] = time.perf_counter() - t0
    write_json_atomic(out / "best.json", result)
    print(f"best: n = {best['polygon']}, objective {best['objective']:+.6g} ({ds.objective}, reduced model), "
          f"b/c = {best['design'][1]:.4f}, c/a = {best['design'][2]:.4f}, L = {best['design'][4] * 1e3:.4g} mm; "
          f"{'constraint satisfied' if best['constraint_satisfied'] else 'CONSTRAINT VIOLATED'} "
          f"-> {out / 'best.json'}")
    ver = result.get("verification")
    if ver is not None:
        if not ver["converged"]:
            print(f"3-D verification failed: {ver['message']}")
        else:
            print(f"3-D verification (refinement {ver['refinement']}, {ver['dofs']} DOFs, {ver['runtime_s']:.0f} s): "
                  f"twist {ver['final_twist_rad']:+.5g} rad at T = {ver['T_reached_K']:.4g} K"
                  + ("" if ver["reached_T_end"] else f" -- {ver['message']}")
                  + "".join(f"; warning: {w}" for w in ver["warnings"]))
    return 0
