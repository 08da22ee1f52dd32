"""One process of tests/test_torch.py's DistributedDataParallel check (not a test itself): joins a gloo
group of WORLD_SIZE processes through a file, scores its share of the images (every WORLD_SIZE-th,
from RANK) with `cfra.torch.GraspSuccess(per_image=True)`, and writes what `compute()` and
`per_image()` give after the sync to OUT as JSON.

    RANK=r WORLD_SIZE=n python3 ddp_worker.py INIT_FILE OUT
"""

import json
import os
import sys

import torch
import torch.distributed as dist

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from torch_data import images  # noqa: E402

import cfra.torch  # noqa: E402


def main():
    rank, world = int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"])
    dist.init_process_group("gloo", init_method=f"file://{sys.argv[1]}", rank=rank, world_size=world)
    predictions, truths = images()
    metric = cfra.torch.GraspSuccess(per_image=True)
    share = list(range(rank, len(predictions), world))
    for b in range(0, len(share), 2):
        batch = share[b : b + 2]
        metric.update([predictions[i] for i in batch], [truths[i] for i in batch])
    accuracy = metric.compute()
    success, best_iou = metric.per_image()
    json.dump(
        {"accuracy": accuracy.item(), "success": success.tolist(), "best_iou": best_iou.tolist()},
        open(sys.argv[2], "w"),
    )
    dist.destroy_process_group()


if __name__ == "__main__":
    main()
