"""``robopid run``: a scenario file (TOML) or an SSP archive; options, exit statuses, the printed
metrics table."""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from robopid.runs import run_scenario
from robopid.scenario import ScenarioError, load_scenario

from .common import PROG


def run_command(argv: Sequence[str] | None = None) -> int:
    """``robopid run SCENARIO.toml [--out DIR] [--workers N] [--resume] [--force] [--no-progress]``;
    returns the exit code.

    Prints the metrics table; 0 when every variant completed, 1 when one failed,
    2 for an invalid scenario (all problems printed to stderr), 130 after Ctrl-C / SIGINT
    (results of the completed variants written; continue with ``--resume``).
    """
    parser = argparse.ArgumentParser(prog="robopid run", description="Run a scenario file.")
    configure_run_parser(parser)
    args = parser.parse_args(argv)
    return run_from_args(args)


def configure_run_parser(parser) -> None:
    """Declare the options of ``robopid run`` on an argparse parser."""
    parser.add_argument("scenario", metavar="SCENARIO.toml", help="scenario file (docs/scenario-format.md), or an "
                        "SSP archive X.ssp (docs/ssp.md)")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="output directory (default: results/<scenario file name without .toml>)")
    parser.add_argument("--resume", action="store_true",
                        help="keep the variants a previous run of this scenario (or SSP archive) completed in DIR "
                             "and run only the others")
    parser.add_argument("--workers", type=int, metavar="N", default=None,
                        help="variants run at the same time, each in its own process (default: the number of "
                             "cores); results are byte-identical whatever N")
    parser.add_argument("--force", action="store_true",
                        help="write into DIR even when it holds another scenario file's (or SSP archive's) results")
    parser.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    parser.add_argument("--max-memory-mb", type=float, metavar="MB", default=None,
                        help="largest memory one run may allocate before its first step (default: half the "
                             "machine's memory; also ROBOPID_MAX_MEMORY_MB)")
    limits = parser.add_argument_group("untrusted archives (FMUs, SSP; see robopid.untrusted)")
    limits.add_argument("--max-extract-mb", type=float, metavar="MB", default=None,
                        help="largest uncompressed size of one archive (default 2048 MiB)")
    limits.add_argument("--max-compression-ratio", type=float, metavar="R", default=None,
                        help="largest compression ratio of a member above 1 MiB (default 200)")
    limits.add_argument("--max-archive-members", type=int, metavar="N", default=None,
                        help="most members in one archive (default 20000)")
    limits.add_argument("--allow-external-fmu", action="store_true",
                        help="SSP only: load components whose source lies outside the archive (warned)")


def apply_archive_options(args) -> None:
    """The archive and memory limits of ``robopid run`` for this process (ValueError for a bad value)."""
    from robopid.untrusted import set_extract_limits

    set_extract_limits(max_extract_mb=args.max_extract_mb, max_ratio=args.max_compression_ratio,
                       max_members=args.max_archive_members)
    if args.max_memory_mb is not None:
        if not (args.max_memory_mb > 0 and math.isfinite(args.max_memory_mb)):
            raise ValueError(f"--max-memory-mb {args.max_memory_mb!r}; expected a number of MiB > 0")
        os.environ["ROBOPID_MAX_MEMORY_MB"] = repr(float(args.max_memory_mb))  # the variant processes too


def _options_applied(args) -> bool:
    """Apply the archive and memory limits of ``args``; False (a one-line message) for a bad value."""
    try:
        apply_archive_options(args)
    except ValueError as exc:
        print(f"{PROG} run: {exc}", file=sys.stderr)
        return False
    return True


