#!/usr/bin/env bash
# Makes (or brings up to date) the project's Python virtual environment at $1 (default target/pyenv) with
# the pinned packages of python/requirements-ci.txt: what the PyTorch-twin tests, the golden and benchmark
# scripts, the pytest suite and the wheel's build use. Idempotent: a second run installs nothing.
set -euo pipefail
cd "$(dirname "$0")/../.."
venv="${1:-target/pyenv}"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r python/requirements-ci.txt
"$venv/bin/python" -c "import numpy, torch, safetensors, skimage, pytest, maturin, onnx, onnxruntime, torchmetrics, abi3audit, auditwheel; print('python environment', '$venv:', 'torch', torch.__version__, 'numpy', numpy.__version__, 'scikit-image', skimage.__version__)"
