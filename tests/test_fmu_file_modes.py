"""Modes of the FMU files robopid builds, and of their members: the mode any file of the user
gets (0666 less the umask, 0644 for umask 022), not the 0600 of ``mkstemp`` and of
``ZipFile.writestr(name, ...)`` -- which ``unzip`` applies to the files it extracts."""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import zipfile
from pathlib import Path

import pytest

from child import run_python
from toy_fmus import FMUS_SRC

from robopid.files import publish_zip, zip_member

HERE = Path(__file__).resolve().parent
SRC = HERE.parent / "src"


def _process_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _member_modes(fmu) -> dict[str, int]:
    with zipfile.ZipFile(fmu) as archive:
        return {info.filename: info.external_attr >> 16 for info in archive.infolist()}


def _unzip_modes(fmu, into: Path) -> dict[str, int]:
    """Permission bits of the files Info-ZIP's unzip extracts from ``fmu`` (it applies the stored ones)."""
    subprocess.run(["unzip", "-q", str(fmu), "-d", str(into)], check=True)
    return {p.relative_to(into).as_posix(): stat.S_IMODE(p.stat().st_mode) for p in into.rglob("*") if p.is_file()}


@pytest.mark.fmu
def test_session_fmus_have_the_users_file_mode(neuroarm3_fmus, tmp_path):
    expected = 0o666 & ~_process_umask()  # 0o644 for the usual umask 022
    for kind in ("plant", "controller"):
        fmu = neuroarm3_fmus[kind]
        assert stat.S_IMODE(os.stat(fmu).st_mode) == expected, (kind, oct(os.stat(fmu).st_mode))
        modes = _member_modes(fmu)
        assert {"modelDescription.xml", "resources/robot.json", f"binaries/linux64/NeuroArm3{kind.title()}.so"} <= set(modes)
        bad = {name: oct(mode) for name, mode in modes.items() if mode != stat.S_IFREG | expected}
        assert bad == {}, kind
        if shutil.which("unzip"):
            extracted = _unzip_modes(fmu, tmp_path / kind)
            assert extracted and set(extracted.values()) == {expected}, kind


_BUILD_WITH_UMASK = r"""
import json, os, stat, sys, zipfile
sys.path.insert(0, sys.argv[1])
os.umask(0o027)
from robopid.fmus.build.builder import build_fmu, load_model, put_status_shim
out = sys.argv[2]
fmu = build_fmu("controller", load_model("neuroarm3"), "UmaskController", dest_dir=out)
from pythonfmu.builder import FmuBuilder
script, helper = sys.argv[3], sys.argv[4]
gain = FmuBuilder.build_FMU(script, dest=out, project_files=[helper])
raw = {i.filename: i.external_attr >> 16 for i in zipfile.ZipFile(gain).infolist()}
shim = put_status_shim(gain, "CosimGain", "auto")
result = {}
for path in (fmu, gain):
    result[os.path.basename(path)] = {
        "file": stat.S_IMODE(os.stat(path).st_mode),
        "members": {i.filename: i.external_attr >> 16 for i in zipfile.ZipFile(path).infolist()}}
print(json.dumps({"fmus": result, "gain_raw": raw, "shim": shim}))
"""


