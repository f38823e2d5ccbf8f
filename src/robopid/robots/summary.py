"""What a user checks before building FMUs from a robot file (``robopid robot FILE``).

:func:`robot_summary` returns a JSON-ready dict; :func:`format_summary` renders it as text
tables. Vectors are in the base (root link) frame at q = 0, SI units; joint limits and
torques in rad / N·m for revolute and m / N for prismatic joints.

>>> print(format_summary(robot_summary("ur5.urdf", tip="tool0")))     # doctest: +SKIP
"""

from __future__ import annotations

import math
import os

import numpy as np

from .urdf import BranchingChainError, read_chain

__all__ = ["robot_summary", "format_summary", "branching_summary", "format_branching", "SUMMARY_FORMAT"]

#: Version tag of the JSON layout.
SUMMARY_FORMAT = "robopid-robot-summary/1"


def _finite(value):
    """JSON value: a float, or None for ±inf / nan (absent limits)."""
    value = float(value)
    return value if math.isfinite(value) else None


def robot_summary(path, tip=None, gravity=(0.0, 0.0, -9.81), *, xacro_args=None, package_dirs=None) -> dict:
    """The chain, joints, bodies, masses, A(0) and the holding torques at q = 0 of a robot file.

    Raises BranchingChainError (with ``.tips``) when the moving joints branch and ``tip`` is
    None, and RobotDescriptionError for anything the loader refuses.
    """
    from ..dynamics.rodrigues import Robot
    from . import check_inertia_matrix

    loaded = read_chain(path, tip, gravity, xacro_args=xacro_args, package_dirs=package_dirs)
    model = loaded.model
    robot = Robot(model)
    check_inertia_matrix(robot, os.fspath(path))
    q0 = np.zeros(model.n)
    inertia = robot.inertia(q0)
    coms = robot.centres_of_mass(q0)
    holding = -robot.gravity(q0)  # τ that holds the arm still at q = 0 (A q̈ + C q̇ − Q^g = τ)
    joints = []
    for i, name in enumerate(model.joint_names):
        prismatic = model.joint_types[i] == "prismatic"
        joints.append({
            "index": i + 1, "name": name, "type": model.joint_types[i], "child_link": model.link_names[i],
            "axis": [float(v) for v in model.axis[i]],
            "lower": _finite(model.lower[i]), "upper": _finite(model.upper[i]),
            "effort": _finite(model.effort[i]), "velocity": _finite(model.velocity[i]),
            "position_unit": "m" if prismatic else "rad", "effort_unit": "N" if prismatic else "N.m",
        })
    bodies = []
    for i in range(model.n):
        links = loaded.body_links[i]
        bodies.append({
            "index": i + 1, "link": model.link_names[i], "moved_by": model.joint_names[i],
            "merged_links": list(links[1:]), "mass_kg": float(model.mass[i]),
            "com_m": [float(v) for v in coms[i]],
            "principal_moments_kg_m2": [float(v) for v in np.linalg.eigvalsh(model.inertia_com[i])],
        })
    return {
        "format": SUMMARY_FORMAT,
        "file": os.fspath(path),
        "robot": model.name,
        "xacro_args": {str(k): str(v) for k, v in dict(xacro_args or {}).items()},
        "chain": {"base": model.base_name, "tip": model.tool_name, "tip_choice": model.tip_choice,
                  "n_joints": model.n, "locked_joints": list(model.locked_joints)},
        "gravity_m_s2": [float(v) for v in model.gravity],
        "joints": joints,
        "bodies": bodies,
        "mass": {"total_kg": loaded.total_mass, "moving_kg": float(np.sum(model.mass)),
                 "stand_kg": loaded.stand_mass, "stand_links": list(loaded.stand_links)},
        "inertia_matrix_q0": [[float(v) for v in row] for row in inertia],
        "inertia_condition_number": float(np.linalg.cond(inertia)),
        "holding_torque_q0": [float(v) for v in holding],
    }


def branching_summary(path, error: BranchingChainError) -> dict:
    """The JSON answer for a tree-shaped robot given without a tip: the possible tips."""
    return {"format": SUMMARY_FORMAT, "file": os.fspath(path), "error": str(error),
            "tips": list(error.tips), "fork": error.fork}


