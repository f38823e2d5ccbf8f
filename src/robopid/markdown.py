"""Text from users (variant labels, messages) placed safely in Markdown reports.

A label with a newline or a ``|`` must not break a table row or a list item of ``summary.md``.
"""

from __future__ import annotations

__all__ = ["md_cell", "md_code", "md_line"]


def md_line(text) -> str:
    """``text`` on one line: CR and LF shown as ``\\r`` and ``\\n``."""
    return str(text).replace("\r", "\\r").replace("\n", "\\n")


def md_cell(text) -> str:
    """``text`` for a table cell: one line, ``|`` and ``\\`` escaped.

    >>> md_cell("a|b\\nc")
    'a\\\\|b\\\\nc'
    """
    return md_line(str(text).replace("\\", "\\\\")).replace("|", "\\|")


def md_code(text) -> str:
    """``text`` as an inline code span on one line (backticks inside are fenced longer)."""
    text = md_line(text)
    fence = "`"
    while fence in text:
        fence += "`"
    pad = " " if text.startswith("`") or text.endswith("`") else ""
    return f"{fence}{pad}{text}{pad}{fence}"
