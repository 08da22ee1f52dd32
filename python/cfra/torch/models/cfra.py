"""The PyTorch twin of cfra's CFRA network (src/model/cfra.rs): the same layers and parameter names, so the
weights of a cfra checkpoint load here (and back) and give the same maps. `Cfra(config, variant,
channels)`: `config` as a sidecar's `config` (or `PRESETS[name]`), `variant` full, no-cf, no-fr or no-ra,
`channels` 3 (RGB), 1 (depth) or 4 (RGB-D, depth last).
"""

import torch
import torch.nn as nn
import torch.nn.functional as F

# The presets' widths (src/model/cfra.rs `CfraSettings::preset`), for a network built without a sidecar.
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
