"""``grasp-station train``: train the multi-grasp detector (or a peer: GG-CNN, GR-ConvNet), resumable.

    grasp-station train --data data/synth_v1 --preset default --out runs/default_v1 --minutes 90
    grasp-station train --model ggcnn --data data/synth_v2 --out runs/ggcnn_v2 --minutes 60
    grasp-station train --data CORNELL --format cornell-aug --init runs/synth_rgb/model.pt ...   (fine-tune)
    grasp-station train --data CORNELL --format cornell-aug --mix-data data/synth_v2 ...      (mixed batches)

The training itself is perception/train.py (``train(TrainOptions(...))``): the paper's
augmentation, AdamW with warm-up + cosine decay over ``--epochs`` or the ``--minutes`` budget,
``log.csv`` / ``run.json`` / ``summary.json``, ``last.pt`` every ``--ckpt-minutes`` (``--resume``
continues it mid-epoch), the fp16 ``model.pt`` and the held-out evaluation ``eval_<split>/``.
``--model ggcnn|grconvnet`` trains a peer network (docs/peers.md) with the same run, data and
evaluation (perception/peers/train.py); GG-CNN needs depth, so RGB-only data is refused.
``--init WEIGHTS`` starts a new run from trained detector weights (their network; the input size
may change); ``--mix-data DIR`` adds a second dataset's train part (``--mix-format``) as
``--mix-fraction`` of every epoch's samples, in the same batches; evaluation stays on ``--data``.
``--set FIELD=VALUE`` changes one field of the preset's network config (an ablation; a new run only).
Bad input (a missing data directory, a file where OUT should be, a resume file that is not a
training checkpoint, no training images) is one line and exit status 2, before anything is written.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from station.commands.common import (
    Parser,
    UsageError,
    data_part,
    dataset_args,
    existing_file,
    float_in,
    int_in,
    non_negative_int,
    note,
    output_dir,
    positive_float,
    positive_int,
    run,
    seed_int,
)

PROG = "grasp-station train"
MODELS = ("detector", "ggcnn", "grconvnet")
DEFAULT_LR = {"detector": 2e-3, "ggcnn": 1e-3, "grconvnet": 1e-3}   # the peers: their papers' Adam lr


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, description=__doc__.split("\n")[0])
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument("--model", default="detector", choices=MODELS,
                   help="our detector (default), or a peer: GG-CNN, GR-ConvNet (docs/peers.md)")
    p.add_argument("--format", default="ours", choices=("ours", "cornell", "ivalab", "cornell-aug"),
                   help="dataset layout (docs/dataset_format.md); cornell-aug is RGB only")
    p.add_argument("--preset", default=None, choices=("default", "paper", "lite0_rgb", "lite0_rgd"),
                   help="our detector's preset (default: default; lite0_rgb / lite0_rgd: EfficientNet-Lite0 "
                        "from ImageNet weights, RGB for real images / RG-D for the station)")
    p.add_argument("--input-mode", default=None, choices=("rgd", "rgb", "rgbd", "depth"),
                   help="override the preset's input (ablation); depth: the peers only "
                        "(ggcnn: depth; grconvnet: rgbd, depth or rgb)")
    p.add_argument("--input-size", type=int_in(16, 4096), default=None,
                   help="override the preset's input size (detector: a multiple of 16; ggcnn: of 12, "
                        "default 300; grconvnet: of 4, default 224)")
    p.add_argument("--backbone-checkpoint", default=None, help="local torchvision backbone weights")
    p.add_argument("--out", required=True, help="run directory (checkpoints, logs)")
    p.add_argument("--split", default="object", choices=("object", "image", "imagesets"),
                   help="object-wise (default), image-wise, or ivalab's ImageSets files: training uses "
                        "its train part, the held-out evaluation its test part")
    p.add_argument("--object-map", default=None, help="Cornell: image -> object id mapping file")
    p.add_argument("--epochs", type=positive_float, default=None, help="epochs (default 20 if no --minutes)")
    p.add_argument("--minutes", type=positive_float, default=None, help="training time budget")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--batch-size", type=positive_int, default=8, help="images per step (default 8)")
    p.add_argument("--lr", type=float_in(0.0), default=None,
                   help="peak learning rate (default 2e-3; the peers 1e-3)")
    p.add_argument("--weight-decay", type=float_in(0.0), default=1e-4, help="AdamW weight decay (default 1e-4)")
    p.add_argument("--warmup", type=non_negative_int, default=150, help="warm-up steps")
    p.add_argument("--workers", type=non_negative_int, default=1,
                   help="DataLoader workers (1-2 on this machine)")
    p.add_argument("--threads", type=positive_int, default=1,
                   help="torch threads (1: on a shared 2-core machine, 2 threads measured 4x slower)")
    p.add_argument("--seed", type=seed_int, default=0, help="random seed (default 0)")
    p.add_argument("--max-images", type=positive_int, default=None, help="use at most this many train images")
    p.add_argument("--log-every", type=positive_int, default=20,
                   help="steps per progress line and log.csv row (default 20)")
    p.add_argument("--ckpt-minutes", type=float_in(0.0), default=5.0,
                   help="minutes between OUT/last.pt checkpoints (default 5; 0: every step)")
    p.add_argument("--no-augment", action="store_true", help="train without the paper's augmentation")
    p.add_argument("--eval-max-images", type=positive_int, default=None,
                   help="the held-out evaluation's images (default: the whole test part)")
    p.add_argument("--no-eval", action="store_true", help="no held-out evaluation at the end")
    p.add_argument("--val-images", type=non_negative_int, default=0,
                   help="validation curve: evaluate this many held-out images, spread over the "
                        "split's test part, every --val-minutes of training (default 0: off)")
    p.add_argument("--val-minutes", type=float_in(0.01), default=10.0,
                   help="minutes of training between validation points (default 10; their time "
                        "is not counted in --minutes)")
    p.add_argument("--device", default="cpu", help="torch device (default cpu; cuda, cuda:0, ...)")
    p.add_argument("--init", default=None, metavar="WEIGHTS",
                   help="start from these detector weights (a path or a shipped name): fine-tuning")
    p.add_argument("--mix-data", default=None, metavar="DIR",
                   help="a second dataset whose train part is mixed into every epoch")
    p.add_argument("--mix-format", default="ours", choices=("ours", "cornell", "ivalab", "cornell-aug"),
                   help="--mix-data's layout (default ours)")
    p.add_argument("--mix-fraction", type=float_in(0.01, 0.99), default=0.5,
                   help="share of each epoch's samples from --mix-data (default 0.5)")
    p.add_argument("--box-loss-weight", type=positive_float, default=1.0,
                   help="weight of the second stage's box-regression loss in the sum (default 1; "
                        "--resume keeps the run's)")
    p.add_argument("--set", dest="config_set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a field of the preset's network config, for ablations (repeatable; "
                        "tuples as comma lists: --set backbone_widths=12,24,32,64,96 --set "
                        "anchor_sizes=16,28,48); a new run from scratch only")
    return p


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)

    def body() -> int:
        import torch

        from perception.detector import CheckpointError
        from perception.model.efficientnet_lite import PretrainedWeightsError
        from perception.train import TrainingInputError, TrainOptions, train

        dataset_args(args.data, args.object_map)
        if args.mix_data:
            dataset_args(args.mix_data, None)
        if args.backbone_checkpoint:
            existing_file(args.backbone_checkpoint, "backbone checkpoint")
        if args.model != "detector":
            from perception.peers.train import train_peer as train
            mode = _check_peer(args)
        else:
            args.preset = args.preset or "default"
            if args.input_size is not None and args.input_size % 16:
                raise UsageError(f"--input-size: {args.input_size} is not a multiple of 16")
            if args.input_mode == "depth":
                raise UsageError("--input-mode depth: our detector takes rgd, rgb or rgbd input (depth alone: "
                                 "--model ggcnn or grconvnet)")
            mode = _check_init(args) if args.init else _check_resume(args) if args.resume else None
            if mode is None:
                mode = _check_config(args)
        if args.lr is None:
            args.lr = DEFAULT_LR[args.model]
        if args.model != "detector" and (args.init or args.mix_data or args.box_loss_weight != 1.0
                                         or args.config_set):
            option = ("init" if args.init else "mix-data" if args.mix_data else "set" if args.config_set
                      else "box-loss-weight")
            raise UsageError(f"--{option}: an option of our detector, not of --model {args.model}")
        if args.mix_data and args.mix_format == "cornell-aug" and mode != "rgb":
            raise UsageError(f"--mix-format cornell-aug: those images have no depth, so the {mode!r} input "
                             "cannot be made: pass --input-mode rgb")
        if args.format == "cornell-aug":
            if mode != "rgb" and args.model == "ggcnn":
                raise UsageError("--model ggcnn: GG-CNN takes depth images, but cornell-aug images are RGB only "
                                 "(no depth): train --model grconvnet --input-mode rgb on them")
            if mode != "rgb":
                what = f"{args.preset!r} preset" if args.model == "detector" else f"{args.model} network"
                raise UsageError(f"--format cornell-aug: the images have no depth, so the {mode!r} input of the "
                                 f"{what} cannot be made: pass --input-mode rgb")
            if args.object_map:
                raise UsageError("--object-map: train reads it only with --format cornell (cornell-aug's "
                                 "object-wise split is by blocks of consecutive originals)")
        out = output_dir(args.out)
        if args.resume:
            existing_file(out / "last.pt", "--resume: checkpoint")     # a peer's (ours: _check_resume)
        try:
            torch.device(args.device)
        except RuntimeError:
            raise UsageError(f"--device: {args.device!r} is not a torch device (cpu, cuda, cuda:0, ...)") from None
        _check_data(args)
        opts = TrainOptions(**vars(args))
        try:
            train(opts, command=" ".join([PROG, *argv]))
        except (CheckpointError, TrainingInputError, PretrainedWeightsError) as e:
            raise UsageError(str(e).splitlines()[0]) from None
        return 0

    return run(PROG, body)


def _check_data(args) -> None:
    """The parts the run reads (train; test for the held-out evaluation and --val-images; the
    --mix-data train part), opened now with their annotation files: a corrupt or empty file, a
    part without images or labels is refused before anything is written under OUT, and
    skipped annotation lines are said once."""
    from perception.datasets import open_dataset

    parts = [(args.data, args.format, "train", "train on")]
    if args.mix_data:
        parts.append((args.mix_data, args.mix_format, "train", "mix in (--mix-data)"))
    if not args.no_eval or args.val_images:       # may be empty: then no held-out evaluation (said)
        parts.append((args.data, args.format, "test", None))
    for data, fmt, part, verb in parts:
        kw = {"object_map": args.object_map} if fmt == "cornell" and args.object_map and data == args.data else {}
        try:
            ds = open_dataset(data, fmt, args.split, part, **kw)
        except ValueError as e:
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise UsageError(msg if str(data) in msg else f"{data}: {msg}") from None
        if verb is not None:
            data_part(ds, data, f"{args.split}-wise {part} part", verb)
        elif ds.scan is not None and ds.scan.skipped_line(data):
            note(ds.scan.skipped_line(data))


def _check_config(args) -> str:
    """The preset with ``--input-mode`` / ``--input-size`` / ``--set`` applied must be a network;
    its input mode. ``--set`` builds a new network, so a resumed run (its own config) refuses it."""
    from perception.config import get_config
    from perception.train import config_overrides

    if args.config_set and args.resume:
        raise UsageError("--set: --resume continues OUT/last.pt with its own network; --set starts a new one")
    try:
        return get_config(args.preset, **config_overrides(args)).input_mode
    except (TypeError, ValueError) as e:
        raise UsageError(f"--set: {e}") from None


def _check_resume(args) -> str:
    """``--resume``'s checks before the data's (the run keeps its own network, so the preset's
    input mode does not apply); the resumed run's input mode."""
    from perception.detector import CheckpointError, load_checkpoint
    from perception.peers import is_map_checkpoint

    if args.config_set:
        raise UsageError("--set: --resume continues OUT/last.pt with its own network; --set starts a new one")
    path = existing_file(Path(args.out) / "last.pt", "--resume: checkpoint")
    try:
        if is_map_checkpoint(path):
            raise UsageError(f"--resume: {path} is a GG-CNN / GR-ConvNet run: pass its --model (ggcnn or grconvnet)")
        mode = load_checkpoint(path)["config"]["input_mode"]
    except (CheckpointError, KeyError, TypeError) as e:
        raise UsageError(f"--resume: {str(e).splitlines()[0] if str(e) else f'{path} is not a training checkpoint'}") from None
    if args.input_mode and args.input_mode != mode:
        raise UsageError(f"--input-mode {args.input_mode}: the resumed run ({path}) takes {mode!r} input")
    return mode


