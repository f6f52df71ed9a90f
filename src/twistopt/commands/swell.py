"""``twistopt swell``: free swelling lambda(T) of the gel at one or several pH values."""
from __future__ import annotations

import numpy as np

from twistopt.commands.common import config_from_args, gel_params
from twistopt.config import ConfigError, parse_range
from twistopt.io.files import prepare_output_dir, to_json, write_json_atomic


def compute(cfg, ph_values, temps, mixing):
    """All swelling results as plain Python data (one dict per pH)."""
    import jax.numpy as jnp

    from twistopt import swelling

    params = gel_params(cfg)
    T = jnp.asarray(temps)
    curves = []
    for ph in ph_values:
        lam0 = float(swelling.reference_stretch(cfg.load.T_reference_K, ph, params, mixing))
        heat = np.asarray(swelling.swelling_curve(T, ph, params, mixing, branch="heating"))
        cool = np.asarray(swelling.swelling_curve(T, ph, params, mixing, branch="cooling"))
        tr = swelling.transitions(ph, params, mixing)
        curves.append(dict(
            ph=float(ph), reference_stretch=lam0,
            stretch_heating=heat, stretch_cooling=cool,
            transitions=dict(kind=tr.kind, heating_jump_K=tr.heating_jump_K,
                             cooling_jump_K=tr.cooling_jump_K, equal_energy_K=tr.equal_energy_K,
                             steepest_K=tr.steepest_K)))
    return curves


def _check_ph(values):
    for ph in values:
        if not 0.0 <= ph <= 14.0:
            raise ConfigError(f"--ph: {ph!r} is out of range (allowed: 0..14)")


def _table(curves, temps, branch) -> str:
    lines = []
    for c in curves:
        tr = c["transitions"]
        lines.append(f"pH {c['ph']:g}  reference stretch lambda0 = {c['reference_stretch']:.6f} "
                     f"(at T0, from dry)  transition: {tr['kind']}")
        for key in ("heating_jump_K", "cooling_jump_K", "equal_energy_K", "steepest_K"):
            if tr[key] is not None and np.isfinite(tr[key]):
                lines.append(f"  {key:<16s} {tr[key]:.4f} K")
        lines.append(f"  {'T [K]':>9s} {'lambda':>10s} {'lambda/l0':>10s}   ({branch} branch)")
        stretch = c[f"stretch_{branch}"]
        for T, lam in zip(temps, stretch):
            lines.append(f"  {T:9.3f} {lam:10.6f} {lam / c['reference_stretch']:10.6f}")
    return "\n".join(lines)


def _plot(path, curves, temps, branch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from twistopt.io.files import save_figure_atomic

    fig, ax = plt.subplots(figsize=(5, 3.6))
    for c in curves:
        (line,) = ax.plot(temps, c["stretch_heating"] / c["reference_stretch"], label=f"pH {c['ph']:g} heating")
        ax.plot(temps, c["stretch_cooling"] / c["reference_stretch"], "--", color=line.get_color(),
                label=f"pH {c['ph']:g} cooling")
    ax.set_xlabel("temperature T [K]")
    ax.set_ylabel(r"free-swelling stretch $\lambda/\lambda_0$")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    save_figure_atomic(fig, path)
    plt.close(fig)


def run(args) -> int:
    cfg = config_from_args(args)
    mixing = args.mixing or cfg.material.mixing
    ph_values = args.ph if args.ph is not None else [cfg.load.ph]
    _check_ph(ph_values)
    start, stop, count = parse_range(args.temperatures or cfg.swell.temperatures)
    temps = np.linspace(start, stop, count)
    if args.plot is not None and not str(args.plot).lower().endswith((".png", ".pdf", ".svg")):
        raise ConfigError(f"--plot: {args.plot!r} must end in .png, .pdf or .svg")
    out = prepare_output_dir(args.out) if args.out else None
    if args.plot:
        from pathlib import Path
        prepare_output_dir(Path(args.plot).resolve().parent)

    curves = compute(cfg, ph_values, temps, mixing)
    first = curves[0]
    result = dict(
        command="swell", mixing=mixing, branch=args.branch,
        temperature_K=temps,
        ph=first["ph"] if len(curves) == 1 else [c["ph"] for c in curves],
        stretch=first[f"stretch_{args.branch}"],
        stretch_ratio=first[f"stretch_{args.branch}"] / first["reference_stretch"],
        reference_stretch=first["reference_stretch"],
        transitions=first["transitions"],
        stretch_heating=first["stretch_heating"], stretch_cooling=first["stretch_cooling"],
        curves=[dict(c, stretch_ratio=c[f"stretch_{args.branch}"] / c["reference_stretch"]) for c in curves],
        config=cfg.to_dict(),
    )
    if args.plot:
        _plot(args.plot, curves, temps, args.branch)
    if out is not None:
        write_json_atomic(out / "swell.json", result)
    if args.json:
        print(to_json(result, indent=None))
    else:
        print(_table(curves, temps, args.branch))
    return 0
