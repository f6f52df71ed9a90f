"""Typed, frozen, validated run configuration.

A config is a TOML file with the sections below; every key has a type, a default and
an allowed range, declared once in the dataclass field metadata. Loading is strict:
an unknown section or key, a wrong type or an out-of-range value raises ConfigError
with one line naming the key, the value and what is allowed. ``--set
section.key=value`` overrides are parsed as TOML literals and validated the same way.
The resolved config (defaults filled in) is a plain dict via ``to_dict`` and is saved
with every result.

Parameters that MODEL.md marks as [assumed] (f, pKa, c_salt, Nv, v, the elastomer
modulus) are entries here with MODEL.md's defaults.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "default.toml"


class ConfigError(ValueError):
    """A config value, key or file that cannot be used; the message is one line."""


def _spec(default, *, lo=None, hi=None, lo_open=False, hi_open=False, choices=None,
          optional=False, doc="", why=""):
    """A config field: default, allowed range or choices, and (why) the reason for the range,
    said in the error."""
    return field(default=default, metadata=dict(lo=lo, hi=hi, lo_open=lo_open,
                                                 hi_open=hi_open, choices=choices,
                                                 optional=optional, doc=doc, why=why))


#: The bath is liquid water at atmospheric pressure: the mixing model (water as the solvent,
#: chi(T, phi) fitted near 290-320 K) means nothing outside it.
WATER_MIN_K, WATER_MAX_K = 273.15, 373.15
MAX_AXIAL_REFINEMENT = 16
_WATER = "the bath is liquid water"


@dataclass(frozen=True)
class Geometry:
    polygon: int = _spec(4, lo=3, hi=8, doc="number of faces n of the gel core")
    edge_um: float = _spec(200.0, lo=0.0, lo_open=True, hi=1e5, doc="core edge a [um]")
    strip_aspect: float = _spec(1.0, lo=0.0, lo_open=True, hi=10.0, doc="strip b/c")
    strip_fraction: float = _spec(0.5, lo=0.0, lo_open=True, hi=1.0, doc="strip c/a")
    offset_um: float = _spec(0.0, lo=0.0, hi=1e5, doc="gap vertex-strip [um]")
    length_mm: float = _spec(1.0, lo=0.0, lo_open=True, hi=1e3, doc="rod length L [mm]")
    chirality: int = _spec(1, choices=(1, -1), doc="+1 paper pinwheel, -1 mirror image")


#: mu_e/NkT(290 K) calibrated to the paper's 4.837 rad (STUDIES.md) by `twistopt calibrate
#: --set mesh.refinement=2` (2026-12-21, 8 ramps of 9,660 DOFs): the max twist falls smoothly with the
#: ratio (-6.7 rad per log ratio) except for a 0.19 rad jump between 0.87743 (4.925 rad) and 0.87909
#: (4.734 rad) that holds the target; 0.8782 is interpolated inside it, so the default reproduces the
#: paper to about 2 %.  Refinement 2 is NOT mesh converged: at this ratio refinement 3 (2026-12-21) stays
#: on its branch with a max twist of 4.830 rad, 1.8 % below refinement 2's 4.919 (at mu_e/NkT = 1, 5.9 % above).  Record: twistopt/data/calibration.json.  Earlier: 0.9674 on refinement 1
#: (2026-12-20), which ends on the other branch past the transition.
CALIBRATED_SHEAR_RATIO = 0.8782


@dataclass(frozen=True)
class Material:
    mixing: str = _spec("truncated", choices=("truncated", "exact"))
    Nv: float = _spec(0.01, lo=0.0, lo_open=True, hi=10.0, doc="N v [-] (assumed)")
    v_m3: float = _spec(1e-28, lo=0.0, lo_open=True, hi=1e-20, doc="water molecule volume [m^3] (assumed)")
    A0: float = _spec(-12.947, lo=-1e3, hi=1e3)
    B0: float = _spec(0.04496, lo=-10.0, hi=10.0, doc="[1/K]")
    A1: float = _spec(17.92, lo=-1e3, hi=1e3)
    B1: float = _spec(-0.0569, lo=-10.0, hi=10.0, doc="[1/K]")
    f: float = _spec(0.05, lo=0.0, hi=1.0, doc="v x acid groups per dry volume (assumed)")
    pKa: float = _spec(4.3, lo=0.0, hi=14.0, doc="acid pKa (assumed)")
    c_salt_molar: float = _spec(1e-3, lo=0.0, lo_open=True, hi=10.0, doc="bath salt [mol/L] (assumed)")
    elastomer_shear_ratio: float = _spec(CALIBRATED_SHEAR_RATIO, lo=0.0, lo_open=True, hi=1e6,
                                         doc="mu_e / NkT at 290 K (calibrated)")
    elastomer_bulk_ratio: float = _spec(1e3, lo=10.0, hi=1e8, doc="kappa / mu_e of the elastomer penalty")
    gradient_length_um: float = _spec(0.0, lo=0.0, hi=1e4, doc="gel gradient-regularisation length l [um]; "
                                      "0: the local gel (reduced model only)")
    gradient_penalty: float = _spec(20.0, lo=0.0, lo_open=True, hi=1e6,
                                    doc="penalty H / NkT tying the regularised field to the gel's polymer fraction")


@dataclass(frozen=True)
class Load:
    ph: float = _spec(2.0, lo=0.0, hi=14.0)
    T_start_K: float = _spec(290.0, lo=WATER_MIN_K, hi=WATER_MAX_K, why=_WATER)
    T_end_K: float = _spec(320.0, lo=WATER_MIN_K, hi=WATER_MAX_K, why=_WATER)
    T_reference_K: float = _spec(290.0, lo=WATER_MIN_K, hi=WATER_MAX_K, why=_WATER,
                                 doc="T0 of the free-swollen reference state")
    block_at_rad: float | None = _spec(None, lo=0.0, lo_open=True, hi=1e3, optional=True,
                                       doc="block the free end once its twist reaches this angle")


@dataclass(frozen=True)
class Model:
    kind: str = _spec("full3d", choices=("full3d", "reduced", "auto"))
    # "twist" is GEOMETRY.md's reduced kinematics (twist about z, no curvature), exact where the
    # state keeps a rotational symmetry of the section; "helical" adds uniform bending and shear,
    # a free rod's uniform state also where the state broke every rotational symmetry.
    reduced_kinematics: str = _spec("twist", choices=("twist", "helical"),
                                    doc="the reduced model's kinematics (model.kind = reduced / auto)")
    # Before the transition every state keeps the section's n-fold symmetry; past it the states
    # break it at a mesh-dependent temperature (docs/measurements.md).  k > 1 solves the 3-D model
    # on the k-fold symmetric states only (fem.cyclic): k times fewer unknowns, one well-defined
    # branch past the break, whose stability in the whole rod the result reports.
    symmetry: int = _spec(1, lo=1, hi=8, doc="3-D model: solve on the states with this rotational symmetry "
                                            "(a divisor of geometry.polygon; 1: none imposed)")
    release_symmetry: bool = _spec(True, doc="with model.symmetry > 1: leave the first state that is unstable in "
                                             "the whole rod and go on in the symmetry the path keeps (none: "
                                             "unconstrained; regained later: imposed again); false: keep the "
                                             "symmetry to T_end")


@dataclass(frozen=True)
class Mesh:
    refinement: int = _spec(2, lo=1, hi=12, doc="3-D mesh level (the calibration's mesh is 2)")
    # A trilinear layer turned by d_phi = tau h cuts the chord of the helix (radius x cos(d_phi/2)):
    # a strongly twisted rod needs thinner layers than its cross-section's element size.
    axial_refinement: int = _spec(1, lo=1, hi=MAX_AXIAL_REFINEMENT, doc="extra factor on the 3-D axial layer count")
    # Past the transition the clamped face keeps its swollen section while the rod shrinks: an
    # end layer (with a singular edge where the strip-core interface meets the clamp) that
    # uniform layers resolve slowly; grading the free end adds a little.  At 320 K
    # (level 2) 8 gave the energy of ~2x and the end twist of ~6x as many uniform layers
    # (docs/measurements.md, 2026-12-24).
    axial_grading: float = _spec(1.0, lo=1.0, hi=50.0, doc="largest / smallest 3-D axial layer over each half "
                                                          "of the rod, smallest at the clamped and at the free face")
    # The strip corners are singular lines of the bonded composite; before the transition the twist
    # converges in the cross-section's element size only (axial layers barely matter), and grading
    # towards the corners cuts its error at every level (docs/measurements.md, graded meshes).
    # simulate / study / stress: the 3-D mesh and the reduced section; optimise: its 3-D verification
    # (the design objective's section is design.section_refinement / design.section_grading).
    grading: float = _spec(1.0, lo=1.0, hi=20.0, doc="largest / smallest element along each section "
                                                      "segment, smallest at the strip corners and the bonded faces")
    # The fixed power map t = s**p grades the same places so that the corner elements shrink like
    # h**p: one family of meshes over the levels (Richardson applies), unlike a fixed ratio.
    grading_power: float = _spec(1.0, lo=1.0, hi=4.0, doc="section grading exponent p (element sizes ~ h**p "
                                                          "at the strip corners and bonded faces; 1: none); "
                                                          "excludes mesh.grading > 1")


@dataclass(frozen=True)
class Solver:
    linear: str = _spec("auto", choices=("auto", "pardiso", "scipy"))
    rtol: float = _spec(1e-8, lo=0.0, lo_open=True, hi=1e-2, doc="residual / force scale")
    # 12 Newton iterations per step and a 0.01 K step floor (then a snap by energy minimisation):
    # converged steps take 1-10 iterations, while near the gel transition most failing attempts
    # wander for all of them, and the path crawls in 1e-3 K steps through micro-folds.  Measured
    # (refinement 1): paper square 134.6 s -> 63.7 s, same +4.60344 rad at 320 K; the triangle
    # optimum reached 317.1 K in 180 s before, and now 320 K in 25.7 s.
    max_newton: int = _spec(12, lo=1, hi=1000, doc="Newton iterations per load step before the step is cut")
    step_K: float = _spec(1.0, lo=0.0, lo_open=True, hi=100.0, doc="initial temperature step")
    min_step_K: float = _spec(1e-2, lo=0.0, lo_open=True, hi=10.0, doc="step floor; below it the ramp snaps")
    max_step_K: float = _spec(2.0, lo=0.0, lo_open=True, hi=100.0)


@dataclass(frozen=True)
class Output:
    fields: bool = _spec(False, doc="write VTU/XDMF fields")
    plot: bool = _spec(True, doc="write PNG plots")


@dataclass(frozen=True)
class Swell:
    temperatures: str = _spec("290:330:81", doc="START:STOP:COUNT in K")


@dataclass(frozen=True)
class Design:
    """[design]: the optimiser (twistopt optimise); bounds as ratios, edge by equal core area."""
    objective: str = _spec("final_twist", choices=("final_twist", "twist_rate", "strip_moment"))
    method: str = _spec("lbfgsb", choices=("lbfgsb", "adam"))
    polygons: tuple[float, ...] = _spec((3.0, 4.0, 5.0, 6.0), doc="polygon counts n to enumerate (3..8)")
    core_area_um2: float = _spec(40000.0, lo=0.0, lo_open=True, hi=1e10, doc="equal core area [um^2]")
    strip_aspect_min: float = _spec(0.5, lo=0.0, lo_open=True, hi=10.0)
    strip_aspect_max: float = _spec(1.5, lo=0.0, lo_open=True, hi=10.0)
    strip_fraction_min: float = _spec(0.3, lo=0.0, lo_open=True, hi=1.0)
    strip_fraction_max: float = _spec(0.7, lo=0.0, lo_open=True, hi=1.0)
    offset_ratio_min: float = _spec(0.0, lo=0.0, hi=1.0, doc="offset / a")
    offset_ratio_max: float = _spec(0.0, lo=0.0, hi=1.0)
    length_ratio_min: float = _spec(5.0, lo=0.0, lo_open=True, hi=1e4, doc="L / a")
    length_ratio_max: float = _spec(5.0, lo=0.0, lo_open=True, hi=1e4)
    min_strip_moment_Nm: float = _spec(0.0, lo=0.0, hi=1.0, doc="0: no moment constraint")
    max_iterations: int = _spec(15, lo=1, hi=10000, doc="L-BFGS-B / adam iterations per n (and outer iteration)")
    outer_iterations: int = _spec(3, lo=1, hi=100)
    learning_rate: float = _spec(0.05, lo=0.0, lo_open=True, hi=10.0, doc="adam")
    section_refinement: int = _spec(1, lo=1, hi=8, doc="reduced-model section level")
    section_grading: float = _spec(1.0, lo=1.0, hi=20.0, doc="the design section's mesh.grading "
                                                              "(optimise and sweep)")
    section_grading_power: float = _spec(1.0, lo=1.0, hi=4.0, doc="the design section's mesh.grading_power "
                                                                    "(optimise and sweep)")
    verify_full3d: bool = _spec(True, doc="re-run the best design with the 3-D model")
    verify_refinement: int = _spec(1, lo=1, hi=12, doc="3-D mesh level of the verification")
    verify_budget_s: float = _spec(180.0, lo=0.0, hi=1e6,
                                   doc="wall-clock budget of the 3-D verification [s]; 0 = none")


@dataclass(frozen=True)
class Sweep:
    """[sweep]: grids of config values (empty = not swept); the product is evaluated."""
    polygon: tuple[float, ...] = _spec((), doc="n values")
    edge_um: tuple[float, ...] = _spec(())
    strip_aspect: tuple[float, ...] = _spec(())
    strip_fraction: tuple[float, ...] = _spec(())
    length_mm: tuple[float, ...] = _spec(())
    path: str = _spec("ramp", choices=("ramp", "continuation"),
                      doc="ramp: every design heated from load.T_reference_K (compiled reduced ramp, "
                          "models.reduced_batch); continuation: Newton/design continuation from the "
                          "previous point at load.T_end_K (cheaper, but past a fold it can land on "
                          "another branch than heating: b/c = 0.6 gave 6.52 rad against 10.10 rad)")


@dataclass(frozen=True)
class Config:
    geometry: Geometry = field(default_factory=Geometry)
    material: Material = field(default_factory=Material)
    load: Load = field(default_factory=Load)
    model: Model = field(default_factory=Model)
    mesh: Mesh = field(default_factory=Mesh)
    solver: Solver = field(default_factory=Solver)
    output: Output = field(default_factory=Output)
    swell: Swell = field(default_factory=Swell)
    design: Design = field(default_factory=Design)
    sweep: Sweep = field(default_factory=Sweep)

    def to_dict(self) -> dict:
        return {s.name: {f.name: _plain(getattr(getattr(self, s.name), f.name))
                         for f in dataclasses.fields(getattr(self, s.name))}
                for s in dataclasses.fields(self)}

    def replace(self, **sections) -> "Config":
        return dataclasses.replace(self, **sections)


SECTIONS = {f.name: f.default_factory for f in dataclasses.fields(Config)}


def _plain(value):
    return list(value) if isinstance(value, tuple) else value


def _range_text(meta) -> str:
    if meta["choices"] is not None:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    parts = []
    if meta["lo"] is not None:
        parts.append(("> " if meta["lo_open"] else ">= ") + f"{meta['lo']:g}")
    if meta["hi"] is not None:
        parts.append(("< " if meta["hi_open"] else "<= ") + f"{meta['hi']:g}")
    return " and ".join(parts) if parts else "any value"


def _coerce(key: str, f: dataclasses.Field, value: Any):
    """Check type and range of one value; return it in its canonical type."""
    meta = f.metadata
    typ = f.type if isinstance(f.type, str) else f.type.__name__
    if value is None:
        if meta["optional"]:
            return None
        raise ConfigError(f"config: {key} is required (allowed: {_range_text(meta)})")
    if typ.startswith("tuple"):
        items = value if isinstance(value, (list, tuple)) else [value]
        try:
            return tuple(float(v) for v in items if not isinstance(v, bool))
        except (TypeError, ValueError):
            raise ConfigError(f"config: {key} = {value!r} must be a list of numbers") from None
    base = typ.split("|")[0].strip()
    if base == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"config: {key} = {value!r} must be true or false")
        return value
    if base == "str":
        if not isinstance(value, str):
            allowed = _range_text(meta) if meta["choices"] is not None else (meta["doc"] or "text")
            raise ConfigError(f"config: {key} = {value!r} must be a string ({allowed})")
        out = value
    elif base == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ConfigError(f"config: {key} = {value!r} must be an integer ({_range_text(meta)})")
        out = value
    elif base == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"config: {key} = {value!r} must be a number ({_range_text(meta)})")
        out = float(value)
        if not math.isfinite(out):
            raise ConfigError(f"config: {key} = {value!r} must be finite ({_range_text(meta)})")
    else:  # pragma: no cover - a declaration error, not a user error
        raise TypeError(f"unsupported config type {typ} for {key}")
    if meta["choices"] is not None and out not in meta["choices"]:
        raise ConfigError(f"config: {key} = {value!r} is not allowed (allowed: {_range_text(meta)})")
    lo, hi = meta["lo"], meta["hi"]
    if ((lo is not None and (out < lo or (meta["lo_open"] and out == lo)))
            or (hi is not None and (out > hi or (meta["hi_open"] and out == hi)))):
        why = f": {meta['why']}" if meta.get("why") else ""
        raise ConfigError(f"config: {key} = {value!r} is out of range (allowed: {_range_text(meta)}{why})")
    return out


def _build_section(name: str, values: Mapping[str, Any]):
    cls = SECTIONS[name]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in values:
        if key not in fields:
            raise ConfigError(f"config: unknown key {name}.{key} (allowed keys: {', '.join(fields)})")
    kwargs = {k: _coerce(f"{name}.{k}", fields[k], v) for k, v in values.items()}
    return cls(**kwargs)


def _check_consistency(cfg: Config) -> None:
    g, ld, s = cfg.geometry, cfg.load, cfg.solver
    strip_um = g.strip_fraction * g.edge_um
    if g.offset_um + strip_um > g.edge_um * (1 + 1e-12):
        raise ConfigError(
            f"config: geometry.offset_um = {g.offset_um!r} is out of range "
            f"(allowed: <= edge_um*(1-strip_fraction) = {g.edge_um - strip_um:g})")
    if s.min_step_K > s.max_step_K:
        raise ConfigError(f"config: solver.min_step_K = {s.min_step_K!r} is out of range "
                          f"(allowed: <= solver.max_step_K = {s.max_step_K:g})")
    if cfg.model.symmetry > 1 and cfg.model.kind == "reduced":
        raise ConfigError(f"config: model.symmetry = {cfg.model.symmetry!r} is out of range (allowed: 1 with "
                          "model.kind = 'reduced'; the symmetry is imposed on the 3-D model)")
    if g.polygon % cfg.model.symmetry:
        raise ConfigError(f"config: model.symmetry = {cfg.model.symmetry!r} is out of range (allowed: a divisor "
                          f"of geometry.polygon = {g.polygon}: "
                          f"{', '.join(str(k) for k in range(1, g.polygon + 1) if g.polygon % k == 0)})")
    if ld.T_end_K == ld.T_start_K:
        raise ConfigError(f"config: load.T_end_K = {ld.T_end_K!r} must differ from load.T_start_K")
    for ratio_key, ratio, power_key, power in (
            ("mesh.grading", cfg.mesh.grading, "mesh.grading_power", cfg.mesh.grading_power),
            ("design.section_grading", cfg.design.section_grading,
             "design.section_grading_power", cfg.design.section_grading_power)):
        if ratio > 1.0 and power > 1.0:
            raise ConfigError(f"config: {power_key} = {power!r} is out of range (allowed: 1 while "
                              f"{ratio_key} = {ratio:g} > 1; choose one grading)")
    parse_range(cfg.swell.temperatures, key="swell.temperatures")


def from_dict(data: Mapping[str, Any]) -> Config:
    """Validate a nested mapping (as parsed from TOML) into a Config."""
    if not isinstance(data, Mapping):
        raise ConfigError("config: top level must be a table of sections")
    sections = {}
    for name, values in data.items():
        if name not in SECTIONS:
            raise ConfigError(f"config: unknown section [{name}] (allowed: {', '.join(SECTIONS)})")
        if not isinstance(values, Mapping):
            raise ConfigError(f"config: [{name}] must be a table, got {values!r}")
        sections[name] = _build_section(name, values)
    cfg = Config(**sections)
    _check_consistency(cfg)
    return cfg


def _parse_literal(text: str):
    try:
        return tomllib.loads(f"x = {text}")["x"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word is a string: --set model.kind=reduced


def apply_overrides(data: dict, overrides: list[str] | tuple[str, ...]) -> dict:
    """Apply ``section.key=value`` strings to a nested dict (a copy)."""
    out = {k: dict(v) if isinstance(v, Mapping) else v for k, v in data.items()}
    for item in overrides:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise ConfigError(f"--set: {item!r} must look like section.key=value")
        path, text = item.split("=", 1)
        section, key = path.strip().split(".", 1)
        out.setdefault(section, {})
        if not isinstance(out[section], dict):
            raise ConfigError(f"--set: {section} is not a section")
        out[section][key.strip()] = _parse_literal(text.strip())
    return out


def load_config(path: str | Path | None = None, overrides=()) -> Config:
    """Read a TOML config (the default one when path is None) and apply overrides."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"config: file {str(path)!r} does not exist") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as err:
        raise ConfigError(f"config: cannot read {str(path)!r}: {err.__class__.__name__}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"config: {path}: invalid TOML: {err}") from None
    return from_dict(apply_overrides(data, list(overrides)))


def parse_range(text: str, key: str = "--temperatures") -> tuple[float, float, int]:
    """'START:STOP:COUNT' -> (start, stop, count) with count >= 1 and positive values."""
    parts = str(text).split(":")
    try:
        if len(parts) != 3:
            raise ValueError
        start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise ConfigError(f"{key}: {text!r} must be START:STOP:COUNT, e.g. 290:330:81") from None
    if not all(math.isfinite(t) and WATER_MIN_K <= t <= WATER_MAX_K for t in (start, stop)):
        raise ConfigError(f"{key}: {text!r} has a temperature outside {WATER_MIN_K}..{WATER_MAX_K} K ({_WATER})")
    if not 1 <= count <= 100000:
        raise ConfigError(f"{key}: count {count} is out of range (allowed: 1..100000)")
    return start, stop, count
