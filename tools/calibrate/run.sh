#!/usr/bin/env bash
# Calibration of the heat-pump EV model (see ev_calibrate.py): makes a virtual
# environment with numpy and scipy from PyPI, builds the KPI server and runs the fit.
#   tools/calibrate/run.sh           print the fit
#   tools/calibrate/run.sh --write   replace the generated section of systems/ev_heat_pump/CALIBRATION.md
set -euo pipefail
cd "$(dirname "$0")/../.."
venv=target/calibrate-venv
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet numpy scipy
fi
exec "$venv/bin/python" tools/calibrate/ev_calibrate.py "$@"
