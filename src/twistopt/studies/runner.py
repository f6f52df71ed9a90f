"""The paper's parametric studies (STUDIES.md): config -> cases -> 3-D ramps -> files.

Design: a study config (configs/studies/NAME.toml) holds a [study] table (title, parameter
"section.key", values, snapshots_K, optional equal_core_area_um2) and [base.*] sections that
are merged over the base run config (configs/default.toml). `load_study` turns it into a
`Study` of validated `Config`s, one per value, with the `--set` overrides applied to every
case (a "study.KEY=VALUE" override edits the [study] table itself). `run_study` runs each
case with `models.full3d.simulate` (or, with `--set model.kind=reduced`, the reduced model's
ramp: theta = tau (L - l_c a), no blocked end) and writes, under the output folder:

    NAME/summary.csv, NAME/study.json, NAME/twist_moment.png,
    NAME/cases/<label>/{history.csv, result.json, hencky_<T>K.vtu ...}

VTU snapshots are written from `simulate`'s on_step the first time T reaches each snapshot
temperature (at the converged step that crosses it; its exact T is in the file name list).
The reduced model's snapshots are its uniform state swept over the rod (`models.reduced_fields`):
the middle of a long rod, without the ends.
"""
from __future__ import annotations

import math
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from twistopt.config import DEFAULT_CONFIG, Config, ConfigError, apply_overrides, from_dict
from twistopt.solve.stepping import SolveFailure

STUDY_DIR = Path(__file__).resolve().parents[3] / "configs" / "studies"
STUDIES = ("cross-section", "size", "strip-aspect", "length", "environment", "blocked-end")
SUMMARY_COLUMNS = ("case", "value", "max_twist_rad", "T_at_max_twist_K", "final_twist_rad",
                   "max_strip_moment_Nm", "max_reaction_moment_Nm", "edge_um", "dofs", "steps", "snaps",
                   "runtime_s", "message", "converged", "model", "reused_from")


@dataclass(frozen=True)
class Case:
    label: str            # file-system safe name, e.g. "polygon_4"
    value: object         # the study parameter's value (as in the config; "free" allowed)
    config: Config


@dataclass(frozen=True)
class Study:
    name: str
    title: str
    parameter: str
    snapshots_K: tuple
    cases: tuple
    table: dict           # the [study] table after overrides (saved with the results)
    dropped_snapshots_K: tuple = ()   # the config's own snapshots outside the (shortened) ramps


def polygon_edge_for_area(n: int, area: float) -> float:
    """Edge a of the regular n-gon of the given area: A = n a^2 / (4 tan(pi/n))."""
    if not (isinstance(n, int) and 3 <= n <= 8):
        raise ValueError(f"n = {n!r} is out of range; allowed: integer 3..8")
    if not area > 0:
        raise ValueError(f"area = {area!r} is out of range; allowed: > 0")
    return math.sqrt(4.0 * area * math.tan(math.pi / n) / n)


def study_path(name: str) -> Path:
    if name not in STUDIES:
        raise ConfigError(f"study: {name!r} is not a study (allowed: {', '.join(STUDIES)})")
    return STUDY_DIR / f"{name.replace('-', '_')}.toml"


def _read_toml(path: Path) -> dict:
    try:
        return tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(f"config: file {str(path)!r} does not exist") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"config: {path}: invalid TOML: {err}") from None


def _label(parameter: str, value) -> str:
    key = parameter.split(".")[-1]
    text = value if isinstance(value, str) else f"{value:g}"
    return f"{key}_{text}".replace(".", "p").replace("-", "m")


