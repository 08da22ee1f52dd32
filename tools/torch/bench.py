"""Time the PyTorch twin with the shapes and keys of `cfra bench --json`.

  python3 tools/torch/bench.py [--json] [--preset paper] [--variant full] [--threads 2] [--runs 5]
                               [--arch cfra|grconvnet|ggcnn|ggcnn2] [--channel-size 32]
                               [--device cpu|cuda] [--batch N]

Keys: threads, forward_b1_ms (inference, batch 1), forward_b8_ms_per_image (inference, batch 8),
train_step_b8_s (forward in training mode, the network's loss: CFRA's weighted smooth L1, GR-ConvNet's
unweighted with its dropout 0.1, GG-CNN's squared error at 300 x 300; backward, Adam step), and
decode_score_ms (the reference decoding with scipy/scikit-image and the scikit-image rectangle metric on one
224x224 image, top-1 against 5 truths). Each is the median of --runs runs after one warm-up, on random input.
"""

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, "..", "..", "tests", "golden"))
from twins import models  # noqa: E402

PRESETS, Cfra, GgCnn, GgCnn2, GrConvNet = models.PRESETS, models.Cfra, models.GgCnn, models.GgCnn2, models.GrConvNet

WEIGHTS = {"cfra": (1.2, 1.0, 1.0, 1.0), "grconvnet": (1.0, 1.0, 1.0, 1.0), "ggcnn": (1.0, 1.0, 1.0, 1.0), "ggcnn2": (1.0, 1.0, 1.0, 1.0)}


SYNC = lambda: None


def median_ms(runs, f):
    f()
    SYNC()
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        f()
        SYNC()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def loss(pred, target, weights, squared=False):
    if squared:
        per = F.mse_loss(pred, target, reduction="none")
    else:
        per = F.smooth_l1_loss(pred, target, reduction="none", beta=1.0)
    return sum(w * per[:, k].mean() for k, w in enumerate(weights))


def decode_score_ms(runs):
    """Reference decode + score of one image (tests/golden/make_golden.py's functions)."""
    try:
        from make_golden import grasp_corners, make_maps, reference_decode, reference_iou
    except ImportError:
        return None
    rng = np.random.default_rng(3)
    q, cos, sin, width = make_maps(rng, 224, 224, 5)
    truths = [grasp_corners(rng.uniform(40, 180), rng.uniform(40, 180), rng.uniform(-1.5, 1.5), 40.0, 20.0) for _ in range(5)]

    def once():
        for r, c, ang, wid, _ in reference_decode(q, cos, sin, width, False, 1):
            pred = grasp_corners(c, r, ang, wid, wid / 2)
            max(reference_iou(pred, t) for t in truths)

    return median_ms(runs, once)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--variant", default="full")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--arch", default="cfra", choices=["cfra", "grconvnet", "ggcnn", "ggcnn2"])
    ap.add_argument("--channel-size", type=int, default=32)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--batch", type=int)
    args = ap.parse_args()
    global SYNC
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    dev = torch.device(args.device)
    if dev.type == "cuda":
        SYNC = torch.cuda.synchronize
        torch.backends.cuda.matmul.allow_tf32 = False
        torch.backends.cudnn.allow_tf32 = False
    cfg = PRESETS[args.preset]
    s = 300 if args.arch in ("ggcnn", "ggcnn2") else cfg["input_size"]
    if args.arch == "grconvnet":
        model = GrConvNet(3, args.channel_size, 0.1)
    elif args.arch == "ggcnn":
        model = GgCnn(3)
    elif args.arch == "ggcnn2":
        model = GgCnn2(3)
    else:
        model = Cfra(cfg, args.variant, 3)
    model = model.to(dev)
    x1, x8 = torch.randn(1, 3, s, s, device=dev), torch.randn(8, 3, s, s, device=dev)
    y8 = torch.randn(8, 4, s, s, device=dev)
    model.eval()
    with torch.no_grad():
        b1 = median_ms(args.runs, lambda: model(x1))
        b8 = median_ms(args.runs, lambda: model(x8))
        if args.batch:
            xb = torch.randn(args.batch, 3, s, s, device=dev)
            yb = torch.randn(args.batch, 4, s, s, device=dev)
            bb = median_ms(args.runs, lambda: model(xb))
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)

    def step(x, y):
        opt.zero_grad(set_to_none=True)
        loss(model(x), y, WEIGHTS[args.arch], args.arch.startswith("ggcnn")).backward()
        opt.step()

    train = median_ms(args.runs, lambda: step(x8, y8))
    out = {
        "implementation": f"pytorch {torch.__version__}",
        "arch": args.arch,
        "preset": args.preset,
        "variant": args.variant,
        "threads": torch.get_num_threads(),
        "forward_b1_ms": b1,
        "forward_b8_ms_per_image": b8 / 8,
        "train_step_b8_s": train / 1e3,
        "decode_score_ms": decode_score_ms(args.runs),
        "device": str(dev),
        # The instruction set PyTorch's CPU kernels dispatch to here (ATen's; oneDNN follows the CPU).
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
    }
    if args.batch:
        out["batch"] = args.batch
        out["forward_batch_ms_per_image"] = bb / args.batch
        out["train_step_batch_s"] = median_ms(args.runs, lambda: step(xb, yb)) / 1e3
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:<26} {v}")


if __name__ == "__main__":
    main()
