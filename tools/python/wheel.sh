#!/usr/bin/env bash
# Builds the `cfra` Python package once as an abi3 wheel (one wheel for CPython 3.9 and later, Linux
# x86_64) into target/wheels with maturin, checks it with abi3audit (only the stable ABI of 3.9 is used)
# and auditwheel (the manylinux tag maturin gave it is the one its symbols allow), and prints the wheel's
# path. Needs the environment of tools/python/venv.sh first on the PATH (maturin, abi3audit, auditwheel).
set -euo pipefail
cd "$(dirname "$0")/../.."
# Earlier wheels of this script's own making go, so that the one printed is this build's.
rm -f target/wheels/cfra-*.whl
python3 -m maturin build --quiet --release --manifest-path python/Cargo.toml --out target/wheels >&2
wheel=$(ls target/wheels/cfra-*-cp39-abi3-manylinux_*_x86_64.whl)
abi3audit --strict "$wheel" >&2
tag=$(basename "$wheel" .whl | sed 's/.*-cp39-abi3-//')
auditwheel show "$wheel" | tr '\n' ' ' | grep -q "consistent with the following platform tag: \"$tag\"" || {
    auditwheel show "$wheel" >&2
    echo "auditwheel does not accept $wheel as $tag" >&2
    exit 1
}
echo "$wheel"
