"""GR-ConvNet, the Generative Residual Convolutional Neural Network (Kumra, Joshi, Sahin, IROS
2020), re-implemented.

A fully convolutional encoder / residual / decoder network from a 224 x 224 image (RGB-D, 4
channels; depth, 1; or RGB, 3) to four maps of the same size: grasp quality Q, cos 2 theta,
sin 2 theta and width (docs/peers.md). With ``c = channel_size`` (32):

    conv 9x9 / c,   stride 1 + BN + ReLU      224 -> 224
    conv 4x4 / 2c,  stride 2 + BN + ReLU      224 -> 112
    conv 4x4 / 4c,  stride 2 + BN + ReLU      112 -> 56
    5 residual blocks, 4c channels            (conv 3x3 + BN + ReLU, conv 3x3 + BN, + input)
    convT 4x4 / 2c, stride 2 + BN + ReLU       56 -> 113
    convT 4x4 / c,  stride 2 + BN + ReLU      113 -> 225
    convT 9x9 / c,  stride 1                  225 -> 225
    4 x (dropout, conv 2x2 / 1)               225 -> 224   (pos, cos, sin, width)

Dropout (p = 0.1 in the authors' training) sits before each output convolution. Any input size
that is a multiple of 4 keeps the output the input's size. 1.9 M parameters for c = 32, RGB-D.
Loss (the paper): the smooth L1 loss of each of the four maps, summed.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from perception.peers.base import MapNet, xavier_init

NUM_RESIDUAL_BLOCKS = 5


class ResidualBlock(nn.Module):
    def __init__(self, channels: int):
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.bn1 = nn.BatchNorm2d(channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)
        self.bn2 = nn.BatchNorm2d(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.bn1(self.conv1(x)))
        return self.bn2(self.conv2(y)) + x


class GRConvNet(MapNet):
    def __init__(self, in_channels: int = 4, channel_size: int = 32, dropout: float = 0.1):
        super().__init__()
        c = channel_size
        self.conv1 = nn.Conv2d(in_channels, c, kernel_size=9, stride=1, padding=4)
        self.bn1 = nn.BatchNorm2d(c)
        self.conv2 = nn.Conv2d(c, 2 * c, kernel_size=4, stride=2, padding=1)
        self.bn2 = nn.BatchNorm2d(2 * c)
        self.conv3 = nn.Conv2d(2 * c, 4 * c, kernel_size=4, stride=2, padding=1)
        self.bn3 = nn.BatchNorm2d(4 * c)
        self.res = nn.Sequential(*(ResidualBlock(4 * c) for _ in range(NUM_RESIDUAL_BLOCKS)))
        self.conv4 = nn.ConvTranspose2d(4 * c, 2 * c, kernel_size=4, stride=2, padding=1, output_padding=1)
        self.bn4 = nn.BatchNorm2d(2 * c)
        self.conv5 = nn.ConvTranspose2d(2 * c, c, kernel_size=4, stride=2, padding=2, output_padding=1)
        self.bn5 = nn.BatchNorm2d(c)
        self.conv6 = nn.ConvTranspose2d(c, c, kernel_size=9, stride=1, padding=4)
        self.outputs = nn.ModuleList(nn.Conv2d(c, 1, kernel_size=2) for _ in range(4))
        self.dropouts = nn.ModuleList(nn.Dropout(p=dropout) for _ in range(4))
        xavier_init(self)

    def maps(self, x: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.bn1(self.conv1(x)))
        x = F.relu(self.bn2(self.conv2(x)))
        x = F.relu(self.bn3(self.conv3(x)))
        x = self.res(x)
        x = F.relu(self.bn4(self.conv4(x)))
        x = F.relu(self.bn5(self.conv5(x)))
        x = self.conv6(x)
        return torch.cat([out(drop(x)) for out, drop in zip(self.outputs, self.dropouts)], dim=1)

    def map_loss(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return F.smooth_l1_loss(pred, target)