@pytest.mark.fmu
def test_fmus_built_under_umask_027_are_0640(tmp_path):
    """An FMU built by build_fmu, and a pythonfmu FMU given the status shim (the SSP stimulus FMU's
    path), in a process with umask 027: files and members 0640 (0666 & ~0027)."""
    proc = run_python(_BUILD_WITH_UMASK, SRC, tmp_path, FMUS_SRC / "CosimGain.py", FMUS_SRC / "cosim_test_base.py",
                      timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    built = data["fmus"]["UmaskController.fmu"]
    assert built["file"] == 0o640
    assert {name: oct(m) for name, m in built["members"].items() if m != stat.S_IFREG | 0o640} == {}
    # pythonfmu itself stores modelDescription.xml as 0600; put_status_shim rewrites every member
    assert data["gain_raw"]["modelDescription.xml"] & 0o777 == 0o600
    if not data["shim"]:
        pytest.skip("no C compiler: the status shim is not built, put_status_shim leaves the FMU as pythonfmu wrote it")
    gain = data["fmus"]["CosimGain.fmu"]
    assert gain["file"] == 0o640
    assert {name: oct(m) for name, m in gain["members"].items() if m != stat.S_IFREG | 0o640} == {}
    if shutil.which("unzip"):
        extracted = _unzip_modes(tmp_path / "UmaskController.fmu", tmp_path / "x")
        assert set(extracted.values()) == {0o640}


def test_zip_member_modes_by_hand():
    # file mode 0640 (umask 027): a plain member 0o100640, one that was executable 0o100750 (x where r),
    # a directory 0o040750 with the MS-DOS directory flag; the original's date is kept
    old_exec = zipfile.ZipInfo("bin/tool", date_time=(2020, 1, 2, 3, 4, 6))
    old_exec.external_attr = 0o100700 << 16
    old_private = zipfile.ZipInfo("a.txt", date_time=(2021, 5, 6, 7, 8, 10))
    old_private.external_attr = 0o100600 << 16
    assert zip_member("a.txt", old_private, 0o640).external_attr >> 16 == 0o100640
    assert zip_member("a.txt", old_private, 0o640).date_time == (2021, 5, 6, 7, 8, 10)
    assert zip_member("bin/tool", old_exec, 0o640).external_attr >> 16 == 0o100750
    d = zip_member("bin/", None, 0o644)
    assert d.external_attr >> 16 == 0o040755 and d.external_attr & 0x10
    new = zip_member("new.cfg", None, 0o644)
    assert new.external_attr >> 16 == 0o100644 and new.compress_type == zipfile.ZIP_DEFLATED
    assert new.create_system == 3


def test_publish_zip_writes_members_and_file_with_the_users_mode(tmp_path):
    expected = 0o666 & ~_process_umask()
    src = tmp_path / "in.zip"
    with zipfile.ZipFile(src, "w") as z:
        z.writestr("private.txt", b"p")  # writestr with a bare name: 0600
    with zipfile.ZipFile(src) as z:
        originals = {i.filename: i for i in z.infolist()}
    assert originals["private.txt"].external_attr >> 16 == 0o600
    out = tmp_path / "out.fmu"
    publish_zip(out, [("private.txt", b"p"), ("new.txt", b"n")], originals)
    assert stat.S_IMODE(out.stat().st_mode) == expected
    assert _member_modes(out) == {"private.txt": stat.S_IFREG | expected, "new.txt": stat.S_IFREG | expected}
    with zipfile.ZipFile(out) as z:
        assert z.read("private.txt") == b"p" and z.read("new.txt") == b"n"
    # an explicit mode for the archive file (fmu-env keeps the FMU's own); nothing left beside it
    publish_zip(out, [("x", b"x")], mode=0o600)
    assert stat.S_IMODE(out.stat().st_mode) == 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.zip", "out.fmu"]


@pytest.mark.fmu
def test_fmu_env_record_rewrite_keeps_the_fmu_files_mode_and_fixes_its_members(neuroarm3_fmus, tmp_path):
    from robopid.fmus.build.fmu_env import _rewrite_record

    expected = 0o666 & ~_process_umask()
    copy = tmp_path / "NeuroArm3Plant.fmu"
    shutil.copyfile(neuroarm3_fmus["plant"], copy)
    os.chmod(copy, 0o600)  # the user made it private: fmu-env keeps that
    before = _member_modes(copy)
    _rewrite_record(copy, "executable = /usr/bin/python3\n")
    assert stat.S_IMODE(copy.stat().st_mode) == 0o600
    after = _member_modes(copy)
    assert set(after) == set(before)
    assert set(after.values()) == {stat.S_IFREG | expected}
    with zipfile.ZipFile(copy) as archive:
        assert archive.read("resources/robopid_python.cfg") == b"executable = /usr/bin/python3\n"
