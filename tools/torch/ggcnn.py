"""The PyTorch twins of cfra's GG-CNN and GG-CNN2 (src/model/ggcnn.rs): their authors' layers and
parameter names, so a cfra checkpoint of either loads here and gives the same maps. `tools/torch/cfra.py
maps` uses them for checkpoints whose sidecar says `"arch": "ggcnn"` or `"ggcnn2"`. As a library:
`GgCnn(input_channels)`, `GgCnn2(input_channels)`.

  python3 tools/torch/ggcnn.py publish ggcnn|ggcnn2 CHANNELS SEED INPUT.npz OUTDIR

writes seeded weights as their authors' scripts publish them, for `cfra` to read without a sidecar:
OUTDIR/state_dict.pt (a state dict, zip format), OUTDIR/module.pt (the whole pickled module, as
`torch.save(net)` does, legacy format), OUTDIR/parallel.pt (an `nn.DataParallel` state dict, names
under `module.`, inside a `{"model_state_dict": ...}` dict), and OUTDIR/maps.npz (`y`: the maps of
INPUT's `x`).
"""

import argparse
import os
import sys

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


class GgCnn(nn.Module):
    HEADS = ("pos_output", "cos_output", "sin_output", "width_output")

    def __init__(self, input_channels=1):
        super().__init__()
        self.conv1 = nn.Conv2d(input_channels, 32, 9, stride=3, padding=3)
        self.conv2 = nn.Conv2d(32, 16, 5, stride=2, padding=2)
        self.conv3 = nn.Conv2d(16, 8, 3, stride=2, padding=1)
        self.convt1 = nn.ConvTranspose2d(8, 8, 3, stride=2, padding=1, output_padding=1)
        self.convt2 = nn.ConvTranspose2d(8, 16, 5, stride=2, padding=2, output_padding=1)
        self.convt3 = nn.ConvTranspose2d(16, 32, 9, stride=3, padding=3, output_padding=1)
        for name in self.HEADS:
            setattr(self, name, nn.Conv2d(32, 1, 2))

    def forward(self, x):
        for layer in (self.conv1, self.conv2, self.conv3, self.convt1, self.convt2, self.convt3):
            x = F.relu(layer(x))
        return torch.cat([getattr(self, n)(x) for n in self.HEADS], 1)


class GgCnn2(nn.Module):
    """GG-CNN2 with its authors' default sizes; parameter names `features.<index>` as their Sequential's."""

    HEADS = GgCnn.HEADS

    def __init__(self, input_channels=1):
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv2d(input_channels, 16, 11, padding=5),
            nn.ReLU(),
            nn.Conv2d(16, 16, 5, padding=2),
            nn.ReLU(),
            nn.MaxPool2d(2, 2),
            nn.Conv2d(16, 16, 5, padding=2),
            nn.ReLU(),
            nn.Conv2d(16, 16, 5, padding=2),
            nn.ReLU(),
            nn.MaxPool2d(2, 2),
            nn.Conv2d(16, 32, 5, dilation=2, padding=4),
            nn.ReLU(),
            nn.Conv2d(32, 32, 5, dilation=4, padding=8),
            nn.ReLU(),
            nn.ConvTranspose2d(32, 16, 3, stride=2, padding=1, output_padding=1),
            nn.ReLU(),
            nn.ConvTranspose2d(16, 16, 3, stride=2, padding=1, output_padding=1),
            nn.ReLU(),
        )
        for name in self.HEADS:
            setattr(self, name, nn.Conv2d(16, 1, 1))

    def forward(self, x):
        x = self.features(x)
        return torch.cat([getattr(self, n)(x) for n in self.HEADS], 1)


def publish(args):
    torch.manual_seed(args.seed)
    net = (GgCnn if args.arch == "ggcnn" else GgCnn2)(args.channels).eval()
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
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("publish")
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
