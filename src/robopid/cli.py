"""Command-line interface: ``robopid <command> ...`` (console script ``robopid = robopid.cli:main``).

Each subcommand is one ``configure(parser)`` function that declares its options and one
``run(args) -> int`` function, registered in :data:`COMMANDS`. To add a command, write the
two functions and add a row to the table; :func:`main` does the rest. Usage errors (bad or
missing options, infeasible specifications) print one line to stderr naming the option and
return exit code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from typing import Callable, Sequence

__all__ = ["main", "COMMANDS", "Command", "UsageError"]

PROG = "robopid"


class UsageError(Exception):
    """A command-line usage error; the message names the offending option."""


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors raise UsageError instead of printing usage and exiting."""

    def error(self, message: str):  # noqa: D102 (argparse API)
        raise UsageError(f"{self.prog}: error: {message}")


@dataclass(frozen=True)
class Command:
    """One subcommand: help text, option declaration and implementation."""

    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


# ----------------------------------------------------------------------------- tune


#: Significant digits of the numbers ``robopid tune --json`` prints: the gains are exact
#: fractions of λ, and 12 digits drop the last-bit noise of their floating-point evaluation
#: (kp = 1/0.2² prints 25.0, not 24.999999999999996).
JSON_DIGITS = 12


def _configure_tune(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "λ-tuning of the PID (eq 25): gains, Ms (eq 27) and Mn (eq 26) for a given λ, "
        "or the smallest λ that meets --max-mn / --max-ms."
    )
    parser.add_argument("--lambda", dest="lam", type=float, metavar="L", help="closed-loop time constant λ, s")
    parser.add_argument("--max-mn", dest="max_mn", type=float, metavar="X", help="upper bound on Mn = kd/Tf, 1/s²")
    parser.add_argument("--max-ms", dest="max_ms", type=float, metavar="Y", help="upper bound on Ms (> 1)")
    parser.add_argument(
        "--step",
        dest="step",
        type=float,
        default=0.0,
        metavar="H",
        help="controller sample period h, s: Ms of the sampled loop (default 0: ideal loop)",
    )
    parser.add_argument(
        "--delay-steps",
        dest="delay_steps",
        type=int,
        default=0,
        metavar="N",
        help="extra loop delay in whole steps (needs --step; default 0)",
    )
    parser.add_argument("--json", action="store_true",
                        help=f"print one JSON object instead of a table (numbers to {JSON_DIGITS} significant digits)")


def _json_number(value: float):
    """``value`` rounded to :data:`JSON_DIGITS` significant digits; None (JSON null) if not finite."""
    return float(f"{value:.{JSON_DIGITS}g}") if math.isfinite(value) else None


