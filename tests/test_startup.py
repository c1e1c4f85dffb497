"""
What each entry point imports, read from sys.modules of a new process (issue 22: commands that start in a blink).

The interface table and the stamps are data: they load no numerics at all. A command loads the heavy modules
of what it does only: `simulate` of a PID experiment no CasADi, Dask, matplotlib or scipy.special, and not
the cascade's or the NMPC's loops; `montecarlo` on this machine no Dask (nor the asyncio and ssl its cluster
probe needs). Times are measured in bench/bench_startup.py, bench/bench_pso.py and bench/bench_montecarlo.py,
never here.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

from conftest import ROOT

pytestmark = pytest.mark.core

#: packages no table may load (numpy and numba are the compiled core's)
NUMERICS = ("numpy", "numba", "llvmlite", "scipy", "casadi", "dask", "distributed", "matplotlib")
#: what a command loads only when it uses it
FEATURES = ("casadi", "dask", "distributed", "matplotlib", "scipy.special", "scipy.stats", "scipy.optimize",
            "reactor_control.loop.cascade_simulation", "reactor_control.loop.nmpc_simulation",
            "reactor_control.laws.nmpc", "reactor_sim.plant.optimal_control")

LOADED = textwrap.dedent("""
    import contextlib, io, json, sys
    {action}
    names = json.loads(sys.argv[1])
    print(json.dumps(sorted(n for n in names if n in sys.modules)))
""")


def loaded(action: str, names) -> list[str]:
    """Return the modules of ``names`` in sys.modules after ``action`` ran in a new Python process."""
    run = subprocess.run([sys.executable, "-c", LOADED.format(action=action), json.dumps(list(names))], cwd=ROOT,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.splitlines()[-1])


@pytest.mark.parametrize("module", ["reactor_control.loop.interface", "reactor_sim.ros.stamps",
                                    "reactor_control.laws.settings", "reactor_sim.plant.plant_constants",
                                    "reactor_control.loop.node_defaults", "reactor_sim.plant.profiles"])
def test_the_tables_load_no_numerics(module):
    assert loaded(f"import {module}", NUMERICS) == []


def test_the_table_still_gives_the_laws_ranges():
    from reactor_control.laws.controllers import gain_errors
    from reactor_control.laws.settings import Gains
    from reactor_control.loop.interface import parameter

    kp, alpha, sigma = (parameter("controller", name) for name in ("kp", "alpha", "sigma"))
    assert (kp.low, kp.high, kp.above, kp.finite) == (0.0, None, False, True)
    assert (alpha.low, alpha.high) == (0.0, 1.0) and (sigma.above, sigma.finite) == (True, False)
    assert kp.problem(-1.0) and gain_errors(Gains(kp=-1.0)) == ["kp must be finite and >= 0, got -1.0"]
    assert alpha.problem(1.5) and gain_errors(Gains(alpha=1.5)) == ["alpha must be in [0, 1], got 1.5"]
    assert sigma.problem(float("inf")) is None and gain_errors(Gains(sigma=float("inf"))) == []


def test_simulate_loads_what_a_pid_run_needs_only():
    action = ("from reactor_sim.tools import cli\n"
              "with contextlib.redirect_stdout(io.StringIO()):\n"
              "    assert cli.main(['simulate', 'config/pid_setpoint.yaml']) == 0")
    assert loaded(action, FEATURES) == []


def test_montecarlo_and_tune_commands_load_no_dask_before_a_cluster_is_asked_for():
    action = ("from reactor_sim.tools import cli\n"
              "import reactor_sim.tools.commands.tune\n"
              "with contextlib.redirect_stdout(io.StringIO()):\n"
              "    assert cli.main(['montecarlo', 'config/realistic_tdof_npid_setpoint.yaml', '--samples', '20',"
              " '--quiet']) == 0")
    assert loaded(action, ("dask", "distributed", "matplotlib", "casadi", "asyncio", "ssl")) == []
