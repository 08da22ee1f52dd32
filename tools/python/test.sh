#!/usr/bin/env bash
# Builds the `cfra` Python package as the abi3 wheel of tools/python/wheel.sh (checked by abi3audit and
# auditwheel), installs that wheel file (not a source build) into the active environment, then runs its
# pytest suite (python/tests) against the `cfra` binary of target/ (CFRA_BIN names another). Run after
# `cargo build` or `cargo test`, with the environment of tools/python/venv.sh first on the PATH.
set -euo pipefail
cd "$(dirname "$0")/../.."
wheel=$(tools/python/wheel.sh)
python3 -m pip install --quiet --disable-pip-version-check --force-reinstall --no-deps "$wheel"
# From outside the source tree, so `import cfra` is the installed package, not python/cfra.
cd target
python3 -m pytest -q ../python/tests -p no:cacheprovider
