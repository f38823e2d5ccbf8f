"""What every command shares: the program name, usage errors and the parser that raises them."""

from __future__ import annotations

import argparse

PROG = "robopid"


class UsageError(Exception):
    """A command-line usage error; the message names the offending option."""


class Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors raise UsageError instead of printing usage and exiting."""

    def error(self, message: str):  # noqa: D102 (argparse API)
        raise UsageError(f"{self.prog}: error: {message}")
