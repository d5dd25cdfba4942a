"""Loader for the augmented Cornell set of the Chu/Xu/Vela preprocessing (docs/dataset_format.md,
'cornell-aug').

Layout (``root`` = e.g. ``cornell-aug224/``; ``Images/`` + ``Annotations/`` and ``.png`` accepted too)::

    images/pcdNNNNr_preprocessed_K.jpg        224x224 RGB, no depth; K = 1..8 augmentations
    annotations/pcdNNNNr_preprocessed_K.txt   one grasp per line: ``cls x1 y1 x2 y2``

The label convention, checked by drawing the labels on the images (docs/dataset_format.md):

* ``x1 y1 x2 y2`` is the grasp rectangle **turned back to angle 0** and centred on the rectangle's
  centre (not the bounding box of the rotated rectangle): ``x2 - x1`` = the opening (the Cornell
  edge p1 -> p2, along the closing axis), ``y2 - y1`` = the jaw (p2 -> p3).
* ``cls`` in 1..19 encodes the closing axis angle measured **counter-clockwise on screen** (y up):
  ``theta = -90 + 10 (cls - 1)`` degrees. Our angles (perception/grasp.py) turn the other way
  (y down), so ``angle_deg = -theta = 90 - 10 (cls - 1)``, wrapped to [-90, 90). This is the
  mirror of ``Grasp.from_ivalab`` (which reads our own exporter's files).

Splits never put two augmentations of one original image (``pcdNNNN``) on both sides:

* ``image``: a seeded random ``test_fraction`` of the originals (all their augmentations) is test.
* ``object``: Cornell shoots each object in a few consecutive images, so the originals, sorted by
  number, are cut into contiguous blocks of ``block`` originals and a seeded random set of blocks
  (about ``test_fraction`` of the originals) is test. Only an object that straddles a block
  boundary between a train and a test block can appear on both sides. With an object map
  (``object_map``: lines ``IMAGE OBJECT_ID [description]`` as in the Cornell loader) the split is
  by those object ids instead (``test_fraction`` of the objects).

The splits are a deterministic function of (originals, seed, test_fraction, block). The ones of
the full shared set are stored in ``cornell_aug_splits/{image,object}.json`` next to this module
(with a README saying how they were made); the loader uses a stored file when its settings match
and it lists every original found in ``root`` (restricted to those present), else computes the
split. ``dataset.split_source`` says which.
"""

from __future__ import annotations

import json
import random
import re
from pathlib import Path
from typing import Sequence

import cv2

from perception.datasets.common import (
    DataScan,
    GraspDatasetBase,
    GraspSample,
    ImageRecord,
    check_image_file,
    read_cls_boxes,
    read_image_file,
    split_ids,
)
from perception.grasp import DEFAULT_NUM_ANGLE_CLASSES, Grasp, class_to_angle

STEM = re.compile(r"^(pcd\d{4})r_preprocessed_(\d+)$")
SPLITS_DIR = Path(__file__).with_name("cornell_aug_splits")
SPLITS = ("image", "object")
DEFAULT_BLOCK = 20
IMAGE_EXTS = (".jpg", ".png", ".jpeg")


# ---- labels -------------------------------------------------------------------------------------
def cls_box_to_grasp(cls: int, x1: float, y1: float, x2: float, y2: float,
                     num_classes: int = DEFAULT_NUM_ANGLE_CLASSES, **kwargs) -> Grasp:
    """One ``cls x1 y1 x2 y2`` label of this set -> Grasp (the class counts counter-clockwise)."""
    return Grasp(((x1 + x2) / 2, (y1 + y2) / 2), -class_to_angle(int(cls), num_classes),
                 x2 - x1, y2 - y1, **kwargs)


def grasp_to_cls_box(g: Grasp, num_classes: int = DEFAULT_NUM_ANGLE_CLASSES) -> tuple[int, float, float, float, float]:
    """The inverse of :func:`cls_box_to_grasp` (class of the mirrored angle, the reset box)."""
    mirrored = Grasp(g.center_px, -g.angle_deg, g.opening_px, g.jaw_px)
    return mirrored.angle_class(num_classes), *g.reset_box()


