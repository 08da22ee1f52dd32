"""Samples a second into a PyTorch training loop: `cfra.torch.GraspDataset` against the GR-ConvNet authors'
`CornellDataset` pipeline, on the same Cornell pictures with the same augmentation, through a
`torch.utils.data.DataLoader` (batch 8, shuffled) with one worker and with two.

The reference pipeline is restated step by step with the libraries its code uses (skumra/robotic-grasping
@ 183c6f6, `utils/data/cornell_data.py`, `utils/dataset_processing/image.py` and `grasp.py`): the RGB PNG
and depth TIFF read by imageio; a quarter turn drawn from {0, 90, 180, 270} degrees and a zoom from
U(0.5, 1); each picture rotated about the labels' centre by `skimage.transform.rotate` (mode symmetric),
cropped to 224 x 224 about it, zoomed (the centre cut out and resized back by
`skimage.transform.resize`), normalised (RGB / 255 minus its mean, depth minus its mean clipped to
[-1, 1]); the rectangles rotated, offset and zoomed alike; the targets drawn by `skimage.draw.polygon`
on the centre third of each rectangle, then cos 2θ, sin 2θ and the width over 112. Each step's share is
timed in one process; the loaders are timed end to end (the median of 3 passes after a warm-up pass).
cfra's side is `GraspDataset(arch="grconvnet", input="rgbd")`, the same RGB-D input, view and targets
as `cfra train --arch grconvnet --input rgbd`.

  python3 tools/bench/loader_speed.py [--dataset ../shared/datasets/cornell-80] [--passes 3] [--json]

Needs the installed cfra package, torch, numpy, imageio and scikit-image (the environment of
tools/python/venv.sh). tools/bench/report.py --loader-only puts the table in docs/performance.md.
"""

import argparse
import json
import os
import random
import statistics
import sys
import time
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import torch
import torch.utils.data
from skimage.draw import polygon
from skimage.transform import resize, rotate

import cfra
from cfra.torch import GraspDataset, collate

ROOT = Path(__file__).resolve().parents[2]
SIZE = 224
STEPS = ("read PNG", "read TIFF", "labels", "rotate", "crop", "zoom", "normalise", "targets")


def cornell_rects(path):
    """A `pcdXXXXcpos.txt` as (N, 4, 2) integer (row, col) corners, as the reference reads them; a
    rectangle with a NaN corner is left out (the reference's reader raises on it)."""
    points = []
    for line in open(path):
        parts = line.split()
        if len(parts) == 2:
            points.append([float(parts[1]), float(parts[0])])
    n = len(points) // 4
    rects = np.array(points[: 4 * n], dtype=np.float64).reshape(n, 4, 2)
    rects = rects[np.isfinite(rects).all(axis=(1, 2))]
    return np.round(rects)


def rotate_points(points, angle, center):
    """Points (row, col) rotated by `angle` about `center`, truncated to integers as the reference casts them."""
    c, s = np.cos(-angle), np.sin(-angle)
    r = np.array([[c, -s], [s, c]])
    return (np.dot(r, (points - center).reshape(-1, 2).T).T.reshape(points.shape) + center).astype(int)


def zoom_points(points, factor, center):
    t = np.array([[1 / factor, 0], [0, 1 / factor]])
    return (np.dot(t, (points - center).reshape(-1, 2).T).T.reshape(points.shape) + center).astype(int)


def zoom_image(img, factor):
    sr = int(img.shape[0] * (1 - factor)) // 2
    sc = int(img.shape[1] * (1 - factor)) // 2
    cut = img[sr : img.shape[0] - sr, sc : img.shape[1] - sc].copy()
    return resize(cut, img.shape, mode="symmetric", preserve_range=True).astype(img.dtype)


def draw_targets(rects):
    """Q, angle and width maps from (row, col) rectangles: the centre third of each filled."""
    pos = np.zeros((SIZE, SIZE))
    ang = np.zeros((SIZE, SIZE))
    width = np.zeros((SIZE, SIZE))
    for p in rects:
        dx, dy = p[1, 1] - p[0, 1], p[1, 0] - p[0, 0]
        angle = (np.arctan2(-dy, dx) + np.pi / 2) % np.pi - np.pi / 2
        length = np.hypot(dx, dy)
        jaw = np.hypot(p[2, 1] - p[1, 1], p[2, 0] - p[1, 0])
        centre = p.mean(axis=0).astype(int)
        # The compact rectangle: a third of the opening along the grasp axis, the whole jaw across it.
        ax, ay = np.cos(angle), np.sin(angle)
        along = np.array([-ay, ax]) * length / 6
        across = np.array([ax, ay]) * jaw / 2
        corners = np.array([centre + along - across, centre - along - across, centre - along + across, centre + along + across])
        rr, cc = polygon(corners[:, 0], corners[:, 1], (SIZE, SIZE))
        pos[rr, cc] = 1.0
        ang[rr, cc] = angle
        width[rr, cc] = length
    return pos, ang, width


