"""The robot-PID profile: what the generic layers must not know about robots and λ-tuned PID
controllers (the λ/Ms section of a summary)."""

from __future__ import annotations

from robopid.errors import RobopidError
from robopid.scenario.problems import _is_number
from robopid.scenario.resolve import ResolvedScenario


def tuning_lines(resolved: ResolvedScenario) -> list[str]:
    """Gains, Ms and Mn for every distinct controller λ of the variants (markdown lines)."""
    lambdas: dict[float, list[str]] = {}
    for label, (_, lam) in _controller_lambdas(resolved).items():
        lambdas.setdefault(lam, []).append(label)
    return tuning_table(lambdas, resolved.scenario.experiment.step_size_s)


def tuning_table(lambdas: dict, h: float) -> list[str]:
    """Markdown lines: gains, Ms (ideal and sampled at the step ``h``, s) and Mn for each λ of
    ``lambdas`` ({λ in s: [variant labels]})."""
    from robopid.markdown import md_cell

    if not lambdas:
        return []
    try:
        from robopid.control.analysis import max_sensitivity, noise_sensitivity
        from robopid.control.tuning import lambda_tuning
    except ImportError as exc:  # pragma: no cover - the control package is part of robopid
        return [f"(controller gains unavailable: {exc})"]
    lines = ["| λ (s) | kp (1/s²) | ki (1/s³) | kd (1/s) | Tf (s) | Ms ideal | Ms sampled at h | Mn = kd/Tf (1/s²) "
             "| variants |", "|---|---|---|---|---|---|---|---|---|"]
    for lam, labels in sorted(lambdas.items(), reverse=True):
        try:
            g = lambda_tuning(lam)
            ms0, msh, mn = max_sensitivity(g), max_sensitivity(g, h), noise_sensitivity(g)
        except RobopidError as exc:
            lines.append(f"| {lam:g} | {md_cell(exc)} | | | | | | | {md_cell(', '.join(labels))} |")
            continue
        lines.append(f"| {lam:g} | {g.kp:.6g} | {g.ki:.6g} | {g.kd:.6g} | {g.Tf:.6g} | {ms0:.4f} | {msh:.4f} "
                     f"| {mn:.6g} | {md_cell(', '.join(labels))} |")
    lines.append("")
    lines.append(f"Ms sampled: the loop sampled at the communication step h = {h:g} s (ZOH).")
    return lines




# ----------------------------------------------------------------------------- checks before a run

#: The signals of a robot-PID scenario, by the FMU contract (docs/architecture.md).
SIGNAL = "plant.q"
TORQUE = "controller.tau"
REFERENCE_INPUT = "q_ref"


def _controller_lambdas(resolved: ResolvedScenario) -> dict:
    """{variant label: (component, λ in s)} for every variant whose controller sets ``lambda``."""
    found = {}
    for label, comps in resolved.parameters.items():
        for name, values in comps.items():
            if "lambda" in values and _is_number(values["lambda"]):
                found[label] = (name, float(values["lambda"]))
    return found


def sampled_loop_instability(resolved: ResolvedScenario) -> dict:
    """{variant label: why}: the variants whose loop, sampled at the controller's communication
    step, is unstable by the analysis (Ms = inf, robopid.control.analysis.max_sensitivity)."""
    scenario = resolved.scenario
    unstable = {}
    for label, (component, lam) in _controller_lambdas(resolved).items():
        multiple = scenario.components[component].step_multiple if component in scenario.components else 1
        why = sampled_loop_unstable(lam, scenario.experiment.step_size_s * multiple)
        if why:
            unstable[label] = why
    return unstable


def sampled_loop_unstable(lam: float, h: float) -> str:
    """Why the λ-tuned loop sampled at the step ``h`` (s) is unstable by the analysis (Ms = inf),
    or "" when it is stable (or λ is not a valid time constant)."""
    import math

    from robopid.control.analysis import max_sensitivity
    from robopid.control.tuning import lambda_tuning

    try:
        ms = max_sensitivity(lambda_tuning(lam), h)
    except RobopidError:
        return ""
    if math.isfinite(ms):
        return ""
    return (f"λ = {lam:g} s sampled at h = {h:g} s: the sampled loop is unstable by the analysis "
            f"(Ms = ∞; it needs λ ≳ {_stable_lambda(h):.3g} s at this step)")


