"""examples/python/grconvnet_validation.py runs (one short epoch) and `cfra.Evaluator` decides every test
image as the reference's scikit-image validation step does."""

import json
import subprocess
import sys

from conftest import need_module


def test_the_validation_example_agrees_with_the_reference(repo, cornell80, published_grconvnet):
    need_module("torch")
    need_module("skimage")
    done = subprocess.run(
        [
            sys.executable, str(repo / "examples/python/grconvnet_validation.py"), "--dataset", str(cornell80),
            "--weights", str(published_grconvnet / "epoch_30_iou_0.97"), "--epochs", "1", "--batches", "1",
            "--test-fraction", "0.2", "--json",
        ],
        capture_output=True, text=True,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    summary = json.loads(done.stdout)
    assert summary["test_images"] == 16
    assert summary["decisions_differing"] == 0
    # The published weights find grasps on these pictures, so the reference computed IoUs too.
    assert summary["per_epoch"][0]["reference_accuracy"] > 0.5
