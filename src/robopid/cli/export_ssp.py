"""``robopid export-ssp``: a scenario variant as an SSP 1.0 archive."""

from __future__ import annotations

import argparse
import sys

from .common import PROG


def configure(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Write one variant of a scenario as an SSP 1.0 archive (SystemStructure.ssd, FMUs under "
        "resources/, parameter bindings); `robopid run OUT.ssp` runs it again. See docs/ssp.md."
    )
    parser.add_argument("scenario", metavar="SCENARIO.toml", help="scenario file")
    parser.add_argument("out", metavar="OUT.ssp", help="archive to write")
    parser.add_argument("--variant", metavar="LABEL", default=None, help="variant to bind (default: the first)")


def run(args: argparse.Namespace) -> int:
    from robopid.interop.ssp import SspError, export_ssp
    from robopid.scenario import ScenarioError

    try:
        path = export_ssp(args.scenario, args.out, variant=args.variant)
    except (ScenarioError, SspError) as exc:
        print(f"{PROG} export-ssp: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0
