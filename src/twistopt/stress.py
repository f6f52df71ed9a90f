"""Numerical stress test: sweep the inputs to their limits and classify every run.

Design:
- A `StressCase` is plain data: a model kind ("swelling", "reduced", "full3d"), config
  overrides (``section.key=value`` strings applied to a base config), the temperature
  path, and for the 3-D model the element counts.  `stress_cases(quick)` lists the sweep:
  pH 0..14, T 280..340 K up and down (exact-mixing hysteresis), mu_e/NkT 0.01..1000,
  b/c 0.2..3, c/a 0.1..1, L/a 1..50, n = 3..8 and meshes from one element per strip to
  refinement 1 (2 in full mode); the reduced cases' section is level 1 in quick mode and the
  config's mesh.refinement in full mode.
- `run_case` runs one case and returns a `CaseOutcome` that is exactly one of
  "ok" (converged, every sanity check passed), "failed" (the code stopped and said why:
  a SolveFailure / ValueError / RuntimeError with a message, or a reduced ramp that
  stopped with its message) or "BAD" (a NaN/inf in a result, a failed sanity check, or an
  exception that is not a diagnosed failure).  Nothing is hidden: every outcome keeps the
  message and the checks that were made.
- Sanity checks are physics that must hold whatever the numbers: finiteness; zero net
  torque on the section (strips + core); equal strip moments (n-fold rotational
  symmetry) up to the first instability of the path (a snap, a saddle, a negative tangent
  eigenvalue), past which a state may break the symmetry (the square's section does near
  309 K, docs/measurements.md) -- a symmetric path cannot lose its symmetry smoothly, and a
  reduced state whose moments differ must be measurably asymmetric too; opposite twist of the mirror image (chirality); for free swelling, the root
  satisfies g(lam, T) = 0 and is stable (dg/dlam > 0), lies above the dry bound, and the
  heating branch is never less swollen than the cooling branch (hysteresis).
- Static topology, dynamic values: compiled models are cached per topology within one
  sweep (`ModelCache`), so a new pH, modulus or shape ratio does not recompile.
"""
from __future__ import annotations

import dataclasses
import math
import time
import traceback
from typing import Callable, NamedTuple, Optional

import numpy as np

from twistopt.config import MAX_AXIAL_REFINEMENT
from twistopt.mesh.quality import check_edge_ratio

OUTCOMES = ("ok", "failed", "BAD")
#: |strips + core| allowed, relative to NkT a^3 (the residual tolerance is 1e-8 NkT a^2).
MOMENT_BALANCE_RTOL = 1e-5
#: Strip moments must agree to this fraction of the largest one (plus the balance floor) until
#: the path meets an instability.
SYMMETRY_RTOL = 1e-5
#: A reduced state whose strip moments differ must measure at least this asymmetry
#: (`reduced_diagnostics.section_asymmetry`: symmetric states measure 1e-16 .. 1e-10).
ASYMMETRY_FLOOR = 1e-8
#: Mirror twist must be -twist to this fraction of the path's largest twist.
MIRROR_RTOL = 1e-6
#: |g| at a free-swelling root (the solver accepts 1e-10).
SWELLING_RESIDUAL_TOL = 1e-9
SUMMARY_COLUMNS = ("name", "group", "model", "outcome", "seconds", "dofs", "T_last_K", "twist_last_rad",
                   "strip_moment_last_Nm", "checks", "message", "overrides")


class StressCase(NamedTuple):
    """One run of the sweep.

    name: unique id; group: the swept quantity; model: "swelling", "reduced" or "full3d";
    overrides: ``section.key=value`` strings applied to the base config;
    temperatures: the visited temperatures [K] (first = start; a swelling case uses the
    span of the first two, both branches); resolution: (m_free, m_strip, m_gap, m_thick,
    nz) for "full3d" (None: the config's mesh.refinement); mirror: also run the mirror
    image (chirality -1) and check the opposite twist.
    """
    name: str
    group: str
    model: str
    overrides: tuple = ()
    temperatures: tuple = (290.0, 300.0)
    resolution: Optional[tuple] = None
    mirror: bool = False


