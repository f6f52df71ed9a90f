"""Scene-aware model choice and the reduced-model run in the 3-D result format.

The scene (the config's geometry and `model.kind`) decides the work: `"full3d"` always
meshes the rod; `"reduced"` solves the uniform cross-section problem (GEOMETRY.md,
"Reduced model") and reports theta = tau (L - l_c a); `"auto"` takes the reduced model
when the rod is long enough for the uniform middle region to dominate (L/a >= 10),
and says why in the result.
"""
from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

#: L/a from which `model.kind = "auto"` picks the reduced model: where the uniform middle
#: region dominates.  How close it is to 3-D there is measured for a few designs only
#: (REDUCED_AGREEMENT); every reduced run past the transition says so in its warnings.
AUTO_REDUCED_MIN_ASPECT = 10.0

#: Temperature from which the reduced (uniform) state twists [K]: below it the uniform state of the
#: paper's designs stays untwisted and a 3-D rod's twist is made at its ends (docs/measurements.md).
REDUCED_TWIST_ONSET_K = 306.0

#: The reduced model against the 3-D rod's middle past the transition, as measured (pH 2, b/c 1,
#: c/a 0.5, mu_e/NkT 0.9674, level-1 section; docs/measurements.md, 2026-12-20).
REDUCED_AGREEMENT = {
    3: "not measured at L/a >= 10 (at L/a = 5 the 3-D middle slope was 0.79 x the reduced rate at 320 K)",
    4: "the 3-D plateau of an L = 10a rod lies within 0.4 % of the reduced twist rate with 4x axial layers, "
       "1.7-2.5 % below it with 2x (pH 2 and 11)",
    5: "the 3-D middle of an L = 10a rod twists the other way (-4.95..-5.11 against +6.54 rad/mm at a = 200 um): "
       "past the transition the reduced ramp reaches one of several uniform states, not the one the ends select",
    6: "the 3-D middle of an L = 10a rod twists 7.4-8.7 % slower than the reduced rate, and not uniformly",
}


def reduced_accuracy_note(polygon: int, T_end: float) -> str | None:
    """What is known of this reduced run's agreement with 3-D (None before the twist onset)."""
    if T_end < REDUCED_TWIST_ONSET_K:
        return None
    known = REDUCED_AGREEMENT.get(polygon, "not measured against 3-D")
    return (f"reduced model past {REDUCED_TWIST_ONSET_K:g} K, n = {polygon}: {known}; theta = tau (L - l_c a) uses "
            "the placeholder l_c = 0, while measured l_c ran from -3.24 a to +2.50 a (L/a = 5, 320 K; "
            "docs/measurements.md), so theta may be off by |l_c| a / L besides")


class ModelChoice(NamedTuple):
    kind: str       # "full3d" or "reduced"
    reason: str


def choose_model(cfg) -> ModelChoice:
    kind = cfg.model.kind
    aspect = cfg.geometry.length_mm * 1e3 / cfg.geometry.edge_um
    if kind != "auto":
        return ModelChoice(kind, f"model.kind = {kind!r} requested")
    if aspect >= AUTO_REDUCED_MIN_ASPECT and cfg.load.block_at_rad is None:
        return ModelChoice("reduced", f"auto: L/a = {aspect:.3g} >= {AUTO_REDUCED_MIN_ASPECT:g} and a free end")
    why = "a blocked end" if cfg.load.block_at_rad is not None else f"L/a = {aspect:.3g} < {AUTO_REDUCED_MIN_ASPECT:g}"
    return ModelChoice("full3d", f"auto: {why} needs the 3-D model")