def load_study(name: str, *, config_path=None, base_path=None, overrides=()) -> Study:
    """Cases of one study; raises ConfigError naming the bad key or value."""
    path = Path(config_path) if config_path is not None else study_path(name)
    data = _read_toml(path)
    unknown = set(data) - {"study", "base"}
    if unknown:
        raise ConfigError(f"config: {path}: unknown table(s) {sorted(unknown)} (allowed: [study], [base.*])")
    study_over = [o[len("study."):] for o in overrides if o.startswith("study.")]
    case_over = [o for o in overrides if not o.startswith("study.")]
    table = apply_overrides({"study": dict(data.get("study", {}))}, [f"study.{o}" for o in study_over])["study"]
    for key in ("parameter", "values"):
        if key not in table:
            raise ConfigError(f"config: {path}: [study] needs '{key}'")
    allowed = {"title", "parameter", "values", "snapshots_K", "equal_core_area_um2"}
    if set(table) - allowed:
        raise ConfigError(f"config: {path}: unknown [study] key(s) {sorted(set(table) - allowed)} "
                          f"(allowed: {', '.join(sorted(allowed))})")
    parameter = table["parameter"]
    if not isinstance(parameter, str) or parameter.count(".") != 1:
        raise ConfigError(f"config: study.parameter = {parameter!r} must look like section.key")
    values = table["values"] if isinstance(table["values"], list) else [table["values"]]
    if not values:
        raise ConfigError("config: study.values must list at least one value")
    raw = table.get("snapshots_K", ())
    try:
        snaps = tuple(float(t) for t in (raw if isinstance(raw, list) else [raw]) if not isinstance(t, bool))
    except (TypeError, ValueError):
        raise ConfigError(f"config: study.snapshots_K = {raw!r} must be a list of temperatures in K") from None
    base = _read_toml(Path(base_path) if base_path is not None else DEFAULT_CONFIG)
    for section, vals in data.get("base", {}).items():
        base.setdefault(section, {})
        base[section] = dict(base[section], **vals)
    section, key = parameter.split(".")
    cases = []
    for value in values:
        d = {k: dict(v) for k, v in base.items()}
        d.setdefault(section, {})
        d[section][key] = None if value == "free" else value
        if "equal_core_area_um2" in table:
            n = int(d[section][key]) if parameter == "geometry.polygon" else int(d["geometry"].get("polygon", 4))
            d["geometry"]["edge_um"] = polygon_edge_for_area(n, float(table["equal_core_area_um2"]))
        d = apply_overrides(d, case_over)
        if d[section].get(key, 0) is None:
            del d[section][key]
        cfg = from_dict(d)
        if cfg.load.block_at_rad is not None and _model_kind(cfg) == "reduced":
            raise ConfigError(f"config: model.kind = {cfg.model.kind!r} picks the reduced model, which has no ends: "
                              f"case {value!r} with load.block_at_rad = {cfg.load.block_at_rad!r} needs 'full3d'")
        cases.append(Case(_label(parameter, value), value, cfg))
    # A snapshot no ramp reaches: an error when asked for on the command line; dropped (the command
    # says so) when it is the study config's own and the ramp was shortened with load.T_*_K.
    explicit = any(o.split("=", 1)[0].strip() == "snapshots_K" for o in study_over)
    lo = max(min(c.config.load.T_start_K, c.config.load.T_end_K) for c in cases)
    hi = min(max(c.config.load.T_start_K, c.config.load.T_end_K) for c in cases)
    outside = [t for t in snaps if not (lo <= t <= hi)]
    if outside and explicit:
        raise ConfigError(f"config: study.snapshots_K = {outside[0]:g} is out of range (allowed: within every "
                          f"case's ramp, {lo:g} .. {hi:g} K)")
    snaps = tuple(t for t in snaps if t not in outside)
    return Study(name, str(table.get("title", name)), parameter, snaps, tuple(cases), table, tuple(outside))


def _model_kind(cfg) -> str:
    from twistopt.models.scene import choose_model

    return choose_model(cfg).kind


def _snapshot_files(case_dir: Path, snapshots):
    """(write(T, fields), written): write(T, fields) writes hencky_<T>K.vtu the first time T reaches
    each snapshot, calling fields() -> (X, x, cells, phase) only then; written lists the files."""
    from twistopt.mesh.export import actuator_fields, write_vtu

    pending = sorted(snapshots)
    written = []

    def write(T, fields):
        while pending and float(T) >= pending[0] - 1e-9:
            target = pending.pop(0)
            X, x, cells, phase = fields()
            pd, cd = actuator_fields(X, x, cells, phase)
            path = case_dir / f"hencky_{target:g}K.vtu"
            write_vtu(path, X, cells, pd, cd)
            written.append(dict(snapshot_K=target, T_K=float(T), file=path.name))

    return write, written


def _snapshot_writer(case_dir: Path, spec, snapshots):
    """on_step callback of the 3-D ramp writing the snapshots (`_snapshot_files`)."""
    from twistopt.models.full3d import mesh_states

    state = mesh_states(spec)
    write, written = _snapshot_files(case_dir, snapshots)
    return (lambda T, u, o: write(T, lambda: state(u))), written


