"""The robot-PID profile: what the generic layers must not know about robots and λ-tuned PID
controllers (the λ/Ms section of a summary)."""

from __future__ import annotations

from robopid.errors import RobopidError
from robopid.scenario.problems import _is_number
from robopid.scenario.resolve import ResolvedScenario


def tuning_lines(resolved: ResolvedScenario) -> list[str]:
    """Gains, Ms and Mn for every distinct controller λ of the variants (markdown lines)."""
    from robopid.markdown import md_cell

    lambdas: dict[float, list[str]] = {}
    for label, comps in resolved.parameters.items():
        for name, values in comps.items():
            if "lambda" in values and _is_number(values["lambda"]):
                lambdas.setdefault(float(values["lambda"]), []).append(label)
    if not lambdas:
        return []
    try:
        from robopid.control.analysis import max_sensitivity, noise_sensitivity
        from robopid.control.tuning import lambda_tuning
    except ImportError as exc:  # pragma: no cover - the control package is part of robopid
        return [f"(controller gains unavailable: {exc})"]
    h = resolved.scenario.experiment.step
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


