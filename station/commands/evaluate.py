"""``grasp-station eval``: evaluate a detector with the paper's metric on a held-out split.

    grasp-station eval --weights runs/default_v1/model.pt --data data/synth_v1 --split object --out runs/default_v1/eval

Top-1 accuracy at Jaccard 0.25 .. 0.40, miss rate vs false positives per image, per object
(perception/evaluate.py). ``--weights`` may also be a GG-CNN / GR-ConvNet checkpoint (``grasp-station
train --model ggcnn|grconvnet``, docs/peers.md): the kind is read from the file. With ``--out``:
``eval.json``, ``miss_rate_vs_fppi.png`` and ``examples.png`` (``--examples`` test images spread
over the split with their top-3 detections and ground truth: the same images for every detector)
there, each written atomically once the evaluation is done. ``--max-images N --spread`` evaluates N
images spread evenly over the part (the sample of ``train --val-images N``) instead of the first N;
``--null-rule`` / ``--null-fallback`` change the decoding of the checkpoint. Bad input (a missing data directory, a missing,
truncated or tampered checkpoint, a file where OUT should be) is one line and exit status 2,
before anything is written.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from station.commands.common import (
    Parser,
    UsageError,
    add_weights,
    data_part,
    dataset_args,
    existing_file,
    non_negative_int,
    output_dir,
    plural,
    positive_int,
    run,
    shown_path,
)

PROG = "grasp-station eval"


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, description=__doc__.split("\n")[0])
    add_weights(p)
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument("--format", default="ours", choices=("ours", "cornell", "ivalab", "cornell-aug"),
                   help="dataset layout (docs/dataset_format.md); cornell-aug is RGB only")
    p.add_argument("--split", default="object", choices=("object", "image", "imagesets"),
                   help="object-wise (default), image-wise, or ivalab's ImageSets files (docs/metric.md)")
    p.add_argument("--part", default="test", choices=("test", "train", "all"),
                   help="which part of the split is evaluated (default test)")
    p.add_argument("--object-map", default=None, help="Cornell: image -> object id mapping file (z.txt)")
    p.add_argument("--max-images", type=positive_int, default=None,
                   help="evaluate this many images: the first ones, or with --spread spread evenly over the part")
    p.add_argument("--spread", action="store_true",
                   help="with --max-images N: N images spread evenly over the part (the sample of train "
                        "--val-images N), not the first N")
    p.add_argument("--out", default=None, help="directory for eval.json, miss_rate_vs_fppi.png, examples.png")
    p.add_argument("--examples", type=non_negative_int, default=8,
                   help="with --out: draw this many test images with their detections (examples.png)")
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads (default 1)")
    p.add_argument("--null-rule", default=None, choices=("best", "total"),
                   help="decoding: reject a proposal when null is its best class (best, the paper's) or "
                        "when p(null) > 1/2 (total); default: the checkpoint's")
    p.add_argument("--null-fallback", type=non_negative_int, default=None, metavar="N",
                   help="decoding: where the null rule rejects every proposal, keep the N least-null ones "
                        "(0: none, the paper's); default: the checkpoint's")
    return p


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)

    def body() -> int:
        from perception.datasets import open_dataset
        from perception.detector import CheckpointError, Detector
        from perception.evaluate import draw_examples, evaluate, report
        from perception.peers import MapDetector, is_map_checkpoint
        from perception.weights import resolve_weights

        dataset_args(args.data, args.object_map)
        if args.spread and not args.max_images:
            raise UsageError("--spread: spreads the --max-images N evaluated images over the part: pass --max-images")
        decoding = {k: v for k, v in (("null_rule", args.null_rule), ("null_fallback", args.null_fallback))
                    if v is not None}
        out = output_dir(args.out) if args.out else None
        weights = resolve_weights(args.weights)     # also "ggcnn" / "grconvnet" (perception/weights.py)
        if args.weights is not None:
            existing_file(weights, "weights file")
        try:
            if is_map_checkpoint(weights):       # GG-CNN / GR-ConvNet (perception/peers)
                if decoding:
                    option = "--" + next(iter(decoding)).replace("_", "-")
                    raise UsageError(f"{option}: {weights} is a peer network (no null class); "
                                     "the option is our detector's")
                det = MapDetector.from_pretrained(weights, num_threads=args.threads)
            else:
                det = Detector.from_pretrained(weights, num_threads=args.threads,
                                               overrides=decoding or None)
        except CheckpointError as e:
            raise UsageError(str(e).splitlines()[0]) from None
        if args.format == "cornell-aug" and det.cfg.input_mode != "rgb":
            raise UsageError(f"{weights}: the {det.cfg.name!r} detector takes {det.cfg.input_mode!r} input, but "
                             "cornell-aug images have no depth: evaluate an RGB detector (train --input-mode rgb)")
        # the data (its annotation files read now: a corrupt one, or a part with no images or
        # no labels, is refused before any image is evaluated)
        kw = ({"object_map": args.object_map} if args.format in ("cornell", "cornell-aug") and args.object_map
              else {})
        try:
            ds = open_dataset(args.data, args.format, args.split, args.part, **kw)
        except ValueError as e:  # a bad manifest, split or object map
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise UsageError(msg if str(args.data) in msg else f"{args.data}: {msg}") from None
        data_part(ds, args.data, f"{args.split}-wise {args.part} part", "evaluate")
        if args.spread:
            from perception.validation import Strided
            ds = Strided(ds, args.max_images)
        name = shown_path(weights)
        n = min(len(ds), args.max_images or len(ds))
        print(f"evaluating {name} (preset {det.cfg.name!r}, {det.cfg.input_mode} input) on "
              f"{plural(n, f'{args.split}-wise {args.part} image')} of {args.data}")
        res = evaluate(det, ds, args.max_images)
        res.update({"weights": name, "data": str(args.data),
                    "format": args.format, "split": args.split, "part": args.part, "preset": det.cfg.name,
                    "null_rule": getattr(det.cfg, "null_rule", None),
                    "null_fallback": getattr(det.cfg, "null_fallback", None), "spread": args.spread})
        title = f"{Path(weights).name} ({det.cfg.name}), {args.split}-wise {args.part} split"
        report(res, Path(out) if out else None, title)
        if out and args.examples:
            draw_examples(det, ds, Path(out) / "examples.png", f"{title} (ground truth green)",
                          args.examples, args.max_images)
            print(f"wrote {Path(out) / 'examples.png'}")
        return 0

    return run(PROG, body)
