"""Grasps in metres through Python against `cfra predict --camera --camera-pose`: `Model.predict` with a
camera gives the command line's metric grasps, `to_metres` takes cameras as paths or dicts, depth as
paths, float metres or integer millimetres, poses as paths or arrays, and refuses what does not fit;
examples/python/onnx_grasps.py, running an exported file in onnxruntime, finds the grasps `cfra predict`
finds."""

import json
import subprocess
import sys

import numpy as np
import pytest

import cfra
from conftest import need_module

POSE = "0 -1 0 0.5\n-1 0 0 0.1\n0 0 -1 0.9\n0 0 0 1\n"


@pytest.fixture(scope="module")
def scene(cli, tmp_path_factory):
    root = tmp_path_factory.mktemp("ocid") / "ocid"
    cli("synth", "--layout", "ocid", "--images", "1", "--seed", "3", "-o", root)
    return root


def test_predict_with_a_camera_gives_the_metres_of_cfra_predict(cli, scene, published_grconvnet, tmp_path):
    pose = tmp_path / "pose.txt"
    pose.write_text(POSE)
    sample = cfra.datasets.open(scene)[0]
    weights = published_grconvnet / "epoch_30_iou_0.97"
    expected = cli(
        "predict", "--model", weights, sample.rgb_path, "--depth", sample.depth_path, "--camera",
        scene / "camera.json", "--camera-pose", pose, "--top-k", 2, "--json", json_out=True,
    )
    model = cfra.load_model(weights)
    grasps, _ = model.predict(
        sample.rgb(), sample.depth(), top_k=2, camera=scene / "camera.json", camera_pose=pose
    )
    assert len(grasps.metres) == len(expected) > 0
    for got, want in zip(grasps.metres, expected):
        np.testing.assert_allclose(got["centre"], want["metres"]["centre"], atol=1e-9)
        np.testing.assert_allclose(got["robot"]["quaternion"], want["metres"]["robot"]["quaternion"], atol=1e-6)
        assert got["opening"] == pytest.approx(want["metres"]["opening"], rel=1e-6)
    assert model.predict(sample.rgb(), sample.depth())[0].metres is None
    with pytest.raises(ValueError, match="depth"):
        model.predict(sample.rgb(), camera=scene / "camera.json")


def test_to_metres_takes_every_form_of_its_arguments():
    camera = {"width": 64, "height": 48, "fx": 60.0, "fy": 61.0, "cx": 31.5, "cy": 23.5}
    grasp = cfra.Grasp(41.5, 23.5, 0.0, 12.0, 6.0)
    metres = np.full((48, 64), 0.5, dtype=np.float32)
    millimetres = np.full((48, 64), 500, dtype=np.uint16)
    a = cfra.to_metres([grasp], metres, camera)[0]
    b = cfra.to_metres(np.array([[41.5, 23.5, 0.0, 12.0, 6.0]]), millimetres, camera)[0]
    assert a == b
    assert a["centre"] == pytest.approx([10 * 0.5 / 60, 0.0, 0.5])
    assert a["opening"] == pytest.approx(12 * 0.5 / 60) and a["jaw"] == pytest.approx(6 * 0.5 / 61)
    turned = cfra.to_metres([grasp], metres, camera, pose=np.array([[float(v) for v in r.split()] for r in POSE.splitlines()]))[0]
    assert turned["robot"]["position"] == pytest.approx([0.5, 0.1 - 10 * 0.5 / 60, 0.4])
    assert cfra.to_metres([grasp], np.zeros((48, 64)), camera) == [None]
    with pytest.raises(ValueError, match="shape"):
        cfra.to_metres([grasp], np.zeros((10, 10)), camera)
    with pytest.raises(cfra.CfraError, match="fx"):
        cfra.to_metres([grasp], metres, dict(camera, fx=-1.0))
    with pytest.raises(ValueError, match="pose"):
        cfra.to_metres([grasp], metres, camera, pose=np.eye(3))
    with pytest.raises(ValueError, match="depth_window"):
        cfra.to_metres([grasp], metres, camera, depth_window=4)


def test_the_onnx_example_gives_the_grasps_of_cfra_predict(cli, repo, scene, published_grconvnet, tmp_path):
    need_module("onnxruntime")
    need_module("onnx")
    weights = published_grconvnet / "epoch_30_iou_0.97"
    exported = tmp_path / "grconvnet.onnx"
    cfra.load_model(weights).export_onnx(exported)
    with pytest.raises(cfra.CfraError, match="exists"):
        cfra.load_model(weights).export_onnx(exported)
    sample = cfra.datasets.open(scene)[0]
    camera = scene / "camera.json"
    expected = cli(
        "predict", "--model", weights, sample.rgb_path, "--depth", sample.depth_path, "--camera", camera,
        "--top-k", 3, "--json", json_out=True,
    )
    done = subprocess.run(
        [sys.executable, str(repo / "examples/python/onnx_grasps.py"), str(exported), str(sample.rgb_path),
         str(sample.depth_path), str(camera), "--top-k", "3", "--json"],
        capture_output=True, text=True,
    )
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout)
    assert len(got) == len(expected) > 0
    for g, e in zip(got, expected):
        assert (g["x"], g["y"]) == (e["x"], e["y"])
        np.testing.assert_allclose(g["metres"]["centre"], e["metres"]["centre"], atol=1e-6)
        assert g["metres"]["opening"] == pytest.approx(e["metres"]["opening"], rel=1e-3)
