#!/usr/bin/env python3
"""GR-ConvNet's training loop with its validation step scored by `cfra.Evaluator`, timed beside the
reference's own scoring (scikit-image), on the same maps.

The loop is the shape of GR-ConvNet's `train_network.py`: a few batches of training a epoch, then the
validation step over the test fold: the network's maps, `post_process_output` (Gaussian blur of Q, angle
and width), `detect_grasps` (`peak_local_max`) and `calculate_iou_match` (raster IoU above 0.25 with any
truth, angle within 30 degrees). The network is the PyTorch twin of GR-ConvNet (`cfra.torch.models`), started
from its authors' published Cornell weights (`--weights`, read by `cfra.read_torch` without running the
file's pickle; `--weights none`: a random start) and fine-tuned a few batches an epoch; the reference's
post-processing and metric are the scikit-image restatement of `tests/golden/make_golden.py`. Each epoch
the same maps are scored both ways and the decisions compared image for image.

    python3 examples/python/grconvnet_validation.py [--dataset ../shared/datasets/cornell-80]
        [--weights FILE|none] [--epochs 5] [--batches 4] [--batch 8] [--test-fraction 0.5] [--json]

Reads Cornell through `cfra.datasets` and splits it with `cfra.split` (image-wise, seed 123). Inputs are
prepared as the reference's `CornellDataset` prepares them: a 224 crop centred on the truncated mean of
the rounded truth corners, RGB / 255 minus its mean, depth minus its mean clipped to [-1, 1], channels
depth, R, G, B. Training targets are GR-ConvNet's: Q = 1 on the centre third of each rectangle, cos and sin
of twice its angle, and its opening clipped to [0, 112] / 112. Prints one line an epoch and a summary
(`--json`: one JSON object) with the medians over epochs of the scoring time per image.
"""

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from skimage.draw import polygon

import cfra

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "golden"))
from cfra.torch.models import GrConvNet  # noqa: E402
from make_golden import grasp_corners, reference_decode, reference_iou  # noqa: E402

SIZE = 224