def _check_init(args) -> str:
    """``--init``'s checks (a readable detector checkpoint, a new run); its input mode."""
    from perception.detector import CheckpointError, resolve_weights
    from perception.train import init_config

    if args.resume:
        raise UsageError("--init starts a new run from weights; --resume continues OUT/last.pt: pass one")
    if args.preset != "default" or args.backbone_checkpoint or args.config_set:
        raise UsageError("--init: the weights fix the network; --preset / --backbone-checkpoint / --set do not apply")
    path = existing_file(resolve_weights(args.init), "--init weights")
    try:
        mode = init_config(path).input_mode
    except CheckpointError as e:
        raise UsageError(f"--init: {str(e).splitlines()[0]}") from None
    if args.input_mode and args.input_mode != mode:
        raise UsageError(f"--input-mode {args.input_mode}: the --init weights ({path}) take {mode!r} input")
    return mode


def _check_peer(args) -> str:
    """The options of a peer network (``--model ggcnn|grconvnet``); its input mode."""
    from perception.peers import get_peer_config

    if args.preset is not None:
        raise UsageError(f"--preset: an option of our detector, not of --model {args.model}")
    if args.backbone_checkpoint:
        raise UsageError(f"--backbone-checkpoint: an option of our detector, not of --model {args.model}")
    args.preset = "default"
    try:
        return get_peer_config(args.model, input_mode=args.input_mode, input_size=args.input_size).input_mode
    except ValueError as e:
        raise UsageError(f"--model {args.model}: {e}") from None