def run_from_args(args) -> int:
    """Implementation of ``robopid run`` for parsed arguments (see `configure_run_parser`)."""
    from robopid import interrupts
    from robopid.metrics import format_metrics_markdown
    from robopid.untrusted import safe_path_component

    if not _options_applied(args):
        return 2
    try:
        if args.workers is not None and args.workers < 1:
            print(f"robopid run: --workers {args.workers}; expected an integer >= 1", file=sys.stderr)
            return 2
        scenario = load_scenario(args.scenario)
        # named after the scenario *file* (two files never share a default folder by their names);
        # one safe folder name under results/, never a path
        out = Path(args.out) if args.out else Path("results") / safe_path_component(
            Path(args.scenario).name.removesuffix(".toml"), "scenario")
        # SIGINT and SIGTERM end the run the same way: raised here at once (the FMUs run in the
        # variant processes, which stop between two steps and hand over their rows)
        with interrupts.interruptible():
            report = run_scenario(scenario, out, progress=args.progress, resume=args.resume, workers=args.workers,
                                  force=args.force)
    except ScenarioError as exc:
        print(f"robopid run: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # outside a variant (loading, metrics): whatever was written stays
        stopped = interrupts.as_run_interrupted(exc)
        print(f"robopid run: interrupted ({stopped.signal_name})", file=sys.stderr)
        return stopped.exit_code
    except OSError as exc:  # output directory not writable, disk full: the previous files stay intact
        print(f"robopid run: cannot write the results: {exc}", file=sys.stderr)
        return 1
    if report.metrics:
        print(format_metrics_markdown(report.metrics, units=report.units, torque_units=report.torque_units), end="")
    for label, message in report.failures.items():
        print(f"robopid run: variant {label!r} failed: {message}", file=sys.stderr)
    for label, why in report.unstable.items():
        print(f"robopid run: variant {label!r} is UNSTABLE: {why}", file=sys.stderr)
    print(f"wrote {report.summary_md}" + (f", {report.results_csv}" if report.results_csv else "")
          + "".join(f", {p}" for p in report.figures))
    return report.exit_code


def configure(parser: argparse.ArgumentParser) -> None:
    parser.description = "Run a scenario file: results.csv, summary.md and figures in --out; print the metrics."
    configure_run_parser(parser)


def run(args: argparse.Namespace) -> int:
    if str(args.scenario).endswith(".ssp"):
        return _run_ssp(args)
    return run_from_args(args)



def _run_ssp(args: argparse.Namespace) -> int:
    """``robopid run OUT.ssp [--out DIR] [--workers N] [--resume] [--force]``: the archive's system
    with our master, through ``runs/`` (results.csv, variants/, summary.md, figures in --out)."""
    from robopid.cosim.errors import CosimConfigError
    from robopid.interop.ssp import SspError, run_ssp
    from robopid.runs import VariantFailed

    if not _options_applied(args):
        return 2
    if args.workers is not None and args.workers < 1:
        print(f"{PROG} run: --workers {args.workers}; expected an integer >= 1", file=sys.stderr)
        return 2
    from robopid import interrupts

    try:
        # SIGINT and SIGTERM: raised here at once (the FMUs run in the variant process, which
        # stops between two steps and hands over its rows)
        with interrupts.interruptible():
            path = run_ssp(args.scenario, args.out, progress=args.progress,
                           allow_external_sources=args.allow_external_fmu, resume=args.resume, force=args.force,
                           workers=args.workers)
    except (SspError, CosimConfigError) as exc:  # the archive, its FMUs, the output folder: bad input
        print(f"{PROG} run: {exc}", file=sys.stderr)
        return 2
    except VariantFailed as exc:
        print(f"{PROG} run: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        stopped = interrupts.as_run_interrupted(exc)
        kept = getattr(stopped, "partial_csv", None)
        print(f"{PROG} run: interrupted ({stopped.signal_name})"
              + (f"; the rows recorded so far are in {kept}" if kept else "; nothing was recorded yet"),
              file=sys.stderr)
        return stopped.exit_code
    except OSError as exc:  # output directory not writable, disk full: the previous files stay intact
        print(f"{PROG} run: cannot write the results: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {path}")
    return 0