def crop_of(sample):
    """The reference's crop: (top, left) of the 224 window centred on the rounded truths' mean."""
    points = sample.truths.reshape(-1, 2)  # (x, y), rounded under the default protocol
    cy, cx = np.mean(points[:, ::-1], axis=0).astype(int)
    left = max(0, min(cx - SIZE // 2, 640 - SIZE))
    top = max(0, min(cy - SIZE // 2, 480 - SIZE))
    return top, left


def prepare(sample):
    """(input (4, 224, 224) in depth, R, G, B order, truths (M, 4, 2) as (x, y) in the crop)."""
    top, left = crop_of(sample)
    window = (slice(top, top + SIZE), slice(left, left + SIZE))
    rgb = sample.rgb()[window].astype(np.float32) / 255.0
    rgb -= rgb.mean()
    depth = sample.depth()[window].astype(np.float32)
    depth = np.clip(depth - depth.mean(), -1.0, 1.0)
    x = np.concatenate([depth[None], rgb.transpose(2, 0, 1)], 0)
    truths = sample.truths - np.array([left, top], dtype=np.float64)
    return x, truths


def targets(truths):
    """GR-ConvNet's training maps of one crop: Q, cos 2θ, sin 2θ, width (centre third of each rectangle)."""
    q, cos, sin, width = (np.zeros((SIZE, SIZE), np.float32) for _ in range(4))
    for corners in truths:
        centre = corners.mean(axis=0)
        along = corners[1] - corners[0]
        opening, jaw = np.hypot(*along), np.hypot(*(corners[2] - corners[1]))
        angle = (np.arctan2(-along[1], along[0]) + np.pi / 2) % np.pi - np.pi / 2
        rows_cols = grasp_corners(centre[0], centre[1], angle, opening / 3, jaw)
        rr, cc = polygon(rows_cols[:, 0], rows_cols[:, 1], (SIZE, SIZE))
        q[rr, cc] = 1.0
        cos[rr, cc] = np.cos(2 * angle)
        sin[rr, cc] = np.sin(2 * angle)
        width[rr, cc] = np.clip(opening, 0.0, SIZE / 2) / (SIZE / 2)
    return np.stack([q, cos, sin, width])


def reference_decisions(maps, truths):
    """The reference's validation step on numpy maps (B, 4, S, S): one decision an image."""
    out = []
    for m, t in zip(maps, truths):
        peaks = reference_decode(m[0], m[1], m[2], m[3], strict=False, k=1)
        truth_rc = [corners[:, ::-1] for corners in t]  # (row, col), as GraspRectangle holds them
        success = False
        for r, c, angle, width, _ in peaks:
            p = grasp_corners(c, r, angle, width, width / 2)
            success = success or any(reference_iou(p, g) > 0.25 for g in truth_rc)
        out.append(success)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", default=str(REPO.parent / "shared" / "datasets" / "cornell-80"))
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--batches", type=int, default=4, help="training batches an epoch")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--test-fraction", type=float, default=0.5)
    ap.add_argument(
        "--weights",
        default=str(REPO.parent / "shared" / "models" / "grconvnet3-cornell-rgbd-ch16" / "epoch_30_iou_0.97"),
        help="published GR-ConvNet weights (16 channels, RGB-D), or none",
    )
    ap.add_argument("--channels", type=int, default=32, help="channel size of a random start")
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)

    ds = cfra.datasets.Cornell(args.dataset)
    fold = cfra.split(ds, test_fraction=args.test_fraction).folds[0]
    train = [prepare(ds[i]) for i in fold.train]
    test = [prepare(ds[i]) for i in fold.test]
    train_targets = [targets(t) for _, t in train]

    if args.weights == "none":
        net = GrConvNet(input_channels=4, channel_size=args.channels)
    else:
        tensors = cfra.read_torch(args.weights)
        net = GrConvNet(input_channels=4, channel_size=tensors["conv1.weight"].shape[0], dropout=0.1)
        net.load_state_dict({k: torch.from_numpy(v) for k, v in tensors.items()})
    optimiser = torch.optim.Adam(net.parameters(), lr=args.lr)
    evaluator = cfra.Evaluator(protocol="grconvnet")
    epochs = []
    for epoch in range(args.epochs):
        net.train()
        losses = []
        for _ in range(args.batches):
            pick = rng.choice(len(train), size=min(args.batch, len(train)), replace=False)
            x = torch.from_numpy(np.stack([train[i][0] for i in pick]))
            y = torch.from_numpy(np.stack([train_targets[i] for i in pick]))
            loss = F.smooth_l1_loss(net(x), y)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            losses.append(loss.item())

        # The validation step: the network's maps once, then each scorer on the same numpy maps.
        net.eval()
        ref_s = cfra_s = 0.0
        reference, ours = [], []
        evaluator.reset()
        with torch.no_grad():
            for start in range(0, len(test), args.batch):
                chunk = test[start:start + args.batch]
                maps = net(torch.from_numpy(np.stack([x for x, _ in chunk]))).numpy()
                truths = [t for _, t in chunk]
                t0 = time.perf_counter()
                reference += reference_decisions(maps, truths)
                t1 = time.perf_counter()
                evaluator.update_maps(maps[:, 0], maps[:, 1], maps[:, 2], maps[:, 3], truths)
                cfra_s += time.perf_counter() - t1
                ref_s += t1 - t0
        report = evaluator.compute()
        ours = [bool(s) for s in report.success]
        n = len(test)
        row = {
            "epoch": epoch,
            "train_loss": statistics.fmean(losses),
            "images": n,
            "accuracy": report.accuracy,
            "reference_accuracy": sum(reference) / n,
            "decisions_differing": sum(a != b for a, b in zip(reference, ours)),
            "reference_ms_per_image": 1e3 * ref_s / n,
            "cfra_ms_per_image": 1e3 * cfra_s / n,
        }
        epochs.append(row)
        if not args.json:
            print(
                f"epoch {epoch}: loss {row['train_loss']:.4f}, accuracy {row['accuracy']:.3f} "
                f"(reference {row['reference_accuracy']:.3f}, {row['decisions_differing']} decisions differ); "
                f"scoring {row['reference_ms_per_image']:.2f} ms/image scikit-image, "
                f"{row['cfra_ms_per_image']:.3f} ms/image cfra"
            )
    ref_ms = statistics.median(r["reference_ms_per_image"] for r in epochs)
    cfra_ms = statistics.median(r["cfra_ms_per_image"] for r in epochs)
    summary = {
        "dataset": args.dataset,
        "weights": args.weights,
        "epochs": args.epochs,
        "test_images": len(test),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "cfra": cfra.build,
        "reference_ms_per_image_median": ref_ms,
        "cfra_ms_per_image_median": cfra_ms,
        "speedup": ref_ms / cfra_ms if cfra_ms > 0 else None,
        "decisions_differing": sum(r["decisions_differing"] for r in epochs),
        "per_epoch": epochs,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"median over {args.epochs} epochs, {len(test)} test images: scikit-image {ref_ms:.2f} ms/image, "
            f"cfra {cfra_ms:.3f} ms/image ({summary['speedup']:.1f}x); "
            f"{summary['decisions_differing']} decisions differ"
        )
    return 0 if summary["decisions_differing"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
