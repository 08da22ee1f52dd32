"""The Python examples run: examples/python/grconvnet_validation.py (one short epoch), where
`cfra.Evaluator` decides every test image as the reference's scikit-image validation step does, and
examples/python/train_grconvnet.py, whose saved weights cfra scores as its own metric did."""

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


def test_the_training_example_saves_weights_cfra_scores_alike(repo, cli, tmp_path):
    need_module("torch")
    need_module("torchmetrics")
    data, run = tmp_path / "data", tmp_path / "run"
    cli("synth", "--layout", "cornell", "-o", data, "--images", 40, "--seed", 2)
    command = [
        sys.executable, str(repo / "examples/python/train_grconvnet.py"), "--dataset", str(data), "--out", str(run),
        "--epochs", "5", "--input-size", "96", "--channel-size", "16", "--test-fraction", "0.25", "--json",
    ]
    done = subprocess.run(command, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
    summary = json.loads(done.stdout)
    assert summary["test_images"] == 10 and len(summary["epochs"]) == 5
    assert summary["decisions_differing"] == 0
    assert summary["cfra_eval_accuracy"] == summary["best_test_accuracy"]
    # The command line scores the saved run on the saved split as the script's own check did.
    report = cli("eval", "--model", run, "--dataset", data, "--split", run / "split.json", "--json", json_out=True)
    assert report["images"] == 10 and report["accuracy"] == summary["cfra_eval_accuracy"]
    # A second run into the same folder is refused: it would replace the first one's files.
    again = subprocess.run(command, capture_output=True, text=True)
    assert again.returncode != 0 and "exists" in again.stderr
