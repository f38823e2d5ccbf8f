"""The variable tables of the plant and controller FMUs: declared once, used everywhere.

One :class:`Variable` row per FMI scalar variable. From these tables the slaves register their
pythonfmu variables (value references = row order), :mod:`robopid.fmus.build.model_description`
writes units, descriptions and the ModelStructure into modelDescription.xml, and
``docs/fmus.md`` is generated (:func:`markdown_table`).

This module uses only the standard library: the FMU imports it before it has checked that
numpy and numba are installed.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Optional

REVOLUTE = "revolute"
PRISMATIC = "prismatic"

#: Integer codes of the plant's ``integrator`` parameter.
INTEGRATORS = {1: "rk4", 2: "adaptive"}
#: Integer codes of the controller's ``mode`` parameter.
MODES = {1: "computed_torque", 2: "pid_gravity"}

#: Default maximum RK4 substep of the plant, s (see docs/fmus.md for how it was chosen).
DEFAULT_MAX_SUBSTEP_S = 1e-3
#: Default tolerance of the adaptive integrator (relative and absolute).
DEFAULT_TOLERANCE = 1e-10

#: FMI 2.0 unit definitions: name -> (base-unit exponents, display units {name: (factor, offset)}).
UNITS: dict[str, tuple[dict[str, int], dict[str, tuple[float, float]]]] = {
    "1": ({}, {"%": (100.0, 0.0)}),
    "s": ({"s": 1}, {"ms": (1000.0, 0.0)}),
    "m": ({"m": 1}, {"mm": (1000.0, 0.0)}),
    "m/s": ({"m": 1, "s": -1}, {"mm/s": (1000.0, 0.0)}),
    "m/s2": ({"m": 1, "s": -2}, {"mm/s2": (1000.0, 0.0)}),
    "rad": ({"rad": 1}, {"deg": (57.29577951308232, 0.0)}),
    "rad/s": ({"rad": 1, "s": -1}, {"deg/s": (57.29577951308232, 0.0), "rpm": (9.549296585513721, 0.0)}),
    "rad/s2": ({"rad": 1, "s": -2}, {"deg/s2": (57.29577951308232, 0.0)}),
    "N.m": ({"kg": 1, "m": 2, "s": -2}, {}),
    "N": ({"kg": 1, "m": 1, "s": -2}, {}),
    "N.m.s/rad": ({"kg": 1, "m": 2, "s": -1, "rad": -1}, {}),
    "N.s/m": ({"kg": 1, "s": -1}, {}),
    "1/s": ({"s": -1}, {}),
    "1/s2": ({"s": -2}, {}),
    "1/s3": ({"s": -3}, {}),
}

#: The display unit each unit is shown in by default (only where it helps a reader).
DEFAULT_DISPLAY_UNIT = {"rad": "deg", "rad/s": "deg/s", "rad/s2": "deg/s2"}


@dataclass(frozen=True)
class Variable:
    """One FMI scalar variable.

    Attributes:
        name: structured name, e.g. ``"q[2]"``.
        type: "Real", "Integer" (pythonfmu has no Enumeration) or "String".
        causality, variability, initial: FMI 2.0 attributes (``initial`` None = FMI default).
        unit: unit name (a key of :data:`UNITS`) or None.
        description: one line, shown by every tool.
        start: start value (None for calculated variables).
        group, index: storage of the value in the slave: ``group`` names an array (or a
            scalar when ``index`` is None), ``index`` is 0-based.
        depends_on: for outputs and calculated parameters, the names of the variables this
            one depends on directly (ModelStructure dependencies); () = none.
    """

    name: str
    type: str
    causality: str
    variability: str
    description: str
    group: str
    index: Optional[int] = None
    unit: Optional[str] = None
    start: object = None
    initial: Optional[str] = None
    depends_on: tuple = ()
    generic: Optional[str] = None

    @property
    def display_unit(self) -> Optional[str]:
        """Default display unit (deg for rad, ...) or None."""
        return DEFAULT_DISPLAY_UNIT.get(self.unit) if self.unit else None


def _units(joint_types):
    """Per joint: (position, velocity, acceleration, effort, viscous-coefficient) unit names."""
    out = []
    for kind in joint_types:
        if kind == PRISMATIC:
            out.append(("m", "m/s", "m/s2", "N", "N.s/m"))
        else:
            out.append(("rad", "rad/s", "rad/s2", "N.m", "N.m.s/rad"))
    return out


def _check_joints(joint_names, joint_types):
    if len(joint_names) != len(joint_types) or not joint_names:
        raise ValueError(
            f"joint_names and joint_types must be non-empty and of equal length, got "
            f"{len(joint_names)} names and {len(joint_types)} types"
        )
    for name, kind in zip(joint_names, joint_types):
        if kind not in (REVOLUTE, PRISMATIC):
            raise ValueError(f"joint {name!r}: type {kind!r}, expected 'revolute' or 'prismatic'")


def plant_variables(joint_names, joint_types, gravity=(0.0, 0.0, -9.81)) -> list:
    """The plant FMU's variables for a chain with these joints (docs/architecture.md contract).

    Parameters:
        joint_names: n joint names (used in descriptions).
        joint_types: n of "revolute" / "prismatic" (sets the units).
        gravity: (3,) default gravity vector of the description, m/s².

    Returns:
        list of :class:`Variable`, in value-reference order.
    """
    _check_joints(joint_names, joint_types)
    n = len(joint_names)
    units = _units(joint_types)
    rng = range(n)
    tau_names = tuple(f"tau[{j + 1}]" for j in rng) + tuple(f"tau_dist[{j + 1}]" for j in rng)
    rows = []

    def per_joint(prefix, causality, variability, unit_slot, text, start=None, initial=None,
                  depends_on=(), unit=None):
        for j in rng:
            rows.append(Variable(
                name=f"{prefix}[{j + 1}]", type="Real", causality=causality,
                variability=variability, group=prefix, index=j,
                unit=unit if unit is not None else units[j][unit_slot],
                description=text.format(j=j + 1, joint=joint_names[j]),
                start=start(j) if callable(start) else start, initial=initial,
                depends_on=depends_on,
                generic=text.replace(" ({joint})", "").format(j="i")))

    per_joint("tau", "input", "continuous", 3,
              "motor torque (force for a prismatic joint) Q^m at joint {j} ({joint})", start=0.0)
    per_joint("tau_dist", "input", "continuous", 3,
              "load disturbance torque added at joint {j} ({joint})", start=0.0)
    per_joint("q", "output", "continuous", 0, "position of joint {j} ({joint})",
              depends_on=())
    per_joint("qd", "output", "continuous", 1, "velocity of joint {j} ({joint})",
              depends_on=())
    per_joint("qdd", "output", "continuous", 2,
              "acceleration of joint {j} ({joint}) at the current state and inputs",
              depends_on=tau_names)
    for k, axis in enumerate("xyz"):
        rows.append(Variable(
            name=f"ee[{k + 1}]", type="Real", causality="output", variability="continuous",
            group="ee", index=k, unit="m",
            description=f"end-effector (tool point) {axis} position in the base frame",
            depends_on=()))
    per_joint("mass_factor", "parameter", "fixed", 0, unit="1", start=1.0,
              text="true mass (and inertia) of the body moved by joint {j} ({joint}) "
                   "= factor x mass in the robot description")
    per_joint("q0", "parameter", "fixed", 0, "initial position of joint {j} ({joint})", start=0.0)
    per_joint("qd0", "parameter", "fixed", 1, "initial velocity of joint {j} ({joint})", start=0.0)
    per_joint("viscous_friction", "parameter", "fixed", 4, start=0.0,
              text="viscous friction coefficient b >= 0 at joint {j} ({joint}): generalized force "
                   "-b qd added to the equations of motion (unmodelled effect, default off)")
    per_joint("coulomb_friction", "parameter", "fixed", 3, start=0.0,
              text="Coulomb friction level Fc at joint {j} ({joint}): torque -Fc tanh(qd/vc), "
                   "vc = 1e-3 (unmodelled effect, default off)")
    for k, axis in enumerate("xyz"):
        rows.append(Variable(
            name=f"gravity[{k + 1}]", type="Real", causality="parameter", variability="fixed",
            group="gravity", index=k, unit="m/s2", start=float(gravity[k]),
            description=f"gravitational acceleration, {axis} component in the base frame"))
    rows.append(Variable(
        name="integrator", type="Integer", causality="parameter", variability="fixed",
        group="integrator", start=1,
        description="internal integrator: 1 = RK4 with equal substeps <= max_substep, "
                    "2 = adaptive DOP853 with tolerance"))
    rows.append(Variable(
        name="max_substep", type="Real", causality="parameter", variability="fixed",
        group="max_substep", unit="s", start=DEFAULT_MAX_SUBSTEP_S,
        description="largest RK4 substep within a communication step (integrator = 1)"))
    rows.append(Variable(
        name="tolerance", type="Real", causality="parameter", variability="fixed",
        group="tolerance", unit="1", start=DEFAULT_TOLERANCE,
        description="relative and absolute tolerance of the adaptive integrator (integrator = 2)"))
    return rows


def controller_variables(joint_names, joint_types, tau_max=None) -> list:
    """The controller FMU's variables (docs/architecture.md contract).

    Parameters:
        joint_names, joint_types: as in :func:`plant_variables`.
        tau_max: (n,) default torque limits (0 = no limit), N·m or N; default all 0.

    Returns:
        list of :class:`Variable`, in value-reference order.
    """
    _check_joints(joint_names, joint_types)
    n = len(joint_names)
    units = _units(joint_types)
    tau_max = [0.0] * n if tau_max is None else [float(t) for t in tau_max]
    rng = range(n)
    all_inputs = tuple(f"{p}[{j + 1}]" for p in ("q", "qd", "q_ref") for j in rng)
    rows = []
    for prefix, slot, text in (
        ("q", 0, "measured position of joint {j} ({joint})"),
        ("qd", 1, "measured velocity of joint {j} ({joint})"),
        ("q_ref", 0, "set point of joint {j} ({joint})"),
    ):
        for j in rng:
            rows.append(Variable(
                name=f"{prefix}[{j + 1}]", type="Real", causality="input", variability="continuous",
                group=prefix, index=j, unit=units[j][slot], start=0.0,
                description=text.format(j=j + 1, joint=joint_names[j]),
                generic=text.replace(" ({joint})", "").format(j="i")))
    for j in rng:
        rows.append(Variable(
            name=f"tau[{j + 1}]", type="Real", causality="output", variability="continuous",
            group="tau", index=j, unit=units[j][3],
            description=f"motor torque command Q^m for joint {j + 1} ({joint_names[j]}) "
                        f"(eq 10; direct feedthrough from q, qd, q_ref)",
            depends_on=all_inputs))
    for j in rng:
        rows.append(Variable(
            name=f"u[{j + 1}]", type="Real", causality="output", variability="continuous",
            group="u", index=j, unit=units[j][2],
            description=f"outer-loop acceleration command for joint {j + 1} (eq 13)",
            depends_on=(f"q[{j + 1}]", f"qd[{j + 1}]", f"q_ref[{j + 1}]")))
    rows.append(Variable(
        name="lambda", type="Real", causality="parameter", variability="fixed", group="lambda",
        unit="s", start=0.5, description="closed-loop time constant lambda of the tuning (eq 25)"))
    for name, unit, text in (
        ("kp", "1/s2", "proportional gain kp = 1/lambda^2 (eq 25)"),
        ("ki", "1/s3", "integral gain ki = 1/(4 lambda^3) (eq 25)"),
        ("kd", "1/s", "derivative gain kd = 3/(2 lambda) (eq 25)"),
        ("Tf", "s", "measurement filter time constant Tf = lambda/4 (eq 25)"),
    ):
        rows.append(Variable(
            name=name, type="Real", causality="calculatedParameter", variability="fixed",
            group=name, unit=unit, initial="calculated", description=text,
            depends_on=("lambda",)))
    for j in rng:
        rows.append(Variable(
            name=f"nominal_mass_factor[{j + 1}]", type="Real", causality="parameter",
            variability="fixed", group="nominal_mass_factor", index=j, unit="1", start=1.0,
            description=f"nominal mass of the body moved by joint {j + 1} ({joint_names[j]}) "
                        f"= factor x mass in the robot description (the controller's model)"))
    for j in rng:
        rows.append(Variable(
            name=f"tau_max[{j + 1}]", type="Real", causality="parameter", variability="fixed",
            group="tau_max", index=j, unit=units[j][3], start=tau_max[j],
            description=f"torque limit abs(tau) <= tau_max at joint {j + 1} ({joint_names[j]}), "
                        f"with anti-windup; 0 = no limit"))
    rows.append(Variable(
        name="sample_time", type="Real", causality="parameter", variability="fixed",
        group="sample_time", unit="s", start=0.0,
        description="controller sample time (output held between samples); 0 = update at "
                    "every communication point"))
    rows.append(Variable(
        name="mode", type="Integer", causality="parameter", variability="fixed", group="mode",
        start=1,
        description="control law: 1 = computed torque with the nominal model (eq 10) + PID "
                    "(eq 13), 2 = PID with gravity compensation only"))
    return rows


def markdown_table(variables) -> str:
    """A Markdown table of ``variables`` (name, causality, variability, unit, start, description).

    Arrays ``x[1]..x[n]`` are shown as one row ``x[i]`` with a generic description.
    """
    lines = ["| name | causality | variability | type | unit (display) | start | description |",
             "|---|---|---|---|---|---|---|"]
    seen = set()
    for v in variables:
        name = v.name
        if v.index is not None:
            name = f"{v.group}[i]" if v.group != "ee" and v.group != "gravity" else f"{v.group}[1..3]"
            if name in seen:
                continue
            seen.add(name)
        unit = v.unit or ""
        if v.display_unit:
            unit += f" ({v.display_unit})"
        desc = v.generic or v.description
        if v.index is not None and not v.generic:
            desc = re.sub(r"joint \d+ \([^)]*\)", "joint i", desc)
            desc = re.sub(r"joint \d+", "joint i", desc)
        start = "" if v.start is None else f"{v.start:g}" if isinstance(v.start, float) else str(v.start)
        if v.group == "gravity":
            start = "0, 0, -9.81"
        lines.append(f"| `{name}` | {v.causality} | {v.variability} | {v.type} | {unit} | {start} | {desc} |")
    return "\n".join(lines) + "\n"


#: Joints used for the generic tables of docs/fmus.md.
_DOC_JOINTS = (("joint1", "joint2", "joint3"), (REVOLUTE, REVOLUTE, REVOLUTE))


def update_docs_tables(text: str) -> str:
    """``text`` (docs/fmus.md) with its generated plant/controller tables replaced by fresh ones."""
    tables = {"plant": markdown_table(plant_variables(*_DOC_JOINTS)),
              "controller": markdown_table(controller_variables(*_DOC_JOINTS))}
    for tag, table in tables.items():
        pattern = re.compile(rf"(<!-- begin {tag} table[^\n]*-->\n).*?(<!-- end {tag} table -->)", re.S)
        if not pattern.search(text):
            raise ValueError(f"docs/fmus.md has no '<!-- begin {tag} table' marker")
        text = pattern.sub(lambda m: m.group(1) + table + m.group(2), text)
    return text


#: Integer codes of the MuJoCo plant's ``integrator`` parameter (MuJoCo's ``opt.integrator``).
MUJOCO_INTEGRATORS = {1: "RK4", 2: "implicitfast", 3: "implicit", 4: "Euler"}
#: Default MuJoCo timestep of the MuJoCo plant, s (RK4: 10 steps per 1 ms communication step).
DEFAULT_MUJOCO_TIMESTEP_S = 1e-4
#: Engines a plant FMU can be built on (besides our own plant): name -> integrator codes.
ENGINE_PLANTS = {"pinocchio": INTEGRATORS, "mujoco": MUJOCO_INTEGRATORS}


def engine_plant_variables(engine, joint_names, joint_types, gravity=(0.0, 0.0, -9.81)) -> list:
    """The variables of a plant FMU on a third-party engine ("pinocchio" or "mujoco").

    The plant contract of :func:`plant_variables` (``tau``, ``tau_dist``, ``q``, ``qd``,
    ``qdd``, ``ee``, ``mass_factor``, ``q0``, ``qd0``, ``viscous_friction``,
    ``coulomb_friction``, ``gravity``, in the same order and with the same names, units and
    causalities; the MuJoCo plant refuses a non-zero ``coulomb_friction``), followed by the
    engine's options: Pinocchio ``integrator`` (1 = RK4, 2 = adaptive DOP853), ``max_substep``,
    ``tolerance``; MuJoCo ``integrator`` (:data:`MUJOCO_INTEGRATORS`) and ``timestep``.

    Returns:
        list of :class:`Variable`, in value-reference order.
    """
    if engine not in ENGINE_PLANTS:
        raise ValueError(f"engine {engine!r}; expected one of {', '.join(ENGINE_PLANTS)}")
    skip = {"integrator", "max_substep", "tolerance"}
    rows = [v for v in plant_variables(joint_names, joint_types, gravity) if v.group not in skip]
    if engine == "pinocchio":
        rows += [v for v in plant_variables(joint_names, joint_types, gravity)
                 if v.group in ("integrator", "max_substep", "tolerance")]
        return rows
    codes = ", ".join(f"{k} = {v}" for k, v in MUJOCO_INTEGRATORS.items())
    rows.append(Variable(
        name="integrator", type="Integer", causality="parameter", variability="fixed",
        group="integrator", start=1,
        description=f"MuJoCo integrator (opt.integrator): {codes}"))
    rows.append(Variable(
        name="timestep", type="Real", causality="parameter", variability="fixed",
        group="timestep", unit="s", start=DEFAULT_MUJOCO_TIMESTEP_S,
        description="largest MuJoCo timestep; each communication step is split into equal "
                    "MuJoCo steps <= timestep"))
    return rows
