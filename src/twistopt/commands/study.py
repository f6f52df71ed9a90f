"""``twistopt study NAME``: a STUDIES.md study, a verification problem, or the report.

NAME is one of the six studies (configs/studies/NAME.toml), verify-swelling, verify-pillar,
or report (docs/reproduction.md regenerated from the study folders on disk).
"""
from __future__ import annotations

import sys
from pathlib import Path

from twistopt.commands.common import progress
from twistopt.config import ConfigError, load_config

VERIFY = ("verify-swelling", "verify-pillar")


def run(args) -> int:
    from twistopt.studies.runner import STUDIES

    name = args.name
    if name == "report":
        from twistopt.studies.report import write_report

        for flag, folder in (("--results", args.results), ("--compare", args.compare)):
            if folder is not None and not Path(folder).is_dir():
                raise ConfigError(f"{flag}: {str(folder)!r} is not a folder (allowed: a results folder written by "
                                  "`twistopt study NAME --out DIR`)")
        path = write_report(Path(args.results) if args.results else Path(args.out), Path(args.out),
                            compare=args.compare)
        print(f"report -> {path}")
        return 0
    if name in VERIFY:
        from twistopt.io.files import prepare_output_dir
        from twistopt.studies import verify

        cfg = load_config(args.base, overrides=args.overrides)
        out = prepare_output_dir(args.out)
        rec = verify.verify_swelling(cfg, out) if name == "verify-swelling" else verify.verify_pillar(cfg, out)
        for c in rec["cases"]:
            print("  ".join(f"{k}={v}" for k, v in c.items() if not isinstance(v, (list, dict))))
        return 0
    if name not in STUDIES:
        raise ConfigError(f"study: {name!r} is not known (allowed: {', '.join(STUDIES + VERIFY)}, report)")
    from twistopt.studies.runner import load_study, run_study

    study = load_study(name, config_path=args.config, base_path=args.base, overrides=args.overrides)
    if study.dropped_snapshots_K:
        listed = ", ".join(f"{t:g}" for t in study.dropped_snapshots_K)
        print(f"warning: study {name}: snapshot(s) {listed} K lie outside the ramp (load.T_start_K .. "
              "load.T_end_K) and are not written", file=sys.stderr)
    rec = run_study(study, args.out, progress=progress, reuse=args.reuse, same_code=args.reuse_same_code)
    print(f"{name}: {len(study.cases)} cases, {rec['runtime_s']:.0f} s -> {Path(args.out) / name / 'summary.csv'}")
    if rec["failed"]:
        raise FloatingPointError(f"study {name}: {len(rec['failed'])} of {len(study.cases)} cases failed "
                                 f"({', '.join(rec['failed'])}); their messages are in summary.csv")
    return 0
