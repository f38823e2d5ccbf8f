"""A variant as a job: plain JSON data (:func:`variant_job` from a scenario, :func:`job_from_system`
from any master ``System``) → the master's ``(System, Experiment)`` (:func:`system_from_job`);
recorded results as ``.npz`` of plain arrays. The format is in docs/architecture.md ("The job")."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from robopid.scenario.resolve import ResolvedScenario, variant_fmu


def _plain(value):
    """Tuples -> lists, recursively (the job is JSON)."""
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    return value


def variant_job(resolved: ResolvedScenario, label: str) -> dict:
    """Everything needed to simulate variant ``label``, as plain JSON-compatible data.

    Keys: ``components`` (name, fmu path, parameters, start values, step_multiple),
    ``connections``, ``stimuli`` (target, kind, fields), ``experiment`` (start, stop, step in s,
    algorithm), ``record`` and ``record_every``.  `system_from_job` builds the master's objects
    from it; the isolated child process receives exactly this (as JSON, never a pickle).
    """
    sc = resolved.scenario
    components = []
    for name, comp in sc.components.items():
        values = resolved.parameters[label][name]
        variables = resolved.variables[name]
        components.append({
            "name": name,
            "fmu": str(variant_fmu(sc, label, name)),
            "parameters": {k: v for k, v in values.items() if variables[k].causality == "parameter"},
            "start": {k: v for k, v in values.items() if variables[k].causality != "parameter"},
            "step_multiple": comp.step_multiple,
        })
    ex = sc.experiment
    return _plain({
        "label": label,
        "components": components,
        "connections": [{"source": c.source, "target": c.destination, "gain": c.gain, "offset": c.offset}
                        for c in resolved.connections],
        "stimuli": [{"target": s.target, "kind": s.signal.kind, "key": s.key, "fields": s.signal.to_plain()["fields"]}
                    for s in resolved.stimuli],
        "experiment": {"start": ex.start_s, "stop": ex.stop_s, "step": ex.step_size_s, "algorithm": ex.scheme.value},
        "record": list(resolved.record),
        "record_every": sc.record.every,
    })


def job_from_system(system, experiment, label: str, record: Sequence[str] | None = None,
                    record_every: int = 1) -> dict:
    """The job of a master ``System`` and ``Experiment`` (e.g. an SSP archive's), in the format of
    `variant_job`: ``system_from_job`` gives back an equal ``(System, Experiment)``.

    Parameters
    ----------
    system : robopid.cosim.System
        Its stimuli must have a plain form (``Signal.to_plain``: the signals of robopid.cosim.stimuli).
    experiment : robopid.cosim.Experiment
    label : str
        The variant's label (``variant`` column of results.csv).
    record : sequence of str, optional
        Names ``component.variable`` to record; None: every output (the master's default).
    record_every : int
        Record every that many base steps.

    Returns
    -------
    dict
        JSON-compatible. Beyond `variant_job`'s keys, only what differs from the defaults:
        ``components[].logging_on`` when False, ``experiment.start_inputs`` when not "propagated".
    """
    from robopid.cosim.algorithm import CouplingScheme

    components = []
    for c in system.components:
        entry = {"name": c.name, "fmu": os.fspath(c.fmu_path), "parameters": dict(c.parameters),
                 "start": dict(c.start_values), "step_multiple": c.step_multiple}
        if not c.logging_on:
            entry["logging_on"] = False
        components.append(entry)
    ex = {"start": experiment.start_s, "stop": experiment.stop_s, "step": experiment.step_size_s,
          "algorithm": CouplingScheme(experiment.scheme).value}
    if experiment.start_inputs != "propagated":
        ex["start_inputs"] = experiment.start_inputs
    return _plain({
        "label": str(label),
        "components": components,
        "connections": [{"source": c.source, "target": c.destination, "gain": c.gain, "offset": c.offset}
                        for c in system.connections],
        "stimuli": [{"target": target, "kind": plain["kind"], "key": None, "fields": plain["fields"]}
                    for target, plain in ((t, s.to_plain()) for t, s in system.stimulus_list())],
        "experiment": ex,
        "record": None if record is None else list(record),
        "record_every": record_every,
    })


def system_from_job(job: Mapping):
    """The master's ``(System, Experiment)`` from a `variant_job` / `job_from_system` dictionary
    (absent optional keys: ``logging_on`` True, ``start_inputs`` "propagated")."""
    from robopid.cosim.algorithm import CouplingScheme
    from robopid.cosim.connections import Connection
    from robopid.cosim.master import Component, Experiment, System
    from robopid.cosim.stimuli import signal_from_plain

    components = [Component(c["name"], Path(c["fmu"]), dict(c["parameters"]), dict(c["start"]),
                            int(c["step_multiple"]), bool(c.get("logging_on", True))) for c in job["components"]]
    connections = [Connection.between(c["source"], c["target"], c["gain"], c["offset"]) for c in job["connections"]]
    stimuli = [(s["target"], signal_from_plain(s["kind"], s["fields"], source=s.get("key") or s["target"]))
               for s in job["stimuli"]]
    ex = job["experiment"]
    experiment = Experiment(float(ex["start"]), float(ex["stop"]), float(ex["step"]), CouplingScheme(ex["algorithm"]),
                            str(ex.get("start_inputs", "propagated")))
    return System(components, connections, stimuli), experiment


def build_system(resolved: ResolvedScenario, label: str):
    """The master's ``(System, Experiment)`` for the variant ``label`` of a resolved scenario."""
    return system_from_job(variant_job(resolved, label))


def _save_results(results, path: str) -> None:
    """Results -> ``.npz`` of plain float arrays and a name array (read back with allow_pickle=False)."""
    import numpy as np

    with open(path, "wb") as fh:
        np.savez(fh, time=np.asarray(results.time, dtype=np.float64),
                 values=np.asarray(results.values, dtype=np.float64), names=np.asarray(list(results.names), dtype=str))


def _load_results(path: str):
    import numpy as np

    from robopid.cosim.recorders import Results

    with np.load(path, allow_pickle=False) as data:
        return Results(data["time"].copy(), [str(n) for n in data["names"]], data["values"].copy())


