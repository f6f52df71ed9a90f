"""``twistopt sweep CONFIG --out DIR``: a grid sweep of geometry values (reduced model).

The [sweep] section (or --set sweep.KEY=[...]) lists grids for polygon, edge_um,
strip_aspect, strip_fraction, length_mm; their product is evaluated at load.T_end_K.
sweep.path = "ramp" (default): every design is heated from load.T_reference_K to
load.T_end_K (outputs every 1 K) by the compiled reduced ramp (`models.reduced_batch`, one
program per polygon count, reused for all its designs), which also gives the ramp's max
|twist|; designs that are one dimensionless scene (same n, b/c, c/a, offset/a: the length
and, at a fixed offset, the size) share one ramp, rescaled (`reduced_batch.rescaled`).
sweep.path = "continuation": the twisted branch at load.T_end_K
(`design.objectives.twisted_state` for the first point of each n, then Newton or design
continuation from the previous point) -- cheaper, but past a fold it can land on another
branch than heating the design does (measured: b/c = 0.6 of the default square, 6.52 rad
by continuation from b/c = 0.8, 10.10 rad heated).  Writes sweep.csv and, for two swept keys, a heat map of
the twist (sweep.png); for one key a line plot.
"""
from __future__ import annotations

import itertools

import numpy as np

from twistopt.commands.common import config_from_args, progress
from twistopt.config import ConfigError
from twistopt.io.files import prepare_output_dir, write_csv_atomic, write_json_atomic

KEYS = ("polygon", "edge_um", "strip_aspect", "strip_fraction", "length_mm")
COLUMNS = KEYS + ("twist_rad", "twist_rate_rad_per_m", "strip_moment_Nm", "max_twist_rad", "converged", "message")


def grid(cfg):
    """(swept keys, list of points as dicts of all KEYS) of a config."""
    sw, g = cfg.sweep, cfg.geometry
    swept = [k for k in KEYS if getattr(sw, k)]
    if not swept:
        raise ConfigError("config: [sweep] lists no grid (set e.g. --set 'sweep.strip_aspect=[0.5, 1.0]')")
    for p in sw.polygon:
        if not float(p).is_integer() or not 3 <= p <= 8:
            raise ConfigError(f"config: sweep.polygon = {list(sw.polygon)!r} is out of range (allowed: integers 3..8)")
    for k in swept:
        if any(v <= 0 for v in getattr(sw, k)):
            raise ConfigError(f"config: sweep.{k} = {list(getattr(sw, k))!r} is out of range (allowed: > 0)")
    values = [getattr(sw, k) if k in swept else (getattr(g, k),) for k in KEYS]
    pts = [dict(zip(KEYS, v)) for v in itertools.product(*values)]
    for p in pts:
        p["polygon"] = int(p["polygon"])
        if p["strip_fraction"] + g.offset_um / p["edge_um"] >= 1.0:
            raise ConfigError(f"config: sweep point strip_fraction = {p['strip_fraction']!r} is out of range "
                              f"(allowed: < 1 - offset_um/edge_um)")
    return swept, pts


