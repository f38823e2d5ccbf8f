"""One campaign run, inside a worker: simulate a job and reduce its signals to one row of metrics.

The worker task :func:`simulate_and_measure` receives the run's job (``runs.jobs`` format) with a
``measure`` entry (:func:`measure_spec`) and returns a JSON-compatible dict, plus the recorded
arrays when the job asks for the trace. Nothing here depends on the executor: the row depends on
the job only, so any executor and any number of workers give the same bits.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from robopid.runs.jobs import _plain

__all__ = ["simulate_and_measure", "measure_spec", "measure", "AGGREGATE_METRICS", "PER_JOINT_METRICS",
           "STATUSES"]

#: How a run ended: "done" (ran to the end, bounded), "diverged" (a signal left the state bound
#: or was not finite, or the plant refused a step), "failed" (any other error, or a worker that
#: died twice).
STATUSES = ("done", "diverged", "failed")

#: Metrics of the whole run (one number per run), with their meaning and unit kind.
AGGREGATE_METRICS = {
    "overshoot_pct": "largest overshoot over the joints, % of the step",
    "rise_time_s": "largest 10-90 % rise time over the joints, s",
    "settling_time_s": "largest settling time over the joints (2 % band, from the step), s; empty if a joint did not settle",
    "steady_state_error": "largest |steady-state error| over the joints, rad; empty if a joint did not settle",
    "iae": "integral of |e| summed over the joints, from the step, rad·s",
    "disturbance_peak": "largest deviation after the load disturbance over the joints, rad",
    "recovery_time_s": "largest recovery time after the load disturbance over the joints, s",
    "peak_torque": "largest |τ| over the joints and the whole run, N·m",
    "max_abs_q": "largest |q| over the joints and the whole run, rad",
}
#: Per-joint metrics also kept as columns ``name[j]``.
PER_JOINT_METRICS = ("overshoot_pct", "settling_time_s")


def measure_spec(metrics_spec, divergence_bound: float, keep_trace: bool = False) -> dict:
    """The ``measure`` entry of a campaign job from the scenario's ``[metrics]``
    (robopid.scenario.model.MetricsSpec) and the campaign's divergence bound (rad or m)."""
    return {
        "signal": metrics_spec.signal, "torque": metrics_spec.torque,
        "reference": _plain(metrics_spec.reference), "joints": _plain(metrics_spec.joints),
        "disturbance_time": metrics_spec.disturbance_time, "step_time": _plain(metrics_spec.step_time),
        "tolerance": metrics_spec.tolerance, "divergence_bound": float(divergence_bound),
        "keep_trace": bool(keep_trace),
    }


def _per_joint(value):
    """A JSON per-joint value back to what metrics_table takes ({"1": x} → {1: x})."""
    if isinstance(value, Mapping):
        return {int(k): v for k, v in value.items()}
    return value


def _joint_columns(names, prefix: str) -> dict[int, int]:
    """{joint index: column index} of ``prefix[j]`` among the recorded ``names``."""
    from robopid.metrics import joint_columns

    return {j: names.index(f"{prefix}[{j}]") for j in joint_columns(names, prefix)}


def _number(x) -> float | None:
    """A float for JSON (None for NaN: the table writes an empty cell)."""
    x = float(x)
    return None if math.isnan(x) else x


def _largest(values) -> float | None:
    """The largest of the defined (not NaN) values, or None."""
    defined = [float(v) for v in values if not math.isnan(float(v))]
    return max(defined) if defined else None