def _run_tune(args: argparse.Namespace) -> int:
    from robopid.control.analysis import SpecificationError, choose_lambda, max_sensitivity, noise_sensitivity
    from robopid.control.tuning import lambda_tuning

    prefix = f"{PROG} tune: error:"
    if not math.isfinite(args.step) or args.step < 0.0:
        raise UsageError(f"{prefix} argument --step: expected a sample period >= 0 s, got {args.step!r}")
    if args.delay_steps < 0:
        raise UsageError(f"{prefix} argument --delay-steps: expected an integer >= 0, got {args.delay_steps!r}")
    if args.delay_steps > 0 and args.step == 0.0:
        raise UsageError(f"{prefix} argument --delay-steps: needs --step > 0, got --step {args.step!r}")
    spec_given = args.max_mn is not None or args.max_ms is not None
    if args.lam is not None and spec_given:
        raise UsageError(f"{prefix} argument --lambda: not allowed with --max-mn/--max-ms")
    if args.lam is None and not spec_given:
        raise UsageError(f"{prefix} one of the arguments --lambda --max-mn --max-ms is required")

    result: dict[str, object]
    if args.lam is not None:
        if not math.isfinite(args.lam) or args.lam <= 0.0:
            raise UsageError(f"{prefix} argument --lambda: expected a positive time constant in s, got {args.lam!r}")
        gains = lambda_tuning(args.lam)
        ms = max_sensitivity(gains, args.step, args.delay_steps)
        active = None
    else:
        try:
            choice = choose_lambda(
                max_ms=args.max_ms, max_mn=args.max_mn, step_size_s=args.step, delay_steps=args.delay_steps
            )
        except SpecificationError as exc:
            option = "--" + exc.parameter.replace("_", "-")
            raise UsageError(f"{prefix} argument {option}: {exc}") from None
        gains, ms, active = choice.gains, choice.Ms, choice.active_constraint
    mn = noise_sensitivity(gains)

    result = {
        "lambda": _json_number(gains.lam),
        "kp": _json_number(gains.kp),
        "ki": _json_number(gains.ki),
        "kd": _json_number(gains.kd),
        "Tf": _json_number(gains.Tf),
        "Ms": _json_number(ms),
        "Mn": _json_number(mn),
        "step_size_s": _json_number(args.step),
        "delay_steps": args.delay_steps,
    }
    if active is not None:
        result["active_constraint"] = active
    if args.json:
        print(json.dumps(result))
        return 0

    loop = "ideal loop" if args.step == 0.0 else f"loop sampled at h = {args.step:g} s, ZOH"
    if args.delay_steps:
        loop += f", +{args.delay_steps} step delay"
    ms_text = f"{ms:.6f}" if math.isfinite(ms) else "inf (closed loop unstable)"
    lines = [
        f"lambda  {gains.lam:.6g} s      closed-loop time constant (4 poles at -1/lambda)",
        f"kp      {gains.kp:.6g} 1/s^2",
        f"ki      {gains.ki:.6g} 1/s^3",
        f"kd      {gains.kd:.6g} 1/s",
        f"Tf      {gains.Tf:.6g} s",
        f"Ms      {ms_text}      max sensitivity (eq 27), {loop}",
        f"Mn      {mn:.6g} 1/s^2      noise sensitivity kd/Tf (eq 26)",
    ]
    if active is not None:
        limit = args.max_ms if active == "max_ms" else args.max_mn
        lines.append(f"active constraint: {active.replace('_', '-')} {limit:g}")
    print("\n".join(lines))
    return 0


# ----------------------------------------------------------------------------- run


def _configure_run(parser: argparse.ArgumentParser) -> None:
    from robopid.scenario import configure_run_parser

    parser.description = "Run a scenario file: results.csv, summary.md and figures in --out; print the metrics."
    configure_run_parser(parser)


def _run_run(args: argparse.Namespace) -> int:
    from robopid.scenario import run_from_args

    if str(args.scenario).endswith(".ssp"):
        return _run_ssp(args)
    return run_from_args(args)


# ----------------------------------------------------------------------------- export-ssp


