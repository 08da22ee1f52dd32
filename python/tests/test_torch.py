"""`cfra.torch.GraspSuccess` (a torchmetrics metric): its accuracy from sum states equals `cfra.score`'s
on the same images whether fed grasps or maps; under torch.distributed (gloo, two processes on this
host, four images each) the synced accuracy and per-image decisions equal one process's over all eight;
the `Evaluator`'s state pickles."""

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import cfra
from conftest import need_module
from torch_data import images

HERE = Path(__file__).resolve().parent


def test_grasp_success_equals_score_on_grasps_and_maps():
    torch = need_module("torch")
    need_module("torchmetrics")
    import cfra.torch as ct

    predictions, truths = images()
    expected = cfra.score(predictions, truths)
    assert 0 < expected.accuracy < 1
    metric = ct.GraspSuccess(per_image=True)
    for b in range(0, 8, 3):
        metric.update(predictions[b : b + 3], truths[b : b + 3])
    accuracy = metric.compute()
    assert isinstance(accuracy, torch.Tensor) and accuracy.item() == expected.accuracy
    success, best_iou = metric.per_image()
    assert success.tolist() == list(expected.success)
    np.testing.assert_allclose(best_iou.numpy(), expected.best_iou)
    metric.reset()
    with pytest.warns(UserWarning, match="before the ``update``"):
        assert metric.compute().item() == 0.0

    # From maps: one clear grasp a map, decoded under the metric's protocol.
    q = torch.zeros(2, 64, 64)
    q[:, 30:34, 20:24] = 0.9
    maps = (q, torch.ones_like(q), torch.zeros_like(q), torch.full_like(q, 0.2))
    evaluator = cfra.Evaluator()
    decoded = evaluator.update_maps(*(m.numpy() for m in maps), truths=[t for t in truths[:2]])
    from_maps = ct.GraspSuccess()
    from_maps.update(maps=maps, truths=truths[:2])
    assert from_maps.compute().item() == evaluator.compute().accuracy
    assert len(decoded) == 2
    with pytest.raises(ValueError):
        from_maps.update(predictions[:1], truths[:1], maps=maps)
    with pytest.raises(ValueError):
        ct.GraspSuccess(protocol="nope")


def test_under_ddp_the_accuracy_over_all_processes_is_the_whole_sets(tmp_path):
    need_module("torch")
    need_module("torchmetrics")
    predictions, truths = images()
    expected = cfra.score(predictions, truths)
    init = tmp_path / "init"
    env = dict(os.environ, WORLD_SIZE="2", PYTHONPATH=str(HERE))
    procs = [
        subprocess.Popen(
            [sys.executable, str(HERE / "ddp_worker.py"), str(init), str(tmp_path / f"rank{r}.json")],
            env=dict(env, RANK=str(r)), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        for r in range(2)
    ]
    for p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    for r in range(2):
        got = json.loads((tmp_path / f"rank{r}.json").read_text())
        assert got["accuracy"] == expected.accuracy
        # The gathered decisions: rank 0's images (0, 2, 4, 6), then rank 1's (1, 3, 5, 7).
        order = [0, 2, 4, 6, 1, 3, 5, 7]
        assert got["success"] == [expected.success[i] for i in order]
        np.testing.assert_allclose(got["best_iou"], [expected.best_iou[i] for i in order])


def test_the_evaluators_state_pickles():
    predictions, truths = images()
    evaluator = cfra.Evaluator(protocol="strict", iou_threshold=0.3, top_k=2)
    evaluator.update(predictions[:5], truths[:5])
    again = pickle.loads(pickle.dumps(evaluator))
    assert again.protocol == "strict" and len(again) == 5
    again.update(predictions[5:], truths[5:])
    evaluator.update(predictions[5:], truths[5:])
    a, b = again.compute(), evaluator.compute()
    assert (a.accuracy, a.ids, list(a.success)) == (b.accuracy, b.ids, list(b.success))
    assert a.sweep == b.sweep