def _stable_lambda(h: float) -> float:
    """The smallest λ on a log grid whose loop sampled at h is stable (for the hint)."""
    import math

    from robopid.control.analysis import max_sensitivity
    from robopid.control.tuning import lambda_tuning

    lam = h
    while lam < 1e3 * h:
        if math.isfinite(max_sensitivity(lambda_tuning(lam), h)):
            return lam
        lam *= 1.1
    return lam


def preflight(resolved: ResolvedScenario) -> list[str]:
    """Warnings before a run: a sampled loop the analysis says is unstable, a λ longer than the
    whole experiment (the response cannot settle within it)."""
    scenario = resolved.scenario
    length = scenario.experiment.stop_s - scenario.experiment.start_s
    warnings = [f"variant {label!r}: {why}; expect a diverging response"
                for label, why in sampled_loop_instability(resolved).items()]
    for label, (_, lam) in _controller_lambdas(resolved).items():
        if lam > length:
            warnings.append(f"variant {label!r}: λ = {lam:g} s is longer than the whole experiment ({length:g} s): "
                            f"the closed loop (4 poles at -1/λ) cannot settle within it")
    return warnings


# ----------------------------------------------------------------------------- after a run


def signal_units(resolved: ResolvedScenario, signal: str) -> dict:
    """{joint index: unit} of ``component.base[i]`` as the FMU declares it ("" when it declares none)."""
    component, _, base = signal.partition(".")
    variables = resolved.variables.get(component, {})
    units = {}
    for name, info in variables.items():
        if name.startswith(base + "[") and name.endswith("]") and name[len(base) + 1:-1].isdigit():
            units[int(name[len(base) + 1:-1])] = info.unit or ""
    return units


def units_or_none(units: dict):
    """``units`` without the joints whose FMU declares no unit (they keep the default), or None."""
    known = {j: u for j, u in units.items() if u}
    return known or None


def metric_units(resolved: ResolvedScenario) -> tuple:
    """({joint: unit} of the metrics signal, {joint: unit} of its torque), as the FMUs declare them;
    (None, None) when they are all rad and N·m, the defaults (or nothing is declared)."""
    spec = resolved.scenario.metrics
    units = units_or_none(signal_units(resolved, spec.signal))
    torque_units = units_or_none(signal_units(resolved, spec.torque))
    if units and set(units.values()) == {"rad"} and (not torque_units or set(torque_units.values()) == {"N.m"}):
        return None, None  # the defaults: tables and figures as they always were
    return units, torque_units


def analyse(resolved: ResolvedScenario, ordered, out_dir, figures: bool = True, units=None):
    """Metrics rows, figures, problems and unstable variants of the completed variants
    ``[(label, Results)]`` (in the scenario's order).

    ``units``: (signal units, torque units) when the caller has them (:func:`metric_units`).
    Returns (rows, figure paths, {"metrics: ...": message}, {label: why unstable}).
    """
    import numpy as np

    scenario = resolved.scenario
    unstable = {label: why for label, why in sampled_loop_instability(resolved).items()
                if any(label == lab for lab, _ in ordered)}
    for label, results in ordered:
        if not np.all(np.isfinite(results.values)) and label not in unstable:
            unstable[label] = "the recorded signals are not finite (the response diverged)"
    units, torque_units = metric_units(resolved) if units is None else units
    rows, paths, problems = metrics_and_figures(ordered, scenario.metrics, scenario.figures, scenario.name, out_dir,
                                                units=units, torque_units=torque_units, figures=figures)
    return rows, paths, problems, unstable