def measure(results, spec: Mapping) -> dict:
    """One run's status and metrics from its Results (``spec``: :func:`measure_spec`).

    Returns {"status", "message", metric: value, f"{metric}[j]": value}; values are floats,
    None where undefined (a joint that did not settle has no settling time).
    """
    from robopid.metrics import MetricsError, metrics_table

    names = list(results.names)
    values = np.asarray(results.values, dtype=np.float64)
    time = np.asarray(results.time, dtype=np.float64)
    q_cols = _joint_columns(names, spec["signal"])
    tau_cols = _joint_columns(names, spec["torque"])
    row: dict = {"status": "done", "message": ""}
    if tau_cols:
        tau = values[:, list(tau_cols.values())]
        row["peak_torque"] = _number(np.max(np.abs(tau))) if np.all(np.isfinite(tau)) else None
    if not q_cols:
        return {**row, "status": "failed", "message": f"no recorded signal {spec['signal']}[j]"}
    q = values[:, list(q_cols.values())]
    bound = spec["divergence_bound"]
    bad = ~np.isfinite(q) | (np.abs(q) > bound)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        joint = list(q_cols)[j]
        what = "is not finite" if not np.isfinite(q[k, j]) else f"= {q[k, j]:.6g}, beyond the bound ±{bound:g}"
        row["max_abs_q"] = None
        return {**row, "status": "diverged", "message": f"{spec['signal']}[{joint}] {what} at t = {time[k]:.6g} s"}
    row["max_abs_q"] = _number(np.max(np.abs(q)))
    if spec["reference"] is None:
        return row
    try:
        table = metrics_table({"run": results}, spec["reference"], joints=spec["joints"],
                              disturbance_time=spec["disturbance_time"], signal=spec["signal"],
                              torque=spec["torque"] if tau_cols else None, tolerance=spec["tolerance"],
                              step_time_s=_per_joint(spec["step_time"]))
    except MetricsError as exc:
        return {**row, "status": "failed", "message": f"metrics: {exc}"}
    per_joint = {m.joint: m.metrics for m in table}
    settled = all(m.settled for m in per_joint.values())
    # _largest, not max: a joint without a step (NaN) must not blank or hide the others, whatever its place
    row["overshoot_pct"] = _largest(m.overshoot_pct for m in per_joint.values())
    row["settling_time_s"] = _largest(m.settling_time_s for m in per_joint.values()) if settled else None
    row["rise_time_s"] = _largest(m.rise_time_s for m in per_joint.values())
    row["iae"] = _number(sum(m.iae for m in per_joint.values()))
    row["steady_state_error"] = _largest(abs(m.steady_state_error) for m in per_joint.values()) if settled else None
    row["disturbance_peak"] = _largest(abs(m.disturbance_peak) for m in per_joint.values())
    row["recovery_time_s"] = _largest(m.recovery_time_s for m in per_joint.values())
    row["settled"] = settled
    for j, m in per_joint.items():
        row[f"overshoot_pct[{j}]"] = _number(m.overshoot_pct)
        row[f"settling_time_s[{j}]"] = _number(m.settling_time_s) if m.settled else None
    return row


def simulate_and_measure(job: Mapping, cache=None):
    """Worker task: simulate ``job`` (reusing the worker's FMU instances ``cache``) and measure it.

    Returns (row dict, arrays or None): the arrays (``time``, ``values``, ``names``) when the
    job's ``measure.keep_trace`` is set. A plant that refuses a step is a "diverged" row, any
    other error a "failed" row (the worker lives on).
    """
    from robopid.cosim.errors import CosimError
    from robopid.cosim.master import simulate
    from robopid.runs.jobs import system_from_job

    spec = job["measure"]
    system, experiment = system_from_job(job)
    clock = _SteppingClock()
    try:
        results = simulate(system, experiment, record=job["record"], record_every=job["record_every"],
                           observers=[clock], instances=cache)
    except CosimError as exc:
        partial = exc.partial_results
        status = "diverged" if exc.function == "fmi2DoStep" else "failed"
        row = {"status": status, "message": str(exc)}
        if partial is not None and len(partial):
            measured = measure(partial, {**spec, "reference": None})
            row.update({k: v for k, v in measured.items() if k not in ("status", "message")})
        return row, (_arrays(partial) if spec["keep_trace"] and partial is not None and len(partial) else None)
    row = measure(results, spec)
    row["stepping_wall_s"] = clock.stepping_s  # for the benchmark; not a column of the table (not reproducible)
    return row, (_arrays(results) if spec["keep_trace"] else None)


class _SteppingClock:
    """Master observer: the wall time of the steps alone (from the end of initialization), s."""

    def __init__(self):
        self.start = None
        self.stepping_s = None

    def simulation_initialized(self, start_s, n_steps) -> None:
        import time

        self.start = time.perf_counter()

    def simulation_complete(self, results) -> None:
        import time

        self.stepping_s = time.perf_counter() - self.start


def _arrays(results) -> dict:
    return {"time": np.asarray(results.time, dtype=np.float64), "values": np.asarray(results.values, dtype=np.float64),
            "names": np.asarray(list(results.names), dtype=str)}
