"""Which package may import which: the "may import" column of docs/architecture.md, checked on
every module of the package (imports inside functions included), so that data keeps flowing one
way (robot description → dynamics → FMUs → master → results) and the table stays true."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "robopid"
ARCHITECTURE = ROOT / "docs" / "architecture.md"
#: Helpers any package may import (docs/architecture.md, "Cross-cutting helpers"), and the
#: package's root (``robopid.__version__``).
CROSS_CUTTING = {"errors", "files", "interrupts", "untrusted", "markdown", ""}
#: Folders that only group packages (their __init__.py imports nothing of the package).
GROUPS = {"fmus", "interop"}


def package_of(module: str) -> str:
    """``robopid.fmus.runtime.plant`` → ``fmus/runtime``; ``robopid.cosim.fmu`` → ``cosim``;
    ``robopid.errors`` → ``errors``; ``robopid`` → ``""``."""
    parts = module.split(".")[1:]
    if not parts or parts[0].startswith("__"):  # robopid.__version__
        return ""
    if parts[0] in ("fmus", "interop") and len(parts) > 1:
        return f"{parts[0]}/{parts[1]}"
    return parts[0]


def allowed_imports() -> dict[str, set[str] | None]:
    """{package: the robopid packages it may import (None: any)} from the table."""
    table: dict[str, set[str] | None] = {}
    for line in ARCHITECTURE.read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 3 or not re.fullmatch(r"`[a-z_/]+/`", cells[0]):
            continue
        package = cells[0].strip("`").rstrip("/")
        if cells[2] == "everything above":
            table[package] = None
            continue
        names = re.sub(r"\([^)]*\)", "", cells[2])  # "cosim (types, `checks`)" → "cosim"
        table[package] = {name.strip().strip("`").rstrip("/") for name in names.split(",") if name.strip()}
    return table


def module_name(path: Path, src: Path = SRC) -> list[str]:
    parts = list(path.relative_to(src.parent).with_suffix("").parts)
    return parts[:-1] if parts[-1] == "__init__" else parts


def robopid_imports(path: Path, src: Path = SRC) -> set[tuple[str, int]]:
    """(imported robopid module, line) of every import statement in ``path`` (a module under ``src``)."""
    name = module_name(path, src)
    package = name if path.name == "__init__.py" else name[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {(alias.name, node.lineno) for alias in node.names if alias.name.split(".")[0] == "robopid"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            if module.split(".")[0] != "robopid":
                continue
            if module == "robopid":  # from robopid import cosim, __version__
                found |= {(f"robopid.{alias.name}", node.lineno) for alias in node.names}
            else:
                found.add((module, node.lineno))
    return found


def test_the_table_names_every_package():
    table = allowed_imports()
    packages = {package_of(".".join(module_name(p))) for p in SRC.rglob("*.py")} - CROSS_CUTTING - GROUPS
    assert packages - set(table) == set(), "packages missing from docs/architecture.md's table"
    assert set(table) - packages == set(), "the table names packages that do not exist"


def test_a_group_imports_nothing():
    for group in GROUPS:
        assert robopid_imports(SRC / group / "__init__.py") == set(), group


@pytest.mark.parametrize("package", sorted(allowed_imports()))
def test_a_package_imports_only_what_the_architecture_allows(package):
    allowed = allowed_imports()[package]
    if allowed is None:
        return
    allowed = allowed | CROSS_CUTTING | {package}
    wrong = []
    for path in sorted(SRC.rglob("*.py")):
        if package_of(".".join(module_name(path))) != package:
            continue
        for module, line in sorted(robopid_imports(path)):
            target = package_of(module)
            if target not in allowed:
                wrong.append(f"{path.relative_to(ROOT)}:{line} imports {module} ({target}/ is not in its 'may import')")
    assert wrong == []


def test_the_check_sees_a_forbidden_import(tmp_path):
    """The checker itself: imports of the master and the runs from dynamics/, one inside a function."""
    fake = tmp_path / "robopid"
    (fake / "dynamics").mkdir(parents=True)
    (fake / "dynamics" / "bad.py").write_text("from . import kernels\ndef f():\n    from ..cosim import master\n"
                                              "    import robopid.runs.jobs\n")
    imports = robopid_imports(fake / "dynamics" / "bad.py", fake)
    assert {m for m, _ in imports} == {"robopid.dynamics", "robopid.cosim", "robopid.runs.jobs"}
    assert {package_of(m) for m, _ in imports} - (allowed_imports()["dynamics"] | CROSS_CUTTING | {"dynamics"}) == {
        "cosim", "runs"}
