#!/usr/bin/env bash
# Builds the `kirchhoff` Python package (crates/python) into a fresh virtual
# environment and runs its pytest suite, then exports FMUs with the CLI and
# checks them with FMPy (tests/fmu). Needs only the Rust toolchain and
# Python >= 3.11 (with venv); maturin, numpy, pandas and pytest come from PyPI.
#
# KIRCHHOFF_VENV=DIR reuses (or creates) the environment in DIR instead of a
# temporary one; PYTHON=python3.11 picks the interpreter; KIRCHHOFF_PY_PROFILE=dev
# builds with the dev profile (dependencies at opt-level 2), which reuses most
# of what `cargo test --workspace` built instead of a second, release build.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
start=$(date +%s)

python=${PYTHON:-python3}
venv=${KIRCHHOFF_VENV:-}
if [ -z "$venv" ]; then
    venv=$(mktemp -d)/venv
    trap 'rm -rf "$(dirname "$venv")"' EXIT
fi
if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv"
fi
# shellcheck disable=SC1091
. "$venv/bin/activate"
python -m pip install --quiet --disable-pip-version-check --upgrade pip
python -m pip install --quiet --disable-pip-version-check "maturin>=1.9,<2" numpy pandas pytest "fmpy>=0.3.20,<0.4"

# The workspace target directory is shared with `cargo test`, so the Rust
# crates are not rebuilt from scratch.
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$root/target}
case ${KIRCHHOFF_PY_PROFILE:-release} in
    release) profile=(--release) ;;
    dev) profile=() ;;
    *) echo "KIRCHHOFF_PY_PROFILE must be release or dev" >&2; exit 2 ;;
esac
(cd crates/python && maturin develop "${profile[@]}" --locked --quiet)

# The CLI and the FMU runtime for the FMU tests (tests/fmu, checked by FMPy),
# in the profile the Python package was built with.
case ${KIRCHHOFF_PY_PROFILE:-release} in
    release) cargo build --release --locked -p kirchhoff -p kirchhoff-fmu; export KIRCHHOFF_PROFILE=release ;;
    dev) cargo build --locked -p kirchhoff -p kirchhoff-fmu; export KIRCHHOFF_PROFILE=debug ;;
esac

# -p no:cacheprovider keeps the work tree clean.
python -m pytest -p no:cacheprovider -q crates/python/tests tests/fmu
echo "python.sh: $(( $(date +%s) - start )) s"