def metrics_and_figures(ordered, spec, options, name: str, out_dir, *, units=None, torque_units=None,
                        figures: bool = True):
    """Metrics rows and the figures (responses.png, torques.png in ``out_dir``) of ``[(label,
    Results)]`` for a metrics spec and a figures spec (robopid.scenario.model); a scenario run and
    an SSP run share it. Returns (rows, figure paths, {"metrics: ...": message})."""
    from robopid.metrics import MetricsError, metrics_table
    from robopid.reports.plots import plot_joint_responses, plot_torques
    from robopid.results import columns_of

    rows: list = []
    paths: list = []
    problems: dict = {}
    has_torque = any(n.startswith(spec.torque + "[") for n in ordered[0][1].names)
    if spec.reference is not None:
        for label, results in ordered:
            try:
                rows += metrics_table(columns_of([(label, results)]), spec.reference, joints=spec.joints,
                                      disturbance_time=spec.disturbance_time, signal=spec.signal,
                                      torque=spec.torque if has_torque else None, tolerance=spec.tolerance,
                                      step_time_s=spec.step_time)
            except MetricsError as exc:
                problems[f"metrics: {label}"] = str(exc)
    if not figures:  # an interrupted run leaves quickly
        return rows, paths, problems
    columns = columns_of(ordered)
    title = options.title or name
    try:
        if options.responses:
            path = out_dir / "responses.png"
            plot_joint_responses(columns, path, joints=spec.joints, reference=spec.reference,
                                 disturbance_time=spec.disturbance_time, title=title, prefix=spec.signal,
                                 dpi=options.dpi, units=units)
            paths.append(path)
        if options.torques and has_torque:
            path = out_dir / "torques.png"
            plot_torques(columns, path, joints=spec.joints, disturbance_time=spec.disturbance_time, title=title,
                         prefix=spec.torque, dpi=options.dpi, torque_units=torque_units)
            paths.append(path)
    except MetricsError as exc:
        problems["metrics: figures"] = str(exc)
    return rows, paths, problems


# ----------------------------------------------------------------------------- joint limits


def _robot_description(fmu_path):
    """The robot.json a robopid plant FMU carries (its joint limits), or None for other FMUs."""
    import json
    import zipfile

    try:
        with zipfile.ZipFile(fmu_path) as archive:
            return json.loads(archive.read("resources/robot.json"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


def limit_problems(resolved: ResolvedScenario) -> list:
    """Problems: initial joint positions ``q0[i]`` outside the joint limits the plant FMU carries
    (robopid plant FMUs carry the URDF's limits in resources/robot.json; other FMUs: no check)."""
    import math

    from robopid.scenario.problems import Problem
    from robopid.scenario.resolve import variant_fmu

    scenario = resolved.scenario
    component = scenario.metrics.signal.partition(".")[0]
    if component not in scenario.components:
        return []
    problems = []
    checked: dict = {}
    for label, comps in resolved.parameters.items():
        fmu = variant_fmu(scenario, label, component)
        if fmu not in checked:
            checked[fmu] = _robot_description(fmu)
        robot = checked[fmu]
        if not robot or "lower" not in robot or "upper" not in robot:
            continue
        values = comps.get(component, {})
        for i, (lower, upper) in enumerate(zip(robot["lower"], robot["upper"]), start=1):
            q0 = values.get(f"q0[{i}]")
            if not _is_number(q0) or lower is None or upper is None:
                continue
            lower, upper = float(lower), float(upper)
            if not (lower - 1e-12 <= float(q0) <= upper + 1e-12):
                prismatic = robot.get("joint_types", [""] * i)[i - 1] == "prismatic"
                unit = "m" if prismatic else "rad"
                hint = (f" ({q0:g} rad is {math.degrees(q0):g}°: degrees typed as radians?)"
                        if not prismatic and abs(q0) > 2 * math.pi else "")
                joint = robot.get("joint_names", [f"joint {i}"] * i)[i - 1]
                problems.append(Problem(str(scenario.path), f"{component}.q0[{i}]",
                                        f"variant {label!r}: q0[{i}] = {q0!r} {unit} is outside the limits "
                                        f"[{lower:g}, {upper:g}] {unit} of joint {joint!r} that {fmu.name} carries"
                                        + hint))
    return problems


# ----------------------------------------------------------------------------- one run's loop figures


def controller_lambda(job) -> tuple:
    """(component, λ in s) of the controller a job sets ``lambda`` on, or (None, None)."""
    for component in job["components"]:
        lam = component["parameters"].get("lambda")
        if _is_number(lam):
            return component["name"], float(lam)
    return None, None


def loop_figures(lam: float, h: float) -> dict:
    """The analysis's figures of the λ-tuned loop sampled at the communication step ``h`` (s):
    {"ms": Ms sampled at h (inf: unstable), "ms_ideal": Ms of the continuous loop,
    "mn": Mn = kd/Tf (1/s²)}; NaNs when λ is not a valid time constant."""
    from robopid.control.analysis import max_sensitivity, noise_sensitivity
    from robopid.control.tuning import lambda_tuning

    try:
        gains = lambda_tuning(lam)
        return {"ms": float(max_sensitivity(gains, h)), "ms_ideal": float(max_sensitivity(gains)),
                "mn": float(noise_sensitivity(gains))}
    except RobopidError:
        nan = float("nan")
        return {"ms": nan, "ms_ideal": nan, "mn": nan}
