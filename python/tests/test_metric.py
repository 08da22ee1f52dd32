"""The metric through Python against `cfra eval`: the same predictions give the same decision and best
IoU for every image, under every protocol, whether scored through `Dataset.evaluate` (the CSV route's
framing: Jacquard in the network's frame under the reference protocols) or through `score` and
`Evaluator` with the truths the dataset hands out."""

import numpy as np
import pytest

import cfra
from conftest import read_per_image, read_predictions

FORMATS = ["cornell", "jacquard", "clutter"]


def cli_per_image(cli, tmp_path, dataset, predictions, protocol):
    out = tmp_path / f"per-image-{protocol}.csv"
    report = cli(
        "eval", "--dataset", dataset, "--predictions", predictions, "--protocol", protocol,
        "--per-image", out, "--json", json_out=True,
    )
    return report, read_per_image(out)


def as_rows(report):
    return {i: (bool(s), f"{b:.6f}") for i, s, b in zip(report.ids, report.success, report.best_iou)}


@pytest.mark.parametrize("protocol", cfra.protocols())
@pytest.mark.parametrize("fmt", FORMATS)
def test_dataset_evaluate_decides_as_cfra_eval(cli, repo, tmp_path, fmt, protocol):
    dataset = repo / "fixtures" / fmt
    predictions = repo / "fixtures" / "predictions" / f"{fmt}.csv"
    expected_report, expected = cli_per_image(cli, tmp_path, dataset, predictions, protocol)
    ds = cfra.datasets.open(dataset, format=fmt)
    report = ds.evaluate(read_predictions(predictions), protocol=protocol)
    assert as_rows(report) == expected
    assert (report.correct, report.images) == (expected_report["correct"], expected_report["images"])
    assert report.accuracy == expected_report["accuracy"]
    assert report.sweep == [(p["iou_threshold"], p["accuracy"]) for p in expected_report["sweep"]]


@pytest.mark.parametrize("protocol", cfra.protocols())
def test_score_with_the_datasets_truths_decides_as_cfra_eval(cli, repo, tmp_path, protocol):
    # Cornell is scored in the file's pixels, so the truths a sample hands out are the ones scored.
    dataset = repo / "fixtures" / "cornell"
    predictions = repo / "fixtures" / "predictions" / "cornell.csv"
    _, expected = cli_per_image(cli, tmp_path, dataset, predictions, protocol)
    ds = cfra.datasets.Cornell(dataset, protocol=protocol)
    table = read_predictions(predictions)
    preds = [table.get(s.id, np.zeros((0, 6))) for s in (ds[i] for i in range(len(ds)))]
    truths = [ds[i].truths for i in range(len(ds))]
    report = cfra.score(preds, truths, protocol=protocol, ids=ds.ids)
    assert as_rows(report) == expected

    evaluator = cfra.Evaluator(protocol=protocol)
    for start in range(0, len(ds), 2):
        evaluator.update(preds[start:start + 2], truths[start:start + 2], ids=ds.ids[start:start + 2])
    assert len(evaluator) == len(ds)
    assert as_rows(evaluator.compute()) == expected
    evaluator.reset()
    assert evaluator.compute().images == 0


def square(x, y, side, angle_deg=0.0):
    """A square grasp (x, y, angle, width, height) as a (1, 5) array."""
    return np.array([[x, y, np.deg2rad(angle_deg), side, side]])


def test_thresholds_override_the_protocols():
    truth = cfra.Grasp(100, 100, 0.0, 40, 40).corners()[None]
    shifted = square(110, 100, 40)  # IoU 30/50 = 0.6 on exact areas
    strict = cfra.score([shifted], [truth], protocol="exact", iou_threshold=0.7)
    loose = cfra.score([shifted], [truth], protocol="exact")
    assert (strict.correct, loose.correct) == (0, 1)
    assert loose.best_iou[0] == pytest.approx(0.6)
    turned = square(100, 100, 40, angle_deg=20)
    assert cfra.score([turned], [truth], angle_threshold=10).correct == 0
    assert cfra.score([turned], [truth]).correct == 1
    # rgd's angle test is 10 degrees.
    assert cfra.score([square(100, 100, 40, 10.5)], [truth], protocol="rgd").correct == 0
    assert cfra.score([square(100, 100, 40, 9.5)], [truth], protocol="rgd").correct == 1


