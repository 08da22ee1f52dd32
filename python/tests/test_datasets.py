"""The readers and splits through Python against `cfra dataset check` and `cfra split`: the same counts,
the same problems (file and line), the same folds; pictures as the files hold them."""

import json

import numpy as np
import pytest

import cfra
from conftest import REPO, SHARED, need, need_module

FIXTURES = [
    ("fixtures/cornell", "cornell"),
    ("fixtures/jacquard", "jacquard"),
    ("fixtures/clutter", "clutter"),
    ("fixtures/ocid", "ocid"),
    ("fixtures/grasp-anything", "grasp-anything"),
    ("fixtures/vmrd", "vmrd"),
    ("fixtures/graspnet", "graspnet-realsense"),
    ("fixtures/jacquard-v2", "jacquard"),
]
SHARED_SETS = [
    ("datasets/cornell-80", "cornell"),
    ("datasets/cornell-sample", "cornell"),
    ("datasets/jacquard-sample", "jacquard"),
    ("datasets/clutter-sample", "clutter"),
]


def every_dataset():
    for rel, fmt in FIXTURES:
        yield pytest.param(REPO / rel, fmt, id=rel)
    for rel, fmt in SHARED_SETS:
        yield pytest.param(SHARED / rel, fmt, id=rel)


@pytest.mark.parametrize("path, fmt", list(every_dataset()))
def test_counts_and_problems_are_cfra_dataset_checks(cli, path, fmt):
    need(path.is_dir(), f"{path} is missing")
    check = cli("dataset", "check", path, "--json", json_out=True)
    ds = cfra.datasets.open(path)
    assert ds.format == fmt == check["format"]
    assert len(ds) == check["samples"]
    assert ds.rect_counts == (check["positive"], check["negative"])
    assert ds.skipped == check["skipped"]
    checked = {(p["file"], p["line"], p["message"]) for p in check["problems"]}
    for p in ds.problems:
        assert (p.file, p.line, p.message) in checked
        assert str(p).startswith(p.file)
    assert sum(1 for i in range(len(ds)) if len(ds[i].truths) == 0) == check["without_positives"]


def test_the_nan_rectangle_is_skipped_with_its_line():
    ds = cfra.datasets.Cornell(REPO / "fixtures/cornell")
    assert ds.skipped == 1
    (problem,) = [p for p in ds.problems if p.file.endswith("pcd0101cpos.txt")]
    assert problem.line == 9
    assert len(ds["pcd0101"].truths) == 3


def test_truths_follow_the_protocol():
    # Half-pixel corners: the reference protocols round them (half to even), strict keeps them.
    rounded = cfra.datasets.Cornell(REPO / "fixtures/cornell")["pcd0100"]
    exact = cfra.datasets.Cornell(REPO / "fixtures/cornell", protocol="strict")["pcd0100"]
    assert np.array_equal(rounded.truths, np.round(exact.positives))
    assert np.array_equal(exact.truths, exact.positives)
    assert not np.array_equal(rounded.truths, exact.truths)
    assert rounded.truths.shape == (3, 4, 2) and rounded.negatives.shape == (1, 4, 2)


def test_pictures_are_the_files_pixels(cornell80):
    imageio = need_module("imageio.v3")
    tifffile = need_module("tifffile")

    sample = cfra.datasets.Cornell(REPO / "fixtures/cornell")["pcd0100"]
    rgb = sample.rgb()
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    assert np.array_equal(rgb, imageio.imread(sample.rgb_path))
    assert sample.depth().shape == (480, 640)
    # The fixture's depth is LZW, which tifffile reads only with imagecodecs: the genuine d.tiff is not.
    genuine = cfra.datasets.Cornell(cornell80)[0]
    depth = genuine.depth()
    assert depth.dtype == np.float32
    assert np.array_equal(depth, tifffile.imread(genuine.depth_path))
    with pytest.raises(cfra.CfraError, match="pcd0102.*no RGB image"):
        cfra.datasets.Cornell(REPO / "fixtures/cornell")["pcd0102"].rgb()


