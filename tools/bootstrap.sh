#!/usr/bin/env bash
# Fresh machine to results: install everything into .venv, then run the thesis experiments
# (Tables 5.4/5.5, Figures 5.7/5.8 in out/) through the ROS 2 node graph in lockstep.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install.sh
. tools/env.sh
reactor-sim reproduce --graph --out out "$@"
