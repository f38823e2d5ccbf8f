"""``robopid fmu-env``: prepare FMUs for another Python installation or another machine.

In a host without Python the status shim starts the interpreter named by a Python record
(:mod:`robopid.fmus.build.python_record`). An FMU carries the record of the Python that built
it; on another machine, or for another Python, :func:`prepare_fmu_python`

An SSP archive (``.ssp``) is prepared as a whole: every FMU inside it.

1. checks the interpreter (CPython 3.10-3.15, 64-bit Linux, a shared libpython, its standard
   library where the record says);
2. checks the FMU's requirements (``resources/requirements.txt``) in it, installing what is
   missing with that interpreter's pip unless told only to check;
3. records the choice: in the FMU (``resources/robopid_python.cfg`` rewritten, the default),
   per user (``~/.config/robopid/fmu-python.cfg``, for every robopid FMU of that user), or in a
   file for ``$ROBOPID_FMU_PYTHON``.
"""

from __future__ import annotations

import inspect
import os
import subprocess
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

from ...errors import RobopidError
from ...files import publish, publish_zip
from ..runtime.slave_base import _version_tuple
from .python_record import (
    RECORD_NAME,
    PythonRecord,
    PythonRecordError,
    describe_python,
    user_record_path,
)

#: Where a record can be written: inside the FMU, per user, or a file of the caller's.
TARGETS = ("fmu", "user", "file")

# Runs in the interpreter being prepared (which need not have robopid): the version comparison
# is the FMUs' own (slave_base._version_tuple), copied in as source.
_CHECK = inspect.getsource(_version_tuple) + r"""
import json, sys
from importlib import metadata
version_tuple = _version_tuple
problems = []
for line in sys.argv[1:]:
    name, _, minimum = line.partition(">=")
    name = name.strip()
    try:
        found = metadata.version(name)
    except metadata.PackageNotFoundError:
        problems.append("%s (>= %s) is not installed" % (name, minimum or "any"))
        continue
    if minimum and version_tuple(found) < version_tuple(minimum):
        problems.append("%s is version %s, need >= %s" % (name, found, minimum))
print(json.dumps(problems))
"""


class FmuEnvError(RobopidError, RuntimeError):
    """An FMU cannot be prepared for a Python (the message names the FMU or the Python)."""


@dataclass(frozen=True)
class PreparedFmu:
    """What :func:`prepare_fmu_python` did: the record, where it went, what it installed."""

    fmu: Path
    record: PythonRecord
    written_to: Path
    installed: tuple


def _fmu_requirements(fmu: Path) -> list:
    from ...untrusted import check_archive

    try:
        with zipfile.ZipFile(fmu) as archive:
            check_archive(fmu, archive, FmuEnvError, what="FMU")  # it is read whole when rewritten
            names = set(archive.namelist())
            if "modelDescription.xml" not in names:
                raise FmuEnvError(f"{fmu}: not an FMU (no modelDescription.xml)")
            if f"resources/{RECORD_NAME}" not in names and "binaries/linux64/pythonfmu-export.so" not in names:
                raise FmuEnvError(f"{fmu}: built without the status shim, so it cannot start Python in a host "
                                  f"without one; rebuild it with 'python build_fmus.py --status-shim on'")
            text = archive.read("resources/requirements.txt").decode("utf-8") \
                if "resources/requirements.txt" in names else ""
    except zipfile.BadZipFile:
        raise FmuEnvError(f"{fmu}: not an FMU (not a ZIP archive)") from None
    except OSError as exc:
        raise FmuEnvError(f"{fmu}: cannot read it: {exc}") from exc
    return [line.strip() for line in text.splitlines() if line.strip() and not line.startswith("#")]


