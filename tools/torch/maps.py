"""Runs a cfra checkpoint through its PyTorch twin (`cfra.torch.models`, loaded from the source tree).

  python3 tools/torch/maps.py CHECKPOINT.safetensors INPUT.npz OUTPUT.npz [--resave OUT.safetensors]
                              [--device cpu|cuda]

Rebuilds the network from the checkpoint's JSON sidecar (CHECKPOINT.json beside it), runs it in inference
mode on the array `x` (B, C, S, S) of INPUT.npz (cfra's channel order) and writes the maps `y` (B, 4, S, S)
to OUTPUT.npz. `--resave` also writes the weights back out through torch's state_dict.
"""

import argparse
import os
import sys

import numpy as np
import torch
from safetensors.torch import save_file

from twins import models


def save(model, path):
    tmp = path + ".tmp"
    save_file(models.state_for_file(model), tmp)
    os.replace(tmp, path)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    m = ap
    m.add_argument("checkpoint")
    m.add_argument("input")
    m.add_argument("output")
    m.add_argument("--resave")
    m.add_argument("--device", default="cpu", help="cpu or cuda (TF32 off, as cfra's candle build)")
    args = ap.parse_args()
    torch.set_num_threads(int(os.environ.get("CFRA_TORCH_THREADS", "2")))
    dev = torch.device(args.device)
    torch.backends.cuda.matmul.allow_tf32 = False
    torch.backends.cudnn.allow_tf32 = False
    model = models.load(args.checkpoint).eval().to(dev)
    x = torch.from_numpy(np.load(args.input)["x"].astype(np.float32)).to(dev)
    with torch.no_grad():
        y = model(x).cpu().numpy()
    np.savez(args.output, y=y)
    if args.resave:
        save(model, args.resave)
    return 0


if __name__ == "__main__":
    sys.exit(main())
