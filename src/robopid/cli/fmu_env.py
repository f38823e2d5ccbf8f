"""``robopid fmu-env``: FMUs prepared for hosts without Python."""

from __future__ import annotations

import argparse
import sys

from .common import PROG


def configure(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Prepare FMUs for hosts without Python on another machine or for another Python: check the "
        "interpreter, check (and install) the FMUs' requirements in it, and record it where the FMUs' "
        "status shim looks (docs/tool-import.md).")
    parser.add_argument("fmus", nargs="+", metavar="FMU",
                        help="robopid FMU files (.fmu), or SSP archives (.ssp: every FMU inside)")
    parser.add_argument("--python", required=True, metavar="PY",
                        help="the Python executable the FMUs should run in (a virtualenv's is fine)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--user", action="store_true",
                       help="record it per user (~/.config/robopid/fmu-python.cfg) instead of inside the FMUs")
    where.add_argument("--output", metavar="FILE",
                       help="write the record to FILE instead (name it in $ROBOPID_FMU_PYTHON)")
    parser.add_argument("--check", action="store_true",
                        help="only check the requirements; fail instead of installing what is missing")


def run(args: argparse.Namespace) -> int:
    from robopid.fmus.build.fmu_env import FmuEnvError, prepare_fmu_python

    target = "user" if args.user else "file" if args.output else "fmu"
    for fmu in args.fmus:
        try:
            done = prepare_fmu_python(fmu, args.python, target=target, output=args.output,
                                      install=not args.check, progress=lambda line: print(f"  {line}"))
        except FmuEnvError as exc:
            print(f"{PROG} fmu-env: {exc}", file=sys.stderr)
            return 2
        print(f"{done.fmu}: runs in Python {done.record.full_version} ({done.record.executable}) in hosts "
              f"without Python; recorded in {done.written_to}")
    return 0