def _configure_export_ssp(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Write one variant of a scenario as an SSP 1.0 archive (SystemStructure.ssd, FMUs under "
        "resources/, parameter bindings); `robopid run OUT.ssp` runs it again. See docs/ssp.md."
    )
    parser.add_argument("scenario", metavar="SCENARIO.toml", help="scenario file")
    parser.add_argument("out", metavar="OUT.ssp", help="archive to write")
    parser.add_argument("--variant", metavar="LABEL", default=None, help="variant to bind (default: the first)")


def _run_export_ssp(args: argparse.Namespace) -> int:
    from robopid.scenario import ScenarioError
    from robopid.ssp import SspError, export_ssp

    try:
        path = export_ssp(args.scenario, args.out, variant=args.variant)
    except (ScenarioError, SspError) as exc:
        print(f"{PROG} export-ssp: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


def _run_ssp(args: argparse.Namespace) -> int:
    """``robopid run OUT.ssp``: the archive's system with our master (results.csv in --out)."""
    from robopid.cosim.errors import CosimConfigError, CosimError
    from robopid.ssp import SspError, run_ssp

    from robopid.scenario import apply_archive_options

    try:
        apply_archive_options(args)
    except ValueError as exc:
        print(f"{PROG} run: {exc}", file=sys.stderr)
        return 2
    from robopid import interrupts

    try:
        with interrupts.interruptible():  # outside the steps (loading, writing): at once
            path = run_ssp(args.scenario, args.out, progress=args.progress,
                           allow_external_sources=args.allow_external_fmu)
    except (SspError, CosimConfigError) as exc:
        print(f"{PROG} run: {exc}", file=sys.stderr)
        return 2
    except CosimError as exc:
        print(f"{PROG} run: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        stopped = interrupts.as_run_interrupted(exc)
        kept = getattr(stopped, "partial_csv", None)
        print(f"{PROG} run: interrupted ({stopped.signal_name})"
              + (f"; the rows recorded so far are in {kept}" if kept else "; nothing was recorded yet"),
              file=sys.stderr)
        return stopped.exit_code
    print(f"wrote {path}")
    return 0


# ----------------------------------------------------------------------------- fmu-env


def _configure_fmu_env(parser: argparse.ArgumentParser) -> None:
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


def _run_fmu_env(args: argparse.Namespace) -> int:
    from robopid.fmu.fmu_env import FmuEnvError, prepare_fmu_python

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


# ----------------------------------------------------------------------------- table and entry


# ----------------------------------------------------------------------------- robot


def _configure_robot(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "What robopid makes of a robot file (URDF or xacro) before you build FMUs from it: the chain "
        "chosen (tip, locked joints), joints with limits and effort, bodies with mass, centre of mass and "
        "principal moments, total mass, A(q = 0) with its condition number, and the holding torques at q = 0."
    )
    parser.add_argument("file", metavar="FILE", help="URDF or xacro file, or a built-in robot name")
    parser.add_argument("--tip", metavar="LINK", help="tip link of the chain (default: chosen as load_robot does)")
    parser.add_argument("--json", action="store_true", help="print the same as JSON, for scripts")
    parser.add_argument("--xacro-arg", action="append", default=[], metavar="NAME:=VALUE",
                        help="value of a <xacro:arg> (repeatable)")
    parser.add_argument("--package-dir", action="append", default=[], metavar="NAME=PATH",
                        help="folder of the ROS package NAME, for $(find NAME) and package://NAME (repeatable)")


def _run_robot(args: argparse.Namespace) -> int:
    import warnings

    from .errors import RobotDescriptionError
    from .robots import TipChoiceWarning, resolve_robot_path
    from .robots.summary import branching_summary, format_branching, format_summary, robot_summary
    from .robots.urdf import BranchingChainError
    from .robots.xacro_expand import parse_package_dir, parse_xacro_arg

    try:
        xacro_args = dict(parse_xacro_arg(text) for text in args.xacro_arg)
        package_dirs = dict(parse_package_dir(text) for text in args.package_dir)
        path = resolve_robot_path(args.file)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TipChoiceWarning)  # the summary says how the tip was chosen
            summary = robot_summary(path, tip=args.tip, xacro_args=xacro_args, package_dirs=package_dirs)
    except BranchingChainError as exc:
        answer = branching_summary(args.file, exc)
        if args.json:
            print(json.dumps(answer, indent=1))
        else:
            print(format_branching(answer), file=sys.stderr)
        return 2
    except RobotDescriptionError as exc:
        if args.json:
            print(json.dumps({"file": args.file, "error": str(exc)}, indent=1))
        print(f"robopid robot: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=1) if args.json else format_summary(summary))
    return 0


COMMANDS: dict[str, Command] = {
    "tune": Command(help="λ-tuning: gains, Ms, Mn; pick λ from a spec", configure=_configure_tune, run=_run_tune),
    "run": Command(help="run a scenario file (TOML) or an SSP archive (.ssp)", configure=_configure_run, run=_run_run),
    "export-ssp": Command(help="write a scenario variant as an SSP 1.0 archive", configure=_configure_export_ssp,
                          run=_run_export_ssp),
    "robot": Command(help="summarize a robot file (URDF or xacro): chain, joints, masses, A(0)",
                     configure=_configure_robot, run=_run_robot),
    "fmu-env": Command(help="prepare FMUs for hosts without Python with another Python or machine",
                       configure=_configure_fmu_env, run=_run_fmu_env),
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


if __name__ == "__main__":
    sys.exit(main())
