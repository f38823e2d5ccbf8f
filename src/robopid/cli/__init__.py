"""Command-line interface: ``robopid <command> ...`` (console script ``robopid = robopid.cli:main``).

Each subcommand is one module of this package with a ``configure(parser)`` function that
declares its options and a ``run(args) -> int`` function, registered in :data:`COMMANDS`. To add
a command, write the module and add a row to the table; :func:`main` does the rest. Usage errors (bad or
missing options, infeasible specifications) print one line to stderr naming the option and
return exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from typing import Callable, Sequence

from . import campaign, export_ssp, fmu_env, robot, run, tune
from .common import PROG, Parser, UsageError

__all__ = ["main", "COMMANDS", "Command", "UsageError"]
_Parser = Parser


@dataclass(frozen=True)
class Command:
    """One subcommand: help text, option declaration and implementation."""

    help: str
    configure: Callable
    run: Callable


COMMANDS: dict[str, Command] = {
    "tune": Command(help="λ-tuning: gains, Ms, Mn; pick λ from a spec", configure=tune.configure, run=tune.run),
    "run": Command(help="run a scenario file (TOML) or an SSP archive (.ssp)", configure=run.configure, run=run.run),
    "campaign": Command(help="run a robustness campaign (grid and Monte Carlo) of a scenario, on all cores or Dask",
                        configure=campaign.configure, run=campaign.run),
    "export-ssp": Command(help="write a scenario variant as an SSP 1.0 archive", configure=export_ssp.configure,
                          run=export_ssp.run),
    "robot": Command(help="summarize a robot file (URDF or xacro): chain, joints, masses, A(0)",
                     configure=robot.configure, run=robot.run),
    "fmu-env": Command(help="prepare FMUs for hosts without Python with another Python or machine",
                       configure=fmu_env.configure, run=fmu_env.run),
}


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="Robust λ-tuned PID control of robot manipulators.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, command in COMMANDS.items():
        command.configure(sub.add_parser(name, help=command.help))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``robopid`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments after the program name.

    Returns
    -------
    int
        0 on success, 2 on a usage error (one line on stderr naming the option).
    """
    parser = _build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            raise UsageError(f"{PROG}: error: a command is required: one of {', '.join(COMMANDS)}")
        return COMMANDS[args.command].run(args)
    except UsageError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2

