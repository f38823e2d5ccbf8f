"""FMU file checks of robopid.cosim.fmu: each bad file gives one clear error naming it."""

from __future__ import annotations

import zipfile

import fmpy
import pytest

from robopid.cosim import Component, Experiment, FmuFileError, System, simulate
from robopid.cosim.fmu import load_fmu

pytestmark = pytest.mark.fmu


def rewrite(source, target, *, drop=(), replace=None, add=None):
    """Copy the ZIP ``source`` to ``target``, dropping members starting with ``drop``."""
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w") as zout:
        for item in zin.infolist():
            if any(item.filename.startswith(d) for d in drop):
                continue
            data = zin.read(item.filename)
            if replace and item.filename == "modelDescription.xml":
                data = replace(data.decode()).encode()
            zout.writestr(item, data)
        for name, data in (add or {}).items():
            zout.writestr(name, data)
    return target


@pytest.fixture(scope="module")
def integrator(test_fmu_dir):
    return test_fmu_dir / "CosimIntegrator.fmu"


def test_missing_file(tmp_path):
    missing = tmp_path / "Nope.fmu"
    with pytest.raises(FmuFileError, match=r"Nope\.fmu: no such FMU file"):
        load_fmu(missing)


def test_missing_file_through_simulate_names_component(tmp_path):
    with pytest.raises(FmuFileError, match=r"component 'plant': .*Nope\.fmu: no such FMU file"):
        simulate(System([Component("plant", tmp_path / "Nope.fmu")]), Experiment(0.0, 1.0, 0.1))


def test_corrupt_file(tmp_path):
    bad = tmp_path / "Bad.fmu"
    bad.write_bytes(b"this is not a zip archive")
    with pytest.raises(FmuFileError, match=r"Bad\.fmu: not a valid FMU \(corrupt or not a ZIP"):
        load_fmu(bad)


@pytest.mark.parametrize("version", ["1.0", "3.0"])
def test_wrong_fmi_version(tmp_path, integrator, version):
    fmu = rewrite(integrator, tmp_path / f"V{version}.fmu",
                  replace=lambda xml: xml.replace('fmiVersion="2.0"', f'fmiVersion="{version}"'))
    with pytest.raises(FmuFileError, match=rf"V{version}\.fmu: FMI version {version}, expected 2\.0"):
        load_fmu(fmu)


def test_model_exchange_only(tmp_path, integrator):
    def to_me(xml):
        start = xml.index("<CoSimulation")
        end = xml.index("/>", start) + 2
        return xml[:start] + '<ModelExchange modelIdentifier="CosimIntegrator"/>' + xml[end:]

    fmu = rewrite(integrator, tmp_path / "Me.fmu", replace=to_me)
    with pytest.raises(FmuFileError, match=r"Me\.fmu: no Co-Simulation interface \(Model Exchange only\)"):
        load_fmu(fmu)


def test_no_binary_for_this_platform(tmp_path, integrator):
    fmu = rewrite(integrator, tmp_path / "NoBin.fmu", drop=(f"binaries/{fmpy.platform}/",))
    with pytest.raises(FmuFileError, match=rf"NoBin\.fmu: no binary for this platform .*has: win64"):
        load_fmu(fmu)


@pytest.mark.parametrize("member", ["../evil.txt", "resources/../../evil.txt", "/abs/evil.txt", "C:/evil.txt"])
def test_path_traversal_is_refused_before_extracting(tmp_path, integrator, member):
    target = tmp_path / "sub"
    target.mkdir()
    fmu = rewrite(integrator, target / "Evil.fmu", add={member: b"owned"})
    with pytest.raises(FmuFileError, match=r"Evil\.fmu: unsafe member name"):
        load_fmu(fmu)
    assert not (tmp_path / "evil.txt").exists()


def test_extracted_once_and_again_when_the_file_changes(tmp_path, integrator):
    copy = rewrite(integrator, tmp_path / "Copy.fmu")
    first = load_fmu(copy)
    assert load_fmu(copy) is first
    assert (first.unzip_dir / "modelDescription.xml").is_file()
    rewrite(integrator, copy, add={"documentation/readme.txt": b"changed"})
    assert load_fmu(copy) is not first


def test_output_without_dependencies_attribute_depends_on_every_input(tmp_path, test_fmu_dir):
    import re

    def strip(xml):
        return re.sub(r' dependencies="[^"]*" dependenciesKind="[^"]*"', "", xml)

    fmu = rewrite(test_fmu_dir / "CosimGain.fmu", tmp_path / "NoDeps.fmu", replace=strip)
    assert load_fmu(fmu).feedthrough_inputs("y") == ("u", "enable", "count_in")  # FMI 2.0: all inputs

    def empty(xml):
        return re.sub(r' dependencies="[^"]*" dependenciesKind="[^"]*"', ' dependencies=""', xml)

    fmu = rewrite(test_fmu_dir / "CosimGain.fmu", tmp_path / "EmptyDeps.fmu", replace=empty)
    assert load_fmu(fmu).feedthrough_inputs("y") == ()


_CLOSE_CHILD = r"""
import json, sys
from robopid.cosim.fmu import FmuInstance, load_fmu
instance = FmuInstance(load_fmu(sys.argv[1]), "plant", True)
calls = []
terminate = instance.slave.terminate
instance.slave.terminate = lambda: (calls.append("terminate"), terminate())[1]
instance.call("setupExperiment", None, 0.0, 1.0)
instance.call("enterInitializationMode")
if sys.argv[2] == "exit":
    instance.exit_initialization_mode()
instance.close()
print("RESULT=" + json.dumps({"calls": calls, "log": list(instance.log_messages)}))
"""


@pytest.mark.fmu
@pytest.mark.parametrize("exit_first", [False, True], ids=["in initialization mode", "initialized"])
def test_close_terminates_only_an_initialized_instance(neuroarm3_fmus, exit_first):
    """fmi2Terminate is allowed only after initialization: an instance left in initialization
    mode (another component failed first) is freed without it, and gets no refused call.
    (One instance per process: pythonfmu 0.7, see tests/test_fmu_built.py.)"""
    import json

    from child import run_python

    proc = run_python(_CLOSE_CHILD, neuroarm3_fmus["plant"], "exit" if exit_first else "stay", timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads([ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT=")][-1][7:])
    assert result["calls"] == (["terminate"] if exit_first else [])
    assert not any("fmi2Terminate" in line for line in result["log"]), result["log"]
