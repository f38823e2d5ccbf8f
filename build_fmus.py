#!/usr/bin/env python
"""Build the robopid FMUs into fmus/.

    python build_fmus.py                                  # every built-in robot
    python build_fmus.py --robot arm.urdf [--name MyArm] [--tip tool0] [--out DIR]
    python build_fmus.py --robot arm.urdf.xacro --xacro-arg prefix:=left_ --package-dir my_description=PATH
    python build_fmus.py --robot arm.urdf --engines pinocchio,mujoco
    python build_fmus.py --status-shim off                # pythonfmu's binary as is

Writes <Name>Plant.fmu and <Name>Controller.fmu per robot (Name defaults to one derived from
the file: ur5.urdf -> Ur5) and prints the chain chosen and one line per FMU; the
default set adds the NeuroArm-3 plants on Pinocchio and MuJoCo (NeuroArm3PinocchioPlant.fmu,
NeuroArm3MujocoPlant.fmu). --engines selects the engine plants to build (comma-separated
"pinocchio", "mujoco", or "none"; default: none for --robot, both for the built-ins).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "src"))

from robopid.errors import RobopidError  # noqa: E402
from robopid.fmus.build.builder import build_builtin_fmus, build_robot_fmus  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", help="URDF or xacro file (or built-in robot name) to build FMUs for")
    parser.add_argument("--name", help="FMU name prefix for --robot, e.g. MyArm (default: derived from the file)")
    parser.add_argument("--tip", help="tip link of the chain (default: the end of the single moving chain, "
                                      "or its standard tool frame such as tool0)")
    parser.add_argument("--xacro-arg", action="append", default=[], metavar="NAME:=VALUE",
                        help="value of a <xacro:arg> of a xacro --robot (repeatable)")
    parser.add_argument("--package-dir", action="append", default=[], metavar="NAME=PATH",
                        help="folder of the ROS package NAME, for $(find NAME) and package://NAME (repeatable)")
    parser.add_argument("--out", default="fmus", help="output folder (default: fmus)")
    parser.add_argument("--engines", default=None,
                        help="engine plants to build too: comma-separated pinocchio, mujoco, or none "
                             "(default: none with --robot, both for the built-in NeuroArm-3)")
    parser.add_argument("--status-shim", choices=("auto", "on", "off"), default="auto",
                        help="wrap pythonfmu's Linux binary in the status shim so refused calls return "
                             "fmi2Error (needs a C compiler; auto: when one is found, default)")
    parser.add_argument("--docs", action="store_true",
                        help="regenerate the variable tables in docs/fmus.md and exit")
    args = parser.parse_args(argv)
    if args.docs:
        from robopid.fmus.runtime.variables import update_docs_tables

        doc = Path(__file__).resolve().parent / "docs" / "fmus.md"
        doc.write_text(update_docs_tables(doc.read_text(encoding="utf-8")), encoding="utf-8")
        print(f"updated {doc}")
        return 0
    for option in ("name", "tip", "xacro_arg", "package_dir"):
        if getattr(args, option) and not args.robot:
            parser.error(f"--{option.replace('_', '-')} needs --robot")
    if args.engines is None:
        engines = () if args.robot else ("pinocchio", "mujoco")
    elif args.engines.strip().lower() == "none":
        engines = ()
    else:
        engines = tuple(e.strip() for e in args.engines.split(",") if e.strip())
    try:
        if args.robot:
            from robopid.robots.xacro_expand import parse_package_dir, parse_xacro_arg

            xacro_args = dict(parse_xacro_arg(text) for text in args.xacro_arg)
            package_dirs = dict(parse_package_dir(text) for text in args.package_dir)
            build_robot_fmus(args.robot, args.name, tip=args.tip, dest_dir=args.out, progress=print,
                             engines=engines, status_shim=args.status_shim, xacro_args=xacro_args,
                             package_dirs=package_dirs)
        else:
            build_builtin_fmus(args.out, progress=print, engines=engines, status_shim=args.status_shim)
    except RobopidError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
