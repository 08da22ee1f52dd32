"""cfra.torch's training side: `GraspDataset` against `cfra dataset examples` and `cfra train`, its
DataLoader workers, the twins of `cfra.torch.models` against cfra's networks (`to_torch`, `build`,
`save`)."""

import csv
import json
import multiprocessing
import re

import numpy as np
import pytest

import cfra
from conftest import need_module


@pytest.fixture(scope="module")
def data(cli, tmp_path_factory):
    """A synthetic Cornell set of 12 pictures (RGB and depth) and an image-wise split: 10 train, 2 test."""
    root = tmp_path_factory.mktemp("train")
    data, split = root / "data", root / "split.json"
    cli("synth", "--layout", "cornell", "-o", data, "--images", 12, "--seed", 4)
    cli("split", "--dataset", data, "--mode", "image-wise", "--test-fraction", "0.15", "-o", split)
    return data, split


def test_items_are_the_bytes_of_cfra_dataset_examples(cli, data, tmp_path):
    need_module("torch")
    from cfra.torch import GraspDataset

    root, split = data
    dataset = cfra.datasets.Cornell(root)
    for arch, inp, size, epoch in [("cfra", "rgb", 64, 0), ("grconvnet", "rgbd", 48, 3), ("ggcnn", "depth", 48, 1)]:
        out = tmp_path / f"{arch}.npz"
        cli(
            "dataset", "examples", root, "--split", split, "--arch", arch, "--input", inp,
            "--input-size", size, "--seed", 9, "--epoch", epoch, "--count", 10, "-o", out,
        )
        expected = np.load(out)
        ds = GraspDataset(dataset, split, arch=arch, input=inp, input_size=size, seed=9)
        ds.set_epoch(epoch)
        assert len(ds) == 10
        got_x = np.stack([ds[i]["x"].numpy() for i in range(10)])
        got_t = np.stack([ds[i]["target"].numpy() for i in range(10)])
        assert got_x.dtype == np.float32 and got_x.tobytes() == expected["x"].tobytes(), arch
        assert got_t.tobytes() == expected["target"].tobytes(), arch
        # Another epoch draws another augmentation; without augmentation every epoch is the same.
        ds.set_epoch(epoch + 1)
        assert ds[0]["x"].numpy().tobytes() != got_x[0].tobytes()
    plain = GraspDataset(dataset, split, augment=False, input_size=64)
    plain.set_epoch(5)
    first = plain[0]["x"].numpy().tobytes()
    plain.set_epoch(6)
    assert plain[0]["x"].numpy().tobytes() == first


def _batches(ds, workers, context):
    import torch.utils.data as tud

    from cfra.torch import collate

    loader = tud.DataLoader(
        ds, batch_size=3, sampler=ds.sampler(), collate_fn=collate, num_workers=workers,
        multiprocessing_context=context if workers else None,
    )
    return list(loader)


def test_workers_by_fork_and_spawn_give_the_same_batches_in_train_order(data):
    torch = need_module("torch")
    from cfra.torch import GraspDataset

    root, split = data
    ds = GraspDataset(cfra.datasets.Cornell(root), split, input="rgbd", input_size=48, seed=2)
    ds.set_epoch(1)
    alone = _batches(ds, 0, None)
    assert [b["x"].shape[0] for b in alone] == [3, 3, 3, 1]
    ids = [i for b in alone for i in b["id"]]
    assert ids == [ds.ids[k] for k in ds.order(1)]
    # A batch's truths stay a list, each image's (N, 4, 2) as many as it has.
    assert all(t.ndim == 3 and t.shape[1:] == (4, 2) for b in alone for t in b["truths"])
    for context in ("fork", "spawn"):
        assert context in multiprocessing.get_all_start_methods()
        got = _batches(ds, 2, context)
        for a, b in zip(alone, got):
            assert torch.equal(a["x"], b["x"]) and torch.equal(a["target"], b["target"]), context
            assert a["id"] == b["id"]