class ReferenceCornell(torch.utils.data.Dataset):
    """The reference's `CornellDataset(output_size=224, include_depth=True, include_rgb=True,
    random_rotate=True, random_zoom=True)` restated; `timings` adds each step's seconds when given."""

    def __init__(self, samples, timings=None):
        self.samples = samples
        self.timings = timings

    def __len__(self):
        return len(self.samples)

    def _timed(self, step, start):
        now = time.perf_counter()
        if self.timings is not None:
            self.timings[step] = self.timings.get(step, 0.0) + now - start
        return now

    def __getitem__(self, idx):
        cpos, rgb_path, depth_path = self.samples[idx]
        rot = random.choice([0, np.pi / 2, np.pi, 3 * np.pi / 2])
        zoom = np.random.uniform(0.5, 1.0)
        t = time.perf_counter()
        rects = cornell_rects(cpos)
        center = rects.reshape(-1, 2).mean(axis=0).astype(int)
        left = max(0, min(center[1] - SIZE // 2, 640 - SIZE))
        top = max(0, min(center[0] - SIZE // 2, 480 - SIZE))
        t = self._timed("labels", t)
        depth = imageio.imread(depth_path)
        t = self._timed("read TIFF", t)
        rgb = imageio.imread(rgb_path)
        t = self._timed("read PNG", t)
        pivot = (center[1], center[0])
        depth = rotate(depth, rot / np.pi * 180, center=pivot, mode="symmetric", preserve_range=True).astype(depth.dtype)
        rgb = rotate(rgb, rot / np.pi * 180, center=pivot, mode="symmetric", preserve_range=True).astype(rgb.dtype)
        t = self._timed("rotate", t)
        window = (slice(top, min(480, top + SIZE)), slice(left, min(640, left + SIZE)))
        depth, rgb = depth[window], rgb[window]
        t = self._timed("crop", t)
        depth = np.clip(depth - depth.mean(), -1, 1)
        t = self._timed("normalise", t)
        depth = zoom_image(depth, zoom)
        rgb = zoom_image(rgb, zoom)
        t = self._timed("zoom", t)
        rgb = rgb.astype(np.float32) / 255.0
        rgb -= rgb.mean()
        rgb = rgb.transpose((2, 0, 1))
        t = self._timed("normalise", t)
        rects = rotate_points(rects, rot, center)
        rects = rects - np.array([top, left])
        rects = zoom_points(rects, zoom, np.array([SIZE // 2, SIZE // 2]))
        t = self._timed("labels", t)
        pos, ang, width = draw_targets(rects)
        width = np.clip(width, 0.0, SIZE / 2) / (SIZE / 2)
        maps = [torch.from_numpy(m[None].astype(np.float32)) for m in (pos, np.cos(2 * ang), np.sin(2 * ang), width)]
        x = torch.from_numpy(np.concatenate((depth[None], rgb), 0).astype(np.float32))
        self._timed("targets", t)
        return x, tuple(maps)


def reference_samples(root):
    out = []
    for cpos in sorted(Path(root).rglob("pcd*cpos.txt")):
        stem = str(cpos)[: -len("cpos.txt")]
        out.append((str(cpos), stem + "r.png", stem + "d.tiff"))
    return out


def loader_rate(dataset, workers, passes, collate_fn=None):
    """Samples a second through a DataLoader (batch 8, shuffled, persistent workers): the median of
    `passes` passes after a warm-up pass (which starts the workers)."""
    loader = torch.utils.data.DataLoader(
        dataset, batch_size=8, shuffle=True, num_workers=workers, collate_fn=collate_fn,
        persistent_workers=workers > 0,
    )
    rates = []
    for p in range(passes + 1):
        t = time.perf_counter()
        n = sum(len(batch["x"] if isinstance(batch, dict) else batch[0]) for batch in loader)
        if p:
            rates.append(n / (time.perf_counter() - t))
    return statistics.median(rates)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", default=str(ROOT.parent / "shared" / "datasets" / "cornell-80"))
    ap.add_argument("--passes", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    samples = reference_samples(args.dataset)
    dataset = cfra.datasets.Cornell(args.dataset)
    ours = GraspDataset(dataset, ids=dataset.ids, arch="grconvnet", input="rgbd", seed=1)
    if len(samples) != len(ours):
        sys.exit(f"{args.dataset}: {len(samples)} pictures for the reference, {len(ours)} for cfra")
    # Each step's share of the reference, and each side's time an item, in this process.
    timings = {}
    reference = ReferenceCornell(samples, timings)
    t = time.perf_counter()
    for i in range(len(reference)):
        reference[i]
    reference_item = (time.perf_counter() - t) / len(reference)
    t = time.perf_counter()
    for i in range(len(ours)):
        ours[i]
    ours_item = (time.perf_counter() - t) / len(ours)
    steps = {s: 1e3 * timings.get(s, 0.0) / len(reference) for s in STEPS}
    rows = []
    for workers in (1, 2):
        theirs = loader_rate(ReferenceCornell(samples), workers, args.passes)
        mine = loader_rate(ours, workers, args.passes, collate)
        rows.append({"workers": workers, "reference": theirs, "cfra": mine, "ratio": mine / theirs})
    result = {
        "samples": len(ours), "reference_item_ms": 1e3 * reference_item, "cfra_item_ms": 1e3 * ours_item,
        "reference_steps_ms": steps, "loaders": rows,
    }
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print("\n".join(table(result)))
    return 0


def table(r):
    lines = [
        "| workers | reference `CornellDataset`, samples/s | cfra `GraspDataset`, samples/s | ratio | target |",
        "|---|---|---|---|---|",
    ]
    for row in r["loaders"]:
        mark = "yes" if row["ratio"] >= 3 else "NO"
        lines.append(f"| {row['workers']} | {row['reference']:.1f} | {row['cfra']:.1f} | {row['ratio']:.1f}x | >= 3x: {mark} |")
    lines += [
        "",
        f"In one process, an item: reference {r['reference_item_ms']:.1f} ms, cfra {r['cfra_item_ms']:.1f} ms. The reference's steps, ms an item:",
        "",
        "| " + " | ".join(STEPS) + " |",
        "|" + "---|" * len(STEPS),
        "| " + " | ".join(f"{r['reference_steps_ms'][s]:.2f}" for s in STEPS) + " |",
    ]
    return lines


if __name__ == "__main__":
    sys.exit(main())
