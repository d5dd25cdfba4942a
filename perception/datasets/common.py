"""What every loader returns, the split helpers, and the paper's augmentation.

A loader is a sequence of :class:`GraspSample` (lazy: files are read in ``__getitem__``) with
``records`` (image id + object ids, read without touching the images) and ``object_names``.

Augmentation (docs/method.md, 'Training'; the reference crops 351, rotates by 0-360 degrees,
crops 320 with a +-50 px shift and resizes to 227): here one random similarity per sample,
composed with the preset's crop + resize into a single 2x3 map (perception/preprocess.py), so the
image is resampled once. The map rotates the crop about its centre by U(0, 360) degrees, shifts
it by U(-max_shift, max_shift) crop pixels in x and y (default 50 px of the 480 crop, as the
reference's 50 of 351) and scales by a log-uniform factor in [1/s, s].
Labels are transformed with the same map (corners, so angles turn with the image); grasps whose
centre leaves the network input are dropped.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from perception.config import DetectorConfig
from perception.grasp import Grasp, angle_to_class
from perception.preprocess import (
    angle_rotation_matrix,
    base_transform,
    compose,
    make_input,
    transform_grasps,
)


class DatasetError(ValueError):
    """A dataset file that is corrupt, empty or unreadable; the message names it and says what is
    wrong. Bad input (``bad_input``): the command line prints it as one line, exit status 2."""

    bad_input = True


@dataclass
class DataScan:
    """What a loader found in its part's annotation files when it opened them (before any image
    is read): images, labels (positive grasps), and the annotation lines it skipped (not a
    label: malformed, out of range, NaN), with the first one as an example."""

    images: int = 0
    labels: int = 0
    skipped: int = 0
    skipped_files: int = 0
    example: str = ""
    what: str = "annotation line"

    def add(self, n_labels: int, skipped: list[str]) -> None:
        self.images += 1
        self.labels += n_labels
        if skipped:
            self.skipped += len(skipped)
            self.skipped_files += 1
            self.example = self.example or skipped[0]

    def skipped_line(self, root) -> str | None:
        """One line saying what was skipped, or None."""
        if not self.skipped:
            return None
        s = "" if self.skipped == 1 else "s"
        f = "" if self.skipped_files == 1 else "s"
        return (f"{root}: skipped {self.skipped} {self.what}{s} in {self.skipped_files} file{f} "
                f"(not a label; e.g. {self.example})")


def read_text_file(path: Path, what: str = "annotation file") -> str:
    """A dataset text file's text, or DatasetError naming it (unreadable, not text)."""
    try:
        return Path(path).read_text()
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: not a text file, expected an {what}") from None
    except OSError as e:
        raise DatasetError(f"{path}: cannot read the {what} ({e.strerror or e})") from None


def check_image_file(path: Path, what: str = "image") -> None:
    """An image a loader will read: present and not empty (decoded later, when loaded)."""
    try:
        size = Path(path).stat().st_size
    except OSError:
        raise DatasetError(f"{path}: {what} not found") from None
    if size == 0:
        raise DatasetError(f"{path}: empty file, expected an {what}")


def read_image_file(path: Path, flags: int, what: str = "image") -> np.ndarray:
    """cv2.imread, or DatasetError naming the file (missing, empty, not an image)."""
    import cv2

    img = cv2.imread(str(path), flags)
    if img is None:
        if not Path(path).is_file():
            raise DatasetError(f"{path}: {what} not found")
        raise DatasetError(f"{path}: cannot read the {what} (empty, truncated or not an image)")
    return img


@dataclass
class ImageRecord:
    image_id: str
    object_ids: tuple[int, ...] = ()


@dataclass
class GraspSample:
    image_id: str
    rgb: np.ndarray                      # (H, W, 3) uint8
    depth_m: np.ndarray | None           # (H, W) float32 metres, 0 = missing
    grasps: list[Grasp]                  # positive rectangles, camera pixels
    object_ids: tuple[int, ...] = ()
    label: np.ndarray | None = None      # (H, W) object id per pixel, 0 = background (if known)
    negatives: list[Grasp] = field(default_factory=list)


class GraspDatasetBase:
    """Common interface of the loaders. ``scan``: what opening the part's annotation files found
    (a corrupt one raises DatasetError there, before any image is read or anything written)."""

    records: list[ImageRecord]
    object_names: dict[int, str]
    scan: DataScan | None = None

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, i: int) -> GraspSample:
        return self.load(self.records[i])

    def load(self, rec: ImageRecord) -> GraspSample:  # pragma: no cover - abstract
        raise NotImplementedError


