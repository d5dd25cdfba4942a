"""Training GG-CNN or GR-ConvNet on our data, with our detector's training run.

    from perception.train import TrainOptions
    from perception.peers.train import train_peer
    summary = train_peer(TrainOptions(model="ggcnn", data="data/synth_v2", out="runs/ggcnn", minutes=60))

Everything but the network is perception/train.py's: the dataset loaders and splits
(``setup_data``), the paper augmentation (perception/datasets/common.py), AdamW with warm-up and
cosine decay over ``--epochs`` or the ``--minutes`` budget (``Schedule``, ``Clock``), the
training step, ``log.csv`` (``TrainLog``, here with the four map losses), ``last.pt`` every
``--ckpt-minutes`` (atomic) and ``--resume`` (step, optimiser, schedule, RNG and data order),
the fp16 ``model.pt`` and the held-out evaluation with the paper's metric
(perception/evaluate.py). This module only says what differs (a :class:`Network`): the config
(:class:`MapConfig` from ``--model`` / ``--input-mode`` / ``--input-size``), the network, the
label maps as training targets (perception/peers/inputs.py ``MapTrainSet``) and the checkpoint
format (perception/peers/detector.py).

GG-CNN needs depth: a dataset without depth (``cornell-aug``: RGB only) is refused with one line,
as is any depth input for it (GR-ConvNet: train ``--input-mode rgb`` on it).
"""

from __future__ import annotations

import torch

from perception.peers.config import ARCHS, MapConfig, build_network, get_peer_config
from perception.peers.detector import (
    MapDetector,
    load_map_checkpoint,
    save_map_checkpoint,
)
from perception.peers.inputs import MapTrainSet
from perception.train import Network, TrainingInputError, TrainLog, TrainOptions, train

PEER_LOG_FIELDS = ["step", "epoch", "loss", "loss_pos", "loss_cos", "loss_sin", "loss_width", "lr",
                   "images_per_s", "elapsed_s"]
DETECTOR_ONLY = {"preset": "default", "backbone_checkpoint": None}


class PeerLog(TrainLog):
    fields = PEER_LOG_FIELDS

    def losses_text(self, row: dict) -> str:
        return (f"(pos {row.get('loss_pos', 0):.4f} cos {row.get('loss_cos', 0):.4f} "
                f"sin {row.get('loss_sin', 0):.4f} width {row.get('loss_width', 0):.4f})")


def peer_config(opts: TrainOptions, state: dict | None) -> MapConfig:
    """The network to train: the resumed checkpoint's (which must be of ``opts.model``), else
    the preset of ``opts.model`` with ``--input-mode`` / ``--input-size``."""
    if state is not None:
        cfg = MapConfig.from_dict(state["config"])
        if cfg.name != opts.model:
            raise TrainingInputError(f"--resume: {opts.out}/last.pt is a {cfg.name} run, not {opts.model}")
        return cfg
    for k, default in DETECTOR_ONLY.items():
        if getattr(opts, k) != default:
            raise TrainingInputError(f"{k.replace('_', '-')} is an option of our detector, not of {opts.model}")
    try:
        return get_peer_config(opts.model, input_mode=opts.input_mode, input_size=opts.input_size)
    except ValueError as e:
        raise TrainingInputError(str(e)) from None


def refuse_without_depth(cfg: MapConfig, has_depth: bool, data) -> None:
    """One line when the network needs depth and the data has none."""
    if cfg.needs_depth and not has_depth:
        hint = (" train GR-ConvNet on it instead (--model grconvnet --input-mode rgb)" if cfg.name == "ggcnn"
                else " pass --input-mode rgb")
        raise TrainingInputError(f"{data}: the images have no depth (RGB only), but {cfg.name} takes "
                                 f"{cfg.input_mode} input:{hint}")


def peer_train_set(base, cfg: MapConfig, augment, seed: int = 0) -> MapTrainSet:
    refuse_without_depth(cfg, base[0].depth_m is not None, getattr(base, "root", "the dataset"))
    return MapTrainSet(base, cfg, augment, seed)


def build_peer(cfg: MapConfig, opts: TrainOptions, device: torch.device):
    model = build_network(cfg).to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=opts.lr, weight_decay=opts.weight_decay)
    return model, opt


def _inference(model: torch.nn.Module, cfg: MapConfig, num_threads: int) -> MapDetector:
    return MapDetector(model, cfg, num_threads=num_threads)


PEERS = Network(models=ARCHS, config=peer_config, build=build_peer, train_set=peer_train_set,
                load_checkpoint=load_map_checkpoint, save_checkpoint=save_map_checkpoint,
                inference=_inference, load_detector=MapDetector.from_pretrained, log=PeerLog)


def train_peer(opts: TrainOptions, command: str | None = None) -> dict:
    """Train (or resume) ``opts.model`` ("ggcnn" | "grconvnet") into ``opts.out``; the summary
    (perception/train.py ``train``: the same files, the same held-out evaluation)."""
    if opts.model not in ARCHS:
        raise TrainingInputError(f"--model {opts.model!r}: the peers are {', '.join(ARCHS)}")
    return train(opts, command, network=PEERS)
