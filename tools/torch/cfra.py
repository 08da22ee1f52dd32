"""The PyTorch twin of cfra's CFRA network (src/model/cfra.rs): the same layers, the same parameter names, the
same safetensors checkpoints, so weights trained by either side run on the other. Checkpoints of cfra's
GR-ConvNet and GG-CNN run through their twins, tools/torch/grconvnet.py and tools/torch/ggcnn.py.

  python3 tools/torch/cfra.py maps CHECKPOINT.safetensors INPUT.npz OUTPUT.npz [--resave OUT.safetensors]

`maps` rebuilds the network from the checkpoint's JSON sidecar (CHECKPOINT.json beside it), runs it in
inference mode on the array `x` (B, C, S, S) of INPUT.npz and writes the maps `y` (B, 4, S, S) to OUTPUT.npz.
`--resave` also writes the weights back out through torch's state_dict (the way in for PyTorch users).
As a library: `Cfra(config, variant, channels)`, `load(path)`, `save(model, path)`.
"""

import argparse
import json
import os
import sys

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.torch import load_file, save_file

CHANNELS = {"rgb": 3, "depth": 1, "rgbd": 4}
PRESETS = {
    "paper": dict(stem=16, cf=32, mid=64, memory=64, decoder=32, input_size=224, fr="eq5"),
    "tiny": dict(stem=8, cf=12, mid=24, memory=16, decoder=12, input_size=112, fr="eq5"),
}


class ConvBn(nn.Module):
    def __init__(self, cin, cout, k, stride=1, padding=None, dilation=1, groups=1, relu=True):
        super().__init__()
        padding = k // 2 if padding is None else padding
        self.conv = nn.Conv2d(cin, cout, k, stride, padding, dilation, groups, bias=False)
        self.bn = nn.BatchNorm2d(cout, eps=1e-5, momentum=0.1)
        self.relu = relu

    def forward(self, x):
        y = self.bn(self.conv(x))
        return F.relu(y) if self.relu else y


def pool(x):
    return x.mean(dim=(2, 3))


def branch_softmax(x1, x2, a, b):
    w = torch.softmax(torch.stack([a, b], 1), dim=1)
    return x1 * w[:, 0, :, None, None] + x2 * w[:, 1, :, None, None]


