"""xacro → URDF text, with ROS's own xacro processor (PyPI ``xacro``) and xacrodoc's package
lookup (PyPI ``xacrodoc``), so no ROS installation is needed.

>>> text = expand_xacro("arm.urdf.xacro", xacro_args={"prefix": "left_"},
...                     package_dirs={"my_description": "/src/my_description"})   # doctest: +SKIP

``$(find NAME)`` and ``package://NAME/`` resolve, in this order, from ``package_dirs``, from a
``package.xml`` named NAME in a folder above the file, and from a ROS installation when there
is one. ``xacro:include`` paths are relative to the including file's folder. Meshes are never
read (dynamics needs none), so ``package://`` mesh paths may point nowhere.

Every failure raises :class:`~robopid.errors.RobotDescriptionError` naming the file and, where
the text at fault can be found in it, the line.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import threading
import warnings
import xml.etree.ElementTree as ElementTree
from pathlib import Path

from ..errors import RobotDescriptionError

__all__ = ["expand_xacro", "is_xacro_file", "parse_xacro_arg", "parse_package_dir", "XACRO_NAMESPACE"]

XACRO_NAMESPACE = "http://www.ros.org/wiki/xacro"
#: xacro keeps its file and macro stacks in module globals: one expansion at a time.
_LOCK = threading.Lock()


def is_xacro_file(path) -> bool:
    """True for ``*.xacro`` files and for files that use xacro elements or ``$(...)``/``${...}``."""
    path = Path(path)
    if path.suffix.lower() == ".xacro":
        return True
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return False
    return XACRO_NAMESPACE in text and ("<xacro:" in text or "${" in text or "$(" in text)


def parse_xacro_arg(text: str) -> tuple[str, str]:
    """``"name:=value"`` (the xacro command line's form) → (name, value)."""
    name, sep, value = str(text).partition(":=")
    if not sep or not name.strip() or not re.fullmatch(r"[A-Za-z_][\w\-./]*", name.strip()):
        raise RobotDescriptionError(f"xacro argument {text!r}: expected NAME:=VALUE, e.g. prefix:=left_")
    return name.strip(), value


def parse_package_dir(text: str) -> tuple[str, Path]:
    """``"NAME=PATH"`` → (package name, folder); the folder must exist."""
    name, sep, folder = str(text).partition("=")
    if not sep or not re.fullmatch(r"[\w\-]+", name.strip()) or not folder.strip():
        raise RobotDescriptionError(f"package folder {text!r}: expected NAME=PATH, e.g. ur_description=./ur_description")
    folder_path = Path(folder.strip()).expanduser()
    if not folder_path.is_dir():
        raise RobotDescriptionError(f"package folder {text!r}: {folder_path} is not a folder")
    return name.strip(), folder_path


def _check_args(where: str, xacro_args) -> dict:
    args = {}
    for name, value in dict(xacro_args or {}).items():
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z_][\w\-./]*", name):
            raise RobotDescriptionError(f"{where}: xacro argument name {name!r} is not a valid name")
        if isinstance(value, bool):
            value = "true" if value else "false"
        if not isinstance(value, (str, int, float)):
            raise RobotDescriptionError(
                f"{where}: xacro argument {name!r} = {value!r}: expected a string or a number")
        args[name] = str(value)
    return args


def _check_package_dirs(where: str, package_dirs) -> dict:
    folders = {}
    for name, folder in dict(package_dirs or {}).items():
        folder = Path(folder).expanduser()
        if not folder.is_dir():
            raise RobotDescriptionError(f"{where}: package {name!r}: folder {folder} does not exist")
        folders[str(name)] = folder.resolve()
    return folders


def _declared_args(files) -> set:
    """Names of the arguments ``files`` (the file and what it included) declare with
    ``<xacro:arg>`` or use as ``$(arg NAME)``."""
    names = set()
    for file in files:
        with contextlib.suppress(OSError, ElementTree.ParseError):
            root = ElementTree.parse(file).getroot()
            for element in root.iter(f"{{{XACRO_NAMESPACE}}}arg"):
                if element.get("name"):
                    names.add(element.get("name"))
            for element in root.iter():
                for value in list(element.attrib.values()) + [element.text or ""]:
                    names.update(re.findall(r"\$\(arg\s+([^\s)]+)\s*\)", value))
    return names


