"""
The errors a command ends with in one line on stderr.

The user can fix (a bad file, a missing bag: exit status 2), a run of the graph failed (exit status 1; a foreign
publisher in a lockstep loop: 4).
"""
from __future__ import annotations


class UserError(Exception):
    """An error caused by the user's input: reported in one line, exit status 2."""


def one_line(error) -> str:
    """Return an error message on one line (a YAML parser's message spans several, with caret marks)."""
    return " ".join(line.strip() for line in str(error).splitlines() if line.strip(" ^"))


EXIT_FAILED = 1
#: a node outside the run publishes into the lockstep loop (issue 11, case 6)
EXIT_FOREIGN_PUBLISHER = 4


class RunError(Exception):
    """The graph failed: a node died, raised an alarm or never connected (exit 1, the message says which)."""

    exit_code = EXIT_FAILED


class ForeignPublisherError(RunError):
    """Lockstep: a loop topic has a publisher that is not the run's node (exit 4)."""

    exit_code = EXIT_FOREIGN_PUBLISHER