class CaseOutcome(NamedTuple):
    name: str
    group: str
    model: str
    outcome: str                # one of OUTCOMES
    message: str                # what happened (always set for "failed" / "BAD")
    checks: tuple               # names of the sanity checks that passed
    seconds: float
    dofs: Optional[int]
    T_last_K: Optional[float]
    twist_last_rad: Optional[float]
    strip_moment_last_Nm: Optional[float]
    overrides: tuple = ()       # the case's config overrides (a random case is reproducible from them)

    def as_row(self) -> dict:
        d = self._asdict()
        d["checks"] = ";".join(self.checks)
        d["overrides"] = " ".join(self.overrides)
        return d


class SanityError(Exception):
    """A result that is finite but physically impossible (or not finite at all)."""


# ----------------------------------------------------------------------------- the sweep

def stress_cases(quick: bool = True) -> list:
    """The sweep.  Quick: short ramps (290 -> 300 K), tiny meshes; full: 290 -> 320 K
    (through the limit point), finer meshes.  Temperatures in K."""
    short = (290.0, 300.0)
    ramp3 = (290.0, 300.0) if quick else (290.0, 320.0)
    red_T = (290.0, 300.0) if quick else tuple(np.arange(290.0, 320.0 + 1e-9, 2.0))
    tiny = (2, 2, 2, 2, 4)
    cases = []
    # free swelling: pH 0..14, T 280..340 both ways, both mixing forms
    for ph in (0.0, 2.0, 7.0, 14.0) if quick else (0.0, 1.0, 2.0, 4.3, 5.0, 7.0, 9.0, 11.0, 14.0):
        for mixing in ("exact", "truncated"):
            cases.append(StressCase(f"swell-pH{ph:g}-{mixing}", "pH/T", "swelling",
                                    (f"load.ph={ph}", f'material.mixing="{mixing}"'), (280.0, 340.0)))
    # 3-D: meshes from very coarse to (quick) refinement 1 / (full) refinement 2
    meshes = [("m0", (1, 1, 1, 1, 2)), ("m1", (1, 1, 1, 1, 4)), ("m2", tiny), ("r1", (2, 2, 2, 2, 10))]
    if not quick:
        meshes.append(("r2", (4, 4, 2, 4, 20)))
    for tag, res in meshes:
        cases.append(StressCase(f"3d-mesh-{tag}", "mesh", "full3d", (), ramp3, res, mirror=(tag == "m2")))
    cases.append(StressCase("3d-cooling-280K", "pH/T", "full3d", (), (290.0, 280.0), tiny))
    cases.append(StressCase("3d-pH14", "pH/T", "full3d", ("load.ph=14.0",), short, tiny))
    cases.append(StressCase("3d-pH0-exact", "pH/T", "full3d", ("load.ph=0.0", 'material.mixing="exact"'),
                            short, tiny))
    for mu in (0.01, 1000.0):
        cases.append(StressCase(f"3d-mu{mu:g}", "mu_e/NkT", "full3d",
                                (f"material.elastomer_shear_ratio={mu}",), short, tiny))
    for la in (1.0, 50.0):     # layers as long as tiny's at L = 5a (as the product's mesh rule does)
        res_la = tiny[:4] + (2 * max(2, round(tiny[4] / 2 * la / 5.0)),)
        cases.append(StressCase(f"3d-L{la:g}a", "L/a", "full3d", (f"geometry.length_mm={la * 0.2}",), short,
                                res_la))
    # the 3-D model on imposed symmetric states (model.symmetry), released where unstable in the whole
    # rod (full: through the transition) or kept to the end
    for n in (3, 6):
        cases.append(StressCase(f"3d-symmetry-n{n}", "n", "full3d", (f"geometry.polygon={n}", f"model.symmetry={n}"),
                                ramp3, tiny))
    cases.append(StressCase("3d-symmetry-kept", "n", "full3d", ("model.symmetry=4", "model.release_symmetry=false"),
                            ramp3, tiny))
    # the needle mesh (L/a = 50 on tiny's 4 layers) gave a silently wrong twist: it must be refused
    cases.append(StressCase("3d-L50a-4-layers", "L/a", "full3d", ("geometry.length_mm=10.0",), short, tiny))
    if not quick:
        cases.append(StressCase("3d-heat-cool-exact", "pH/T", "full3d", ('material.mixing="exact"',),
                                (290.0, 320.0, 290.0), tiny))
    # reduced model: n = 3..8, mu, b/c, c/a, L/a
    for n in (3, 4, 5, 6, 7, 8):
        cases.append(StressCase(f"red-n{n}", "n", "reduced", (f"geometry.polygon={n}",), red_T))
    for mu in (0.01, 1000.0):
        cases.append(StressCase(f"red-mu{mu:g}", "mu_e/NkT", "reduced",
                                (f"material.elastomer_shear_ratio={mu}",), red_T))
    for bc in (0.2, 3.0):
        cases.append(StressCase(f"red-bc{bc:g}", "b/c", "reduced", (f"geometry.strip_aspect={bc}",), red_T))
    for ca in (0.1, 1.0):
        cases.append(StressCase(f"red-ca{ca:g}", "c/a", "reduced", (f"geometry.strip_fraction={ca}",), red_T))
    for la in (1.0, 50.0):
        cases.append(StressCase(f"red-L{la:g}a", "L/a", "reduced", (f"geometry.length_mm={la * 0.2}",), red_T))
    cases.append(StressCase("red-pH11-exact", "pH/T", "reduced", ("load.ph=11.0", 'material.mixing="exact"'),
                            red_T))
    # the helical kinematics (uniform bending and shear as well): every n, and the extreme strip aspect
    for n in (3, 4, 5, 6, 7, 8) if not quick else (3,):
        cases.append(StressCase(f"redh-n{n}", "n", "reduced", (f"geometry.polygon={n}",
                                                                'model.reduced_kinematics="helical"'), red_T))
    if not quick:
        cases.append(StressCase("redh-bc3", "b/c", "reduced", ("geometry.strip_aspect=3.0",
                                                               'model.reduced_kinematics="helical"'), red_T))
    if quick:       # quick: the reduced cases on the level-1 section (full: the config's mesh.refinement)
        cases = [c._replace(overrides=("mesh.refinement=1",) + c.overrides) if c.model == "reduced" else c
                 for c in cases]
    names = [c.name for c in cases]
    assert len(set(names)) == len(names), "stress case names must be unique"
    return cases