def simulate_reduced(spec, T_start: float, T_end: float, *, step: float = 1.0, min_step: float = 1e-2,
                     max_step: float = 2.0, output_step: float = 1.0, linear: str = "auto",
                     on_fields=None) -> dict:
    """The reduced model through the ramp; history rows use the 3-D observable names.
    on_fields(T, fields): called at every output temperature; fields() -> (X, x, cells, phase) sweeps
    that state over the rod (`reduced_fields.state_fields`) when the callback asks for it."""
    from twistopt.models import reduced
    from twistopt.models import reduced_diagnostics
    from twistopt.models.full3d import section_topology

    t0 = time.perf_counter()
    topo = section_topology(spec)
    settings = reduced.settings_from_spec(spec)
    design = spec.design
    am = reduced.make_reduced_model(topo, settings, backend=linear, sample_design=design)
    material = reduced.MaterialVector(spec.elastomer_shear_ratio, spec.params.Nv, spec.params.f, spec.params.pKa)
    count = max(2, int(round(abs(T_end - T_start) / output_step)) + 1)
    temps = np.linspace(T_start, T_end, count)
    # The section is stress free at T_reference: a ramp that starts elsewhere is first walked
    # there from T_reference, unrecorded, as the 3-D model does (a cooling ramp from above
    # the transition is thus a heat-then-cool cycle: the path, not just T, sets the state).
    walk_in = 0
    if abs(T_start - spec.T_reference) > 1e-12:
        walk = np.linspace(spec.T_reference, T_start,
                           max(2, int(round(abs(T_start - spec.T_reference) / output_step)) + 1))
        walk_in, temps = walk.size - 1, np.concatenate([walk[:-1], temps])
    on_state, outputs = None, iter(range(temps.size))
    if on_fields is not None:
        from twistopt.models.reduced_fields import state_fields

        def on_state(T, x, q):
            if next(outputs) >= walk_in:
                on_fields(T, lambda: state_fields(am, x, q, spec.length))
    res = reduced.solve_ramp(am, design, material, spec.ph, temps, step=step, min_step=min_step,
                             max_step=max_step, on_state=on_state)
    rec = slice(walk_in, None)
    res = res._replace(**{f: getattr(res, f)[rec] for f in (
        "T", "tau", "lambda_z", "strip_moment", "core_moment", "theta", "newton_iterations",
        "negative_eigenvalues", "converged", "residual", "asymmetry", "bending", "centreline_radius",
        "bending_curvature")})
    message = res.message if not walk_in else (
        f"walked from the reference {spec.T_reference:g} K to T_start = {T_start:g} K first (unrecorded); "
        + res.message)
    history = []
    for i in range(len(res.T)):
        strips = np.atleast_1d(res.strip_moment[i])
        history.append(dict(T=float(res.T[i]), twist=float(res.theta[i]), twist_rate=float(res.tau[i]),
                            strip_moment=float(np.mean(strips)), strip_moments=strips,
                            core_moment=float(res.core_moment[i]),
                            section_moment=float(np.sum(strips) + res.core_moment[i]),
                            reaction_moment=0.0, axial_stretch=float(res.lambda_z[i]),
                            core_volume_ratio=None, max_hencky=None, bending_reaction=float(res.bending[i]),
                            centreline_radius=float(res.centreline_radius[i]),
                            bending_curvature=float(res.bending_curvature[i]),
                            newton_iterations=int(res.newton_iterations[i]),
                            negative_eigenvalues=int(res.negative_eigenvalues[i])))
    broken = reduced_diagnostics.symmetry_break(res.T, res.asymmetry)
    warnings = [] if broken is None else [
        reduced_diagnostics.symmetry_break_note(spec.polygon, *broken) + ": which state past the collapse a ramp reaches "
        "depends on the mesh here; compare section levels (docs/measurements.md)"]
    moment_scale = float(reduced.stress_scale(spec.params.Nv, spec.params.v)) * spec.edge ** 3   # N k T a^3
    for note in (reduced_diagnostics.bending_note(res.T, res.bending, res.strip_moment, moment_scale),
                 reduced_diagnostics.wobble_note(res.T, res.centreline_radius / spec.edge),
                 reduced_accuracy_note(spec.polygon, float(res.T[-1]))):
        if note:
            warnings.append(note)
    return dict(history=history, message=message, newton_iterations=int(np.sum(res.newton_iterations)),
                newton_work=dict(res.work), warnings=warnings,
                snaps=res.snaps,
                dofs=int(am.model.nfree), elements=int(topo.ncells), runtime_s=time.perf_counter() - t0,
                clamped_end_correction=reduced.CLAMPED_END_CORRECTION[spec.polygon],
                clamped_end_correction_provenance=reduced.CLAMPED_END_CORRECTION_PROVENANCE)
