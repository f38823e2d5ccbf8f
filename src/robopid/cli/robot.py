"""``robopid robot``: what robopid makes of a robot file (URDF or xacro)."""

from __future__ import annotations

import argparse
import json
import sys


def configure(parser: argparse.ArgumentParser) -> None:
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


def run(args: argparse.Namespace) -> int:
    import warnings

    from robopid.errors import RobotDescriptionError
    from robopid.robots import TipChoiceWarning, resolve_robot_path
    from robopid.robots.summary import (
        branching_summary,
        format_branching,
        format_summary,
        robot_summary,
    )
    from robopid.robots.urdf import BranchingChainError
    from robopid.robots.xacro_expand import parse_package_dir, parse_xacro_arg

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
