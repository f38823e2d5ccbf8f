"""Reliability of the master's FMU file handling: every bad FMU file is one line naming it and the fault.

The FMUs here are small ZIP archives with a hand-written modelDescription.xml (no build step);
each case goes through `robopid.cosim.fmu.load_fmu` (what the master calls), and a selection
through ``robopid run`` in a subprocess, which must refuse before anything runs (exit code 2,
no output directory).  Also: no unsafe loading in ``src/robopid`` (no pickle, TOML only).
"""

from __future__ import annotations

import re
import sys
import zipfile
from pathlib import Path

import fmpy
import pytest

from child import run_process

from robopid.cosim import FmuFileError
from robopid.cosim.fmu import check_fmu, load_fmu

SRC = Path(__file__).resolve().parents[1] / "src" / "robopid"
LIB = f"binaries/{fmpy.platform}/M{fmpy.sharedLibraryExtension}"


def description(version="2.0", interface="cs"):
    """A minimal schema-valid modelDescription (one input u, one output y) of the given FMI version."""
    cs = '<CoSimulation modelIdentifier="M"/>' if "cs" in interface else ""
    me = '<ModelExchange modelIdentifier="M"/>' if "me" in interface else ""
    if version == "3.0":
        return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="3.0" modelName="M" '
                f'instantiationToken="{{1}}">{cs.replace("CoSimulation", "CoSimulation")}<ModelVariables>'
                '<Float64 name="y" valueReference="1" causality="output"/></ModelVariables>'
                '<ModelStructure><Output valueReference="1"/></ModelStructure></fmiModelDescription>')
    if version == "1.0":
        return ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="1.0" modelName="M" '
                'modelIdentifier="M" guid="{1}" numberOfContinuousStates="0" numberOfEventIndicators="0">'
                '<ModelVariables><ScalarVariable name="y" valueReference="1" causality="output"><Real/>'
                '</ScalarVariable></ModelVariables><Implementation><CoSimulation_StandAlone>'
                '<Capabilities/></CoSimulation_StandAlone></Implementation></fmiModelDescription>')
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="{version}" modelName="M" '
            f'guid="{{1}}" numberOfEventIndicators="0">{me}{cs}<ModelVariables>'
            '<ScalarVariable name="u" valueReference="1" causality="input" variability="continuous">'
            '<Real start="0"/></ScalarVariable>'
            '<ScalarVariable name="q[1]" valueReference="2" causality="output" variability="continuous"><Real/>'
            '</ScalarVariable></ModelVariables><ModelStructure><Outputs><Unknown index="2"/></Outputs>'
            '</ModelStructure></fmiModelDescription>')


def make_zip(path: Path, members: dict[str, bytes | str]) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return path


def good_members(**extra):
    return {"modelDescription.xml": description(), LIB: b"\x7fELF not really", **extra}


def truncated(path: Path) -> Path:
    make_zip(path, good_members())
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


# (case id, builder(tmp_path) -> path, regex that the one-line message must match after the file name)
CASES = [
    ("missing", lambda d: d / "Missing.fmu", r"no such FMU file"),
    ("directory", lambda d: (d / "Dir.fmu").mkdir() or d / "Dir.fmu", r"not a file"),
    ("not_a_zip", lambda d: (d / "Text.fmu").write_text("hello") and d / "Text.fmu",
     r"not a valid FMU \(corrupt or not a ZIP archive"),
    ("truncated_zip", lambda d: truncated(d / "Half.fmu"), r"not a valid FMU \(corrupt or not a ZIP archive"),
    ("empty_file", lambda d: (d / "Empty.fmu").write_bytes(b"") or d / "Empty.fmu",
     r"not a valid FMU \(corrupt or not a ZIP archive"),
    ("no_model_description", lambda d: make_zip(d / "NoMd.fmu", {LIB: b"x"}), r"no modelDescription\.xml"),
    ("malformed_xml", lambda d: make_zip(d / "BadXml.fmu", {"modelDescription.xml": "<fmiModel", LIB: b"x"}),
     r"modelDescription\.xml is not well-formed XML"),
    ("fmi_1_0", lambda d: make_zip(d / "Fmi1.fmu", {"modelDescription.xml": description("1.0"), LIB: b"x"}),
     r"FMI version 1\.0, expected 2\.0"),
    ("fmi_3_0", lambda d: make_zip(d / "Fmi3.fmu", {"modelDescription.xml": description("3.0"), LIB: b"x"}),
     r"FMI version 3\.0, expected 2\.0"),
    ("model_exchange_only", lambda d: make_zip(d / "Me.fmu", {"modelDescription.xml": description(interface="me"),
                                                              LIB: b"x"}),
     r"no Co-Simulation interface \(Model Exchange only\)"),
    ("no_interface", lambda d: make_zip(d / "NoIf.fmu", {"modelDescription.xml": description(interface=""),
                                                         LIB: b"x"}),
     r"no Co-Simulation interface \(no interface element\)"),
    ("schema_invalid", lambda d: make_zip(d / "Invalid.fmu", {
        "modelDescription.xml": description().replace('valueReference="2"', 'valueReference="two"'), LIB: b"x"}),
     r"invalid modelDescription\.xml"),
    ("win64_only", lambda d: make_zip(d / "Win.fmu", {"modelDescription.xml": description(),
                                                      "binaries/win64/M.dll": b"MZ"}),
     r"no binary for this platform \(binaries/.* missing; has: win64\)"),
    ("darwin64_only", lambda d: make_zip(d / "Mac.fmu", {"modelDescription.xml": description(),
                                                         "binaries/darwin64/M.dylib": b"x"}),
     r"no binary for this platform \(binaries/.* missing; has: darwin64\)"),
    ("no_binaries", lambda d: make_zip(d / "NoBin.fmu", {"modelDescription.xml": description()}),
     r"no binary for this platform \(binaries/.* missing; has: none\)"),
    ("parent_member", lambda d: make_zip(d / "Up.fmu", good_members(**{"../evil.txt": b"owned"})),
     r"unsafe member name '\.\./evil\.txt'"),
    ("nested_parent_member", lambda d: make_zip(d / "Up2.fmu", good_members(**{"resources/../../evil": b"x"})),
     r"unsafe member name 'resources/\.\./\.\./evil'"),
    ("absolute_member", lambda d: make_zip(d / "Abs.fmu", good_members(**{"/tmp/evil.txt": b"owned"})),
     r"unsafe member name '/tmp/evil\.txt'"),
    ("drive_member", lambda d: make_zip(d / "Drive.fmu", good_members(**{"C:/evil.txt": b"owned"})),
     r"unsafe member name 'C:/evil\.txt'"),
    ("backslash_member", lambda d: make_zip(d / "Back.fmu", good_members(**{"..\\evil.txt": b"owned"})),
     r"unsafe member name '\.\.\\\\evil\.txt'"),
]


