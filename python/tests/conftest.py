"""Shared fixtures of the Python suite: where the repository, the `cfra` binary and `../shared` are.

The suite compares the module with the command line, so it needs the `cfra` binary: `CFRA_BIN`, else
`target/debug/cfra` or `target/release/cfra` of this checkout (`.ci/run` builds it with `cargo test`
first). The genuine samples in `../shared` are skipped when missing, except under `CI=true`, where a
missing binary or folder fails the test instead (CI always has both).
"""

import json
import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SHARED = REPO.parent / "shared"


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("true", "1")


def need(condition: bool, why: str) -> None:
    """Skips the test when `condition` is false; under CI=true fails it instead."""
    if not condition:
        if in_ci():
            pytest.fail(f"{why}, and CI=true: CI has it, so this is a broken setup")
        pytest.skip(why)


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def cfra_bin() -> Path:
    given = os.environ.get("CFRA_BIN")
    candidates = [Path(given)] if given else [REPO / "target/debug/cfra", REPO / "target/release/cfra"]
    found = [c for c in candidates if c.is_file()]
    need(bool(found), f"no cfra binary at {', '.join(map(str, candidates))} (cargo build)")
    return max(found, key=lambda p: p.stat().st_mtime)


@pytest.fixture(scope="session")
def cli(cfra_bin):
    """Runs the binary; returns its stdout, failing the test with stderr when it fails."""

    def run(*args, json_out=False):
        done = subprocess.run([str(cfra_bin), *map(str, args)], capture_output=True, text=True)
        assert done.returncode == 0, f"cfra {' '.join(map(str, args))}: {done.stderr}"
        return json.loads(done.stdout) if json_out else done.stdout

    return run


def shared_path(relative: str) -> Path:
    path = SHARED / relative
    need(path.exists(), f"{path} is missing (the real samples live beside the repository)")
    return path


@pytest.fixture(scope="session")
def cornell80() -> Path:
    return shared_path("datasets/cornell-80")


@pytest.fixture(scope="session")
def published_grconvnet() -> Path:
    return shared_path("models/grconvnet3-cornell-rgbd-ch16")


def read_per_image(path: Path):
    """`image,success,best_iou` rows (as `cfra eval --per-image` writes them) -> {image: (success, iou)}."""
    rows = {}
    with open(path) as f:
        next(f)
        for line in f:
            image, success, best = line.strip().split(",")
            rows[image] = (success == "true", best)
    return rows


def read_predictions(path: Path):
    """A predictions CSV -> {image: (N, 6) array of x, y, angle, width, height, quality}, file order."""
    import numpy as np

    table = {}
    with open(path) as f:
        header = next(f).strip().split(",")
        cols = [header.index(c) for c in ("x", "y", "angle", "width", "height", "quality")]
        image_col = header.index("image")
        for line in f:
            fields = line.strip().split(",")
            table.setdefault(fields[image_col], []).append([float(fields[c]) for c in cols])
    return {k: np.array(v, dtype=np.float64) for k, v in table.items()}


def need_module(name: str):
    """Imports a Python package the test needs; skips without it, fails under CI=true (CI's virtual
    environment, made by `.ci/run` from python/requirements-ci.txt, has it)."""
    import importlib

    try:
        return importlib.import_module(name)
    except ImportError:
        need(False, f"the Python package {name} is not installed")
