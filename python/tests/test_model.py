"""The networks through Python against `cfra eval --model` and `cfra predict`: the published GR-ConvNet
weights decide every cornell-80 image as the command line does (and as their authors' code does), a
cfra run trained here predicts the grasps `cfra predict` gives, and `maps` runs a prepared batch."""

import json

import numpy as np
import pytest

import cfra
from conftest import need_module, read_per_image


def weights(folder):
    return folder / "epoch_30_iou_0.97"


def test_published_weights_decide_as_cfra_eval(cli, cornell80, published_grconvnet, tmp_path):
    per_image = tmp_path / "per-image.csv"
    cli("eval", "--model", weights(published_grconvnet), "--dataset", cornell80, "--per-image", per_image)
    expected = read_per_image(per_image)
    model = cfra.load_model(weights(published_grconvnet))
    assert model.info["arch"] == "grconvnet" and model.input == "rgbd" and model.input_size == 224
    report = model.evaluate(cfra.datasets.Cornell(cornell80))
    got = {i: (bool(s), f"{b:.6f}") for i, s, b in zip(report.ids, report.success, report.best_iou)}
    assert got == expected
    # The authors' own evaluation code's decisions (../shared/models/.../reference-decisions.json).
    reference = json.loads((published_grconvnet / "reference-decisions.json").read_text())["per_image"]
    assert {i: v["success"] for i, v in reference.items()} == {i: s for i, (s, _) in got.items()}


def test_predict_gives_the_grasps_of_cfra_predict(cli, cornell80, published_grconvnet):
    sample = cfra.datasets.Cornell(cornell80)[3]
    expected = cli(
        "predict", "--model", weights(published_grconvnet), sample.rgb_path, "--depth", sample.depth_path,
        "--top-k", 3, "--json", json_out=True,
    )
    model = cfra.load_model(weights(published_grconvnet))
    grasps, maps = model.predict(sample.rgb(), sample.depth(), top_k=3)
    got = [dict(zip(["x", "y", "angle", "width", "height", "quality"], row)) for row in grasps.array.tolist()]
    assert got == expected
    assert set(maps) == {"q", "cos", "sin", "width"} and maps["q"].shape == (224, 224)
    # The maps decode to the same grasps (in the view's frame, here the centred window).
    again = cfra.decode(maps["q"], maps["cos"], maps["sin"], maps["width"], top_k=3, protocol="strict")
    left, top = (640 - 224) // 2, (480 - 224) // 2
    assert [(g.x + left, g.y + top) for g in again] == [(g["x"], g["y"]) for g in expected]


def test_a_cfra_run_predicts_as_the_cli(cli, tmp_path):
    data, split, run = tmp_path / "data", tmp_path / "split.json", tmp_path / "run"
    cli("synth", "--layout", "cornell", "-o", data, "--images", 6, "--no-point-clouds")
    cli("split", "--dataset", data, "--mode", "image-wise", "-o", split)
    cli(
        "train", "--dataset", data, "--split", split, "-o", run, "--preset", "tiny", "--input-size", 64,
        "--batch", 2, "--epochs", 1, "--input", "rgb",
    )
    model = cfra.load_model(run)
    assert model.info["arch"] == "cfra" and model.info["checkpoint_epoch"] is not None
    sample = cfra.datasets.Cornell(data)[0]
    expected = cli("predict", "--model", run, sample.rgb_path, "--top-k", 2, "--json", json_out=True)
    grasps, _ = model.predict(sample.rgb(), top_k=2)
    assert [g["x"] for g in expected] == [g.x for g in grasps]
    assert [g["quality"] for g in expected] == [g.quality for g in grasps]
    x = np.zeros((2, 3, 64, 64), np.float32)
    out = model.maps(x)
    assert out.shape == (2, 4, 64, 64) and out.dtype == np.float32
    assert np.array_equal(out[0], out[1])


def test_model_errors(tmp_path, cornell80, published_grconvnet):
    with pytest.raises(cfra.CfraError) as e:
        cfra.load_model(tmp_path / "nothing")
    assert "nothing" in str(e.value)
    model = cfra.load_model(weights(published_grconvnet))
    with pytest.raises(ValueError, match="reads"):
        model.maps(np.zeros((1, 3, 224, 224), np.float32))
    rgb = cfra.datasets.Cornell(cornell80)[0].rgb()
    with pytest.raises(cfra.CfraError, match="no depth image"):
        model.predict(rgb)
    with pytest.raises(ValueError, match="rgb: shape"):
        model.predict(rgb[..., :2], np.zeros((480, 640), np.float32))


def test_read_torch_gives_the_twin_the_published_weights(cornell80, published_grconvnet, repo):
    torch = need_module("torch")
    from cfra.torch.models import GrConvNet

    tensors = cfra.read_torch(weights(published_grconvnet))
    twin = GrConvNet(input_channels=4, channel_size=16).eval()
    missing, unexpected = twin.load_state_dict({k: torch.from_numpy(v) for k, v in tensors.items()}, strict=False)
    assert (missing, unexpected) == ([], [])
    # The same prepared input through the twin (its authors' channel order: depth, R, G, B) and through
    # cfra's network of the same file (the pipeline's: R, G, B, depth).
    x = np.random.default_rng(3).standard_normal((2, 4, 224, 224)).astype(np.float32) * 0.3
    ours = cfra.load_model(weights(published_grconvnet)).maps(x)
    with torch.no_grad():
        theirs = twin(torch.from_numpy(np.concatenate([x[:, 3:4], x[:, :3]], 1))).numpy()
    # cfra's maps are the heads' raw outputs, as GR-ConvNet's are.
    assert np.abs(ours - theirs).max() < 1e-3
