"""Untrusted archives and names (robopid.untrusted, docs/reliability.md "Untrusted input").

Every archive here is crafted in the test from a real FMU or SSP archive of this session:
zip bombs, oversized and over-full archives, symbolic links, components outside the archive,
corrupt members and bad annotations; and names that would become paths.
"""

from __future__ import annotations

import re
import stat
import zipfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robopid.untrusted import ExtractLimits, check_archive, safe_path_component, set_extract_limits

ROOT = Path(__file__).resolve().parents[1]
FIG6 = ROOT / "scenarios" / "paper_fig6.toml"


@pytest.fixture(autouse=True)
def default_limits(monkeypatch):
    """Every test starts from the default limits and leaves them as they were."""
    import robopid.untrusted as untrusted

    monkeypatch.setattr(untrusted, "_process_limits", [])
    for name in ("ROBOPID_MAX_EXTRACT_MB", "ROBOPID_MAX_COMPRESSION_RATIO", "ROBOPID_MAX_ARCHIVE_MEMBERS"):
        monkeypatch.delenv(name, raising=False)


# ----------------------------------------------------------------------------- names


@pytest.mark.parametrize("name, expected", [("../../x", "x"), ("/etc/passwd", "etc_passwd"), ("a/b\\c", "a_b_c"),
                                            ("..", "run"), ("", "run"), ("paper_fig6", "paper_fig6"),
                                            ("+10% mass", "+10%_mass"), (".hidden", "hidden")])
def test_safe_path_component_examples(name, expected):
    assert safe_path_component(name) == expected


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.text(min_size=0, max_size=300))
def test_any_name_becomes_one_safe_folder_name(name):
    out = safe_path_component(name)
    assert out and len(out) <= 100
    assert "/" not in out and "\\" not in out and "\x00" not in out and ".." not in out
    assert not out.startswith(".") and Path(out).name == out and not Path(out).is_absolute()


def test_a_scenario_name_cannot_choose_where_results_go(tmp_path, monkeypatch):
    """``name = "../../x"``: the default output folder is results/<file name>, inside the working folder."""
    import robopid.cli.run as scenario_module

    text = FIG6.read_text()
    text = re.sub(r'(?m)^name = ".*"$', 'name = "../../x"', text, count=1)
    text = text.replace('"../fmus/', f'"{ROOT}/fmus/')
    assert 'name = "../../x"' in text
    (tmp_path / "evil.toml").write_text(text)
    seen = []

    class Report:
        metrics, failures, figures, results_csv, exit_code, unstable = [], {}, [], None, 0, {}
        summary_md = "summary.md"

    monkeypatch.setattr(scenario_module, "run_scenario", lambda sc, out, **kw: seen.append(Path(out)) or Report())
    monkeypatch.chdir(tmp_path)
    from robopid.cli import main

    assert main(["run", "evil.toml"]) == 0
    assert seen == [Path("results") / "evil"]  # named after the scenario file, never after its name


# ----------------------------------------------------------------------------- archive rules


def _rewrite(source: Path, out: Path, extra=(), drop=(), edit=None) -> Path:
    """A copy of the archive ``source`` with members dropped, edited ({name: bytes -> bytes}) and
    ``extra`` (ZipInfo or name, data) added."""
    with zipfile.ZipFile(source) as zin:
        members = [(info, zin.read(info.filename)) for info in zin.infolist() if info.filename not in drop]
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for info, data in members:
            if edit and info.filename in edit:
                data = edit[info.filename](data)
            zout.writestr(info, data)
        for info, data in extra:
            zout.writestr(info, data, compress_type=zipfile.ZIP_DEFLATED)
    return out


class Refused(Exception):
    pass


def _check(path, limits=None):
    with zipfile.ZipFile(path) as archive:
        check_archive(path, archive, Refused, what="FMU", limits=limits)


def test_a_zip_bomb_fmu_is_refused_before_anything_is_extracted(neuroarm3_fmus, tmp_path):
    from robopid.cosim.errors import FmuFileError
    from robopid.cosim.fmu import load_fmu

    bomb = _rewrite(neuroarm3_fmus["plant"], tmp_path / "Bomb.fmu", extra=[("resources/zeros.bin", bytes(64 << 20))])
    assert bomb.stat().st_size < 2 << 20  # 64 MiB of zeros in well under 2 MB
    with pytest.raises(FmuFileError, match=r"Bomb\.fmu: member 'resources/zeros\.bin' of the FMU unpacks from "
                                           r"\d+ bytes to 67108864 \(ratio \d+, limit 200\): refusing a possible zip bomb"):
        load_fmu(bomb)
    # trusted by the user: the limit is raised, the FMU loads
    set_extract_limits(max_ratio=1e6)
    assert load_fmu(bomb).model_identifier == "NeuroArm3Plant"