def run(args) -> int:
    cfg = config_from_args(args)
    swept, pts = grid(cfg)
    if cfg.model.reduced_kinematics != "twist":      # before the output folder exists
        raise ConfigError(f"config: model.reduced_kinematics = {cfg.model.reduced_kinematics!r}: sweep takes the "
                          "twist kinematics only (allowed: 'twist'); run the helical kinematics with twistopt simulate")
    out = prepare_output_dir(args.out)
    from twistopt.commands.optimise import reduced_inputs
    from twistopt.design.objectives import branch_state, design_section
    from twistopt.models import reduced as R
    from twistopt.models import reduced_diagnostics as RD

    material, rs = reduced_inputs(cfg)
    g, T, pH = cfg.geometry, cfg.load.T_end_K, cfg.load.ph
    off = g.offset_um * 1e-6
    models, ramps, warm, rows, failed = {}, {}, {}, [], []
    T0 = cfg.load.T_reference_K
    temps = np.linspace(T0, T, max(2, int(round(abs(T - T0))) + 1))

    scenes = {}      # (n, scene_key) -> (design, ramp): one ramp per dimensionless scene

    def heated(n, am, d):
        """(twist, twist rate, strip moment, max twist) of heating d from T0 (compiled ramp,
        one program per n; designs of one dimensionless scene share one ramp, rescaled), or
        (None, why)."""
        from twistopt.models import reduced_batch as B
        key = (n,) + B.scene_key(am, d)
        if key not in scenes:
            if n not in ramps:
                ramps[n] = B.make_ramp(am, temps)
            scenes[key] = (d, B.ramp_one(am, d, material, pH, temps, ramps[n]))
        d0, res0 = scenes[key]
        res = B.rescaled(res0, am, d0, d)
        if not res.converged.all():
            return None, B.failure_message(res)
        k = int(np.argmax(np.abs(res.theta)))
        broken = RD.symmetry_break(res.T, res.asymmetry)
        note = "" if broken is None else RD.symmetry_break_note(n, *broken)
        return (float(res.theta[-1]), float(res.tau[-1]), float(res.strip_moment[-1][0]), float(res.theta[k])), note

    def continued(n, am, d):
        """(twist, twist rate, strip moment, "") at T from the previous point's state (Newton,
        else design continuation), else the twisted branch of d's own ramp; or (None, why)."""
        q = R.section_load(am, R.as_design(d), material, T, pH)
        x = None
        if n in warm:
            for attempt in (lambda: R.solve_at(am, q, warm[n][0]).x,
                            lambda: R.design_path(am, warm[n][0], warm[n][1], d, material, T, pH)):
                try:
                    x = attempt()
                    break
                except RuntimeError:
                    x = None
        if x is None:
            try:
                x = branch_state(am, d, material, pH, [T0, T])
            except RuntimeError as err:       # this point failed: say so, keep sweeping
                return None, str(err).splitlines()[0]
        warm[n] = (np.asarray(x), d)
        st = R.observe(am, x, q)
        asym = RD.section_asymmetry(am, st.u, *RD.symmetry_frame(am, d))
        note = "" if asym <= RD.ASYMMETRY_WARNING else RD.symmetry_break_note(n, T, asym)
        return (float(R.twist_angle(am, st.tau, d)), float(st.tau), float(st.strip_moment[0]), ""), note

    evaluate = heated if cfg.sweep.path == "ramp" else continued
    for p in pts:
        n = p["polygon"]
        if n not in models:
            topo = design_section(n, cfg.design.section_refinement, cfg.design.section_grading,
                                  chirality=g.chirality, has_offset=off > 0,
                                  grading_power=cfg.design.section_grading_power)
            models[n] = R.make_reduced_model(topo, rs)
        d = np.array([p["edge_um"] * 1e-6, p["strip_aspect"], p["strip_fraction"], off, p["length_mm"] * 1e-3])
        values, message = evaluate(n, models[n], d)
        if values is None:
            failed.append(p)
            row = [p[k] for k in KEYS] + ["", "", "", "", False, message]
        else:
            row = [p[k] for k in KEYS] + list(values) + [True, message]
        rows.append(row)
        progress("  ".join(f"{k} = {v}" for k, v in zip(COLUMNS, row)))
        write_csv_atomic(out / "sweep.csv", COLUMNS, rows)          # rewritten as it goes
    solves = len(scenes) if cfg.sweep.path == "ramp" else len(rows)
    write_json_atomic(out / "sweep.json", dict(model="reduced", path=cfg.sweep.path, T_K=T, ph=pH, swept=swept,
                                               columns=COLUMNS, solves=solves,
                                               rows=rows, config=cfg.to_dict()))
    if cfg.output.plot:
        plot_sweep(out / "sweep.png", swept, rows)
    shared = (f", {solves} ramp{'s' * (solves > 1)} (designs of one b/c, c/a, offset/a share one)"
              if solves < len(rows) else "")
    print(f"{len(rows)} designs (reduced model, T = {T:g} K{shared}) -> {out / 'sweep.csv'}")
    if failed:
        raise FloatingPointError(f"sweep: {len(failed)} of {len(rows)} designs failed (converged = false in "
                                 f"sweep.csv, with the solver's message)")
    return 0


def plot_sweep(path, swept, rows):
    from twistopt.io.files import save_figure_atomic
    from twistopt.io.plots import _pyplot

    plt = _pyplot()
    arr = np.asarray([r[:len(KEYS) + 3] for r in rows if r[COLUMNS.index("converged")]], dtype=float)
    if not arr.size:
        return
    tw = arr[:, COLUMNS.index("twist_rad")]
    fig, ax = plt.subplots(figsize=(4.5, 3.4))
    if len(swept) == 2:
        i, j = KEYS.index(swept[0]), KEYS.index(swept[1])
        xs, ys = np.unique(arr[:, i]), np.unique(arr[:, j])
        Z = np.full((ys.size, xs.size), np.nan)
        for r, t in zip(arr, tw):
            Z[np.searchsorted(ys, r[j]), np.searchsorted(xs, r[i])] = t
        im = ax.pcolormesh(xs, ys, Z, shading="nearest")
        fig.colorbar(im, ax=ax, label="twist [rad]")
        ax.set_xlabel(swept[0])
        ax.set_ylabel(swept[1])
    else:
        i = KEYS.index(swept[0])
        ax.plot(arr[:, i], tw, marker="o")
        ax.set_xlabel(swept[0])
        ax.set_ylabel("twist [rad]")
    fig.tight_layout()
    save_figure_atomic(fig, path)
    plt.close(fig)
