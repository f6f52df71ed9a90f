"""Shared glue for the CLI commands: config -> model parameters, result folders."""
from __future__ import annotations

import sys

from twistopt.config import Config, load_config


def config_from_args(args) -> Config:
    """Load the config named on the command line (or the default) with --set applied."""
    return load_config(args.config, overrides=args.overrides)


def gel_params(cfg: Config):
    """MODEL.md's GelParams from the [material] section (SI inside)."""
    from twistopt.materials.gel import GelParams

    m = cfg.material
    return GelParams(Nv=m.Nv, v=m.v_m3, A0=m.A0, B0=m.B0, A1=m.A1, B1=m.B1,
                     f=m.f, pKa=m.pKa, c_salt=m.c_salt_molar)


def progress(line: str) -> None:
    """One progress line per step, only on a terminal (never pollutes --json output)."""
    if sys.stderr.isatty():
        print(line, file=sys.stderr, flush=True)

