"""One 3-D solve per dimensionless scene: a study case copied, rescaled, from an earlier case.

GEOMETRY.md's scale invariance: the equilibrium has no material length, so two designs with
the same shape ratios (n, b/c, c/a, offset/a, L/a), material, stimulus, mesh level and solver
settings have the same dimensionless states on the whole ramp.  The twist, stretches, volume
ratios and strains are equal; lengths (end deflection, centreline radius) scale as a,
curvatures and twist rates as 1/a, and moments as a^3.  The size and length studies share
cases this way (a = 100 um at L = 1 mm is L/a = 10, as a = 200 um at L = 2 mm), and the
blocked-end study's free case is the size study's a = 200 um case.

`scene_key` names the dimensionless scene of a config; `find_source` looks for an earlier
converged case with the same key in the given study folders (`twistopt study --reuse DIR`);
`rescale_case` writes the new case's history.csv, result.json and VTU snapshots from it, and
records where it came from.  Only converged 3-D cases whose snapshot list covers the request
are reused; anything else is solved.
"""
from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

import numpy as np

#: result.json / history.csv quantities and the power of the length scale they carry.
LENGTH_POWER = {
    "twist_rate_rad_per_m": -1, "bending_curvature_per_m": -1,
    "end_deflection_m": 1, "centreline_radius_m": 1,
    "strip_moment_Nm": 3, "core_moment_Nm": 3, "section_moment_Nm": 3, "reaction_moment_Nm": 3,
    "bending_reaction_Nm": 3, "max_strip_moment_Nm": 3, "max_reaction_moment_Nm": 3,
}
_SKIP_SECTIONS = ("output", "design", "sweep", "swell")   # they do not change a 3-D ramp
_REL = 1e-12


def scene_key(config: dict) -> dict:
    """The dimensionless scene of a run config (Config.to_dict()): every setting a 3-D ramp
    depends on, with the lengths divided by the edge a."""
    a = float(config["geometry"]["edge_um"])
    key = {s: dict(v) for s, v in config.items() if s not in _SKIP_SECTIONS}
    g = key["geometry"]
    g["offset_ratio"] = float(g.pop("offset_um")) / a
    g["length_ratio"] = 1e3 * float(g.pop("length_mm")) / a
    del g["edge_um"]
    m = key["material"]
    m["gradient_length_ratio"] = float(m.pop("gradient_length_um")) / a
    return key


def same_scene(x, y) -> bool:
    """Equal scene keys (`scene_key`): numbers to a relative 1e-12, the rest exactly."""
    if isinstance(x, dict) and isinstance(y, dict):
        return x.keys() == y.keys() and all(same_scene(x[k], y[k]) for k in x)
    if isinstance(x, bool) or isinstance(y, bool) or x is None or y is None or isinstance(x, str):
        return x == y
    if isinstance(x, (int, float)) and isinstance(y, (int, float)):
        return math.isclose(float(x), float(y), rel_tol=_REL, abs_tol=1e-300)
    if isinstance(x, list) and isinstance(y, list):
        return len(x) == len(y) and all(same_scene(p, q) for p, q in zip(x, y))
    return x == y


def candidate_cases(folders) -> list[Path]:
    """Case folders under each folder: a results folder (<study>/cases/<case>) or one study's."""
    out = []
    for folder in folders:
        folder = Path(folder)
        out += sorted(folder.glob("*/cases/*")) + sorted(folder.glob("cases/*"))
    return out


def find_source(config: dict, snapshots, case_dirs, code: str | None = None) -> Path | None:
    """The first converged 3-D case folder of `case_dirs` of the same dimensionless scene whose
    snapshots cover `snapshots` (itself not a reused case); None if there is none.
    code: if given, only a case solved by that commit (result.json software.source) qualifies."""
    want = scene_key(config)
    need = {float(t) for t in snapshots}
    for case_dir in map(Path, case_dirs):
        try:
            r = json.loads((case_dir / "result.json").read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if not (r.get("converged") and r.get("model") == "full3d" and "config" in r and not r.get("reused_from")):
            continue
        if code is not None and (r.get("software") or {}).get("source") != code:
            continue
        have = {float(snap["snapshot_K"]) for snap in r.get("snapshots", [])}
        if need <= have and (case_dir / "history.csv").exists() and same_scene(scene_key(r["config"]), want):
            return case_dir
    return None


def same_code(solved_by: str | None, here: str | None) -> bool | None:
    """Whether a source was solved by this run's code: True for one clean commit, False for two
    different commits, None when either is unrecorded (an older result, no checkout) or both are
    the same commit with uncommitted changes (which may differ)."""
    if not solved_by or not here:
        return None
    if solved_by != here:
        return False
    return None if here.endswith("+dirty") else True


def _scaled(name: str, value, s: float):
    p = LENGTH_POWER.get(name)
    if p is None or value is None or value == "":
        return value
    if isinstance(value, list):
        return [None if v is None else float(v) * s ** p for v in value]
    return float(value) * s ** p


def _rescale_vtu(src: Path, dst: Path, s: float) -> None:
    import meshio

    from twistopt.mesh.export import write_vtu

    m = meshio.read(src)
    cells = m.cells_dict["hexahedron"]
    point = {k: (np.asarray(v) * s if k == "displacement" else np.asarray(v)) for k, v in m.point_data.items()}
    cell = {k: np.asarray(v[0]) for k, v in m.cell_data.items()}
    write_vtu(dst, np.asarray(m.points) * s, cells, point, cell)


def rescale_case(source: Path, case_dir: Path, config: dict, *, case: str, value, snapshots) -> dict:
    """Write case_dir/{history.csv, result.json, hencky_<T>K.vtu} of `config` from the case in
    `source` (same dimensionless scene, `find_source`); returns the new result."""
    from twistopt.commands.simulate import software
    from twistopt.io.files import write_csv_atomic, write_json_atomic

    t0 = time.perf_counter()
    src = json.loads((source / "result.json").read_text())
    s = float(config["geometry"]["edge_um"]) / float(src["config"]["geometry"]["edge_um"])
    case_dir.mkdir(parents=True, exist_ok=True)
    with open(source / "history.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    write_csv_atomic(case_dir / "history.csv", header,
                     ([_scaled(h, v, s) for h, v in zip(header, row)] for row in rows[1:]))
    written = []
    for snap in src.get("snapshots", []):
        if any(math.isclose(float(snap["snapshot_K"]), float(t)) for t in snapshots):
            _rescale_vtu(source / snap["file"], case_dir / snap["file"], s)
            written.append(dict(snap))
    result = {k: _scaled(k, v, s) for k, v in src.items()}
    here = software()
    solved_by = (src.get("software") or {}).get("source")
    result.update(config=config, case=case, value=value, snapshots=written, software=here,
                  runtime_s=time.perf_counter() - t0,
                  reused_from=dict(case=str(source), edge_scale=s, runtime_s=src["runtime_s"],
                                   software=src.get("software"),
                                   same_code=same_code(solved_by, here["source"]),
                                   why="same dimensionless scene (GEOMETRY.md scale invariance): twist and "
                                       "strains equal, lengths x s, rates / curvatures / s, moments x s^3, "
                                       "s = a / a_source"))
    write_json_atomic(case_dir / "result.json", result)
    return result
