"""``robopid campaign FILE``: a robustness campaign (grid and Monte Carlo runs of a scenario) on
local worker processes or a Dask cluster; the run table, maps and summary.md in ``--out``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .common import PROG


def configure(parser: argparse.ArgumentParser) -> None:
    parser.description = ("Run a campaign file (docs/campaigns.md): every grid point and Monte Carlo sample of a "
                          "scenario, on all cores or a Dask cluster; runs.csv, maps and summary.md in --out.")
    parser.add_argument("campaign", metavar="CAMPAIGN.toml", help="campaign file (docs/campaigns.md)")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="output directory (default: results/<campaign file name without .toml>)")
    parser.add_argument("--workers", type=int, metavar="N", default=None,
                        help="worker processes (default: the number of cores); the table is identical whatever N")
    parser.add_argument("--executor", choices=("local", "dask"), default="local",
                        help="local worker processes (default) or a Dask cluster")
    parser.add_argument("--scheduler", metavar="ADDRESS", default=None,
                        help="Dask scheduler address (e.g. tcp://host:8786); default: a local Dask cluster of "
                             "--workers processes")
    parser.add_argument("--resume", action="store_true",
                        help="keep the runs an earlier run of this campaign finished in DIR; run the missing "
                             "and the failed ones")
    parser.add_argument("--force", action="store_true",
                        help="write into DIR even when it holds another campaign file's runs")
    parser.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from robopid import interrupts
    from robopid.campaign import CampaignError, load_campaign
    from robopid.campaign.runner import run_campaign
    from robopid.untrusted import safe_path_component

    if args.workers is not None and args.workers < 1:
        print(f"{PROG} campaign: --workers {args.workers}; expected an integer >= 1", file=sys.stderr)
        return 2
    if args.scheduler is not None and args.executor != "dask":
        print(f"{PROG} campaign: --scheduler needs --executor dask", file=sys.stderr)
        return 2
    try:
        campaign = load_campaign(args.campaign)
        out = Path(args.out) if args.out else Path("results") / safe_path_component(
            Path(args.campaign).name.removesuffix(".toml"), "campaign")
        with interrupts.interruptible():
            report = run_campaign(campaign, out, workers=args.workers, executor=args.executor,
                                  scheduler_address=args.scheduler, resume=args.resume, force=args.force,
                                  progress=args.progress)
    except CampaignError as exc:
        print(f"{PROG} campaign: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # while loading: nothing was run
        stopped = interrupts.as_run_interrupted(exc)
        print(f"{PROG} campaign: interrupted ({stopped.signal_name})", file=sys.stderr)
        return stopped.exit_code
    except OSError as exc:
        print(f"{PROG} campaign: cannot write the results: {exc}", file=sys.stderr)
        return 1
    counts = report.counts
    print(f"{PROG} campaign: {sum(counts.values())} runs: {counts.get('done', 0)} done, "
          f"{counts.get('diverged', 0)} diverged, {counts.get('failed', 0)} failed "
          f"in {report.wall_time_s:.1f} s")
    print(f"wrote {report.summary_md}, {report.table}" + "".join(f", {p}" for p in report.figures))
    return report.exit_code