class SelectiveKernel(nn.Module):
    def __init__(self, c):
        super().__init__()
        hidden = max(c // 4, 4)
        self.small = ConvBn(c, c, 3)
        self.large = ConvBn(c, c, 3, padding=2, dilation=2)
        self.squeeze = nn.Linear(c, hidden, bias=False)
        self.to_small = nn.Linear(hidden, c, bias=False)
        self.to_large = nn.Linear(hidden, c, bias=False)

    def forward(self, x):
        a, b = self.small(x), self.large(x)
        z = F.relu(self.squeeze(pool(a + b)))
        return branch_softmax(a, b, self.to_small(z), self.to_large(z))


class CoarseToFine(nn.Module):
    def __init__(self, cin, cfg, with_fine):
        super().__init__()
        self.coarse1 = ConvBn(cin, cfg["stem"], 9)
        self.coarse2 = ConvBn(cfg["stem"], cfg["cf"], 7, stride=2)
        self.with_fine = with_fine
        if with_fine:
            self.fine1 = ConvBn(cin, cfg["stem"], 5)
            self.fine2 = ConvBn(cfg["stem"], cfg["cf"], 7, stride=2)
            self.sk = SelectiveKernel(cfg["cf"])
            self.sk_out = nn.Conv2d(cfg["cf"], cfg["cf"], 1)

    def forward(self, x):
        coarse = self.coarse2(self.coarse1(x))
        if not self.with_fine:
            return coarse
        fine = self.fine2(self.fine1(x))
        e = fine + self.sk_out(self.sk(fine))
        return 0.5 * coarse + 0.5 * F.relu(e)


class FeatureRefinement(nn.Module):
    """FR. `eq5` (the paper's Eq. 5): branch 1 = depthwise 1x1, pointwise 1x1, standard 3x3; branch 2 =
    depthwise 3x3, pointwise 1x1, standard 1x1. `separable-pair` (checkpoints whose sidecar names no
    layout): branch 1 = 1x1 then depthwise 3x3, branch 2 = depthwise 3x3 then 1x1."""

    def __init__(self, c, layout="separable-pair"):
        super().__init__()
        self.layout = layout
        if layout == "eq5":
            self.b1_dw = nn.Conv2d(c, c, 1, groups=c, bias=False)
            self.b1_pw = ConvBn(c, c, 1)
            self.b1_conv = ConvBn(c, c, 3)
            self.b2_dw = nn.Conv2d(c, c, 3, padding=1, groups=c, bias=False)
            self.b2_pw = ConvBn(c, c, 1)
            self.b2_conv = ConvBn(c, c, 1)
        elif layout == "separable-pair":
            self.b1_point = nn.Conv2d(c, c, 1, bias=False)
            self.b1_depth = ConvBn(c, c, 3, groups=c)
            self.b2_depth = nn.Conv2d(c, c, 3, padding=1, groups=c, bias=False)
            self.b2_point = ConvBn(c, c, 1)
        else:
            raise ValueError(f"unknown FR layout {layout!r}")

    def forward(self, x):
        if self.layout == "eq5":
            f1 = self.b1_conv(self.b1_pw(self.b1_dw(x)))
            f2 = self.b2_conv(self.b2_pw(self.b2_dw(x)))
        else:
            f1 = self.b1_depth(self.b1_point(x))
            f2 = self.b2_point(self.b2_depth(x))
        return x + branch_softmax(f1, f2, pool(f1), pool(f2))


class Residual(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.a = ConvBn(c, c, 3)
        self.b = ConvBn(c, c, 3, relu=False)

    def forward(self, x):
        return F.relu(x + self.b(self.a(x)))


class ExternalAttention(nn.Module):
    def __init__(self, c, slots):
        super().__init__()
        self.mk = nn.Linear(c, slots, bias=False)
        self.mv = nn.Linear(slots, c, bias=False)
        self.out = ConvBn(c, c, 1, relu=False)

    def forward(self, x):
        b, c, h, w = x.shape
        tokens = x.flatten(2).transpose(1, 2)
        attn = torch.softmax(self.mk(tokens), dim=1)
        attn = attn / (attn.sum(dim=2, keepdim=True) + 1e-9)
        y = self.mv(attn).transpose(1, 2).reshape(b, c, h, w)
        return F.relu(x + self.out(y))


class ResidualAttention(nn.Module):
    def __init__(self, c, slots):
        super().__init__()
        self.first = Residual(c)
        self.attention = ExternalAttention(c, slots)
        self.second = Residual(c)

    def forward(self, x):
        return self.second(self.attention(self.first(x)))


class Up(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.conv = nn.ConvTranspose2d(cin, cout, 4, stride=2, padding=1, bias=False)
        self.bn = nn.BatchNorm2d(cout, eps=1e-5, momentum=0.1)

    def forward(self, x):
        return F.relu(self.bn(self.conv(x)))


class Cfra(nn.Module):
    def __init__(self, cfg, variant="full", channels=3):
        super().__init__()
        self.cf = CoarseToFine(channels, cfg, variant != "no-cf")
        self.down = ConvBn(cfg["cf"], cfg["mid"], 4, stride=2, padding=1)
        layout = cfg.get("fr", "separable-pair")
        self.fr0 = FeatureRefinement(cfg["mid"], layout) if variant != "no-fr" else None
        self.fr1 = FeatureRefinement(cfg["mid"], layout) if variant != "no-fr" else None
        self.ra = ResidualAttention(cfg["mid"], cfg["memory"]) if variant != "no-ra" else None
        self.up1 = Up(cfg["mid"], cfg["decoder"])
        self.up2 = Up(cfg["decoder"], cfg["decoder"] // 2)
        self.heads = nn.ModuleDict({n: nn.Conv2d(cfg["decoder"] // 2, 1, 1) for n in ("q", "cos", "sin", "width")})

    def forward(self, x):
        y = self.down(self.cf(x))
        for fr in (self.fr0, self.fr1):
            if fr is not None:
                y = fr(y)
        if self.ra is not None:
            y = self.ra(y)
        y = self.up2(self.up1(y))
        return torch.cat([self.heads[n](y) for n in ("q", "cos", "sin", "width")], 1)


def state_for_file(model):
    """The state dict under cfra's names (BatchNorm's batch counter is not part of a checkpoint)."""
    return {k: v.detach().contiguous() for k, v in model.state_dict().items() if not k.endswith("num_batches_tracked")}


def save(model, path):
    tmp = path + ".tmp"
    save_file(state_for_file(model), tmp)
    os.replace(tmp, path)


class InPipelineOrder(nn.Module):
    """A GR-ConvNet fed cfra's channel order, as cfra's predictor feeds it; keeps its parameter names."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, x):
        return self.net(self.net.pipeline_order(x))

    def state_dict(self, *args, **kwargs):
        return self.net.state_dict(*args, **kwargs)

    def load_state_dict(self, *args, **kwargs):
        return self.net.load_state_dict(*args, **kwargs)


def load(path):
    """The network of a cfra checkpoint (weights + its JSON sidecar): CFRA, or GR-ConvNet (the sidecar's
    `arch`; tools/torch/grconvnet.py) fed in cfra's channel order."""
    sidecar = json.load(open(os.path.splitext(path)[0] + ".json"))
    cfg = sidecar["config"]
    if sidecar.get("arch", "cfra") == "grconvnet":
        from grconvnet import GrConvNet

        net = GrConvNet(CHANNELS[sidecar["input"]], sidecar["channel_size"], sidecar.get("dropout", 0.0))
        model = InPipelineOrder(net)
    elif sidecar.get("arch") in ("ggcnn", "ggcnn2"):
        from ggcnn import GgCnn, GgCnn2

        model = (GgCnn if sidecar["arch"] == "ggcnn" else GgCnn2)(CHANNELS[sidecar["input"]])
    else:
        model = Cfra(cfg, sidecar["variant"], CHANNELS[sidecar["input"]])
    tensors = load_file(path)
    missing, unexpected = model.load_state_dict(tensors, strict=False)
    missing = [k for k in missing if not k.endswith("num_batches_tracked")]
    if missing or unexpected:
        raise SystemExit(f"{path}: missing {missing}, unexpected {unexpected}")
    return model


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    m = sub.add_parser("maps")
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
    model = load(args.checkpoint).eval().to(dev)
    x = torch.from_numpy(np.load(args.input)["x"].astype(np.float32)).to(dev)
    with torch.no_grad():
        y = model(x).cpu().numpy()
    np.savez(args.output, y=y)
    if args.resave:
        save(model, args.resave)
    return 0


if __name__ == "__main__":
    sys.exit(main())
