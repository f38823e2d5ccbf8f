"""The output folder of a run: results files written atomically, the stamp that --resume checks."""

from __future__ import annotations

import sys
from pathlib import Path

from robopid.scenario.problems import Problem, ScenarioError

#: The run's stamp in its output folder: the scenario's digest, and the row count and SHA-256 of
#: each completed variant's block of results.csv (checked by --resume).
STAMP_NAME = ".robopid-run.json"


def _variant_digest(label: str, results) -> dict:
    import hashlib

    from robopid.cosim.recorders import _format_block

    return {"rows": len(results), "sha256": hashlib.sha256(_format_block(str(label), results).encode()).hexdigest()}


def _resume_from(out_dir: Path, results_path: Path, stamp_path: Path, digest: str, scenario) -> dict:
    """The variants of results.csv that --resume may keep: the stamp names this scenario and
    each block still has its recorded row count and checksum. Anything else is run again, with
    a message; a corrupted file is never a traceback."""
    import json

    from robopid.cosim.recorders import read_results_csv

    if not results_path.is_file():
        return {}
    try:
        stamp = json.loads(stamp_path.read_text(encoding="utf-8")) if stamp_path.is_file() else {}
    except (OSError, ValueError):
        stamp = {}
    if not isinstance(stamp, dict) or stamp.get("scenario_sha256") != digest:
        raise ScenarioError([Problem(str(scenario.path), "", f"cannot resume in {out_dir}: its results.csv "
                                     "comes from another version of this scenario (or none); run without "
                                     "--resume")])
    try:
        done = read_results_csv(results_path)
    except (OSError, ValueError, IndexError, StopIteration, UnicodeDecodeError) as exc:
        print(f"robopid run: {results_path} cannot be read ({type(exc).__name__}: {exc}); running every variant "
              "again", file=sys.stderr, flush=True)
        return {}
    recorded = stamp.get("variants", {})
    kept = {}
    for label, results in done.items():
        if recorded.get(label) == _variant_digest(label, results):
            kept[label] = results
        else:
            print(f"robopid run: variant {label!r} in {results_path} does not match the rows and checksum recorded "
                  "when it completed (changed or corrupted): running it again", file=sys.stderr, flush=True)
    return kept


