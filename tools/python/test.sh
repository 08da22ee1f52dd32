#!/usr/bin/env bash
# Builds and installs the `cfra` Python package from this checkout (`pip install ./python`: maturin builds a
# release wheel) into the active environment, then runs its pytest suite (python/tests) against the `cfra`
# binary of target/ (CFRA_BIN names another). Run after `cargo build` or `cargo test`, with the
# environment of tools/python/venv.sh first on the PATH.
set -euo pipefail
cd "$(dirname "$0")/../.."
python3 -m pip install --quiet --disable-pip-version-check --force-reinstall --no-deps --no-build-isolation ./python
# From outside the source tree, so `import cfra` is the installed package, not python/cfra.
cd target
python3 -m pytest -q ../python/tests -p no:cacheprovider