#: Ranges of the random designs (`random_cases`): (low, high); log-uniform where marked.
RANDOM_RANGES = dict(polygon=(3, 8), strip_aspect=(0.25, 3.0, "log"), strip_fraction=(0.15, 0.95),
                     edge_um=(50.0, 1000.0, "log"), length_over_edge=(1.5, 50.0, "log"),
                     length_over_edge_3d=(1.5, 10.0, "log"), ph=(0.0, 14.0),
                     elastomer_shear_ratio=(0.03, 30.0, "log"), T_end_K=(300.0, 335.0))
#: Every RANDOM_3D_EVERY-th random design is also run in 3-D (refinement 1, with its mirror image).
RANDOM_3D_EVERY = 3


def _draw(rng, name):
    lo, hi, *log = RANDOM_RANGES[name]
    if isinstance(lo, int):
        return int(rng.integers(lo, hi + 1))
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) if log else float(rng.uniform(lo, hi))


def random_cases(count: int, seed: int = 0, quick: bool = True) -> list:
    """`count` random designs with every input drawn at once (the fixed sweep moves one at a
    time, which misses interactions): n, b/c, c/a, the offset (none for half of them), a,
    L/a, pH, mixing, mu_e/NkT and the end temperature of the ramp (a quarter also cool back
    to 290 K), from RANDOM_RANGES.  Each design runs in the reduced model, and every
    RANDOM_3D_EVERY-th also in 3-D on refinement 1 with its mirror image (the same rod in both
    models, L/a <= 10).
    Design i depends on (seed, i) only, so a case is reproducible from its name.  Quick: ramps
    end at 300 K and the reduced section is level 1."""
    if isinstance(count, bool) or int(count) != count or count < 1:
        raise ValueError(f"count must be an integer >= 1, got {count!r}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    cases = []
    for i in range(int(count)):
        rng = np.random.default_rng([int(seed), i])
        n, bc, ca = _draw(rng, "polygon"), _draw(rng, "strip_aspect"), _draw(rng, "strip_fraction")
        a = _draw(rng, "edge_um")
        offset = 0.0 if rng.uniform() < 0.5 else float(rng.uniform(0.05, 0.9)) * a * (1.0 - ca)
        # both drawn whatever the design, so that the later draws (and case i) stay as they are
        la, la3 = _draw(rng, "length_over_edge"), _draw(rng, "length_over_edge_3d")
        in_3d = i % RANDOM_3D_EVERY == RANDOM_3D_EVERY - 1
        length = f"geometry.length_mm={(la3 if in_3d else la) * a * 1e-3:.6g}"   # one rod in both models
        ph, mu = _draw(rng, "ph"), _draw(rng, "elastomer_shear_ratio")
        mixing = "exact" if rng.uniform() < 0.5 else "truncated"
        T_end = 300.0 if quick else round(_draw(rng, "T_end_K"), 2)
        cool = (not quick) and rng.uniform() < 0.25
        design = (f"geometry.polygon={n}", f"geometry.strip_aspect={bc:.6g}", f"geometry.strip_fraction={ca:.6g}",
                  f"geometry.edge_um={a:.6g}", f"geometry.offset_um={offset:.6g}", f"load.ph={ph:.6g}",
                  f'material.mixing="{mixing}"', f"material.elastomer_shear_ratio={mu:.6g}")
        grid = tuple(float(t) for t in np.arange(290.0, T_end - 1e-9, 2.0)) + (T_end,)
        red_T = grid + (tuple(reversed(grid[:-1])) if cool else ())
        tag = f"rand{seed}-{i}"
        red_mesh = ("mesh.refinement=1",) if quick else ()
        cases.append(StressCase(f"{tag}-red", "random", "reduced",
                                red_mesh + design + (length,), red_T))
        if in_3d:
            path = (290.0, T_end, 290.0) if cool else (290.0, T_end)
            cases.append(StressCase(f"{tag}-3d", "random", "full3d",
                                    ("mesh.refinement=1",) + design + (length,), path, None, mirror=True))
    return cases


# ----------------------------------------------------------------------------- model cache

class ModelCache:
    """Compiled models per static key within one sweep (topology, mixing, bulk ratio)."""

    def __init__(self):
        self._store: dict = {}

    def get(self, key, build: Callable):
        if key not in self._store:
            self._store[key] = build()
        return self._store[key]


def _case_config(base_cfg, case: StressCase):
    from twistopt.config import apply_overrides, from_dict

    data = {k: {kk: vv for kk, vv in v.items() if vv is not None} for k, v in base_cfg.to_dict().items()}
    return from_dict(apply_overrides(data, list(case.overrides)))


# ----------------------------------------------------------------------------- checks

def _finite(name: str, value) -> float:
    if value is None:
        raise SanityError(f"{name} is missing (None)")
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise SanityError(f"{name} is not finite: {arr!r}")
    return arr


def check_history(history, *, moment_scale: float, checks: list, keys=("twist", "strip_moment",
                  "core_moment", "section_moment", "axial_stretch"), instabilities=(),
                  asymmetry=None) -> Optional[tuple]:
    """Finiteness, zero net section torque, equal strip moments up to the first instability
    (instabilities: T [K] of the snaps' starts, saddles and states with negative tangent
    eigenvalues; asymmetry: the reduced states' geometric symmetry measure, per row),
    positive axial stretch.  Returns (T of the first state with unequal strip moments,
    T of the instability before it), or None if the symmetry held."""
    for row in history:
        for k in keys:
            _finite(f"{k} at T = {row.get('T')} K", row.get(k))
    checks.append("finite")
    broken = None
    for i, row in enumerate(history):
        m = _finite("strip_moments", row["strip_moments"])
        net = float(np.sum(m) + row["core_moment"])
        if abs(net) > MOMENT_BALANCE_RTOL * moment_scale:
            raise SanityError(f"section moment balance violated at T = {row['T']:.4g} K: strips + core = "
                              f"{net:.3e} N m > {MOMENT_BALANCE_RTOL:g} NkT a^3 = {MOMENT_BALANCE_RTOL * moment_scale:.3e}")
        spread = float(np.max(m) - np.min(m)) if m.size else 0.0
        if spread > SYMMETRY_RTOL * (float(np.max(np.abs(m))) + moment_scale):
            before = [float(t) for t in instabilities if t <= row["T"] + 1e-9]
            if not before:
                raise SanityError(f"strip moments differ at T = {row['T']:.4g} K (n-fold symmetry) on a path with "
                                  f"no snap, saddle or negative tangent eigenvalue before it: {m}")
            if asymmetry is not None and not asymmetry[i] >= ASYMMETRY_FLOOR:
                raise SanityError(f"strip moments differ at T = {row['T']:.4g} K but the section state is "
                                  f"symmetric (asymmetry {asymmetry[i]:.2e}): {m}")
            broken = broken or (float(row["T"]), max(before))
        if not row["axial_stretch"] > 0.0:
            raise SanityError(f"axial stretch {row['axial_stretch']!r} <= 0 at T = {row['T']:.4g} K")
        cvr = row.get("core_volume_ratio")
        if cvr is not None and not (np.isfinite(cvr) and cvr > 0.0):
            raise SanityError(f"core volume ratio {cvr!r} is not a positive number at T = {row['T']:.4g} K")
    checks += ["moment balance", "strip symmetry" if broken is None else "strip symmetry up to an instability",
               "stretch > 0"]
    return broken


def _symmetry_note(broken) -> str:
    return "" if broken is None else (f"; n-fold symmetry broken at T = {broken[0]:.4g} K, past the instability "
                                      f"at {broken[1]:.4g} K")


def _moment_scale(spec) -> float:
    return spec.shear_scale() * spec.edge ** 3


# ----------------------------------------------------------------------------- runners

def _run_swelling(cfg, case, cache, checks):
    import jax
    import jax.numpy as jnp

    from twistopt import swelling
    from twistopt.commands.common import gel_params

    p = gel_params(cfg)
    mixing, ph = cfg.material.mixing, cfg.load.ph
    lo, hi = sorted(case.temperatures[:2])
    temps = np.linspace(lo, hi, 61)
    heat = _finite("heating stretch", swelling.swelling_curve(temps, ph, p, mixing, "heating"))
    cool = _finite("cooling stretch", swelling.swelling_curve(temps, ph, p, mixing, "cooling"))
    checks.append("finite")
    lam_dry = float(swelling.lower_stretch(p))
    for name, lam in (("heating", heat), ("cooling", cool)):
        if np.any(lam <= lam_dry) or np.any(lam > swelling.LAM_MAX):
            raise SanityError(f"{name} stretch outside ({lam_dry:.4g}, {swelling.LAM_MAX:g}]: "
                              f"min {lam.min():.4g}, max {lam.max():.4g}")
        g = np.asarray(swelling.free_swelling_residual(jnp.asarray(lam), jnp.asarray(temps), ph, p, mixing))
        if np.max(np.abs(g)) > SWELLING_RESIDUAL_TOL:
            i = int(np.argmax(np.abs(g)))
            raise SanityError(f"{name} root is not a root: g = {g[i]:.3e} at T = {temps[i]:.4g} K")
        slope = np.asarray(jax.vmap(jax.grad(lambda l, t: swelling.free_swelling_residual(l, t, ph, p, mixing)))(
            jnp.asarray(lam), jnp.asarray(temps)))
        if np.any(slope <= 0.0):
            i = int(np.argmin(slope))
            raise SanityError(f"{name} root is unstable (dg/dlam = {slope[i]:.3e} <= 0) at T = {temps[i]:.4g} K")
    checks += ["stretch bounds", "g = 0", "stable"]
    if np.any(heat < cool * (1.0 - 1e-9)):
        i = int(np.argmax(cool - heat))
        raise SanityError(f"hysteresis order violated: heating {heat[i]:.6g} < cooling {cool[i]:.6g} "
                          f"at T = {temps[i]:.4g} K")
    checks.append("heating >= cooling")
    tr = swelling.transitions(ph, p, mixing)
    if tr.kind == "discontinuous":
        if not tr.heating_jump_K >= tr.cooling_jump_K:
            raise SanityError(f"heating jump {tr.heating_jump_K} K below cooling jump {tr.cooling_jump_K} K")
        checks.append("jump order")
    msg = f"{tr.kind} transition" + (f", jumps {tr.heating_jump_K:.3f} K up / {tr.cooling_jump_K:.3f} K down"
                                     if tr.kind == "discontinuous" else "")
    return dict(message=msg, dofs=None, T_last=float(temps[-1]), twist=None, moment=None)


def _full3d_model(spec, resolution, cache, linear):
    from twistopt.mesh.actuator import MeshResolution, node_coordinates
    from twistopt.models.full3d import actuator_topology, build_full3d
    from twistopt.swelling import reference_stretch

    res = MeshResolution(*resolution) if resolution is not None else None
    topo = actuator_topology(spec, res)
    # topo.key: n, counts (nz from L/a), grading, flags; the imposed symmetry changes the unknowns
    key = ("full3d", topo.key, spec.mixing, linear, spec.symmetry)
    base = cache.get(key, lambda: build_full3d(spec, linear=linear, resolution=res))
    # same topology and compiled system; new dynamic values (design, pH, moduli)
    lam0 = float(reference_stretch(spec.T_reference, spec.ph, spec.params, spec.mixing))
    return dataclasses.replace(base, spec=spec, X=node_coordinates(base.topology, spec.design), lam0=lam0)


def _run_full3d_once(cfg, case, cache, checks, chirality=None):
    from twistopt.models.full3d import run_ramp, spec_from_config, with_symmetry

    spec = spec_from_config(cfg)
    if chirality is not None:
        spec = dataclasses.replace(spec, chirality=chirality)
    spec.design  # validates the geometry
    s = cfg.solver
    model = _full3d_model(spec, case.resolution, cache, s.linear)
    check_edge_ratio(model.X, model.topology.cells, "stress (full3d)", spec.axial_refinement,
                     MAX_AXIAL_REFINEMENT)   # ValueError: a refusal, as simulate
    checks.append("edge ratio")
    temps = list(case.temperatures)
    history, x0, twist0, snaps, saddles = [], None, 0.0, [], []
    asked = model.spec.symmetry       # a later segment may regain what an earlier one released
    for T_a, T_b in zip(temps[:-1], temps[1:]):
        r = run_ramp(model, T_a, T_b, step=s.step_K, min_step=s.min_step_K, max_step=s.max_step_K,
                     rtol=s.rtol, max_newton=s.max_newton, x0=x0, twist0=twist0, asked_symmetry=asked)
        history += r.history if not history else r.history[1:]
        x0, twist0 = r.x_free, r.history[-1]["twist"]
        snaps += r.snaps
        saddles += r.saddles
        imposed = model.spec.symmetry     # an imposed symmetry released at a bifurcation (or regained): go on in it
        for T_, g in r.symmetry_changes:
            if g < imposed:
                saddles.append(T_)
            imposed = g
        model = with_symmetry(model, r.symmetry)
    history[0]["snaps"] = snaps   # reported in the message: a snap is a deliberate branch change
    unstable = ([sn["T_before"] for sn in snaps] + saddles
                + [h["T"] for h in history if h.get("negative_eigenvalues") or h.get("whole_rod_negative_eigenvalues")])
    history[0]["symmetry_break"] = check_history(
        history, moment_scale=_moment_scale(spec), checks=checks, instabilities=unstable,
        keys=("twist", "strip_moment", "core_moment", "section_moment", "axial_stretch", "core_volume_ratio",
              "max_hencky"))
    return model, history


def _run_full3d(cfg, case, cache, checks):
    model, history = _run_full3d_once(cfg, case, cache, checks)
    last = history[-1]
    msg = f"{len(history) - 1} steps, {sum(h['newton_iterations'] for h in history)} Newton iterations"
    negs = [h["negative_eigenvalues"] for h in history if h.get("negative_eigenvalues")]
    if history[0].get("snaps"):
        sn = history[0]["snaps"]
        msg += f"; {len(sn)} snap(s), first at {sn[0]['T_before']:.4g} -> {sn[0]['T_after']:.4g} K"
    if negs:
        msg += f"; up to {max(negs)} negative tangent eigenvalue(s) on the path"
    msg += f"; max Hencky strain {max(h['max_hencky'] for h in history):.3g}"
    msg += _symmetry_note(history[0].get("symmetry_break"))
    if case.mirror:
        mchecks: list = []
        _, mh = _run_full3d_once(cfg, case, cache, mchecks, chirality=-cfg.geometry.chirality)
        t, tm = last["twist"], mh[-1]["twist"]
        # relative to the path's largest twist: a ramp that cools back ends near 0 rad (6.7e-11 rad
        # after 290 -> 330 -> 290 K, random seed 2), where the solver's tolerance, not the
        # chirality, sets the last digits
        scale = max(max(abs(h["twist"]) for h in history), 1e-12)
        if abs(t + tm) > MIRROR_RTOL * scale or abs(mh[-1]["T"] - last["T"]) > 1e-9:
            raise SanityError(f"mirror image twists {tm:+.9e} rad, expected {-t:+.9e} rad (chirality)")
        checks.append("mirror twist")
        msg += f"; mirror twist {tm:+.6e} rad"
    return dict(message=msg, dofs=model.dofs, T_last=last["T"], twist=last["twist"], moment=last["strip_moment"])


def _run_reduced(cfg, case, cache, checks):
    from twistopt.models import reduced
    from twistopt.models.full3d import section_topology, spec_from_config

    spec = spec_from_config(cfg)
    design = spec.design
    settings = reduced.settings_from_spec(spec)
    topo = section_topology(spec)
    key = ("reduced", topo.key, settings, cfg.solver.linear)
    am = cache.get(key, lambda: reduced.make_reduced_model(topo, settings, backend=cfg.solver.linear,
                                                           sample_design=design))
    material = reduced.MaterialVector(spec.elastomer_shear_ratio, spec.params.Nv, spec.params.f, spec.params.pKa)
    s = cfg.solver
    res = reduced.solve_ramp(am, design, material, spec.ph, np.asarray(case.temperatures), step=s.step_K,
                             min_step=s.min_step_K, max_step=s.max_step_K, on_failure="stop")
    history = []
    for i in range(len(res.T)):
        strips = np.atleast_1d(res.strip_moment[i])
        history.append(dict(T=float(res.T[i]), twist=float(res.theta[i]), strip_moment=float(np.mean(strips)),
                            strip_moments=strips, core_moment=float(res.core_moment[i]),
                            section_moment=float(np.sum(strips) + res.core_moment[i]),
                            axial_stretch=float(res.lambda_z[i])))
    negs = np.asarray(res.negative_eigenvalues)
    unstable = ([sn["T_before"] for sn in res.snaps] + list(res.saddles)
                + [float(t) for t, k in zip(res.T, negs) if k])
    broken = check_history(history, moment_scale=_moment_scale(spec), checks=checks, instabilities=unstable,
                           asymmetry=None if res.asymmetry is None else np.asarray(res.asymmetry))
    last = history[-1]
    out = dict(message=res.message + _symmetry_note(broken), dofs=int(am.model.nfree), T_last=last["T"], twist=last["twist"],
               moment=last["strip_moment"])
    if not bool(np.all(res.converged)):
        out["failed"] = True
    return out


RUNNERS = {"swelling": _run_swelling, "full3d": _run_full3d, "reduced": _run_reduced}


def _diagnosed_types():
    from twistopt.config import ConfigError
    from twistopt.solve.linear import LinearSolveError
    from twistopt.solve.stepping import SolveFailure

    return (SolveFailure, LinearSolveError, ConfigError, ValueError, RuntimeError)


def run_case(case: StressCase, base_cfg, cache: Optional[ModelCache] = None) -> CaseOutcome:
    """Run one case; never raises for a numerical problem (KeyboardInterrupt passes)."""
    cache = ModelCache() if cache is None else cache
    checks: list = []
    t0 = time.perf_counter()
    out = dict(message="", dofs=None, T_last=None, twist=None, moment=None)
    try:
        if case.model not in RUNNERS:
            raise ValueError(f"case {case.name}: model {case.model!r} is not one of {tuple(RUNNERS)}")
        cfg = _case_config(base_cfg, case)
        out.update(RUNNERS[case.model](cfg, case, cache, checks))
        outcome = "failed" if out.pop("failed", False) else "ok"
        if outcome == "failed" and not out["message"].strip():
            outcome, out["message"] = "BAD", "stopped without a message"
    except SanityError as err:
        outcome, out["message"] = "BAD", f"sanity: {err}"
    except _diagnosed_types() as err:
        text = " ".join(str(err).split())
        outcome = "failed" if text else "BAD"
        out["message"] = f"{type(err).__name__}: {text}" if text else f"{type(err).__name__} without a message"
    except Exception as err:  # noqa: BLE001 - an undiagnosed crash is exactly what we report
        tb = traceback.extract_tb(err.__traceback__)[-1]
        outcome = "BAD"
        out["message"] = (f"undiagnosed {type(err).__name__}: {' '.join(str(err).split())} "
                          f"({tb.filename.rsplit('/', 1)[-1]}:{tb.lineno})")
    for k in ("twist", "moment", "T_last"):   # a NaN must never leave as a result
        v = out.get(k)
        if v is not None and not math.isfinite(v):
            outcome, out["message"] = "BAD", f"non-finite {k} = {v!r}; " + out["message"]
    return CaseOutcome(case.name, case.group, case.model, outcome, out["message"], tuple(checks),
                       time.perf_counter() - t0, out["dofs"], out["T_last"], out["twist"], out["moment"],
                       tuple(case.overrides))


def run_stress(cases, base_cfg, *, progress: Optional[Callable[[CaseOutcome], None]] = None) -> list:
    """Run every case in order with one shared model cache; returns the CaseOutcomes."""
    cache = ModelCache()
    results = []
    for case in cases:
        r = run_case(case, base_cfg, cache)
        results.append(r)
        if progress is not None:
            progress(r, results)
    return results


# ----------------------------------------------------------------------------- summary

def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


def summary_table(results) -> str:
    """Fixed-width table, one line per case, then the outcome counts."""
    lines = [f"{'case':<24} {'group':<9} {'model':<8} {'outcome':<7} {'time[s]':>7} {'DOFs':>6} "
             f"{'T[K]':>7} {'twist[rad]':>12} {'strip M[N m]':>12}  message"]
    for r in results:
        lines.append(f"{r.name:<24} {r.group:<9} {r.model:<8} {r.outcome:<7} {r.seconds:7.1f} "
                     f"{_fmt(r.dofs, '6d'):>6} {_fmt(r.T_last_K, '7.2f'):>7} {_fmt(r.twist_last_rad, '+12.5e'):>12} "
                     f"{_fmt(r.strip_moment_last_Nm, '+12.4e'):>12}  {r.message[:160]}")
    counts = {o: sum(r.outcome == o for r in results) for o in OUTCOMES}
    lines.append("outcomes: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    return "\n".join(lines)


def write_summary(out_dir, results, *, complete: bool, meta: Optional[dict] = None) -> None:
    """DIR/stress.json (all fields, counts, meta) and DIR/stress.csv, each written atomically."""
    from pathlib import Path

    from twistopt.io.files import write_csv_atomic, write_json_atomic

    out_dir = Path(out_dir)
    rows = [r.as_row() for r in results]
    counts = {o: sum(r.outcome == o for r in results) for o in OUTCOMES}
    write_json_atomic(out_dir / "stress.json", dict(complete=complete, counts=counts, cases=rows, **(meta or {})))
    write_csv_atomic(out_dir / "stress.csv", SUMMARY_COLUMNS,
                     ([row[k] if row[k] is not None else "" for k in SUMMARY_COLUMNS] for row in rows))