def test_to_torch_build_and_save_round_trip_every_network(tmp_path):
    torch = need_module("torch")
    import cfra.torch as ct

    cases = [("cfra", v, "rgb", 32) for v in ("full", "no-cf", "no-fr", "no-ra")]
    cases += [("grconvnet", "full", "rgbd", 32), ("ggcnn", "full", "depth", 48), ("ggcnn2", "full", "rgb", 32)]
    x_rng = np.random.default_rng(0)
    for arch, variant, inp, size in cases:
        network = {
            "arch": arch, "variant": variant, "input": inp,
            "config": dict(ct.models.PRESETS["tiny"], preset="tiny", input_size=size, normalisation="shared-mean"),
        }
        if arch == "grconvnet":
            network.update(channel_size=8, dropout=0.0)
        twin = ct.build(network, seed=5)
        # One training step in PyTorch, so the saved weights are not the initial ones.
        x = torch.from_numpy(x_rng.standard_normal((2, ct.models.CHANNELS[inp], size, size)).astype(np.float32))
        twin.train()
        opt = torch.optim.Adam(twin.parameters(), lr=1e-3)
        twin(x).square().mean().backward()
        opt.step()
        path = tmp_path / f"{arch}-{variant}.safetensors"
        ct.save(twin, path)
        with pytest.raises(cfra.CfraError, match="exists"):
            ct.save(twin, path)
        model = cfra.load_model(path)
        assert model.network["arch"] == arch
        ours = model.maps(x.numpy())
        with torch.no_grad():
            theirs = twin.eval()(x).numpy()
            back = model.to_torch()(x).numpy()
        assert np.abs(ours - theirs).max() < 1e-4, (arch, variant)
        assert np.abs(back - ours).max() < 1e-4, (arch, variant)
    with pytest.raises(ValueError, match="cfra_network"):
        ct.save(torch.nn.Linear(2, 2), tmp_path / "bare.safetensors")
    # Settings are bounded as a sidecar's are: no network of 10^9 channels is built.
    grconvnet = dict(network, arch="grconvnet", input="rgbd", channel_size=10**9, dropout=0.0)
    with pytest.raises(ValueError, match="channel_size is 1000000000"):
        ct.build(grconvnet)


def test_published_weights_come_to_torch(published_grconvnet):
    need_module("torch")
    model = cfra.load_model(published_grconvnet / "epoch_30_iou_0.97")
    twin = model.to_torch()
    x = np.random.default_rng(1).standard_normal((1, 4, 224, 224)).astype(np.float32) * 0.3
    import torch

    with torch.no_grad():
        theirs = twin(torch.from_numpy(x)).numpy()
    assert np.abs(model.maps(x) - theirs).max() < 1e-4


def test_a_twin_trained_on_the_dataset_matches_cfra_train(cli, data, tmp_path):
    """Five steps of GR-ConvNet (dropout off, batch 2) in PyTorch on `GraspDataset`'s batches from
    `build`'s start, against `cfra train` with the same settings: every weight within 1e-4 relative.

    The seed is one whose five steps meet no ReLU input within float32 round-off of zero: where one
    does, it passes its gradient in one implementation and not in the other, Adam turns the difference
    into whole steps, and the weights part by up to 1e-1 (2 of seeds 0-11 met 1e-4; docs/python.md). The
    biases before a batch norm get no gradient in cfra (exactly zero; PyTorch moves them on round-off),
    so they and the running means they feed are left out of the comparison."""
    torch = need_module("torch")
    import torch.nn.functional as F

    import cfra.torch as ct

    root, split = data
    run, seed = tmp_path / "run", 8
    cli(
        "train", "--dataset", root, "--split", split, "-o", run, "--arch", "grconvnet", "--input", "rgbd",
        "--input-size", 48, "--seed", seed, "--batch", 2, "--epochs", 1, "--lr", "1e-4", "--channel-size", 8,
        "--dropout", 0,
    )
    ds = ct.GraspDataset(cfra.datasets.Cornell(root), split, arch="grconvnet", input="rgbd", input_size=48, seed=seed)
    network = dict(ds.network, channel_size=8, dropout=0.0)
    with open(run / "last.json") as f:
        sidecar = json.load(f)
    assert {k: sidecar[k] for k in network} == network
    torch.set_num_threads(1)
    twin = ct.build(network, seed=seed).train()
    start = {k: v.clone().numpy() for k, v in ct.models.state_for_file(twin).items()}
    opt = torch.optim.Adam(twin.parameters(), lr=1e-4)
    ds.set_epoch(0)
    loader = torch.utils.data.DataLoader(ds, batch_size=2, sampler=ds.sampler(), collate_fn=ct.collate)
    losses = []
    for batch in loader:
        out = twin(batch["x"])
        loss = sum(F.smooth_l1_loss(out[:, k], batch["target"][:, k]) for k in range(4))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert len(losses) == 5
    with open(run / "log.csv") as f:
        logged = float(next(csv.DictReader(f))["loss"])
    assert abs(np.mean(losses) - logged) / logged < 1e-5
    trained = cfra.load_model(run / "last.safetensors").weights()
    mine = {k: v.numpy() for k, v in ct.models.state_for_file(twin).items()}
    assert set(mine) == set(trained)
    before_bn = re.compile(r"^(conv[1-5]|res\d\.conv[12])\.bias$")
    for name, value in trained.items():
        if before_bn.search(name):
            assert np.array_equal(value, start[name]), name
        elif not name.endswith("running_mean"):
            rel = np.linalg.norm(mine[name] - value) / np.linalg.norm(value)
            assert rel < 1e-4, (name, rel)


def test_the_networks_and_the_dataset_need_no_torchmetrics():
    need_module("torch")
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['torchmetrics'] = None\n"
        "import cfra.torch as ct\n"
        "assert ct.models.GrConvNet and ct.GraspDataset and ct.collate\n"
        "try:\n    ct.GraspSuccess\nexcept ImportError:\n    print('no metric')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.strip() == "no metric", done.stderr
