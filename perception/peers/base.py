"""What both dense-map networks share: four output maps, and their loss against the label maps.

A :class:`MapNet` maps a (B, C, S, S) float input to (B, 4, S, S) maps in the order of
:data:`MAP_NAMES` (grasp quality Q, cos 2 theta, sin 2 theta, width). Called with training
targets (one dict per image holding ``"maps"``: a (4, S, S) tensor, perception/peers/maps.py) it
returns the loss of each map instead, as our detector does, so the shared training step
(perception/train.py ``train_step``) trains it unchanged.
"""

from __future__ import annotations

import torch
from torch import nn

MAP_NAMES = ("pos", "cos", "sin", "width")


def xavier_init(module: nn.Module) -> None:
    """Xavier-uniform weights (gain 1) for every convolution, as both papers' code."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
            nn.init.xavier_uniform_(m.weight, gain=1)


class MapNet(nn.Module):
    """Base class: subclasses define :meth:`maps` and :meth:`map_loss`."""

    def maps(self, x: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def map_loss(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:  # pragma: no cover
        raise NotImplementedError

    def forward(self, x: torch.Tensor, targets: list[dict] | torch.Tensor | None = None):
        # channels-last (NHWC) throughout, with the weights so too (config.build_network): oneDNN's
        # NHWC kernels are faster for these wide full-resolution maps. Measured here on 2 threads,
        # a training step of 8 images: GG-CNN 1.34 -> 0.79 s, GR-ConvNet 4.09 -> 3.28 s; one image
        # on one thread: 72 -> 33 ms and 221 -> 170 ms. The same function; only the memory layout.
        pred = self.maps(x.contiguous(memory_format=torch.channels_last))
        if pred.shape[-2:] != x.shape[-2:]:
            raise ValueError(f"{type(self).__name__}: input {tuple(x.shape[-2:])} gives maps of "
                             f"{tuple(pred.shape[-2:])}; use an input size the network supports")
        if targets is None:
            return pred
        y = targets if isinstance(targets, torch.Tensor) else torch.stack([t["maps"] for t in targets])
        y = y.to(pred.dtype)
        return {f"loss_{n}": self.map_loss(pred[:, i], y[:, i]) for i, n in enumerate(MAP_NAMES)}