def read_annotation(path: Path, num_classes: int = DEFAULT_NUM_ANGLE_CLASSES,
                    skipped: list[str] | None = None) -> list[Grasp]:
    """An annotation file -> grasps. Lines that are not ``cls x1 y1 x2 y2`` with cls in 1..R,
    finite numbers and x2 > x1, y2 > y1 are skipped (and listed in ``skipped``); a missing file
    is no grasps."""
    return [cls_box_to_grasp(cls, x1, y1, x2, y2, num_classes)
            for cls, x1, y1, x2, y2 in read_cls_boxes(path, num_classes, skipped)]


# ---- splits -------------------------------------------------------------------------------------
def original_of(stem: str) -> str:
    """``pcd0100r_preprocessed_3`` -> ``pcd0100`` (the original Cornell image)."""
    m = STEM.match(stem)
    if not m:
        raise ValueError(f"{stem!r} is not a pcdNNNNr_preprocessed_K name")
    return m.group(1)


def image_split(originals: Sequence[str], seed: int = 0, test_fraction: float = 0.2) -> tuple[list[str], list[str]]:
    """(train, test) originals: a seeded random ``test_fraction`` of them is test."""
    return split_ids(originals, test_fraction, seed)


def object_split(originals: Sequence[str], seed: int = 0, test_fraction: float = 0.2,
                 block: int = DEFAULT_BLOCK) -> tuple[list[str], list[str]]:
    """(train, test) originals: contiguous blocks of ``block`` originals (sorted by number), a
    seeded random set of blocks with about ``test_fraction`` of the originals is test (blocks
    shrink to the test part's size on sets smaller than ``block / test_fraction``)."""
    if block < 1:
        raise ValueError(f"block must be >= 1, got {block}")
    ids = sorted(set(originals))
    if len(ids) < 2:
        return ids, []
    target = max(1, int(round(test_fraction * len(ids))))
    block = min(block, target)                              # a small set: blocks no larger than the test part
    blocks = [ids[i:i + block] for i in range(0, len(ids), block)]
    order = list(range(len(blocks)))
    random.Random(seed).shuffle(order)
    test: set[str] = set()
    for b in order:
        n = len(blocks[b])
        if not test or len(test) + n <= target + n // 2:   # take a block unless it overshoots by over half
            test.update(blocks[b])
        if len(test) >= target:
            break
    if len(test) == len(ids):                               # never an empty train part
        test -= set(blocks[order[-1]])
    return [i for i in ids if i not in test], [i for i in ids if i in test]


def compute_split(kind: str, originals: Sequence[str], seed: int = 0, test_fraction: float = 0.2,
                  block: int = DEFAULT_BLOCK) -> dict:
    """The split file's content: settings, ``train`` and ``test`` (original ids)."""
    if kind == "image":
        train, test = image_split(originals, seed, test_fraction)
    elif kind == "object":
        train, test = object_split(originals, seed, test_fraction, block)
    else:
        raise ValueError(f"cornell-aug split must be one of {SPLITS}, got {kind!r}")
    d = {"format": "cornell-aug-split", "split": kind, "seed": seed, "test_fraction": test_fraction}
    if kind == "object":
        d["block"] = block
    d.update({"originals": len(set(originals)), "train": train, "test": test})
    return d


