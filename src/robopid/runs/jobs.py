"""A variant as a job: plain JSON data (:func:`variant_job`) → the master's ``(System, Experiment)``
(:func:`system_from_job`); recorded results as ``.npz`` of plain arrays."""

from __future__ import annotations

from collections.abc import Mapping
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


def system_from_job(job: Mapping):
    """The master's ``(System, Experiment)`` from a `variant_job` dictionary."""
    from robopid.cosim.algorithm import CouplingScheme
    from robopid.cosim.connections import Connection
    from robopid.cosim.master import Component, Experiment, System
    from robopid.cosim.stimuli import signal_from_plain

    components = [Component(c["name"], Path(c["fmu"]), dict(c["parameters"]), dict(c["start"]),
                            int(c["step_multiple"])) for c in job["components"]]
    connections = [Connection.between(c["source"], c["target"], c["gain"], c["offset"]) for c in job["connections"]]
    stimuli = [(s["target"], signal_from_plain(s["kind"], s["fields"], source=s.get("key") or s["target"]))
               for s in job["stimuli"]]
    ex = job["experiment"]
    experiment = Experiment(float(ex["start"]), float(ex["stop"]), float(ex["step"]), CouplingScheme(ex["algorithm"]))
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


