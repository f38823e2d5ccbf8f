"""The output folder of a run of a scenario file or an SSP archive (:class:`RunStore`).

What it holds, and when each file is written:

* ``variants/NNN-<label>.csv``: one variant's rows (``variant, time, ...`` as results.csv), written
  atomically the moment the variant completes: a run never rewrites what it has already written;
* ``.robopid-run.json``, the manifest: the owner file (scenario or SSP archive; key ``scenario_file``)
  and its SHA-256 (``scenario_sha256``), and per completed variant
  its file, row count and the SHA-256 of its rows (what ``--resume`` checks); rewritten atomically
  after each variant;
* ``results.csv``: every completed variant in the owner's order, written once when the run
  ends (also after an interruption or a failure), from the variants in memory;
* ``partial.csv``: the rows of variants that failed or were interrupted, when there are any.

A folder belongs to the file (scenario or SSP archive) that first wrote it: another file's run is
refused unless forced (two runs never overwrite each other's results silently).
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

from robopid.files import file_sha256, foreign_folder, read_manifest, write_text_atomic
from robopid.results import format_block, read_results_csv, write_results_csv
from robopid.scenario.problems import Problem, ScenarioError
from robopid.untrusted import safe_path_component

__all__ = ["RunStore", "MANIFEST_NAME", "VARIANTS_DIR"]

MANIFEST_NAME = ".robopid-run.json"
MANIFEST_FORMAT = "robopid-run/2"
VARIANTS_DIR = "variants"
#: Kept for readers of the first layout (stamp with results.csv blocks only).
STAMP_NAME = MANIFEST_NAME


def variant_digest(label: str, results) -> dict:
    """Row count and SHA-256 of a variant's rows as results.csv writes them."""
    return {"rows": len(results), "sha256": hashlib.sha256(format_block(str(label), results).encode()).hexdigest()}


def _describe(owner: str) -> str:
    """What the owner of a folder is, for messages: "scenario file", "SSP archive" or "file"."""
    suffix = Path(owner).suffix.lower()
    return {".toml": "scenario file", ".ssp": "SSP archive"}.get(suffix, "file")


