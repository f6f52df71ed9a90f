"""``twistopt simulate``: one actuator through a temperature ramp; result.json, history.csv, twist.png.

A numerical failure still writes result.json (``converged: false``, the message, the
partial history) and then exits with code 1 and one line on stderr.
"""
from __future__ import annotations

import functools
import sys
import time
from pathlib import Path

import numpy as np

from twistopt.commands.common import config_from_args, progress
from twistopt.config import ConfigError
from twistopt.io.files import prepare_output_dir, write_csv_atomic, write_json_atomic

HISTORY_COLUMNS = ("T", "twist", "twist_rate", "strip_moment", "core_moment", "section_moment",
                   "reaction_moment", "axial_stretch", "core_volume_ratio", "max_hencky",
                   "gel_J_min", "gel_J_max", "end_deflection", "bending_reaction", "centreline_radius",
                   "bending_curvature",
                   "newton_iterations", "negative_eigenvalues", "whole_rod_negative_eigenvalues", "imposed_symmetry")
CSV_NAMES = ("temperature_K", "twist_rad", "twist_rate_rad_per_m", "strip_moment_Nm", "core_moment_Nm",
             "section_moment_Nm", "reaction_moment_Nm", "axial_stretch", "core_volume_ratio",
             "max_hencky_strain", "gel_J_min", "gel_J_max", "end_deflection_m", "bending_reaction_Nm",
             "centreline_radius_m", "bending_curvature_per_m", "newton_iterations", "negative_eigenvalues",
             "whole_rod_negative_eigenvalues", "imposed_symmetry")


def _signed_max(values):
    values = np.asarray(values, dtype=float)
    return float(values[np.argmax(np.abs(values))]) if values.size else float("nan")


def summarise(cfg, history, *, model_kind, dofs, elements, runtime_s, newton_iterations, converged,
              message, snaps=(), blocked_at=None, extra=None) -> dict:
    col = {k: [h.get(k) for h in history] for k in HISTORY_COLUMNS}
    result = dict(
        temperature_K=col["T"], ph=cfg.load.ph, twist_rad=col["twist"], strip_moment_Nm=col["strip_moment"],
        core_moment_Nm=col["core_moment"], twist_rate_rad_per_m=col["twist_rate"],
        reaction_moment_Nm=col["reaction_moment"], axial_stretch=col["axial_stretch"],
        core_volume_ratio=col["core_volume_ratio"], max_hencky_strain=col["max_hencky"],
        # 3-D: lateral displacement of the end face's centroid (the rod bends once the section's
        # rotational symmetry is lost); reduced: the bending moment its kinematics holds as a reaction
        end_deflection_m=col["end_deflection"], bending_reaction_Nm=col["bending_reaction"],
        # reduced: the radius of the helix the section's centroid traces about the rod's axis
        centreline_radius_m=col["centreline_radius"],
        # reduced: the curvature of the centroid line's frame (0 in states with a rotational symmetry)
        bending_curvature_per_m=col["bending_curvature"],
        max_twist_rad=_signed_max(col["twist"]), final_twist_rad=col["twist"][-1] if history else None,
        max_strip_moment_Nm=_signed_max(col["strip_moment"]),
        max_reaction_moment_Nm=_signed_max(col["reaction_moment"]),
        model=model_kind, dofs=dofs, elements=elements, runtime_s=runtime_s,
        newton_iterations=newton_iterations, converged=converged, message=message,
        snaps=list(snaps), blocked_at=blocked_at,
        moment_sign_convention="z-moment about the rod axis transmitted across z = L/2 from the upper "
                               "onto the lower half; twist is the rotation of the free end about +z",
        config=cfg.to_dict(), software=software())
    if extra:
        result.update(extra)
    return result


def software() -> dict:
    """The versions a result was computed with (provenance for result.json): a copy of the record
    taken at the first call in this process (the CLI takes it at launch, `cli._dispatch`).  A
    result written hours after launch must name the code that was imported, not the tree as it
    is then: a study's later cases named a commit made, and edits begun, while it ran."""
    return dict(_software_at_first_call())


