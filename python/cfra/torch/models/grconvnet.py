"""The PyTorch twin of cfra's GR-ConvNet (src/model/grconvnet.rs): GR-ConvNet version 3 with its authors'
parameter names, so a cfra checkpoint of it (or their own weights) loads here and gives the same maps.

`GrConvNet(input_channels, channel_size, dropout, cfra_order=False)`: `forward` takes the channels in its
authors' order (depth, R, G, B for RGB-D), or with `cfra_order` in cfra's (R, G, B, depth), as cfra's
network and `cfra.torch.GraspDataset` give them; `pipeline_order` reorders cfra's to its authors'.
"""

import torch
import torch.nn as nn
import torch.nn.functional as F


class Residual(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.conv1 = nn.Conv2d(c, c, 3, padding=1)
        self.bn1 = nn.BatchNorm2d(c)
        self.conv2 = nn.Conv2d(c, c, 3, padding=1)
        self.bn2 = nn.BatchNorm2d(c)

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        return self.bn2(self.conv2(y)) + x


class GrConvNet(nn.Module):
    HEADS = ("pos_output", "cos_output", "sin_output", "width_output")

    def __init__(self, input_channels=4, channel_size=32, dropout=0.0, cfra_order=False):
        super().__init__()
        self.cfra_order = cfra_order
        c = channel_size
        self.conv1 = nn.Conv2d(input_channels, c, 9, padding=4)
        self.bn1 = nn.BatchNorm2d(c)
        self.conv2 = nn.Conv2d(c, 2 * c, 4, stride=2, padding=1)
        self.bn2 = nn.BatchNorm2d(2 * c)
        self.conv3 = nn.Conv2d(2 * c, 4 * c, 4, stride=2, padding=1)
        self.bn3 = nn.BatchNorm2d(4 * c)
        for i in range(1, 6):
            setattr(self, f"res{i}", Residual(4 * c))
        self.conv4 = nn.ConvTranspose2d(4 * c, 2 * c, 4, stride=2, padding=1, output_padding=1)
        self.bn4 = nn.BatchNorm2d(2 * c)
        self.conv5 = nn.ConvTranspose2d(2 * c, c, 4, stride=2, padding=2, output_padding=1)
        self.bn5 = nn.BatchNorm2d(c)
        self.conv6 = nn.ConvTranspose2d(c, c, 9, padding=4)
        for name in self.HEADS:
            setattr(self, name, nn.Conv2d(c, 1, 2))
        self.dropout = nn.Dropout(dropout)
        self.input_channels = input_channels

    def forward(self, x):
        if self.cfra_order:
            x = self.pipeline_order(x)
        x = F.relu(self.bn1(self.conv1(x)))
        x = F.relu(self.bn2(self.conv2(x)))
        x = F.relu(self.bn3(self.conv3(x)))
        for i in range(1, 6):
            x = getattr(self, f"res{i}")(x)
        x = F.relu(self.bn4(self.conv4(x)))
        x = F.relu(self.bn5(self.conv5(x)))
        x = self.conv6(x)
        return torch.cat([getattr(self, n)(self.dropout(x)) for n in self.HEADS], 1)

    def pipeline_order(self, x):
        """cfra's channel order (R, G, B, depth) to its authors' (depth, R, G, B)."""
        return torch.cat([x[:, 3:4], x[:, :3]], 1) if self.input_channels == 4 else x