def split_ids(ids: Sequence, test_fraction: float = 0.2, seed: int = 0) -> tuple[list, list]:
    """Deterministic random split of ids: (train, test), test = round(fraction * n), at least 1."""
    ids = sorted(set(ids))
    rng = random.Random(seed)
    shuffled = ids[:]
    rng.shuffle(shuffled)
    n_test = max(1, int(round(test_fraction * len(ids)))) if len(ids) > 1 else 0
    test = set(shuffled[:n_test])
    return [i for i in ids if i not in test], [i for i in ids if i in test]


def split_records(records: list[ImageRecord], split: str, part: str, test_fraction: float = 0.2,
                  seed: int = 0) -> list[ImageRecord]:
    """Image-wise (random 1/5 of images) or object-wise (1/5 of objects, all their images) split.

    Object-wise: an image goes to test if all its objects are test objects, to train if none is;
    images mixing both are dropped (so no test object is ever seen in training)."""
    if part not in ("train", "test", "all"):
        raise ValueError(f"part must be train, test or all, got {part!r}")
    if part == "all":
        return list(records)
    if split == "image":
        train, test = split_ids([r.image_id for r in records], test_fraction, seed)
        keep = set(test if part == "test" else train)
        return [r for r in records if r.image_id in keep]
    if split == "object":
        objs = {o for r in records for o in r.object_ids}
        if not objs:
            raise ValueError("object-wise split needs object ids for the images (none found)")
        _, test_objs = split_ids(objs, test_fraction, seed)
        test_objs = set(test_objs)
        out = []
        for r in records:
            s = set(r.object_ids)
            is_test = bool(s) and s <= test_objs
            is_train = not (s & test_objs)
            if (part == "test" and is_test) or (part == "train" and is_train):
                out.append(r)
        return out
    raise ValueError(f"split must be 'image' or 'object', got {split!r}")


# ---- labels for the network ---------------------------------------------------------------------
def grasp_label(g: Grasp, num_angle_classes: int) -> int:
    """Training label 1..R-1 of a grasp: angle_to_class, with class R (the same orientation as
    class 1, angles in [90 - step/2, 90)) folded onto class 1 so one orientation has one label."""
    k = angle_to_class(g.angle_deg, num_angle_classes)
    return 1 if k == num_angle_classes else k


def grasps_to_target(grasps: Sequence[Grasp], num_angle_classes: int):
    import torch
    if grasps:
        boxes = torch.tensor([g.reset_box() for g in grasps], dtype=torch.float32)
        labels = torch.tensor([grasp_label(g, num_angle_classes) for g in grasps], dtype=torch.int64)
    else:
        boxes = torch.zeros((0, 4), dtype=torch.float32)
        labels = torch.zeros((0,), dtype=torch.int64)
    return {"boxes": boxes, "labels": labels}


@dataclass(frozen=True)
class AugmentConfig:
    rotate: bool = True
    max_shift_px: float = 50.0      # in camera (crop) pixels
    scale_range: float = 1.1        # scale in U(1/s, s)
    brightness: float = 0.15        # multiplicative colour jitter U(1-b, 1+b) on RGB


def random_transform(cfg: DetectorConfig, image_wh: tuple[int, int], rng: random.Random,
                     aug: AugmentConfig) -> np.ndarray:
    """Camera pixels -> network input: random rotation/shift/scale about the crop centre, then the
    preset's crop + resize."""
    base = base_transform(cfg, image_wh)
    s_in = base[0, 0]
    c = cfg.input_size / 2.0
    angle = rng.uniform(0.0, 360.0) if aug.rotate else 0.0
    scale = math.exp(rng.uniform(-math.log(aug.scale_range), math.log(aug.scale_range))) if aug.scale_range > 1 else 1.0
    R = angle_rotation_matrix((c, c), angle, scale)
    dx = rng.uniform(-aug.max_shift_px, aug.max_shift_px) * s_in
    dy = rng.uniform(-aug.max_shift_px, aug.max_shift_px) * s_in
    R[:, 2] += (dx, dy)
    return compose(R, base)


def grasps_in_input(grasps: Sequence[Grasp], M: np.ndarray, size: int) -> list[Grasp]:
    out = []
    for g in transform_grasps(grasps, M):
        x, y = g.center_px
        if 0 <= x < size and 0 <= y < size:
            out.append(g)
    return out