@functools.cache
def _software_at_first_call() -> dict:
    import platform
    from importlib.metadata import PackageNotFoundError, version

    import twistopt

    out = dict(twistopt=twistopt.__version__, python=platform.python_version())
    for name in ("jax", "jaxlib", "numpy", "scipy", "pypardiso"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    out["source"] = source_commit(Path(twistopt.__file__).parent)
    return out


def source_commit(package_dir: Path) -> str | None:
    """The git commit of the source tree the package was imported from, with '+dirty' when
    tracked files differ from it; None outside a git checkout (an installed wheel).  The
    version number alone does not change between commits, so this is what tells two results'
    code apart (a case reused by `twistopt study --reuse`, a benchmark row)."""
    import subprocess

    def git(*args):
        return subprocess.run(["git", "-C", str(package_dir), *args], capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
    try:
        commit = git("rev-parse", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no", "--", "."))
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+dirty" if dirty else "")


def write_history(path, history):
    rows = ([h.get(k) if h.get(k) is not None else "" for k in HISTORY_COLUMNS] for h in history)
    write_csv_atomic(path, CSV_NAMES, rows)


def _finish(cfg, out, result, history):
    write_history(out / "history.csv", history)
    if cfg.output.plot:
        from twistopt.io.plots import plot_twist_and_moment

        plot_twist_and_moment(out / "twist.png", [dict(x=result["temperature_K"], twist_rad=result["twist_rad"],
                                                       strip_moment_Nm=result["strip_moment_Nm"])],
                              title=f"n = {cfg.geometry.polygon}, a = {cfg.geometry.edge_um:g} um, "
                                    f"L = {cfg.geometry.length_mm:g} mm, pH {cfg.load.ph:g} ({result['model']})")
    write_json_atomic(out / "result.json", result)
    for w in result.get("warnings") or ():
        print(f"warning: {w}", file=sys.stderr)
    print(f"twist {result['final_twist_rad']:+.5f} rad at {result['temperature_K'][-1]:.2f} K "
          f"(max {result['max_twist_rad']:+.5f} rad), max strip moment {result['max_strip_moment_Nm']:+.4e} N m; "
          f"{result['model']}, {result['dofs']} DOFs, {result['runtime_s']:.1f} s -> {out / 'result.json'}")
    return 0


def reduced_result(cfg, res, runtime_s, **extra) -> dict:
    """result.json of a finished reduced ramp (`scene.simulate_reduced`'s record), plus extra keys."""
    return summarise(cfg, res["history"], model_kind="reduced", dofs=res["dofs"], elements=res["elements"],
                     runtime_s=runtime_s, newton_iterations=res["newton_iterations"], converged=True,
                     message=res["message"], snaps=res["snaps"],
                     extra=dict(warnings=res["warnings"], newton_work=res["newton_work"],
                                reduced_kinematics=cfg.model.reduced_kinematics,
                                clamped_end_correction_a=res["clamped_end_correction"],
                                clamped_end_correction_provenance=res["clamped_end_correction_provenance"], **extra))


class _FieldWriter:
    """The ramp's fields for ParaView, either model: each state as a step of an XDMF time series
    (fields.xdmf, temperature as time) and the last one as final.vtu.  A state comes as a thunk
    returning (X, x, cells, phase) -- reference and current node positions -- so that the reduced
    model sweeps its section over the rod only here.  close() finishes both files, abort() leaves
    the series closed and writes no final.vtu.  The series' time is T [K] on a heating ramp and
    the temperature drop T_start - T [K] on a cooling one (ParaView wants increasing times)."""

    def __init__(self, out, T_start, T_end):
        self.out, self.series, self.last = out, None, None
        self.time = (lambda T: T) if T_end > T_start else (lambda T: T_start - T)

    def __call__(self, T, fields):
        from twistopt.mesh.export import XdmfSeriesWriter, actuator_fields

        X, x, cells, phase = fields()
        if self.series is None:
            self.series = XdmfSeriesWriter(self.out / "fields.xdmf", X, cells)
            self.ctx = self.series.__enter__()
        pd, cd = actuator_fields(X, x, cells, phase)
        self.ctx.write(self.time(float(T)), pd, cd)
        self.last = (X, cells, pd, cd)

    def on_step_3d(self, spec):
        """full3d.simulate's on_step(T, u, obs) writing the states of the 3-D mesh of spec."""
        from twistopt.models.full3d import mesh_states

        state = mesh_states(spec)
        return lambda T, u, o: self(T, lambda: state(u))

    def close(self):
        from twistopt.mesh.export import write_vtu

        if self.series is not None:
            self.series.__exit__(None, None, None)
            write_vtu(self.out / "final.vtu", *self.last)

    def abort(self, err):
        if self.series is not None:
            self.series.__exit__(RuntimeError, err, None)


def _run_reduced(cfg, out, choice) -> int:
    from twistopt.models.full3d import spec_from_config
    from twistopt.models.scene import simulate_reduced

    t0 = time.perf_counter()
    spec = spec_from_config(cfg)
    spec.design
    s = cfg.solver
    fields = _FieldWriter(out, cfg.load.T_start_K, cfg.load.T_end_K) if cfg.output.fields else None
    try:
        res = simulate_reduced(spec, cfg.load.T_start_K, cfg.load.T_end_K, step=s.step_K, min_step=s.min_step_K,
                               max_step=s.max_step_K, linear=s.linear, on_fields=fields)
    except BaseException as fail:
        if fields is not None:    # no half-written series, whatever stopped the ramp
            fields.abort(fail)
        if not isinstance(fail, RuntimeError):
            raise
        # SolveFailure included: keep the diagnosis, then exit 1
        write_json_atomic(out / "result.json", dict(converged=False, message=str(fail), model="reduced",
                                                    model_choice=choice.reason, ph=cfg.load.ph,
                                                    config=cfg.to_dict(), runtime_s=time.perf_counter() - t0))
        raise
    if fields is not None:
        fields.close()
    result = reduced_result(cfg, res, time.perf_counter() - t0, model_choice=choice.reason)
    return _finish(cfg, out, result, res["history"])


def run(args) -> int:
    cfg = config_from_args(args)
    from twistopt.models.scene import choose_model

    choice = choose_model(cfg)
    gradient = getattr(args, "gradient", False)
    # every refusal before the output folder exists: a refused run leaves nothing behind
    if gradient and (choice.kind == "reduced" or cfg.load.block_at_rad is not None):
        raise ConfigError("--gradient needs the free 3-D model (model.kind = 'full3d', no load.block_at_rad)")
    if choice.kind == "reduced" and cfg.load.block_at_rad is not None:
        raise ConfigError("config: load.block_at_rad needs model.kind = 'full3d' (the reduced model has no ends)")
    from twistopt.models.full3d import simulate, spec_from_config, unconstrained
    from twistopt.solve import SolveFailure

    spec = spec_from_config(cfg)
    spec.design  # validates the geometry before any work
    out = prepare_output_dir(args.out)
    if choice.kind == "reduced":
        return _run_reduced(cfg, out, choice)
    s = cfg.solver
    t0 = time.perf_counter()
    writer = _FieldWriter(out, cfg.load.T_start_K, cfg.load.T_end_K) if cfg.output.fields else None
    on_step = writer.on_step_3d(spec) if writer is not None else None
    tracker = None
    if gradient:   # keep the state of the maximum twist for the adjoint (models.full3d_gradient)
        from twistopt.models.full3d_gradient import StateTracker

        on_step = tracker = StateTracker(on_step)
    try:
        res = simulate(spec, cfg.load.T_start_K, cfg.load.T_end_K, block_at=cfg.load.block_at_rad,
                       linear=s.linear, progress=progress, on_step=on_step, step=s.step_K,
                       min_step=s.min_step_K, max_step=s.max_step_K, rtol=s.rtol, max_newton=s.max_newton)
    except BaseException as fail:
        if writer is not None:    # no half-written series, whatever stopped the ramp
            writer.abort(fail)
        if not isinstance(fail, SolveFailure):
            raise
        reached = fail.path or []        # the path walked up to the failure
        if reached:
            write_history(out / "history.csv", reached)
        write_json_atomic(out / "result.json", dict(converged=False, message=str(fail), model="full3d",
                                                    ph=cfg.load.ph, config=cfg.to_dict(),
                                                    T_reached_K=reached[-1]["T"] if reached else None,
                                                    twist_reached_rad=reached[-1]["twist"] if reached else None,
                                                    history="history.csv" if reached else None,
                                                    runtime_s=time.perf_counter() - t0))
        raise
    if writer is not None:
        writer.close()
    model = res["model"]
    result = summarise(cfg, res["history"], model_kind="full3d", dofs=model.dofs, elements=model.elements,
                       runtime_s=time.perf_counter() - t0, newton_iterations=res["newton_iterations"],
                       converged=True, message=res["message"], snaps=res["snaps"],
                       blocked_at=res["blocked_at"],
                       extra=dict(model_choice=choice.reason, warnings=res["warnings"],
                                  # model.symmetry = k > 1: dofs counts the unknowns of the k-fold symmetric
                                  # states, whole_rod_dofs the rod's; the history's
                                  # whole_rod_negative_eigenvalues is each state's stability in the whole rod
                                  symmetry=spec.symmetry, whole_rod_dofs=unconstrained(model).dofs,
                                  symmetry_released_at_K=res["symmetry_released_at_K"],
                                  # every release or regain: where, and the symmetry imposed from there (1: none)
                                  symmetry_changes=[dict(T_K=T_, symmetry=g) for T_, g in res["symmetry_changes"]],
                                  # every Newton solve, failed attempts included (newton_iterations
                                  # counts the recorded steps' only)
                                  newton_work=res["newton_work"]))
    if tracker is not None:
        from twistopt.models.full3d_gradient import max_twist_gradient_report

        result["gradient"] = max_twist_gradient_report(model, tracker)
    return _finish(cfg, out, result, res["history"])