def test_samples_by_index_and_id():
    ds = cfra.datasets.Jacquard(REPO / "fixtures/jacquard")
    assert ds[-1].id == ds.ids[-1] and ds[ds.ids[0]].id == ds.ids[0]
    assert ds.ids[0] in ds and "nope" not in ds
    with pytest.raises(IndexError):
        ds[len(ds)]
    with pytest.raises(KeyError):
        ds["nope"]
    assert ds[0].object is not None


@pytest.mark.parametrize(
    "path, mode, extra",
    [
        ("fixtures/cornell", "image-wise", {}),
        ("fixtures/cornell", "sequential", {}),
        ("fixtures/jacquard", "object-wise", {}),
        ("fixtures/jacquard", "image-wise", {"seed": 7, "folds": 2, "val_fraction": 0.5}),
        ("fixtures/ocid", "official", {}),
        ("fixtures/vmrd", "official", {}),
        ("fixtures/graspnet", "official", {}),
        ("fixtures/vmrd", "object-wise", {}),
    ],
)
def test_split_gives_the_folds_of_cfra_split(cli, tmp_path, path, mode, extra):
    out = tmp_path / "split.json"
    flags = []
    for key, value in extra.items():
        flags += [f"--{key.replace('_', '-')}", value]
    cli("split", "--dataset", REPO / path, "--mode", mode, "-o", out, *flags)
    ds = cfra.datasets.open(REPO / path)
    made = cfra.split(ds, mode=mode, **extra)
    assert json.loads(made.to_json()) == json.loads(out.read_text())
    written = tmp_path / "from-python.json"
    made.write(written)
    assert json.loads(written.read_text()) == json.loads(out.read_text())
    # GraspNet's official split has three folds (its seen, similar and novel test sets).
    folds = 3 if path == "fixtures/graspnet" and mode == "official" else extra.get("folds", 1)
    assert made.mode == mode and len(made.folds) == folds


def test_the_newer_layouts_have_their_constructors():
    assert cfra.datasets.OCID(REPO / "fixtures/ocid").format == "ocid"
    assert cfra.datasets.VMRD(REPO / "fixtures/vmrd").format == "vmrd"
    ga = cfra.datasets.GraspAnything(REPO / "fixtures/grasp-anything")
    assert ga.format == "grasp-anything" and len(ga) == 3
    assert cfra.datasets.GraspNet(REPO / "fixtures/graspnet").format == "graspnet-realsense"
    assert len(cfra.datasets.GraspNet(REPO / "fixtures/graspnet", camera="kinect")) == 1
    with pytest.raises(ValueError):
        cfra.datasets.GraspNet(REPO / "fixtures/graspnet", camera="zed")
    scored = cfra.datasets.GraspNet(REPO / "fixtures/graspnet", min_score=0.6)
    assert scored.rect_counts == (1, 0)
    assert any(n.startswith("3 rectangles scored below 0.6") for n in scored.notes)
    with pytest.raises(cfra.CfraError, match="no scores"):
        cfra.datasets.open(REPO / "fixtures/cornell", min_score=0.6)
    v2 = cfra.datasets.Jacquard(REPO / "fixtures/jacquard-v2")
    assert len(v2) == 1


def test_split_of_the_shared_cornell_80(cli, cornell80, tmp_path):
    out = tmp_path / "split.json"
    cli("split", "--dataset", cornell80, "--mode", "image-wise", "--folds", 5, "-o", out)
    made = cfra.split(cfra.datasets.Cornell(cornell80), folds=5)
    assert json.loads(made.to_json()) == json.loads(out.read_text())
    assert sum(len(f.test) for f in made.folds) == 5 * len(made.folds[0].test)


def test_errors_are_the_clis(tmp_path):
    with pytest.raises(cfra.CfraError, match="not a folder"):
        cfra.datasets.Cornell(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(cfra.CfraError, match="no dataset found"):
        cfra.datasets.open(tmp_path / "empty")
    with pytest.raises(ValueError, match="unknown format"):
        cfra.datasets.open(tmp_path, format="coco")
    ds = cfra.datasets.Cornell(REPO / "fixtures/cornell")
    with pytest.raises(ValueError, match="unknown split mode"):
        cfra.split(ds, mode="random")
    with pytest.raises(cfra.CfraError, match="folds"):
        cfra.split(ds, folds=0)
