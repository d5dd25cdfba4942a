"""GG-CNN, the Generative Grasping CNN (Morrison, Corke, Leitner, RSS 2018), re-implemented.

A fully convolutional network from a 300 x 300 depth image to four maps of the same size: grasp
quality Q, cos 2 theta, sin 2 theta and the gripper width (docs/peers.md). Three strided
convolutions, three transposed convolutions back up, ReLU after each, then four 2 x 2 output
convolutions (no activation) that bring the 301 x 301 decoder output back to 300 x 300:

    conv  9x9 / 32, stride 3   300 -> 100
    conv  5x5 / 16, stride 2   100 -> 50
    conv  3x3 /  8, stride 2    50 -> 25
    convT 3x3 /  8, stride 2    25 -> 50
    convT 5x5 / 16, stride 2    50 -> 100
    convT 9x9 / 32, stride 3   100 -> 301
    4 x conv 2x2 / 1           301 -> 300   (pos, cos, sin, width)

Any input size that is a multiple of 12 keeps the output the input's size. 62 k parameters.
Loss (the paper): the mean squared error of each of the four maps, summed.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from perception.peers.base import MapNet, xavier_init

FILTERS = (32, 16, 8, 8, 16, 32)
KERNELS = (9, 5, 3, 3, 5, 9)
STRIDES = (3, 2, 2, 2, 2, 3)


class GGCNN(MapNet):
    def __init__(self, in_channels: int = 1):
        super().__init__()
        f, k, s = FILTERS, KERNELS, STRIDES
        self.conv1 = nn.Conv2d(in_channels, f[0], k[0], stride=s[0], padding=3)
        self.conv2 = nn.Conv2d(f[0], f[1], k[1], stride=s[1], padding=2)
        self.conv3 = nn.Conv2d(f[1], f[2], k[2], stride=s[2], padding=1)
        self.convt1 = nn.ConvTranspose2d(f[2], f[3], k[3], stride=s[3], padding=1, output_padding=1)
        self.convt2 = nn.ConvTranspose2d(f[3], f[4], k[4], stride=s[4], padding=2, output_padding=1)
        self.convt3 = nn.ConvTranspose2d(f[4], f[5], k[5], stride=s[5], padding=3, output_padding=1)
        self.pos_output = nn.Conv2d(f[5], 1, kernel_size=2)
        self.cos_output = nn.Conv2d(f[5], 1, kernel_size=2)
        self.sin_output = nn.Conv2d(f[5], 1, kernel_size=2)
        self.width_output = nn.Conv2d(f[5], 1, kernel_size=2)
        xavier_init(self)

    def maps(self, x: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.conv1(x))
        x = F.relu(self.conv2(x))
        x = F.relu(self.conv3(x))
        x = F.relu(self.convt1(x))
        x = F.relu(self.convt2(x))
        x = F.relu(self.convt3(x))
        return torch.cat([self.pos_output(x), self.cos_output(x), self.sin_output(x),
                          self.width_output(x)], dim=1)

    def map_loss(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return F.mse_loss(pred, target)
