"""The PyTorch twins of cfra's GG-CNN and GG-CNN2 (src/model/ggcnn.rs): their authors' layers and parameter
names, so a cfra checkpoint of either, or their authors' weights, load here and give the same maps.
`GgCnn(input_channels)`, `GgCnn2(input_channels)`.
"""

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