def missing_requirements(executable: str, requirements: list) -> list:
    """Requirements (``name>=version`` lines) the Python ``executable`` lacks, one text each."""
    import json

    if not requirements:
        return []
    proc = subprocess.run([executable, "-I", "-c", _CHECK, *requirements], capture_output=True, text=True,
                          timeout=300, stdin=subprocess.DEVNULL)
    if proc.returncode != 0:
        raise FmuEnvError(f"checking the requirements in {executable} failed: {proc.stderr.strip()[-800:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _install(executable: str, requirements: list) -> None:
    proc = subprocess.run([executable, "-m", "pip", "install", "--quiet", *requirements], capture_output=True,
                          text=True, timeout=1800, stdin=subprocess.DEVNULL)
    if proc.returncode != 0:
        raise FmuEnvError(f"installing {' '.join(requirements)} into {executable} failed (pip exit "
                          f"{proc.returncode}): {(proc.stderr or proc.stdout).strip()[-1500:]}")


def _check_record(record: PythonRecord) -> None:
    """What the shim will check, checked now with clear messages."""
    if record.library is None:
        raise FmuEnvError(f"{record.executable} has no shared libpython (libpython{record.version}.so): the "
                          f"FMUs cannot start it in a host without Python; use a Python built with "
                          f"--enable-shared (most distributions' python3, pyenv with "
                          f"PYTHON_CONFIGURE_OPTS=--enable-shared, conda)")
    landmark = Path(record.home) / "lib" / f"python{record.version}" / "encodings" / "__init__.py"
    if not landmark.is_file():
        raise FmuEnvError(f"{record.executable}: no standard library at its home {record.home} ({landmark} is "
                          f"missing); the shim starts the interpreter from there")


def _rewrite_record(fmu: Path, text: str) -> None:
    """Replace ``resources/robopid_python.cfg`` inside ``fmu`` (atomically, other members kept)."""
    member = f"resources/{RECORD_NAME}"
    with zipfile.ZipFile(fmu) as archive:
        originals = {info.filename: info for info in archive.infolist()}
        entries = [(info.filename, archive.read(info.filename)) for info in archive.infolist()
                   if info.filename != member]
    # the members (the new record too) with the user's file mode; the FMU file keeps its own
    publish_zip(fmu, entries + [(member, text.encode("utf-8"))], originals, mode=fmu.stat().st_mode & 0o777)


def _write_file(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
    with os.fdopen(fd, "w", encoding="utf-8") as handle:
        handle.write(text)
    publish(tmp, path)


def prepare_fmu_python(fmu, python, target: str = "fmu", output=None, install: bool = True,
                       progress=None) -> PreparedFmu:
    """Make ``fmu`` start the Python ``python`` in hosts without Python.

    Parameters:
        fmu: a robopid FMU file (built with the status shim).
        python: the interpreter's executable (a virtualenv's is fine).
        target: "fmu" (rewrite the FMU's own record), "user" (the per-user record, used by every
            robopid FMU of this user) or "file" (write ``output``, for ``$ROBOPID_FMU_PYTHON``).
        output: the record file for ``target="file"``.
        install: install missing requirements with that interpreter's pip (else only check).
        progress: optional callable receiving one line per step.

    Raises :class:`FmuEnvError` (or :class:`PythonRecordError`) naming the FMU or Python at fault.
    """
    say = progress or (lambda line: None)
    fmu = Path(fmu)
    if target not in TARGETS:
        raise FmuEnvError(f"record target {target!r}; expected one of {', '.join(TARGETS)}")
    if target == "file" and output is None:
        raise FmuEnvError("target 'file' needs an output file")
    if not fmu.is_file():
        raise FmuEnvError(f"FMU {str(fmu)!r} does not exist")
    if fmu.suffix.lower() == ".ssp":
        return _prepare_archive(fmu, python, target, output, install, say)
    requirements = _fmu_requirements(fmu)
    try:
        record = describe_python(python)
    except PythonRecordError as exc:
        raise FmuEnvError(str(exc)) from exc
    _check_record(record)
    say(f"Python {record.full_version} at {record.executable} (library {record.library})")
    missing = missing_requirements(record.executable, requirements)
    installed = ()
    if missing and not install:
        raise FmuEnvError(f"{record.executable} lacks what {fmu.name} needs: {'; '.join(missing)}. Install with "
                          f"'{record.executable} -m pip install {' '.join(requirements)}' or drop --check")
    if missing:
        say(f"installing {' '.join(requirements)} ({'; '.join(missing)})")
        _install(record.executable, requirements)
        still = missing_requirements(record.executable, requirements)
        if still:
            raise FmuEnvError(f"after installing, {record.executable} still lacks: {'; '.join(still)}")
        installed = tuple(requirements)
    else:
        say(f"requirements present: {', '.join(requirements) or 'none'}")
    text = record.text(f"written by 'robopid fmu-env' for {fmu.name}")
    if target == "fmu":
        _rewrite_record(fmu, text)
        written = fmu
    elif target == "user":
        written = user_record_path()
        _write_file(written, text)
    else:
        written = Path(output)
        _write_file(written, text)
    say(f"recorded in {written}" + (f" (resources/{RECORD_NAME})" if target == "fmu" else ""))
    return PreparedFmu(fmu, record, written, installed)


def _prepare_archive(ssp: Path, python, target: str, output, install: bool, say) -> PreparedFmu:
    """Every FMU inside an SSP archive (``resources/*.fmu``): records rewritten in place."""
    with tempfile.TemporaryDirectory(prefix="robopid-fmu-env-") as tmp:
        from ...untrusted import check_archive

        try:
            with zipfile.ZipFile(ssp) as archive:
                check_archive(ssp, archive, FmuEnvError, what="SSP archive")
                infos = archive.infolist()
                members = {info.filename: archive.read(info.filename) for info in infos}
        except zipfile.BadZipFile:
            raise FmuEnvError(f"{ssp}: not an SSP archive (not a ZIP file)") from None
        fmus = [name for name in members if name.lower().endswith(".fmu") and "/" in name
                and ".." not in Path(name).parts and not name.startswith("/")]
        if not fmus:
            raise FmuEnvError(f"{ssp}: holds no FMU (resources/*.fmu)")
        done = None
        for name in fmus:
            path = Path(tmp) / Path(name).name
            path.write_bytes(members[name])
            label = f"{ssp}:{name}"
            say(f"{label}")
            try:
                done = prepare_fmu_python(path, python, target=target, output=output, install=install,
                                          progress=lambda line: None if line.startswith("recorded in") else say(line))
            except FmuEnvError as exc:
                raise FmuEnvError(str(exc).replace(str(path), label)) from exc
            members[name] = path.read_bytes()
        if target == "fmu":
            fd, staged = tempfile.mkstemp(suffix=".ssp", dir=ssp.parent)
            os.close(fd)
            try:
                with zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as out:
                    for info in infos:
                        out.writestr(info, members[info.filename])
                os.chmod(staged, ssp.stat().st_mode & 0o777)
                os.replace(staged, ssp)
            except BaseException:
                os.unlink(staged)
                raise
            say(f"recorded in every FMU of {ssp}")
    return PreparedFmu(ssp, done.record, ssp if target == "fmu" else done.written_to, done.installed)