def _locate(message: str, files) -> str:
    """" (line N)"-style location of the text a xacro message is about, in the innermost file
    that contains it; "" when it cannot be found."""
    patterns = []
    match = re.search(r"when evaluating expression '(.+?)'", message)
    if match:
        patterns.append(match.group(1))
    match = re.search(r"[Uu]ndefined substitution argument (\S+)", message)
    if match:
        patterns += [f"$(arg {match.group(1)})", match.group(1)]
    match = re.search(r"Package not found: (\S+)", message)
    if match:
        patterns += [f"$(find {match.group(1)})", f"package://{match.group(1)}"]
    match = re.search(r"[Uu]nknown macro name:? ?(\S+)", message)
    if match:
        patterns.append(f"<{match.group(1)}")
    match = re.search(r"No such file or directory: (\S+)", message)
    if match:
        patterns.append(os.path.basename(match.group(1)))
    patterns += re.findall(r"'([^'\s]{2,})'", message)
    for file in files:
        try:
            text = Path(file).read_text(encoding="utf-8", errors="replace")
        except OSError:
            continue
        # XML comments cannot be at fault: blank them, keeping the line breaks
        lines = re.sub(r"<!--.*?-->", lambda m: re.sub(r"[^\n]", " ", m.group(0)), text, flags=re.S).splitlines()
        for pattern in patterns:
            for number, line in enumerate(lines, start=1):
                if pattern in line:
                    return f"{file}, line {number}"
    return ""


def expand_xacro(path, xacro_args=None, package_dirs=None) -> str:
    """Expand the xacro file ``path`` into URDF XML text.

    Parameters
    ----------
    path : str or os.PathLike
        ``*.urdf.xacro`` (or any file using xacro elements).
    xacro_args : dict, optional
        Values of ``<xacro:arg>`` (``name:=value`` on xacro's command line); every name must
        be declared in the file or what it includes.
    package_dirs : dict, optional
        Package name → folder, for ``$(find NAME)`` and ``package://NAME/``.

    Returns
    -------
    str
        The URDF document. xacro's own warnings become Python warnings naming the file.
    """
    where = os.fspath(path)
    if not os.path.isfile(where):
        raise RobotDescriptionError(f"{where}: xacro file not found")
    args = _check_args(where, xacro_args)
    folders = _check_package_dirs(where, package_dirs)
    import xml.parsers.expat

    import xacro
    from xacrodoc import (
        packages,  # importing xacrodoc points xacro's $(find) at its package finder
    )

    with _LOCK:
        packages.reset()
        packages.update_package_cache({name: str(folder) for name, folder in folders.items()})
        packages.walk_up_from(where)
        messages = io.StringIO()
        try:
            with contextlib.redirect_stderr(messages):
                document = xacro.process_file(where, mappings=args)
        except xml.parsers.expat.ExpatError as exc:
            file = (xacro.filestack or [where])[-1] or where
            raise RobotDescriptionError(
                f"{file}, line {exc.lineno}: malformed XML ({xml.parsers.expat.ErrorString(exc.code)})"
                + ("" if file == where else f" (included from {where})")) from None
        except Exception as exc:  # xacro raises XacroException, NameError, KeyError, ... with a message
            message = " ".join(str(exc).split()) or type(exc).__name__
            stack = [f for f in reversed(xacro.filestack or []) if f]
            for macro in reversed(xacro.macrostack or []):
                with contextlib.suppress(AttributeError, IndexError):
                    stack.insert(0, macro.history[-1][-1])
            location = _locate(message, stack + [where]) or where
            if "Package not found" in message or type(exc).__name__ == "PackageNotFoundError":
                package = message.split(":")[-1].strip()
                message = (f"package {package!r} not found; name its folder with --package-dir "
                           f"{package}=PATH (Python: package_dirs={{{package!r}: PATH}})")
            raise RobotDescriptionError(f"{location}: xacro: {message}") from None
        finally:
            packages.reset()
        included = [where] + list(dict.fromkeys(getattr(xacro, "all_includes", [])))
    for line in messages.getvalue().splitlines():
        line = re.sub(r"\x1b\[[0-9;]*m", "", line).strip()
        if line:
            warnings.warn(f"{where}: xacro: {line}", UserWarning, stacklevel=3)
    unknown = sorted(set(args) - _declared_args(included))
    if unknown:
        declared = sorted(_declared_args(included))
        raise RobotDescriptionError(
            f"{where}: xacro argument(s) {', '.join(repr(u) for u in unknown)} not declared by the file "
            f"(declared: {', '.join(declared) if declared else 'none'})")
    return document.toxml()