def _table(headers, rows) -> list:
    """Plain-text table lines, columns left-aligned, numbers right-aligned."""
    cells = [[str(c) for c in row] for row in rows]
    widths = [max(len(h), *(len(r[k]) for r in cells)) if cells else len(h) for k, h in enumerate(headers)]

    def line(row, numeric):
        return "  ".join(c.rjust(w) if num else c.ljust(w) for c, w, num in zip(row, widths, numeric)).rstrip()

    numeric = [all(_is_number(r[k]) for r in cells) and bool(cells) for k in range(len(headers))]
    return [line(headers, numeric), line(["-" * w for w in widths], numeric)] + [line(r, numeric) for r in cells]


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return text in ("-", "inf", "-inf")
    return True


def _num(value, digits=4) -> str:
    if value is None:
        return "-"
    return f"{value:.{digits}g}"


def _vec(values, digits=4) -> str:
    return "(" + ", ".join(f"{v:.{digits}g}" if abs(v) > 1e-15 else "0" for v in values) + ")"


def format_summary(summary: dict) -> str:
    """:func:`robot_summary` as text: chain, joints, bodies, masses, A(0), holding torques."""
    chain = summary["chain"]
    out = [f"robot {summary['robot']!r} from {summary['file']}"]
    if summary["xacro_args"]:
        out.append("xacro arguments: " + ", ".join(f"{k}:={v}" for k, v in summary["xacro_args"].items()))
    out.append(f"chain: {chain['base']} -> {chain['tip']}, {chain['n_joints']} moving joints")
    out.append(f"tip {chain['tip']!r}: {chain['tip_choice']}")
    locked = chain["locked_joints"]
    out.append("locked joints (off the chain, held at their lock position): "
               + (", ".join(locked) if locked else "none"))
    out.append("")
    out.append("joints (axis in the base frame at q = 0):")
    out += ["  " + line for line in _table(
        ["#", "joint", "type", "axis", "lower", "upper", "unit", "effort", "unit", "velocity", "unit"],
        [[j["index"], j["name"], j["type"], _vec(j["axis"], 3), _num(j["lower"]), _num(j["upper"]),
          j["position_unit"], _num(j["effort"]), j["effort_unit"], _num(j["velocity"]), j["position_unit"] + "/s"]
         for j in summary["joints"]])]
    out.append("")
    out.append("bodies (each moving link with the links rigidly attached to it; COM in the base frame at q = 0):")
    out += ["  " + line for line in _table(
        ["#", "link", "mass (kg)", "COM (m)", "principal moments (kg·m²)", "merged links"],
        [[b["index"], b["link"], _num(b["mass_kg"]), _vec(b["com_m"]), _vec(b["principal_moments_kg_m2"]),
          ", ".join(b["merged_links"]) or "-"] for b in summary["bodies"]])]
    mass = summary["mass"]
    out.append("")
    out.append(f"total mass {mass['total_kg']:.6g} kg: moving {mass['moving_kg']:.6g} kg, fixed stand "
               f"{mass['stand_kg']:.6g} kg ({', '.join(mass['stand_links']) or '-'})")
    out.append("")
    out.append(f"inertia matrix A(q = 0), condition number {summary['inertia_condition_number']:.4g}:")
    for row in summary["inertia_matrix_q0"]:
        out.append("  " + "  ".join(f"{v:11.4e}" for v in row))
    out.append("")
    scale = max([abs(t) for t in summary["holding_torque_q0"]] + [1e-300])
    out.append(f"holding torques at q = 0 (gravity {_vec(summary['gravity_m_s2'], 3)} m/s²; the motor effort "
               "that keeps the arm still):")
    out += ["  " + line for line in _table(
        ["#", "joint", "torque", "unit", "of effort limit"],
        [[j["index"], j["name"], _num(t if abs(t) > 1e-12 * scale else 0.0), j["effort_unit"],
          "-" if j["effort"] in (None, 0.0) else f"{100 * abs(t) / j['effort']:.0f} %"]
         for j, t in zip(summary["joints"], summary["holding_torque_q0"])])]
    return "\n".join(out)


def format_branching(summary: dict) -> str:
    """:func:`branching_summary` as text, with one command per possible tip."""
    lines = [summary["error"], "", "possible tips:"]
    lines += [f"  robopid robot {summary['file']} --tip {tip}" for tip in summary["tips"]]
    if summary.get("fork"):
        lines.append(f"  robopid robot {summary['file']} --tip {summary['fork']}   (where they fork: locks every branch)")
    return "\n".join(lines)