class RunStore:
    """The output folder ``out_dir`` of one run of ``owner_file`` (see the module docstring).

    Parameters
    ----------
    out_dir : Path
    owner_file : str or Path
        The scenario file or SSP archive whose results the folder holds (identified by its
        resolved path; ``--resume`` checks its SHA-256).
    labels : sequence of str
        The variants' labels in the owner's order (the manifest lists them in that order).
    kind : str
        How messages name the owner ("scenario", "SSP archive").
    """

    def __init__(self, out_dir: Path, owner_file, labels, kind: str = "scenario"):
        self.out_dir = Path(out_dir)
        self.owner_path = str(owner_file)
        self.labels = tuple(str(label) for label in labels)
        self.kind = kind
        self.results_path = self.out_dir / "results.csv"
        self.partial_path = self.out_dir / "partial.csv"
        self.manifest_path = self.out_dir / MANIFEST_NAME
        self.digest = file_sha256(owner_file)
        self.scenario_file = str(Path(owner_file).resolve())
        self._previous = read_manifest(self.manifest_path)
        self._entries: dict = {}

    @classmethod
    def for_scenario(cls, out_dir: Path, scenario) -> "RunStore":
        """The store of a parsed `robopid.scenario.Scenario` (its file, its variants' labels)."""
        return cls(out_dir, scenario.path, [v.label for v in scenario.variants])

    # -- ownership and resume ------------------------------------------------------------------

    def _refuse(self, message: str):
        raise ScenarioError([Problem(self.owner_path, "", message)])

    def check_owner(self, force: bool) -> None:
        """Refuse to write into a folder that holds another file's results (unless ``force``)."""
        if force:
            return
        owner = self._previous.get("scenario_file")
        problem = foreign_folder(self.out_dir, self._previous, owner, self.scenario_file, self.results_path, "results",
                                 _describe(owner or ""), self.kind)
        if problem:
            self._refuse(problem)

    def kept_for_resume(self) -> dict:
        """The completed variants ``--resume`` may keep: the manifest names this owner file's
        current content and each variant's rows still have their count and checksum. Anything
        else runs again, with a message; a corrupted file is never a traceback."""
        manifest = self._previous
        if not manifest and not self.results_path.exists():
            return {}
        if manifest.get("scenario_sha256") != self.digest:
            self._refuse(f"cannot resume in {self.out_dir}: its results come from another version of this "
                         f"{self.kind} (or none); run without --resume")
        kept = {}
        recorded = manifest.get("variants", {})
        old_layout = any("file" not in entry for entry in recorded.values() if isinstance(entry, dict))
        blocks = self._read(self.results_path) if old_layout else {}
        for label, entry in recorded.items():
            if not isinstance(entry, dict):
                continue
            if "file" in entry:
                results = self._read(self.out_dir / entry["file"]).get(label)
            else:
                results = blocks.get(label)
            if results is not None and {k: entry.get(k) for k in ("rows", "sha256")} == variant_digest(label, results):
                kept[label] = results
                self._entries[label] = entry
            else:
                print(f"robopid run: variant {label!r} in {self.out_dir} does not match the rows and checksum "
                      "recorded when it completed (changed or corrupted): running it again", file=sys.stderr,
                      flush=True)
        return kept

    @staticmethod
    def _read(path: Path) -> dict:
        if not path.is_file():
            return {}
        try:
            return read_results_csv(path)
        except (OSError, ValueError, IndexError, StopIteration, UnicodeDecodeError) as exc:
            print(f"robopid run: {path} cannot be read ({type(exc).__name__}: {exc}); running its variants again",
                  file=sys.stderr, flush=True)
            return {}

    def start(self, resume: bool) -> None:
        """Without ``resume``: remove the previous run's variant files and partial rows."""
        if resume:
            return
        for entry in self._previous.get("variants", {}).values():
            if isinstance(entry, dict) and "file" in entry:
                path = self.out_dir / entry["file"]
                if path.parent == self.out_dir / VARIANTS_DIR:
                    path.unlink(missing_ok=True)
        self.partial_path.unlink(missing_ok=True)

    # -- writing -------------------------------------------------------------------------------

    def save_variant(self, index: int, label: str, results) -> None:
        """Write a completed variant's rows (``variants/NNN-label.csv``) and record it in the manifest."""
        folder = self.out_dir / VARIANTS_DIR
        folder.mkdir(exist_ok=True)
        name = f"{index:03d}-{safe_path_component(label, 'variant')}.csv"
        write_results_csv(folder / name, [(label, results)])
        self._entries[label] = {"file": f"{VARIANTS_DIR}/{name}", **variant_digest(label, results)}
        self._write_manifest()

    def _write_manifest(self) -> None:
        order = self.labels
        write_text_atomic(self.manifest_path, json.dumps({
            "format": MANIFEST_FORMAT, "scenario_file": self.scenario_file, "scenario_sha256": self.digest,
            "variants": {label: self._entries[label] for label in order if label in self._entries}}, indent=1) + "\n")

    def write_results(self, ordered) -> Path | None:
        """results.csv from ``[(label, Results)]`` in the owner's order (None: nothing completed)."""
        if not ordered:
            return None
        write_results_csv(self.results_path, ordered)
        return self.results_path

    def write_partial(self, partials: dict) -> Path | None:
        """partial.csv from ``{label: Results}`` (the ones with the first one's columns), or remove it."""
        if not partials:
            self.partial_path.unlink(missing_ok=True)
            return None
        names = next(iter(partials.values())).names
        write_results_csv(self.partial_path, [(label, r) for label, r in partials.items() if r.names == names])
        return self.partial_path