def test_size_and_member_limits_name_the_file_and_the_limit(neuroarm3_fmus, tmp_path, monkeypatch):
    plant = neuroarm3_fmus["plant"]
    with pytest.raises(Refused, match=r"unpacks to more than 0.25 MiB"):  # a real FMU unpacks to ~0.9 MiB
        _check(plant, ExtractLimits(max_total_bytes=1 << 18))
    with pytest.raises(Refused, match=r"has \d+ members, more than 5"):
        _check(plant, ExtractLimits(max_members=5))
    _check(plant)  # the defaults take a real FMU
    monkeypatch.setenv("ROBOPID_MAX_ARCHIVE_MEMBERS", "5")
    with pytest.raises(Refused, match="more than 5"):
        _check(plant)
    monkeypatch.setenv("ROBOPID_MAX_ARCHIVE_MEMBERS", "many")
    with pytest.raises(ValueError, match="ROBOPID_MAX_ARCHIVE_MEMBERS = 'many'"):
        _check(plant)
    monkeypatch.delenv("ROBOPID_MAX_ARCHIVE_MEMBERS")
    with pytest.raises(ValueError, match="max_ratio = -1"):
        set_extract_limits(max_ratio=-1)


def test_symbolic_link_members_are_refused(neuroarm3_fmus, tmp_path):
    from robopid.cosim.errors import FmuFileError
    from robopid.cosim.fmu import load_fmu

    link = zipfile.ZipInfo("resources/passwd")
    link.external_attr = (stat.S_IFLNK | 0o777) << 16
    fmu = _rewrite(neuroarm3_fmus["plant"], tmp_path / "Link.fmu", extra=[(link, b"/etc/passwd")])
    with pytest.raises(FmuFileError, match=r"member 'resources/passwd' of the FMU is a symbolic link"):
        load_fmu(fmu)


@pytest.mark.parametrize("name", ["../evil.so", "/abs/evil.so", "C:/evil.dll", "a\\..\\evil"])
def test_member_names_outside_the_folder_are_refused(neuroarm3_fmus, tmp_path, name):
    fmu = _rewrite(neuroarm3_fmus["plant"], tmp_path / "Names.fmu", extra=[(zipfile.ZipInfo(name), b"x")])
    with pytest.raises(Refused, match="unsafe member name"):
        _check(fmu)


# ----------------------------------------------------------------------------- SSP archives


@pytest.fixture(scope="module")
def fig6_archive(neuroarm3_fmus, tmp_path_factory):
    from robopid.interop.ssp import export_ssp

    work = tmp_path_factory.mktemp("untrusted_ssp")
    text = FIG6.read_text()
    for kind in ("plant", "controller"):
        text = text.replace(f'"../fmus/NeuroArm3{kind.title()}.fmu"', f'"{neuroarm3_fmus[kind]}"')
    (work / "fig6.toml").write_text(text)
    return export_ssp(work / "fig6.toml", work / "fig6.ssp", variant="nominal")


def _ssd_edit(pattern, replacement, count=1):
    def edit(data: bytes) -> bytes:
        text, n = re.subn(pattern, replacement, data.decode(), count=count)
        assert n, pattern
        return text.encode()

    return {"SystemStructure.ssd": edit}


@pytest.mark.parametrize("source", ["/tmp/elsewhere/plant.fmu", "../plant.fmu", "resources/../../plant.fmu"])
def test_ssp_components_must_come_from_the_archive(fig6_archive, neuroarm3_fmus, tmp_path, source):
    from robopid.interop.ssp import SspError, read_ssp

    archive = _rewrite(fig6_archive, tmp_path / "external.ssp",
                       edit=_ssd_edit(r'source="resources/plant\.fmu"', f'source="{source}"'))
    with pytest.raises(SspError, match=r"component 'plant': source .* lies outside the archive; an FMU carries "
                                       r"native code"):
        read_ssp(archive)