def test_top_k_and_quality_order():
    truth = cfra.Grasp(100, 100, 0.0, 40, 20).corners()[None]
    good, bad = [100, 100, 0.0, 40, 20], [300, 300, 0.0, 40, 20]
    # With qualities the best-quality grasp comes first, whatever the row order.
    assert cfra.score([np.array([bad + [0.1], good + [0.9]])], [truth]).correct == 1
    assert cfra.score([np.array([bad + [0.9], good + [0.1]])], [truth]).correct == 0
    assert cfra.score([np.array([bad + [0.9], good + [0.1]])], [truth], top_k=2).correct == 1
    # Grasp objects and corner arrays are read alike.
    as_objects = [cfra.Grasp(*good, quality=0.5)]
    as_corners = cfra.Grasp(*good).corners()[None]
    assert cfra.score([as_objects], [truth]).best_iou[0] == 1.0
    assert cfra.score([as_corners], [truth]).best_iou[0] == 1.0


def test_the_report_is_plain_data():
    truth = cfra.Grasp(50, 50, 0.0, 30, 15).corners()[None]
    report = cfra.score([square(50, 50, 30), np.zeros((0, 5))], [truth, truth])
    d = report.to_dict()
    assert (d["images"], d["correct"], d["accuracy"]) == (2, 1, 0.5)
    assert [row[0] for row in d["per_image"]] == ["0", "1"]
    assert report.success.dtype == np.bool_ and report.best_iou.dtype == np.float64
    assert [t for t, _ in report.sweep] == [0.25, 0.30, 0.35, 0.40]


@pytest.mark.parametrize(
    "prediction, message",
    [
        (np.zeros((2, 3)), "shape"),
        (np.array([[np.nan, 1, 0, 10, 5]]), "not a finite number"),
        (np.array([[1e9, 1, 0, 10, 5]]), "beyond the limit"),
        (np.full((1, 4, 2), 1e12), "beyond the limit"),
    ],
)
def test_bad_predictions_name_the_argument(prediction, message):
    truth = np.zeros((1, 4, 2))
    with pytest.raises(ValueError, match=message) as e:
        cfra.score([prediction], [truth])
    assert "predictions[0]" in str(e.value)


def test_bad_arguments():
    with pytest.raises(ValueError, match="unknown protocol"):
        cfra.score([], [], protocol="nope")
    with pytest.raises(ValueError, match="1 image"):
        cfra.score([np.zeros((0, 5))], [])
    with pytest.raises(ValueError, match="iou_threshold"):
        cfra.Evaluator(iou_threshold=1.5)
    with pytest.raises(TypeError):
        cfra.score("predictions", [])


class GraspRectangle:
    """GR-ConvNet's `GraspRectangle` as far as scoring reads it: `points`, (4, 2) as (row, col)."""

    def __init__(self, points):
        self.points = points


class GraspRectangles:
    """GR-ConvNet's `GraspRectangles`: its rectangles in `grs`."""

    def __init__(self, grs):
        self.grs = grs


def test_corners_as_rows_and_columns_score_as_the_examples_manual_flip(cli, repo, tmp_path):
    # examples/python/grconvnet_validation.py flips cfra's (x, y) truths by hand into GraspRectangle's
    # (row, col): `corners[:, ::-1]`. Given with order="rc", or as GR-ConvNet's own objects, they score
    # as the (x, y) truths do; the same flipped arrays read as (x, y) do not.
    dataset = repo / "fixtures" / "cornell"
    predictions = read_predictions(repo / "fixtures" / "predictions" / "cornell.csv")
    ds = cfra.datasets.Cornell(dataset)
    preds = [predictions.get(s.id, np.zeros((0, 6))) for s in (ds[i] for i in range(len(ds)))]
    truths = [ds[i].truths for i in range(len(ds))]
    flipped = [np.stack([corners[:, ::-1] for corners in t]) for t in truths]
    expected = as_rows(cfra.score(preds, truths, ids=ds.ids))
    assert as_rows(cfra.score(preds, flipped, ids=ds.ids, order="rc")) == expected
    objects = [GraspRectangles([GraspRectangle(c) for c in t]) for t in flipped]
    assert as_rows(cfra.score(preds, objects, ids=ds.ids)) == expected
    lists = [[GraspRectangle(c) for c in t] for t in flipped]
    evaluator = cfra.Evaluator()
    evaluator.update(preds, lists, ids=ds.ids)
    assert as_rows(evaluator.compute()) == expected
    assert as_rows(cfra.score(preds, flipped, ids=ds.ids)) != expected
    with pytest.raises(ValueError, match="order"):
        cfra.score(preds, truths, order="yx")