def run_reduced_case(case: Case, case_dir: Path, snapshots=()) -> dict:
    """One reduced-model ramp; writes history.csv, result.json and the snapshots of the uniform
    state swept over the rod (`reduced_fields`: no ends); returns the summary."""
    from twistopt.commands.simulate import reduced_result, summarise, write_history
    from twistopt.io.files import write_json_atomic
    from twistopt.models.full3d import spec_from_config
    from twistopt.models.scene import choose_model, simulate_reduced

    cfg = case.config
    spec = spec_from_config(cfg)
    spec.design
    case_dir.mkdir(parents=True, exist_ok=True)
    s = cfg.solver
    write, written = _snapshot_files(case_dir, snapshots)   # the uniform state swept over the rod
    on_fields = write if snapshots else None
    extra = dict(case=case.label, value=case.value, snapshots=written, model_choice=choose_model(cfg).reason)
    t0 = time.perf_counter()
    try:
        res = simulate_reduced(spec, cfg.load.T_start_K, cfg.load.T_end_K, step=s.step_K, min_step=s.min_step_K,
                               max_step=s.max_step_K, linear=s.linear, on_fields=on_fields)
    except RuntimeError as fail:   # SolveFailure included: the study goes on, the message is kept
        result = summarise(cfg, [], model_kind="reduced", dofs=None, elements=None,
                           runtime_s=time.perf_counter() - t0, newton_iterations=None, converged=False,
                           message="FAILED: " + str(fail).splitlines()[0],
                           extra=dict(extra, reduced_kinematics=cfg.model.reduced_kinematics))
        write_json_atomic(case_dir / "result.json", result)
        return result
    result = reduced_result(cfg, res, time.perf_counter() - t0, **extra)
    write_history(case_dir / "history.csv", res["history"])
    write_json_atomic(case_dir / "result.json", result)
    return result


def run_case(case: Case, case_dir: Path, snapshots=(), progress: Optional[Callable] = None) -> dict:
    """One ramp; writes history.csv, result.json and (3-D) the VTU snapshots; returns the summary."""
    from twistopt.commands.simulate import summarise, write_history
    from twistopt.models.full3d import simulate, spec_from_config

    cfg = case.config
    if _model_kind(cfg) == "reduced":
        return run_reduced_case(case, case_dir, snapshots)
    spec = spec_from_config(cfg)
    spec.design
    case_dir.mkdir(parents=True, exist_ok=True)
    on_step, written = _snapshot_writer(case_dir, spec, snapshots)
    s = cfg.solver
    t0 = time.perf_counter()
    try:
        res = simulate(spec, cfg.load.T_start_K, cfg.load.T_end_K, block_at=cfg.load.block_at_rad,
                       linear=s.linear, progress=progress, on_step=on_step, step=s.step_K,
                       min_step=s.min_step_K, max_step=s.max_step_K, rtol=s.rtol, max_newton=s.max_newton)
    except SolveFailure as fail:
        # Keep the path this case walked and say where it stopped; the study goes on.
        from twistopt.io.files import write_json_atomic

        walked = fail.path or []
        result = summarise(cfg, walked, model_kind="full3d", dofs=None, elements=None,
                           runtime_s=time.perf_counter() - t0, newton_iterations=None, converged=False,
                           message=f"FAILED at T = {walked[-1]['T'] if walked else cfg.load.T_start_K:.4f} K: "
                                   + str(fail).splitlines()[0],
                           snaps=[], blocked_at=None, extra=dict(case=case.label, value=case.value, snapshots=written))
        if walked:
            write_history(case_dir / "history.csv", walked)
        write_json_atomic(case_dir / "result.json", result)
        return result
    model = res["model"]
    result = summarise(cfg, res["history"], model_kind="full3d", dofs=model.dofs, elements=model.elements,
                       runtime_s=time.perf_counter() - t0, newton_iterations=res["newton_iterations"],
                       converged=True, message=res["message"], snaps=res["snaps"], blocked_at=res["blocked_at"],
                       extra=dict(case=case.label, value=case.value, snapshots=written))
    from twistopt.io.files import write_json_atomic

    write_history(case_dir / "history.csv", res["history"])
    write_json_atomic(case_dir / "result.json", result)
    return result


