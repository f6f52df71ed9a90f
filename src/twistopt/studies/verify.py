"""Verification runs with files and plots: the free-swelling block and the pillar shell.

`verify_swelling` wraps `models.verification.swelling_block` (STUDIES.md item 2) for both
mixing forms and compares the block's stretch with the scalar free-swelling curve.
`verify_pillar` runs `studies.pillar.pillar_ramp` on a sequence of meshes at pH 2 and 7.4 and
compares the outer radius and the pillar hoop stress with the independent 1-D solution of
`studies.pillar_reference` at common temperatures, up to the temperature where the radial
problem stops being elliptic (beyond it the FE path is reported, but it is not verified).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from twistopt.io.files import prepare_output_dir, write_csv_atomic, write_json_atomic


def verify_swelling(cfg, out, *, T_end: float = 320.0) -> dict:
    from twistopt import swelling
    from twistopt.commands.common import gel_params
    from twistopt.models.verification import swelling_block

    folder = prepare_output_dir(Path(out) / "verify-swelling")
    p, ph = gel_params(cfg), cfg.load.ph
    record, curves = dict(ph=ph, cases=[]), []
    for mixing in ("truncated", "exact"):
        t0 = time.perf_counter()
        res = swelling_block(p, mixing, ph, T_end)
        ref = np.asarray(swelling.swelling_curve(res.temperatures, ph, p, mixing, branch="heating")) / res.lam0
        err = np.abs(res.stretch_ratio - ref)
        write_csv_atomic(folder / f"swelling_{mixing}.csv",
                         ("temperature_K", "fe_stretch_ratio", "scalar_stretch_ratio", "abs_error", "max_deviation"),
                         zip(res.temperatures, res.stretch_ratio, ref, err, res.max_deviation))
        record["cases"].append(dict(mixing=mixing, max_abs_error=float(err.max()), steps=len(err),
                                    min_ratio=float(ref.min()), runtime_s=time.perf_counter() - t0))
        curves.append((mixing, res.temperatures, res.stretch_ratio, ref))
    _plot_swelling(folder / "swelling.png", curves, ph)
    write_json_atomic(folder / "verify_swelling.json", record)
    return record


def _plot_swelling(path, curves, ph):
    from twistopt.io.plots import _pyplot
    from twistopt.io.files import save_figure_atomic

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    for mixing, T, fe, ref in curves:
        (line,) = ax.plot(T, ref, label=f"scalar curve, {mixing}")
        ax.plot(T, fe, "o", ms=3, color=line.get_color(), label=f"hex block, {mixing}")
    ax.set_xlabel("temperature T [K]")
    ax.set_ylabel(r"stretch $\lambda/\lambda_0$")
    ax.set_title(f"free swelling, pH {ph:g}", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, frameon=False)
    fig.tight_layout()
    save_figure_atomic(fig, path)
    plt.close(fig)


def verify_pillar(cfg, out, *, meshes=(2, 4, 8), ph_values=(2.0, 7.4), T_end: float = 320.0,
                  every: float = 2.5) -> dict:
    from twistopt.commands.common import gel_params
    from twistopt.studies.pillar import pillar_ramp
    from twistopt.studies.pillar_reference import GelConstants, pillar_reference

    folder = prepare_output_dir(Path(out) / "verify-pillar")
    p = gel_params(cfg)
    mixing = cfg.material.mixing
    consts = GelConstants(*[float(v) for v in p])
    stops = list(np.arange(290.0 + every, T_end + 1e-9, every))
    record = dict(mixing=mixing, meshes=list(meshes), cases=[])
    for ph in ph_values:
        ref = pillar_reference(stops, ph, constants=consts, mixing=mixing)
        nref = len(ref.temperatures)
        rows = {T: [T] for T in stops}
        fe_runs = []
        for n in meshes:
            t0 = time.perf_counter()
            fe = pillar_ramp(p, ph, T_end, mixing=mixing, nr=n, ntheta=n, stops=stops, step=every,
                             max_step=every)
            idx = [int(np.argmin(np.abs(fe.temperatures - T))) for T in stops]
            o, h = fe.outer_ratio[idx], fe.hoop_pillar[idx]
            for T, a, b in zip(stops, o, h):
                rows[T] += [a, b]
            err_o = np.abs(o[:nref] - ref.outer_ratio)
            err_h = np.abs(h[:nref] - ref.hoop_pillar) / np.maximum(np.abs(ref.hoop_pillar), 1e-30)
            fe_runs.append(dict(n=n, T=stops, outer=o, hoop=h))
            record["cases"].append(dict(ph=ph, n=n, dofs=fe.dofs, runtime_s=time.perf_counter() - t0,
                                        max_outer_error=float(err_o.max()),
                                        max_hoop_rel_error=float(err_h[1:].max()) if nref > 1 else None,
                                        compared_up_to_K=float(ref.temperatures[-1]),
                                        snaps=fe.snaps, final_outer_ratio=float(fe.outer_ratio[-1]),
                                        final_min_J=float(fe.min_J[-1])))
        for k, T in enumerate(stops):
            rows[T] += ([ref.outer_ratio[k], ref.hoop_pillar[k]] if k < nref else ["", ""])
        header = ["temperature_K"] + [f"{q}_n{n}" for n in meshes for q in ("fe_outer_ratio", "fe_hoop_pillar_Pa")]
        header += ["ref_outer_ratio", "ref_hoop_pillar_Pa"]
        write_csv_atomic(folder / f"pillar_ph{ph:g}.csv", header, [rows[T] for T in stops])
        record["cases"].append(dict(ph=ph, reference_lost_ellipticity_K=ref.lost_ellipticity_K,
                                    reference_message=ref.message[:300]))
        _plot_pillar(folder / f"pillar_ph{ph:g}.png", fe_runs, ref, ph)
    write_json_atomic(folder / "verify_pillar.json", record)
    return record


def _plot_pillar(path, fe_runs, ref, ph):
    from twistopt.io.plots import _pyplot
    from twistopt.io.files import save_figure_atomic

    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(7.0, 2.8))
    a1.plot(ref.temperatures, ref.outer_ratio, "k-", label="1-D reference")
    a2.plot(ref.temperatures, np.asarray(ref.hoop_pillar) / 1e3, "k-", label="1-D reference")
    for run in fe_runs:
        a1.plot(run["T"], run["outer"], "o--", ms=3, label=f"hex slice {run['n']}x{run['n']}")
        a2.plot(run["T"], np.asarray(run["hoop"]) / 1e3, "o--", ms=3, label=f"hex slice {run['n']}x{run['n']}")
    if ref.lost_ellipticity_K is not None:
        for ax in (a1, a2):
            ax.axvline(ref.lost_ellipticity_K, color="0.5", lw=0.8, ls=":")
    a1.set_ylabel(r"outer radius $r_o/R_o$")
    a2.set_ylabel(r"hoop stress at the pillar [kPa]")
    for ax in (a1, a2):
        ax.set_xlabel("temperature T [K]")
        ax.grid(alpha=0.3)
    a1.legend(fontsize=7, frameon=False)
    fig.suptitle(f"gel shell on a rigid pillar, pH {ph:g}", fontsize=9)
    fig.tight_layout()
    save_figure_atomic(fig, path)
    plt.close(fig)
