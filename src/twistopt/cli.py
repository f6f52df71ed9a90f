"""Command-line interface: parse, build, call -- nothing else.

``main(argv)`` is tested in-process. Bad input (config, flags, paths) prints one line
on stderr and returns 2; a numerical failure prints one line and returns 1; no
traceback reaches the user.
"""
from __future__ import annotations

import argparse
import sys

from twistopt.config import ConfigError
from twistopt.io.files import OutputError


class UsageError(ValueError):
    """A bad command-line argument."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 2, no usage dump
        raise UsageError(f"{self.prog}: {message}")


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    from twistopt import __version__

    try:
        jax = version("jax")
    except PackageNotFoundError:
        jax = "not installed"
    return f"twistopt {__version__} (jax {jax}, python {sys.version.split()[0]})"


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", nargs="?", default=None,
                   help="TOML config (default: configs/default.toml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config value (repeatable)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="twistopt", description="Hydrogel twisting-actuator analysis and design.")
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    swell = sub.add_parser("swell", help="free swelling of the gel against temperature")
    _add_config_args(swell)
    swell.add_argument("--ph", type=float, nargs="+", default=None, help="bath pH value(s), 0..14")
    swell.add_argument("--temperatures", default=None, metavar="START:STOP:COUNT",
                       help="temperatures in K, e.g. 290:330:81")
    swell.add_argument("--mixing", choices=("exact", "truncated"), default=None)
    swell.add_argument("--branch", choices=("heating", "cooling"), default="heating")
    swell.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    swell.add_argument("--plot", default=None, metavar="FILE.png", help="plot lambda/lambda0 against T")
    swell.add_argument("--out", default=None, metavar="DIR", help="also write swell.json and the config here")
    swell.set_defaults(handler="twistopt.commands.swell:run")

    sim = sub.add_parser("simulate", help="the actuator through the temperature ramp (3-D FE, or the reduced model: model.kind)")
    _add_config_args(sim)
    sim.add_argument("--out", required=True, metavar="DIR", help="result folder")
    sim.add_argument("--gradient", action="store_true",
                     help="add d(max twist)/d(design) to result.json (implicit, one adjoint solve)")
    sim.set_defaults(handler="twistopt.commands.simulate:run")

    for name in ("optimise", "optimize"):
        opt = sub.add_parser(name, help="maximise the twist over the geometry and n (reduced model, 3-D check)")
        _add_config_args(opt)
        opt.add_argument("--out", required=True, metavar="DIR", help="result folder (resumes a checkpoint there)")
        opt.set_defaults(handler="twistopt.commands.optimise:run")

    sw = sub.add_parser("sweep", help="grid sweep of geometry values ([sweep] section or --set sweep.*)")
    _add_config_args(sw)
    sw.add_argument("--out", required=True, metavar="DIR", help="result folder")
    sw.set_defaults(handler="twistopt.commands.sweep:run")

    cal = sub.add_parser("calibrate", help="fit mu_e/NkT to the paper's 4.837 rad maximum twist (3-D ramps)")
    _add_config_args(cal)
    cal.add_argument("--out", required=True, metavar="DIR", help="result folder")
    cal.add_argument("--target", type=float, default=4.837, help="maximum twist to match [rad]")
    cal.add_argument("--rtol", type=float, default=2e-3, help="relative tolerance on the twist")
    cal.add_argument("--max-evaluations", type=int, default=6, help="budget of 3-D ramps")
    cal.add_argument("--resume", default=None, metavar="EVALUATIONS.json",
                     help="reuse the evaluations of an interrupted run of the same config")
    cal.add_argument("--no-package-data", action="store_true",
                     help="do not write src/twistopt/data/calibration.json")
    cal.set_defaults(handler="twistopt.commands.calibrate:run")

    study = sub.add_parser("study", help="a STUDIES.md study, a verification problem, or the report")
    study.add_argument("name", help="cross-section, size, strip-aspect, length, environment, blocked-end, "
                                    "verify-swelling, verify-pillar or report")
    study.add_argument("--config", default=None, metavar="TOML",
                       help="study config (default: configs/studies/NAME.toml)")
    study.add_argument("--base", default=None, metavar="TOML", help="base config (default: configs/default.toml)")
    study.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                       help="override for every case (study.KEY overrides the [study] table)")
    study.add_argument("--out", required=True, metavar="DIR", help="result folder (report: where the .md goes)")
    study.add_argument("--results", default=None, metavar="DIR",
                       help="report only: folder holding one sub-folder per study (default: the --out folder)")
    study.add_argument("--reuse", action="append", default=[], metavar="DIR",
                       help="rescale a 3-D case from a converged case of the same dimensionless scene (same shape "
                            "ratios, L/a, material, stimulus, mesh, solver) found in DIR (a results folder or one "
                            "study's folder) instead of solving it; repeatable")
    study.add_argument("--reuse-same-code", action="store_true",
                       help="with --reuse: rescale only cases solved by this commit (result.json software.source; "
                            "needs a clean git checkout) and solve the others")
    study.add_argument("--compare", default=None, metavar="DIR",
                       help="report only: the same studies run with --set model.kind=reduced, set beside the 3-D")
    study.set_defaults(handler="twistopt.commands.study:run")

    st = sub.add_parser("stress", help="numerical stress test: sweep inputs to their limits, classify each run")
    _add_config_args(st)
    st.add_argument("--out", required=True, metavar="DIR", help="folder for stress.json and stress.csv")
    st.add_argument("--quick", action="store_true", help="short ramps and tiny meshes")
    st.add_argument("--random", type=int, default=None, metavar="N",
                    help="instead of the fixed sweep, N random designs with every input drawn at once "
                         "(reduced model; every third also in 3-D, refinement 1, with its mirror image)")
    st.add_argument("--seed", type=int, default=None, metavar="S", help="seed of --random (default 0)")
    st.add_argument("--only", nargs="+", default=None, metavar="SUBSTRING",
                    help="run only the cases whose name contains one of these")
    st.set_defaults(handler="twistopt.commands.stress:run")
    return parser


def _dispatch(args) -> int:
    import importlib

    from twistopt.commands.simulate import software

    software()          # the provenance record of the code as launched (results may be written hours later)
    module, func = args.handler.split(":")
    return getattr(importlib.import_module(module), func)(args)


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help(sys.stderr)
            return 2
        return _dispatch(args)
    except (ConfigError, OutputError, UsageError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except ValueError as err:  # validation in constructors: still the user's input
        print(f"error: {str(err).splitlines()[0] if str(err) else err.__class__.__name__}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except _numerical_failures() as err:
        print(f"error: numerical failure: {str(err).splitlines()[0]}", file=sys.stderr)
        return 1


def _numerical_failures():
    try:
        from twistopt.solve.stepping import SolveFailure
    except ImportError:  # the FE core may not be installed in a partial checkout
        return (ArithmeticError, RuntimeError)
    # RuntimeError: solver-level failures (a Newton or root solve that did not converge) raised below
    # the CLI; they are numerical outcomes, so one line and exit code 1, never a traceback.
    return (SolveFailure, ArithmeticError, RuntimeError)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
