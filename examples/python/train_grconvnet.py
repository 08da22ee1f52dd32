#!/usr/bin/env python3
"""Trains GR-ConvNet in PyTorch on cfra's data pipeline and saves weights cfra scores.

The loop: `cfra.torch.GraspDataset` (the train part of an image-wise split, RGB-D, augmented as
`cfra train` augments, drawn anew each epoch by `set_epoch`) in a DataLoader with `cfra.torch.collate`;
the network is `cfra.torch.build(dataset.network, seed)`, the PyTorch twin of cfra's GR-ConvNet with the
weights `cfra train --seed` starts from; its loss is its authors' (the four smooth L1 terms) under Adam.
After every epoch the test part (unaugmented) is scored by `cfra.torch.GraspSuccess` on the network's
maps, and the best epoch's weights are written by `cfra.torch.save` as a checkpoint (RUN/best.safetensors,
with the split as RUN/split.json) that `cfra eval --model RUN --split RUN/split.json`, `cfra predict`
and `cfra.load_model` read; at the end that checkpoint is scored again by cfra itself
(`Model.evaluate`), which decides the same images as GraspSuccess did.

    python3 examples/python/train_grconvnet.py --dataset DIR --out RUN [--epochs 10] [--batch 8]
        [--lr 1e-3] [--input-size 224] [--channel-size 32] [--workers 2] [--seed 0] [--json]

`--dataset` may be any layout cfra reads (`cfra synth --layout cornell -o DIR` makes one). RUN must not
hold a run already (`--overwrite` replaces its split and checkpoint).
"""

import argparse
import json
import sys
from pathlib import Path

import torch
import torch.nn.functional as F

import cfra
import cfra.torch as ct


def parse():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[1])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--input-size", type=int, default=224)
    ap.add_argument("--channel-size", type=int, default=32)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--test-fraction", type=float, default=0.1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--json", action="store_true")
    return ap.parse_args()


def validate(net, loader, metric):
    """The accuracy of the network's maps on the loader's images (GraspSuccess, cfra's default protocol)."""
    metric.reset()
    net.eval()
    with torch.no_grad():
        for batch in loader:
            q, cos, sin, width = net(batch["x"]).unbind(1)
            metric.update(maps=(q, cos, sin, width), truths=batch["truths"])
    net.train()
    return float(metric.compute())


def main():
    args = parse()
    torch.manual_seed(args.seed)
    dataset = cfra.datasets.open(args.dataset)
    split = cfra.split(dataset, mode="image-wise", seed=args.seed, test_fraction=args.test_fraction)
    common = dict(arch="grconvnet", input="rgbd", input_size=args.input_size, seed=args.seed)
    train = ct.GraspDataset(dataset, split, part="train", augment=True, **common)
    test = ct.GraspDataset(dataset, split, part="test", augment=False, **common)
    loader = torch.utils.data.DataLoader(
        train, batch_size=args.batch, shuffle=True, num_workers=args.workers, collate_fn=ct.collate,
        generator=torch.Generator().manual_seed(args.seed),
    )
    test_loader = torch.utils.data.DataLoader(test, batch_size=args.batch, collate_fn=ct.collate)
    network = dict(train.network, channel_size=args.channel_size)
    net = ct.build(network, seed=args.seed).train()
    optimiser = torch.optim.Adam(net.parameters(), lr=args.lr)
    metric = ct.GraspSuccess(per_image=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    best_path = out / "best.safetensors"
    # The split beside the weights, so that `cfra eval --model RUN --split RUN/split.json` scores the
    # same test part.
    if (out / "split.json").exists() and not args.overwrite:
        sys.exit(f"{out / 'split.json'} exists (--overwrite replaces the run)")
    split.write(out / "split.json")
    best, log = -1.0, []
    for epoch in range(args.epochs):
        # Non-persistent workers are started anew each epoch, so they see the epoch set here.
        train.set_epoch(epoch)
        total, images = 0.0, 0
        for batch in loader:
            out_maps = net(batch["x"])
            loss = sum(F.smooth_l1_loss(out_maps[:, k], batch["target"][:, k]) for k in range(4))
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * len(batch["x"])
            images += len(batch["x"])
        accuracy = validate(net, test_loader, metric)
        log.append({"epoch": epoch + 1, "loss": total / images, "test_accuracy": accuracy})
        if not args.json:
            print(f"epoch {epoch + 1}: loss {total / images:.4f}, test accuracy {accuracy:.3f}", file=sys.stderr)
        if accuracy > best:
            best = accuracy
            best_success = metric.per_image()[0].tolist()
            ct.save(net, best_path, overwrite=args.overwrite or epoch > 0)
    # cfra scores the saved checkpoint itself: the same decisions as GraspSuccess on the best epoch.
    report = cfra.load_model(best_path).evaluate(dataset, ids=test.ids)
    summary = {
        "checkpoint": str(best_path),
        "train_images": len(train),
        "test_images": len(test),
        "epochs": log,
        "best_test_accuracy": best,
        "cfra_eval_accuracy": report.accuracy,
        "decisions_differing": int(sum(a != b for a, b in zip(best_success, report.success))),
    }
    print(json.dumps(summary, indent=1) if args.json else f"{best_path}: cfra scores {report.accuracy:.3f} on the test part")
    return 0


if __name__ == "__main__":
    sys.exit(main())
