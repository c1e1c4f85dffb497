"""Errors the user can fix (a bad file, a missing bag): one line on stderr, exit status 2."""
from __future__ import annotations


class UserError(Exception):
    """An error caused by the user's input: reported in one line, exit status 2."""


def one_line(error) -> str:
    """Return an error message on one line (a YAML parser's message spans several, with caret marks)."""
    return " ".join(line.strip() for line in str(error).splitlines() if line.strip(" ^"))