def _summary_row(case: Case, r: dict) -> list:
    tw = np.asarray(r["twist_rad"], dtype=float)
    k = int(np.argmax(np.abs(tw)))
    return [case.label, case.value, r["max_twist_rad"], r["temperature_K"][k] if tw.size else "", r["final_twist_rad"],
            r["max_strip_moment_Nm"], r["max_reaction_moment_Nm"], case.config.geometry.edge_um, r["dofs"],
            len(tw), len(r["snaps"]), r["runtime_s"], r["message"], bool(r["converged"]), r["model"],
            (r.get("reused_from") or {}).get("case", "")]


def run_study(study: Study, out, progress: Optional[Callable] = None, reuse=(), same_code: bool = False) -> dict:
    """Run every case; write the study's summary CSV, JSON and plot. Returns the study record.

    A 3-D case of the same dimensionless scene as an earlier case of this run, or as a converged
    case in the `reuse` folders (results folders or study folders), is rescaled from it instead
    of solved (`studies.reuse`); its result.json says so.  same_code: rescale only cases solved
    by this run's commit (a clean checkout; else ConfigError), solve the others."""
    from twistopt.commands.simulate import software
    from twistopt.io.files import prepare_output_dir, write_csv_atomic, write_json_atomic
    from twistopt.io.plots import plot_twist_and_moment
    from twistopt.studies.reuse import candidate_cases, find_source, rescale_case

    for r in reuse:
        if not Path(r).is_dir():
            raise ConfigError(f"--reuse: {str(r)!r} is not a folder (allowed: a results folder or a study folder)")
    code = None
    if same_code:
        code = software()["source"]
        if not code or code.endswith("+dirty"):
            raise ConfigError(f"--reuse-same-code: this run's code is {code or 'not in a git checkout'} "
                              "(allowed: a clean git commit, to compare with a source's result.json "
                              "software.source): commit the changes or drop --reuse-same-code")
    folder = prepare_output_dir(Path(out) / study.name)
    own = (folder / "cases").resolve()
    earlier = [c for c in candidate_cases(reuse) if c.resolve().parent != own]   # never this study's old cases
    t0 = time.perf_counter()
    rows, curves, cases = [], [], []
    for case in study.cases:
        case_dir = folder / "cases" / case.label
        source = None
        if _model_kind(case.config) == "full3d":
            done = [folder / "cases" / c["label"] for c in cases]
            source = find_source(case.config.to_dict(), study.snapshots_K, done + earlier, code=code)
        if progress is not None:
            progress(f"[{study.name}] case {case.label}" + (f": rescaled from {source}" if source else ""))
        if source is not None:
            r = rescale_case(source, case_dir, case.config.to_dict(), case=case.label, value=case.value,
                             snapshots=study.snapshots_K)
            if not r["reused_from"]["same_code"]:
                solved_by = (r["reused_from"]["software"] or {}).get("source") or "an unrecorded commit"
                print(f"warning: [{study.name}] {case.label} is rescaled from {source}, solved by {solved_by}; "
                      f"this run is {r['software']['source'] or 'not in a git checkout'}: check that the solver "
                      "did not change in between (result.json reused_from.software)", file=sys.stderr)
        else:
            r = run_case(case, case_dir, study.snapshots_K, progress=None)
        rows.append(_summary_row(case, r))
        curves.append(dict(x=r["temperature_K"], twist_rad=r["twist_rad"], strip_moment_Nm=r["strip_moment_Nm"],
                           label=f"{study.parameter.split('.')[-1]} = {case.value}"))
        cases.append(dict(label=case.label, value=case.value, config=case.config.to_dict()))
        write_csv_atomic(folder / "summary.csv", SUMMARY_COLUMNS, rows)   # partial results survive a kill
    plot_twist_and_moment(folder / "twist_moment.png", curves, title=study.title)
    converged = SUMMARY_COLUMNS.index("converged")
    failed = [row[0] for row in rows if not row[converged]]
    models = sorted({_model_kind(c.config) for c in study.cases})
    record = dict(name=study.name, title=study.title, parameter=study.parameter, study=study.table, models=models,
                  cases=cases, failed=failed, runtime_s=time.perf_counter() - t0)
    write_json_atomic(folder / "study.json", record)
    return record
