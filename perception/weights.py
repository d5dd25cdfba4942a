"""The shipped weights: one table, name -> file and what its model card says, and one resolver.

    from perception.weights import SHIPPED, resolve_weights
    SHIPPED["cornell_rgb"].input_mode        # "rgb" (input_size 224, data, card: the model card)
    resolve_weights("ggcnn")                 # models/detector/ggcnn.pt
    resolve_weights("runs/x/model.pt")       # a path stays a path

In the spirit of torchvision's ``Weights`` enums: every shipped checkpoint is one
:class:`ShippedWeights` entry of :data:`SHIPPED` (its name, the network that reads it, the input
its card describes, the data it was trained on, its card). The detector
(``Detector.from_pretrained``), the peers (``load_map_detector``) and the station's grasp sources
all resolve a name here, and nothing else builds a ``models/detector/<name>.pt`` path. Shipping a
new checkpoint is its file, its card and one entry below.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from perception import MODELS_DIR

WEIGHTS_DIR = MODELS_DIR / "detector"     # the shipped checkpoints and their model cards


@dataclass(frozen=True)
class ShippedWeights:
    """One shipped checkpoint, as its model card describes it."""

    name: str            # what callers pass: Detector.from_pretrained(name), --weights NAME
    model: str           # the network reading it: "detector" (perception.detector), "ggcnn" or
                         # "grconvnet" (perception.peers); `grasp-station train --model MODEL`
    input_mode: str      # the network's input channels: "rgd", "rgb", "depth" or "rgbd"
    input_size: int      # the side of the square network input, pixels
    data: str            # what it was trained on (the card's "Data")
    card: str            # the model card, a file beside the weights

    @property
    def path(self) -> Path:
        return WEIGHTS_DIR / f"{self.name}.pt"

    @property
    def card_path(self) -> Path:
        return WEIGHTS_DIR / self.card

    @property
    def is_peer(self) -> bool:
        """A GG-CNN / GR-ConvNet checkpoint (perception.peers) rather than our detector's."""
        return self.model != "detector"


SHIPPED: dict[str, ShippedWeights] = {w.name: w for w in (
    ShippedWeights("default", "detector", "rgd", 320,
                   "synth_v2, object-wise train split (rendered scenes, RG-D)", "MODEL_CARD.md"),
    ShippedWeights("drake_wsg", "detector", "rgd", 320,
                   "default.pt fine-tuned on synth_wsg (rendered scenes labelled for Drake's WSG 50, "
                   "models/scenarios/drake_models.yaml), object-wise train split", "DRAKE_WSG_MODEL_CARD.md"),
    ShippedWeights("cornell_rgb", "detector", "rgb", 224,
                   "EfficientNet-Lite0 from ImageNet weights, fine-tuned on cornell-aug224 (real "
                   "Cornell images), image-wise split", "CORNELL_RGB_MODEL_CARD.md"),
    ShippedWeights("sim_rgb", "detector", "rgb", 224,
                   "EfficientNet-Lite0 from ImageNet weights, trained on cornell_look renders only "
                   "(grasp-station dataset --look cornell), object-wise train split", "SIM_RGB_MODEL_CARD.md"),
    ShippedWeights("ggcnn", "ggcnn", "depth", 300,
                   "synth_v2, object-wise train split (rendered scenes, depth)", "GGCNN_MODEL_CARD.md"),
    ShippedWeights("grconvnet", "grconvnet", "rgbd", 224,
                   "synth_v2, object-wise train split (rendered scenes, RGB-D)", "GRCONVNET_MODEL_CARD.md"),
    ShippedWeights("grconvnet_cornell_rgb", "grconvnet", "rgb", 224,
                   "cornell-aug224 (real Cornell images), image-wise split",
                   "GRCONVNET_CORNELL_RGB_MODEL_CARD.md"),
)}

DEFAULT = "default"
DEFAULT_WEIGHTS = SHIPPED[DEFAULT].path


def resolve_weights(spec: str | Path | None) -> Path:
    """A checkpoint path, or the name of shipped weights (:data:`SHIPPED`: ``"default"`` ->
    models/detector/default.pt, ``"ggcnn"``, ...); None: the default weights.

    An existing file, or a path with a folder, is itself; a shipped name is its file (missing or
    not: the error then names the shipped file); another bare name is ``models/detector/NAME.pt``
    when that file exists, else the path it spells (the loader's FileNotFoundError names it)."""
    if spec is None:
        return SHIPPED[DEFAULT].path
    p = Path(spec)
    if p.exists() or p.name != str(spec):
        return p
    if str(spec) in SHIPPED:
        return SHIPPED[str(spec)].path
    dropped = WEIGHTS_DIR / f"{spec}.pt"
    return dropped if dropped.is_file() else p


def shipped_at(path: str | Path) -> ShippedWeights | None:
    """The entry whose file ``path`` is (for a message saying how to make a missing one), or None."""
    p = Path(path)
    w = SHIPPED.get(p.stem)
    return w if w is not None and p == w.path else None