def write_split_files(originals: Sequence[str], out_dir: Path, seed: int = 0, test_fraction: float = 0.2,
                      block: int = DEFAULT_BLOCK) -> list[Path]:
    """Write ``image.json`` and ``object.json`` for these originals into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for kind in SPLITS:
        p = out_dir / f"{kind}.json"
        p.write_text(json.dumps(compute_split(kind, originals, seed, test_fraction, block), indent=1) + "\n")
        paths.append(p)
    return paths


def stored_split(kind: str, originals: Sequence[str], seed: int, test_fraction: float, block: int,
                 splits_dir: Path | None = SPLITS_DIR) -> tuple[list[str], list[str]] | None:
    """The stored split restricted to ``originals``, if a file with these settings lists them all."""
    if splits_dir is None:
        return None
    p = Path(splits_dir) / f"{kind}.json"
    if not p.is_file():
        return None
    try:
        d = json.loads(p.read_text())
        train, test = set(d["train"]), set(d["test"])
        same = (d["seed"] == seed and abs(float(d["test_fraction"]) - test_fraction) < 1e-12
                and (kind != "object" or d.get("block") == block))
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{p}: not a cornell-aug split file ({e})") from None
    ids = set(originals)
    if not same or not ids <= (train | test):
        return None
    return sorted(ids & train), sorted(ids & test)


# ---- the loader ---------------------------------------------------------------------------------
class CornellAugDataset(GraspDatasetBase):
    """The augmented Cornell set: RGB only (``depth_m`` is None: train with ``input_mode='rgb'``)."""

    def __init__(self, root, split: str | None = "image", part: str = "all", seed: int = 0,
                 test_fraction: float = 0.2, block: int = DEFAULT_BLOCK, object_map=None,
                 num_angle_classes: int = DEFAULT_NUM_ANGLE_CLASSES, splits_dir: Path | None = SPLITS_DIR):
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"cornell-aug directory not found: {self.root}")
        self.image_dir = next((self.root / n for n in ("images", "Images") if (self.root / n).is_dir()), None)
        self.ann_dir = next((self.root / n for n in ("annotations", "Annotations") if (self.root / n).is_dir()), None)
        if self.image_dir is None or self.ann_dir is None:
            raise FileNotFoundError(f"{self.root}: expected images/ and annotations/ (pcdNNNNr_preprocessed_K "
                                    "files): not a cornell-aug layout")
        if part not in ("train", "test", "all"):
            raise ValueError(f"part must be train, test or all, got {part!r}")
        split = split or "image"
        if split not in SPLITS:
            raise ValueError(f"cornell-aug splits are {' and '.join(SPLITS)} (by original image), got {split!r}")
        self.num_angle_classes = num_angle_classes
        self.images: dict[str, Path] = {}
        for p in sorted(self.image_dir.iterdir()):
            if p.suffix.lower() in IMAGE_EXTS and STEM.match(p.stem) and p.stem not in self.images:
                self.images[p.stem] = p
        if not self.images:
            raise FileNotFoundError(f"{self.image_dir}: no pcdNNNNr_preprocessed_K images")
        self.object_map = {}
        if object_map is not None:
            from perception.datasets.cornell import read_object_map
            self.object_map = read_object_map(object_map)
        self.object_names = {oid: desc for oid, desc in self.object_map.values()}
        stems = sorted(self.images, key=lambda s: (original_of(s), int(STEM.match(s).group(2))))
        records = []
        for s in stems:
            oid = self.object_map.get(original_of(s)[3:])
            records.append(ImageRecord(s, (oid[0],) if oid else ()))
        self.originals = sorted({original_of(s) for s in stems})
        self.split, self.part, self.seed = split, part, seed
        self.split_source = "none (part all)"
        if part == "all":
            self.records = records
            self._scan_labels()
            return
        if split == "object" and self.object_map:
            missing = [o for o in self.originals if o[3:] not in self.object_map]
            if missing:
                raise ValueError(f"object map has no entry for {len(missing)} originals, e.g. {missing[:5]}")
            _, test_objs = split_ids({r.object_ids[0] for r in records}, test_fraction, seed)
            test_objs = set(test_objs)
            test = {original_of(r.image_id) for r in records if r.object_ids[0] in test_objs}
            self.split_source = "object map"
        else:
            got = stored_split(split, self.originals, seed, test_fraction, block, splits_dir)
            if got is not None:
                test = set(got[1])
                self.split_source = str(Path(splits_dir) / f"{split}.json")
            else:
                test = set(compute_split(split, self.originals, seed, test_fraction, block)["test"])
                self.split_source = "computed"
        keep_test = part == "test"
        self.records = [r for r in records if (original_of(r.image_id) in test) == keep_test]
        self._scan_labels()

    def _scan_labels(self) -> None:
        """The part's annotation files read now (small), the images checked present: a corrupt
        file is refused naming it, and the skipped lines are counted (``scan``)."""
        self.scan = DataScan()
        for rec in self.records:
            check_image_file(self.images[rec.image_id])
            skipped: list[str] = []
            n = len(read_annotation(self.ann_dir / f"{rec.image_id}.txt", self.num_angle_classes, skipped))
            self.scan.add(n, skipped)

    def load(self, rec: ImageRecord) -> GraspSample:
        p = self.images[rec.image_id]
        img = read_image_file(p, cv2.IMREAD_COLOR)
        rgb = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        oid = rec.object_ids[0] if rec.object_ids else None
        grasps = read_annotation(self.ann_dir / f"{rec.image_id}.txt", self.num_angle_classes)
        if oid is not None:
            grasps = [Grasp(g.center_px, g.angle_deg, g.opening_px, g.jaw_px, object_id=oid) for g in grasps]
        return GraspSample(rec.image_id, rgb, None, grasps, rec.object_ids)