@pytest.mark.parametrize("case, build, expected", CASES, ids=[c[0] for c in CASES])
def test_bad_fmu_file_is_one_line_naming_file_and_fault(tmp_path, case, build, expected):
    path = build(tmp_path)
    with pytest.raises(FmuFileError) as info:
        load_fmu(path)
    message = str(info.value)
    assert "\n" not in message, message
    assert re.match(re.escape(str(path)) + ": " + expected, message), message
    # check_fmu (used by the scenario layer before any run) gives the same answer
    with pytest.raises(FmuFileError) as again:
        check_fmu(path)
    assert str(again.value) == message
    # nothing was extracted next to the archive or above it
    assert not (tmp_path.parent / "evil.txt").exists() and not (tmp_path / "evil.txt").exists()


def test_the_good_archive_passes_the_file_checks(tmp_path):
    """The reference archive of the cases above is fine (each case breaks one thing only)."""
    md = check_fmu(make_zip(tmp_path / "Good.fmu", good_members()))
    assert md.fmiVersion == "2.0" and md.coSimulation.modelIdentifier == "M"


SCENARIO = """
[components.plant]
fmu = "{fmu}"
[experiment]
stop = 1.0
step = 0.1
"""


@pytest.mark.parametrize("case", ["missing", "not_a_zip", "fmi_1_0", "fmi_3_0", "model_exchange_only",
                                  "win64_only", "darwin64_only", "parent_member", "absolute_member"])
def test_robopid_run_refuses_bad_fmus_before_anything_runs(tmp_path, case):
    _, build, expected = next(c for c in CASES if c[0] == case)
    fmu = build(tmp_path)
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO.format(fmu=fmu.as_posix()))
    out = tmp_path / "out"
    proc = run_process([sys.executable, "-m", "robopid.cli", "run", scenario, "--out", out, "--no-progress"],
                       timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "components.plant.fmu" in proc.stderr
    line = next(ln for ln in proc.stderr.splitlines() if "components.plant.fmu" in ln)
    if case == "missing":  # the scenario layer's own wording, with the build hint
        assert f"FMU file not found: {fmu} (build it with" in line, line
    else:
        assert re.search(re.escape(str(fmu)) + ": " + expected, line), line
    assert not out.exists()  # refused before anything ran


def test_no_pickle_or_code_execution_in_the_package():
    """No module of src/robopid imports pickle/marshal/shelve or evaluates strings as code.

    Variants travel to their child process as JSON (job) and JSON + .npz read with
    allow_pickle=False (result); FMU state is JSON (robopid.fmus.runtime.slave_base); scenarios are TOML.
    The master's exception classes define ``__reduce__`` so that *callers* may pickle them;
    robopid itself never unpickles anything.
    """
    offenders = []
    pattern = re.compile(r"^\s*(import|from)\s+(pickle|cPickle|dill|marshal|shelve|cloudpickle)\b"
                         r"|\b(pickle|marshal)\.loads?\(|\beval\(|\bexec\(|allow_pickle\s*=\s*True|yaml\.load\(",
                         re.M)
    for path in SRC.rglob("*.py"):
        for m in pattern.finditer(path.read_text(encoding="utf-8")):
            offenders.append(f"{path.relative_to(SRC)}: {m.group(0).strip()}")
    assert offenders == []
    assert "tomllib.loads" in (SRC / "scenario" / "parse.py").read_text(encoding="utf-8")
    assert "allow_pickle=False" in (SRC / "runs" / "jobs.py").read_text(encoding="utf-8")