def test_an_external_component_loads_only_when_allowed_and_is_warned(fig6_archive, neuroarm3_fmus, tmp_path):
    from robopid.interop.ssp import read_ssp

    real = str(Path(neuroarm3_fmus["plant"]).resolve())
    archive = _rewrite(fig6_archive, tmp_path / "external.ssp",
                       edit=_ssd_edit(r'source="resources/plant\.fmu"', f'source="{real}"'))
    with pytest.warns(RuntimeWarning, match=f"component 'plant' loads the FMU '{re.escape(real)}' from outside"):
        ssp = read_ssp(archive, allow_external_sources=True)
    assert {c.name for c in ssp.system.components} == {"plant", "controller", "stimuli"}


def test_an_ssp_zip_bomb_is_refused(fig6_archive, tmp_path):
    from robopid.interop.ssp import SspError, read_ssp

    bomb = _rewrite(fig6_archive, tmp_path / "bomb.ssp", extra=[("resources/zeros.bin", bytes(32 << 20))])
    with pytest.raises(SspError, match="refusing a possible zip bomb"):
        read_ssp(bomb)


def _corrupt_member(source: Path, out: Path, member: str) -> Path:
    """Flip a byte inside ``member``'s compressed data (its CRC no longer matches)."""
    data = bytearray(source.read_bytes())
    with zipfile.ZipFile(source) as archive:
        info = archive.getinfo(member)
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    data[start + info.compress_size // 2] ^= 0xFF
    out.write_bytes(bytes(data))
    return out


@pytest.mark.parametrize("case, edit, drop, message", [
    ("recordEvery not a number", (r'recordEvery="2"', 'recordEvery="abc"'), (),
     r"<Experiment recordEvery='abc'>: expected a whole number >= 1"),
    ("stepSize not a number", (r'stepSize="0\.001"', 'stepSize="fast"'), (), r"<Experiment stepSize='fast'>"),
    ("unknown algorithm", (r'algorithm="gauss-seidel"', 'algorithm="telepathy"'), (),
     r"coupling algorithm 'telepathy'; expected one of"),
    ("stopTime infinite", (r'stopTime="5\.0"', 'stopTime="INF"'), (), r"stopTime = inf; expected finite times"),
    ("missing .ssv", (r'(<ssd:System name="root">)',
                      r'\1<ssd:ParameterBindings><ssd:ParameterBinding source="resources/gone.ssv"/></ssd:ParameterBindings>'),
     (), r"resources/gone\.ssv.*a file the SystemStructure\.ssd refers to"),
    ("no SSD", None, ("SystemStructure.ssd",), r"no SystemStructure\.ssd in the archive"),
])
def test_bad_ssp_archives_get_a_message_naming_the_fault(fig6_archive, tmp_path, case, edit, drop, message):
    from robopid.interop.ssp import SspError, read_ssp

    archive = _rewrite(fig6_archive, tmp_path / "bad.ssp", drop=drop, edit=_ssd_edit(*edit) if edit else None)
    with pytest.raises(SspError, match=message):
        read_ssp(archive)


def test_a_corrupt_ssp_member_is_named(fig6_archive, tmp_path):
    from robopid.interop.ssp import SspError, read_ssp

    archive = _corrupt_member(fig6_archive, tmp_path / "crc.ssp", "resources/plant.fmu")
    with pytest.raises(SspError, match=r"member 'resources/plant\.fmu' is corrupt \(bad CRC\)"):
        read_ssp(archive)


def test_an_ssp_name_cannot_choose_where_results_go(fig6_archive, tmp_path, monkeypatch):
    from robopid.interop.ssp import run_ssp

    archive = _rewrite(fig6_archive, tmp_path / "named.ssp",
                       edit=_ssd_edit(r'(<ssd:SystemStructureDescription [^>]*?) name="paper_fig6"',
                                      r'\1 name="../../owned"'))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    written = run_ssp(archive, progress=False)
    assert written.resolve() == (work / "results" / "owned" / "results.csv").resolve()
    assert not (tmp_path / "owned").exists() and not (tmp_path.parent / "owned").exists()


def test_fmu_env_checks_the_archive_before_reading_it(neuroarm3_fmus, tmp_path):
    import sys

    from child import run_process

    bomb = _rewrite(neuroarm3_fmus["plant"], tmp_path / "Bomb.fmu", extra=[("resources/zeros.bin", bytes(64 << 20))])
    proc = run_process([sys.executable, "-m", "robopid.cli", "fmu-env", bomb, "--python", sys.executable, "--check"],
                       timeout=120)
    assert proc.returncode == 2 and "refusing a possible zip bomb" in proc.stderr, proc.stderr
