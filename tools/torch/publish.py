"""Seeded GG-CNN and GG-CNN2 weights written as their authors' scripts publish them, for `cfra` to read
without a sidecar (tests/published.rs).

  python3 tools/torch/publish.py ggcnn|ggcnn2 CHANNELS SEED INPUT.npz OUTDIR

writes OUTDIR/state_dict.pt (a state dict, zip format), OUTDIR/module.pt (the whole pickled module, as
`torch.save(net)` does, legacy format), OUTDIR/parallel.pt (an `nn.DataParallel` state dict, names
under `module.`, inside a `{"model_state_dict": ...}` dict), and OUTDIR/maps.npz (`y`: the maps of
INPUT's `x`). The networks are the twins of `cfra.torch.models`, loaded from the source tree.
"""

import argparse
import os
import sys

import numpy as np
import torch

from twins import models


def publish(args):
    torch.manual_seed(args.seed)
    net = (models.GgCnn if args.arch == "ggcnn" else models.GgCnn2)(args.channels).eval()
    os.makedirs(args.outdir, exist_ok=True)
    out = lambda name: os.path.join(args.outdir, name)
    torch.save(net.state_dict(), out("state_dict.pt"))
    torch.save(net, out("module.pt"), _use_new_zipfile_serialization=False)
    parallel = {"module." + k: v for k, v in net.state_dict().items()}
    torch.save({"model_state_dict": parallel}, out("parallel.pt"))
    x = torch.from_numpy(np.load(args.input)["x"].astype(np.float32))
    with torch.no_grad():
        np.savez(out("maps.npz"), y=net(x).numpy())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p = ap
    p.add_argument("arch", choices=["ggcnn", "ggcnn2"])
    p.add_argument("channels", type=int)
    p.add_argument("seed", type=int)
    p.add_argument("input")
    p.add_argument("outdir")
    args = ap.parse_args()
    torch.set_num_threads(int(os.environ.get("CFRA_TORCH_THREADS", "2")))
    publish(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
