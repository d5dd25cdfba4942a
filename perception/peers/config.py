"""The configuration of a dense-map peer network (GG-CNN, GR-ConvNet), its presets, and the builder.

A :class:`MapConfig` describes the network and everything around it (input construction, the
label maps, the decoding) so that a checkpoint rebuilds it from the config stored inside it.
Its ``crop_xywh`` / ``input_size`` fields mean exactly what they mean in our detector's config, so
perception/preprocess.py's ``base_transform`` and the training augmentation take it as they are.

Presets
-------
``ggcnn``      GG-CNN (Morrison, Corke, Leitner, RSS 2018): 300 x 300 depth input (1 channel).
``grconvnet``  GR-ConvNet (Kumra, Joshi, Sahin, IROS 2020): 224 x 224, RGB-D (4 channels) by
               default; ``input_mode`` "depth" (1) or "rgb" (3) selectable.

Both take the central 480 x 480 square of our 640 x 480 camera (x 80..560, as our detector) and
resize it to the input size; smaller images (the 224 x 224 Cornell set) use their central square.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

MAP_CONFIG_VERSION = 1
ARCHS = ("ggcnn", "grconvnet")
INPUT_MODES = {"ggcnn": ("depth",), "grconvnet": ("rgbd", "depth", "rgb")}
CHANNELS = {"depth": 1, "rgb": 3, "rgbd": 4}
# input size constraint so that the decoder's output has the input's size (docs/peers.md)
SIZE_MULTIPLE = {"ggcnn": 12, "grconvnet": 4}
DEPTH_FILLS = ("inpaint", "median")
# fields a trained network may change at load time (they only act after the network)
DECODING_FIELDS = ("q_sigma", "angle_sigma", "width_sigma", "peak_min_distance", "peak_threshold",
                   "max_peaks")


@dataclass(frozen=True)
class MapConfig:
    name: str = "ggcnn"                    # the architecture: ggcnn | grconvnet
    version: int = MAP_CONFIG_VERSION

    # ---- input (perception/peers/inputs.py) ---------------------------------------------------
    input_mode: str = "depth"              # depth | rgb | rgbd
    crop_xywh: tuple[int, int, int, int] | None = (80, 0, 480, 480)   # camera pixels, None = all
    input_size: int = 300
    depth_fill: str = "inpaint"            # missing depth: cv2.inpaint (Navier-Stokes) or the median

    # ---- network ------------------------------------------------------------------------------
    channel_size: int = 32                 # GR-ConvNet: the width of its first layer
    dropout: float = 0.0                   # GR-ConvNet: dropout before the output convs (0.1)

    # ---- label maps (perception/peers/maps.py) -----------------------------------------------
    max_width_px: float = 150.0            # width map = opening (network input px) / this, clipped to 1

    # ---- decoding -----------------------------------------------------------------------------
    q_sigma: float = 2.0                   # Gaussian smoothing of Q (px)
    angle_sigma: float = 2.0               # of the cos / sin maps before atan2
    width_sigma: float = 1.0               # of the width map
    peak_min_distance: int = 10            # no two peaks within this many input px (Chebyshev)
    peak_threshold: float = 0.05           # peaks need Q above this
    max_peaks: int = 50                    # at most this many grasps per image

    def __post_init__(self) -> None:
        if self.name not in ARCHS:
            raise ValueError(f"architecture must be one of {ARCHS}, got {self.name!r}")
        if self.input_mode not in INPUT_MODES[self.name]:
            raise ValueError(f"{self.name} takes input_mode {' or '.join(INPUT_MODES[self.name])}, "
                             f"got {self.input_mode!r}")
        m = SIZE_MULTIPLE[self.name]
        if self.input_size < 4 * m or self.input_size % m:
            raise ValueError(f"{self.name}: input_size must be a multiple of {m} (at least {4 * m}), "
                             f"got {self.input_size}")
        if self.depth_fill not in DEPTH_FILLS:
            raise ValueError(f"depth_fill must be one of {DEPTH_FILLS}, got {self.depth_fill!r}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if self.max_width_px <= 0 or self.peak_min_distance < 1 or self.max_peaks < 1:
            raise ValueError("max_width_px must be > 0, peak_min_distance and max_peaks >= 1")

    # ---- derived -------------------------------------------------------------------------------
    @property
    def in_channels(self) -> int:
        return CHANNELS[self.input_mode]

    @property
    def needs_depth(self) -> bool:
        return self.input_mode != "rgb"

    def replace(self, **changes) -> "MapConfig":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "MapConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown MapConfig fields {sorted(unknown)} (newer checkpoint?)")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


PRESETS: dict[str, MapConfig] = {
    "ggcnn": MapConfig(),
    "grconvnet": MapConfig(name="grconvnet", input_mode="rgbd", input_size=224, dropout=0.1),
}


def get_peer_config(arch: str, **overrides) -> MapConfig:
    """The preset of ``arch`` ("ggcnn" | "grconvnet") with ``overrides`` (None values ignored)."""
    if arch not in PRESETS:
        raise ValueError(f"unknown peer network {arch!r}; choose from {ARCHS}")
    changes = {k: v for k, v in overrides.items() if v is not None}
    return PRESETS[arch].replace(**changes) if changes else PRESETS[arch]


def build_network(cfg: MapConfig):
    """A freshly initialised network for ``cfg`` (Xavier-uniform convolutions, as both papers' code),
    its weights channels-last (perception/peers/base.py ``MapNet.forward`` says why)."""
    import torch

    if cfg.name == "ggcnn":
        from perception.peers.ggcnn import GGCNN
        net = GGCNN(cfg.in_channels)
    else:
        from perception.peers.grconvnet import GRConvNet
        net = GRConvNet(cfg.in_channels, cfg.channel_size, cfg.dropout)
    return net.to(memory_format=torch.channels_last)
