#!/usr/bin/env bash
# Side-by-side work-precision tables: Kirchhoff's engine (Rust, release) and
# scipy / CasADi IDAS (Python venv under /tmp). Usage: bench/peers/run.sh
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="${PEERS_VENV:-/tmp/kirchhoff-peers-venv}"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --upgrade pip
  "$venv/bin/pip" install --quiet numpy scipy casadi
fi
echo "== Kirchhoff (cargo bench -p kirchhoff-sim --bench peers)"
(cd "$root" && cargo bench -q -p kirchhoff-sim --bench peers 2>/dev/null)
echo "== peers ($("$venv/bin/python" -c 'import scipy, casadi; print("scipy", scipy.__version__, "casadi", casadi.__version__)'))"
"$venv/bin/python" "$here/peers.py"
