"""``twistopt stress``: the numerical stress test (twistopt.stress) -> table, stress.json, stress.csv.

The summary files are rewritten atomically after every case (``complete: false`` until the
last), so an interrupted sweep still leaves a readable, honest summary.  Exit code 0 when
no case is BAD (diagnosed failures are legitimate outcomes and are listed), 1 otherwise.
"""
from __future__ import annotations

import os
import platform
import sys

from twistopt.commands.common import config_from_args
from twistopt.config import ConfigError
from twistopt.io.files import prepare_output_dir


def run(args) -> int:
    from twistopt import stress

    cfg = config_from_args(args)
    if args.seed is not None and args.random is None:
        raise ConfigError(f"--seed {args.seed} needs --random N (the fixed sweep has no seed)")
    seed = 0 if args.seed is None else args.seed
    if args.random is not None:
        try:
            cases = stress.random_cases(args.random, seed=seed, quick=args.quick)
        except ValueError as err:
            raise ConfigError(f"--random / --seed: {err}") from None
    else:
        cases = stress.stress_cases(quick=args.quick)
    cases_all = cases
    if args.only:
        wanted = [w for w in args.only]
        cases = [c for c in cases if any(w in c.name for w in wanted)]
        if not cases:
            raise ConfigError(f"--only: {' '.join(wanted)!r} matches no case (names: "
                              f"{', '.join(c.name for c in cases_all)})")
    out = prepare_output_dir(args.out)
    meta = dict(quick=bool(args.quick), random=args.random, seed=seed if args.random is not None else None,
                config=cfg.to_dict(), machine=platform.platform(),
                cores=os.cpu_count(), load_average_start=os.getloadavg()[0])

    def progress(r, done):
        if sys.stderr.isatty():
            print(f"[{len(done)}/{len(cases)}] {r.name}: {r.outcome} ({r.seconds:.1f} s) {r.message[:100]}",
                  file=sys.stderr, flush=True)
        stress.write_summary(out, done, complete=False, meta=meta)

    results = stress.run_stress(cases, cfg, progress=progress)
    meta["load_average_end"] = os.getloadavg()[0]
    stress.write_summary(out, results, complete=True, meta=meta)
    print(stress.summary_table(results))
    print(f"-> {out / 'stress.json'}, {out / 'stress.csv'}")
    return 1 if any(r.outcome == "BAD" for r in results) else 0
