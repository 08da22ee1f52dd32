#!/usr/bin/env python3
"""End to end, as a user runs it: `cfra eval --model` on a Cornell folder against a Python pipeline that does
the work GR-ConvNet's own evaluation does, each as a whole process, timed in alternating rounds.

The Python pipeline (`--python-only` runs it alone) is the reference's `evaluate.py` path restated: for every
sample, read `pcdXXXXr.png` (imageio) and `pcdXXXXd.tiff` (tifffile) and the positive rectangles
(`int(round(float))`, as its `GraspRectangles.load_from_cornell_file`), crop 224x224 around the rectangles'
mean, normalise (RGB / 255 minus its one mean, depth minus its mean clipped to [-1, 1]), run the PyTorch twin
of GR-ConvNet (`cfra.torch.models`, batch 1 as the reference's loader gives it) with the published
weights (read by `cfra.read_torch`, which runs nothing: `torch.load` would need the authors' source), then
`post_process_output` (scikit-image's Gaussian blur), `detect_grasps` (`peak_local_max`) and
`calculate_iou_match` (raster IoU above 0.25, angle within 30 degrees): the restatement in
`tests/golden/make_golden.py`. Both sides' decisions are compared image for image.

    python3 tools/bench/eval_pipeline.py [--dataset ../shared/datasets/cornell-80] [--weights FILE]
        [--cfra target/release/cfra] [--rounds 3] [--threads 2] [--json]

Prints each round's wall time of both processes and a summary (`--json`: one JSON object) with the medians
in images a second and their ratio.
"""

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SIZE = 224


def python_pipeline(dataset, weights, threads):
    """The reference's evaluation in this process: {sample id: success}."""
    import imageio.v3 as iio
    import numpy as np
    import tifffile
    import torch

    import cfra

    sys.path.insert(0, str(REPO / "tools" / "torch"))
    sys.path.insert(0, str(REPO / "tests" / "golden"))
    from twins import models
    from make_golden import grasp_corners, load_cornell, reference_decode, reference_iou

    torch.set_num_threads(threads)
    tensors = cfra.read_torch(weights)
    net = models.GrConvNet(input_channels=4, channel_size=tensors["conv1.weight"].shape[0], dropout=0.1)
    net.load_state_dict({k: torch.from_numpy(v) for k, v in tensors.items()})
    net.eval()
    out = {}
    for cpos in sorted(Path(dataset).rglob("pcd*cpos.txt")):
        sid = cpos.name[: -len("cpos.txt")]
        truths = load_cornell(cpos)  # (row, col) corners
        if not truths:
            continue
        rgb = iio.imread(cpos.with_name(f"{sid}r.png"))
        depth = tifffile.imread(cpos.with_name(f"{sid}d.tiff"))
        cy, cx = np.mean(np.concatenate(truths), axis=0).astype(int)
        left = max(0, min(cx - SIZE // 2, rgb.shape[1] - SIZE))
        top = max(0, min(cy - SIZE // 2, rgb.shape[0] - SIZE))
        window = (slice(top, top + SIZE), slice(left, left + SIZE))
        r = rgb[window].astype(np.float32) / 255.0
        r -= r.mean()
        d = depth[window].astype(np.float32)
        d = np.clip(d - d.mean(), -1.0, 1.0)
        x = np.concatenate([d[None], r.transpose(2, 0, 1)], 0)[None]
        with torch.no_grad():
            maps = net(torch.from_numpy(x)).numpy()[0]
        peaks = reference_decode(maps[0], maps[1], maps[2], maps[3], strict=False, k=1)
        crop_truths = [t - np.array([top, left], dtype=np.float64) for t in truths]
        success = False
        for row, col, angle, width, _ in peaks:
            p = grasp_corners(col, row, angle, width, width / 2)
            success = success or any(reference_iou(p, g) > 0.25 for g in crop_truths)
        out[sid] = bool(success)
    return out


def timed(cmd, env):
    start = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", default=str(REPO.parent / "shared" / "datasets" / "cornell-80"))
    ap.add_argument(
        "--weights",
        default=str(REPO.parent / "shared" / "models" / "grconvnet3-cornell-rgbd-ch16" / "epoch_30_iou_0.97"),
    )
    ap.add_argument("--cfra", default=str(REPO / "target" / "release" / "cfra"))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2, help="threads for both sides")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--python-only", metavar="OUT", help="run the Python pipeline, write its decisions here")
    args = ap.parse_args()
    if args.python_only:
        decisions = python_pipeline(args.dataset, args.weights, args.threads)
        Path(args.python_only).write_text(json.dumps(decisions))
        return

    env = dict(os.environ, RAYON_NUM_THREADS=str(args.threads))
    with tempfile.TemporaryDirectory() as tmp:
        py_out, cfra_out = Path(tmp) / "python.json", Path(tmp) / "cfra.csv"
        py_cmd = [sys.executable, __file__, "--dataset", args.dataset, "--weights", args.weights,
                  "--threads", str(args.threads), "--python-only", str(py_out)]
        cfra_cmd = [args.cfra, "eval", "--model", args.weights, "--dataset", args.dataset,
                    "--per-image", str(cfra_out), "--json"]
        rounds = []
        for k in range(args.rounds):
            row = {"python_s": timed(py_cmd, env), "cfra_s": timed(cfra_cmd, env)}
            rounds.append(row)
            if not args.json:
                print(f"round {k}: python {row['python_s']:.2f} s, cfra {row['cfra_s']:.2f} s", file=sys.stderr)
        python = json.loads(py_out.read_text())
        with open(cfra_out) as f:
            ours = {r["image"]: r["success"] == "true" for r in csv.DictReader(f)}
    images = len(python)
    differ = sorted(i for i in python if ours.get(i) != python[i])
    py_s = statistics.median(r["python_s"] for r in rounds)
    cfra_s = statistics.median(r["cfra_s"] for r in rounds)
    summary = {
        "dataset": args.dataset,
        "images": images,
        "threads": args.threads,
        "rounds": rounds,
        "python_images_per_s": images / py_s,
        "cfra_images_per_s": images / cfra_s,
        "speedup": py_s / cfra_s,
        "python_correct": sum(python.values()),
        "cfra_correct": sum(ours.get(i, False) for i in python),
        "decisions_differing": differ,
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"{images} images: python {summary['python_images_per_s']:.1f} images/s, "
            f"cfra {summary['cfra_images_per_s']:.1f} images/s ({summary['speedup']:.2f}x); correct "
            f"{summary['python_correct']} / {summary['cfra_correct']}, {len(differ)} decisions differ"
        )


if __name__ == "__main__":
    main()
