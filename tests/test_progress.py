"""
Progress on stderr (issue 21).

Rate and ETA, off unless stderr is a terminal or REACTOR_SIM_PROGRESS=1 asks, never on stdout (a --json command's stdout
stays pure JSON).
"""
from __future__ import annotations

import io
import json
import os
import re
import subprocess
import sys

import pytest

from conftest import ROOT
from reactor_sim.tools import progress
from reactor_sim.tools.progress import Progress

pytestmark = pytest.mark.core


class Terminal(io.StringIO):
    """A text stream that says it is a terminal (what Progress asks of stderr)."""

    def isatty(self) -> bool:
        return True


def test_off_on_a_pipe_unless_asked_and_on_a_terminal_unless_refused(monkeypatch):
    monkeypatch.delenv(progress.SWITCH, raising=False)
    assert not progress.wanted(io.StringIO()) and progress.wanted(Terminal())
    monkeypatch.setenv(progress.SWITCH, "1")
    assert progress.wanted(io.StringIO())
    monkeypatch.setenv(progress.SWITCH, "0")
    assert not progress.wanted(Terminal())


def test_asked_on_a_pipe_a_line_at_the_start_and_per_tenth_with_rate_and_eta(monkeypatch):
    monkeypatch.setenv(progress.SWITCH, "1")
    stream = io.StringIO()
    with Progress("run x", 200, "samples", stream) as bar:
        for done in range(1, 201):
            bar.update(done)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 11 and lines[0].startswith("run x  1/200 samples  ")      # the first, then each tenth
    assert lines[1].startswith("run x  20/200 samples  ") and "ETA" in lines[1]
    assert re.fullmatch(r"run x  200/200 samples  [0-9.e+]+/s  \([0-9.]+ s\)", lines[-1]), lines[-1]


def test_on_a_terminal_one_line_redrawn_in_place_and_closed_at_the_end(monkeypatch):
    monkeypatch.delenv(progress.SWITCH, raising=False)
    stream = Terminal()
    with Progress("tune", 3, "iterations", stream) as bar:
        for done in (1, 2, 3):
            bar.update(done)
    text = stream.getvalue()
    assert text.startswith("\r\x1b[Ktune  1/3 iterations") and text.endswith("\n") and text.count("\n") == 1


def test_a_json_command_keeps_stdout_pure_json_with_progress_on_stderr():
    pytest.importorskip("tclab", reason="the tclab package is not installed (tools/install.sh installs it)")
    out = subprocess.run([sys.executable, "-m", "reactor_sim.tools.cli", "lab-tune", str(ROOT / "config" /
                          "tclab_step.yaml"), "pso", "--swarm", "4", "--iterations", "3", "--json"],
                         capture_output=True, text=True, timeout=300, env={**os.environ, progress.SWITCH: "1"})
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["method"] == "pso"
    assert [line.split("  ")[1] for line in out.stderr.splitlines()] == ["1/3 iterations", "2/3 iterations",
                                                                         "3/3 iterations"]
