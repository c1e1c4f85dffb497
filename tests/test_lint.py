"""
The tree passes ament_flake8 and ament_pep257, as a ROS package's test_flake8.py / test_pep257.py run them.

ament_flake8 runs with setup.cfg's [flake8] section: ament_flake8's own configuration with the project's line
length (120); the checks that run are those of the flake8 plugins installed: pycodestyle and pyflakes (mccabe is
installed but off without a max-complexity; the import-order and quotes plugins a ROS install adds are not in the
requirements, their options in the configuration are unused). ament_pep257 runs its default convention, 'ament'
(pydocstyle's checks less D100-D107, D203, D212 and D404).
"""
from __future__ import annotations

import pytest
from ament_flake8.main import main_with_errors as flake8_main_with_errors
from ament_pep257.main import main as pep257_main

from conftest import ROOT

pytestmark = pytest.mark.core

#: everything that holds Python: the two packages, the tests, the benches, the tools, the launch file, setup.py
PATHS = ["reactor_sim", "reactor_control", "tests", "bench", "tools", "launch", "setup.py"]


def test_flake8(monkeypatch, capsys):
    monkeypatch.chdir(ROOT)  # ament_flake8 skips the folders under the working directory that start with . or _
    rc, errors = flake8_main_with_errors(argv=["--config", str(ROOT / "setup.cfg"), *PATHS])
    checked = capsys.readouterr().out
    assert "files checked" in checked and "* tests/test_lint.py" in checked and "* setup.py" in checked, checked[-2000:]
    assert rc == 0 and not errors, f"{len(errors)} flake8 finding(s):\n" + "\n".join(errors)


def test_pep257(monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    rc = pep257_main(argv=PATHS)
    captured = capsys.readouterr()
    assert "checking tests/test_lint.py" in captured.out and "checking setup.py" in captured.out, captured.out[-2000:]
    assert rc == 0, f"pep257 findings:\n{captured.err}"
