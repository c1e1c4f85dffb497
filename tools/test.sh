#!/usr/bin/env bash
# The test suite: installs what is missing into .venv, then runs pytest over tests/, one process per test file
# (tools/run_tests.py), and closes with the totals in one line.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install.sh
. tools/env.sh
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
exec python tools/run_tests.py "$@"