class DetectionTrainSet:
    """torch-style dataset: (uint8 tensor (C, S, S), target dict) with augmentation."""

    def __init__(self, base: GraspDatasetBase, cfg: DetectorConfig, augment: AugmentConfig | None,
                 seed: int = 0, with_grasps: bool = False):
        self.base, self.cfg, self.augment, self.seed = base, cfg, augment, seed
        self.with_grasps = with_grasps  # also return (N, 5) cx, cy, angle_deg, opening, jaw
        self.epoch = 0

    def __len__(self) -> int:
        return len(self.base)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __getitem__(self, i: int):
        from perception.preprocess import to_tensor
        s = self.base[i]
        h, w = s.rgb.shape[:2]
        if self.augment is not None:
            rng = random.Random(hash((self.seed, self.epoch, i)) & 0xFFFFFFFF)
            M = random_transform(self.cfg, (w, h), rng, self.augment)
        else:
            rng, M = None, base_transform(self.cfg, (w, h))
        rgb = s.rgb
        if rng is not None and self.augment.brightness > 0:
            f = rng.uniform(1 - self.augment.brightness, 1 + self.augment.brightness)
            rgb = np.clip(rgb.astype(np.float32) * f, 0, 255).astype(np.uint8)
        arr = make_input(rgb, s.depth_m, self.cfg, M, replicate_border=True, nan_as_missing=True)
        grasps = grasps_in_input(s.grasps, M, self.cfg.input_size)
        target = grasps_to_target(grasps, self.cfg.num_angle_classes)
        if self.with_grasps:
            import torch
            target["grasps"] = torch.tensor([[*g.center_px, g.angle_deg, g.opening_px, g.jaw_px] for g in grasps],
                                            dtype=torch.float32).reshape(-1, 5)
        return to_tensor(arr), target


class MixedTrainSet:
    """Mixed batches: every sample of ``primary`` plus, each epoch, a fresh seeded draw of
    ``n_mix`` samples of ``secondary``, so a shuffled batch holds about ``fraction`` of the second
    set (e.g. synthetic images beside real ones)."""

    def __init__(self, primary: DetectionTrainSet, secondary: DetectionTrainSet, fraction: float,
                 seed: int = 0):
        if not 0.0 < fraction < 1.0:
            raise ValueError(f"mix fraction must be in (0, 1), got {fraction}")
        self.primary, self.secondary, self.seed = primary, secondary, seed
        self.n_mix = max(1, int(round(len(primary) * fraction / (1.0 - fraction))))
        self.set_epoch(0)

    def __len__(self) -> int:
        return len(self.primary) + self.n_mix

    def set_epoch(self, epoch: int) -> None:
        self.primary.set_epoch(epoch)
        self.secondary.set_epoch(epoch)
        rng = np.random.default_rng([self.seed, epoch])
        m = len(self.secondary)
        self.draw = rng.choice(m, size=self.n_mix, replace=self.n_mix > m)

    def __getitem__(self, i: int):
        n = len(self.primary)
        return self.primary[i] if i < n else self.secondary[int(self.draw[i - n])]


def collate(batch):
    import torch
    images = torch.stack([b[0] for b in batch])
    return images, [b[1] for b in batch]


def read_cls_boxes(path: Path, num_classes: int,
                   skipped: list[str] | None = None) -> list[tuple[int, float, float, float, float]]:
    """The ``cls x1 y1 x2 y2`` lines of an annotation file (the ivalab multi-object format, also
    the augmented Cornell set's): lines that are not five numbers with an integer cls in 1..R,
    finite coordinates and x2 > x1, y2 > y1 are skipped (blank lines silently; the others are
    appended to ``skipped`` as 'FILE line N: TEXT'); a missing file is no lines. How a class
    maps to an angle differs between the sets: the loaders convert."""
    out = []
    if not Path(path).is_file():
        return out

    def skip(k: int, line: str) -> None:
        if skipped is not None:
            skipped.append(f"{path} line {k}: {line.strip()[:40]!r}")

    for k, line in enumerate(read_text_file(path).splitlines(), 1):
        tok = line.split()
        if not tok:
            continue
        if len(tok) != 5:
            skip(k, line)
            continue
        try:
            cls = float(tok[0])
            x1, y1, x2, y2 = map(float, tok[1:])
        except ValueError:
            skip(k, line)
            continue
        if not (np.isfinite(cls) and cls == int(cls) and 1 <= cls <= num_classes) \
                or not np.all(np.isfinite([x1, y1, x2, y2])) or x2 <= x1 or y2 <= y1:
            skip(k, line)
            continue
        out.append((int(cls), x1, y1, x2, y2))
    return out
