"""Loader for the ivalab multi-object multi-grasp layouts (docs/dataset_format.md, 'ivalab').

Two layouts are recognised, in this order:

1. The raw multi-object set (``ivalab/grasp_multiObject``), 640x480 RGB-D:
   ``rgbd/rgb_NNNN.png`` (RGB), ``rgbd/depth_NNNN.png`` (depth: uint16 millimetres; a uint8 image
   is taken as already RG-D-normalised B values, see below), ``annotations/rgb_NNNN_annotations.txt``
   (Cornell-style rectangles: 4 lines ``x y`` per rectangle, p1->p2 = opening; NaN rectangles are
   skipped). ``rgd/rgd_NNNN.png`` (or ``rgd/rgb_NNNN.png``) is used when no depth file exists.
2. The training layout of ``grasp_multiObject_multiGrasp`` (a tf-faster-rcnn "devkit"):
   ``[data/]Images/NAME.png`` (RG-D images: blue = uint8((depth_mm - 500) / 700 * 255)),
   ``[data/]Annotations/NAME.txt`` with one ``cls x1 y1 x2 y2`` line per grasp (cls 1..19 in
   10-degree steps, the axis-aligned reset box; class 0 / malformed lines are skipped), optional
   ``[data/]ImageSets/{train,test}.txt``.

The depth of an RG-D image is recovered by inverting the conversion (B = 0 -> missing); its blue
colour channel is unknown and is filled with green, so only the ``rgd`` input mode is meaningful
on layout 2. These images carry no object ids, so only the image-wise split exists (or, for
layout 2, the ImageSets files when present: ``split="imagesets"``).
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from perception.datasets.common import (
    DataScan,
    GraspDatasetBase,
    GraspSample,
    ImageRecord,
    read_cls_boxes,
    read_image_file,
    read_text_file,
    split_records,
)
from perception.datasets.cornell import read_rectangles
from perception.grasp import Grasp
from perception.preprocess import rgd_to_depth_m


def read_ivalab_grasps(path: Path, num_angle_classes: int = 19,
                       skipped: list[str] | None = None) -> list[Grasp]:
    """An ivalab annotation file -> grasps (``Grasp.from_ivalab``'s angle convention)."""
    return [Grasp.from_ivalab(cls, x1, y1, x2, y2, num_classes=num_angle_classes)
            for cls, x1, y1, x2, y2 in read_cls_boxes(path, num_angle_classes, skipped)]


class IvalabDataset(GraspDatasetBase):
    def __init__(self, root, split: str = "image", part: str = "all", seed: int = 0,
                 test_fraction: float = 0.2, num_angle_classes: int = 19):
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"ivalab directory not found: {self.root}")
        self.num_angle_classes = num_angle_classes
        self.object_names = {}
        if (self.root / "annotations").is_dir():
            self.layout = "multiobject"
            ids = sorted(m.group(1) for p in (self.root / "annotations").glob("rgb_*_annotations.txt")
                         if (m := re.match(r"rgb_(\w+?)_annotations\.txt$", p.name)))
        else:
            base = self.root / "data" if (self.root / "data" / "Annotations").is_dir() else self.root
            if not (base / "Annotations").is_dir():
                raise FileNotFoundError(f"{self.root}: neither annotations/ (multi-object set) nor "
                                        "[data/]Annotations/ (grasp_multiObject_multiGrasp layout) found")
            self.layout, self.base = "devkit", base
            ids = sorted(p.stem for p in (base / "Annotations").glob("*.txt"))
        if not ids:
            raise FileNotFoundError(f"{self.root}: no annotation files")
        records = [ImageRecord(i) for i in ids]
        if split == "imagesets" and part != "all":
            if self.layout != "devkit":
                raise ValueError("split 'imagesets' exists only in the grasp_multiObject_multiGrasp layout")
            f = self.base / "ImageSets" / f"{part}.txt"
            if not f.is_file():
                raise FileNotFoundError(f"{f}: ImageSets file not found (split 'imagesets', part {part!r})")
            keep = {l.strip() for l in read_text_file(f, "ImageSets file").splitlines() if l.strip()}
            self.records = [r for r in records if r.image_id in keep]
        elif split == "object" and part != "all":
            raise ValueError("the ivalab multi-object images carry no object ids: use split='image'")
        else:
            self.records = split_records(records, split, part, test_fraction, seed) if part != "all" else records
        self.split, self.part = split, part
        self.scan = DataScan(what="annotation line" if self.layout == "devkit" else "rectangle")
        for rec in self.records:            # the labels now (small files), the images when loaded
            skipped: list[str] = []
            self.scan.add(len(self._grasps(rec.image_id, skipped)), skipped)

    def _grasps(self, i: str, skipped: list[str] | None = None) -> list[Grasp]:
        if self.layout == "multiobject":
            return read_rectangles(self.root / "annotations" / f"rgb_{i}_annotations.txt", skipped)
        return read_ivalab_grasps(self.base / "Annotations" / f"{i}.txt", self.num_angle_classes, skipped)

    def _find(self, *cands: Path) -> Path | None:
        for c in cands:
            if c.is_file():
                return c
        return None

    def load(self, rec: ImageRecord) -> GraspSample:
        i = rec.image_id
        if self.layout == "multiobject":
            r = self.root
            grasps = self._grasps(i)
            rgb_p = self._find(r / "rgbd" / f"rgb_{i}.png", r / "rgb" / f"rgb_{i}.png")
            dep_p = self._find(r / "rgbd" / f"depth_{i}.png", r / "depth" / f"depth_{i}.png")
            if rgb_p is not None and dep_p is not None:
                rgb = cv2.cvtColor(read_image_file(rgb_p, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
                d = read_image_file(dep_p, cv2.IMREAD_UNCHANGED, "depth image")
                if d.ndim == 3:
                    d = d[..., 0]
                depth = (d.astype(np.float32) / 1000.0 if d.dtype == np.uint16 else rgd_to_depth_m(d))
                return GraspSample(i, rgb, depth, grasps)
            rgd_p = self._find(r / "rgd" / f"rgd_{i}.png", r / "rgd" / f"rgb_{i}.png")
            if rgd_p is None:
                raise FileNotFoundError(f"no image for {i}: expected rgbd/rgb_{i}.png + rgbd/depth_{i}.png "
                                        f"or rgd/rgd_{i}.png under {r}")
            return self._from_rgd(i, rgd_p, grasps)
        p = self._find(self.base / "Images" / f"{i}.png", self.base / "Images" / f"{i}.jpg")
        if p is None:
            raise FileNotFoundError(f"no image Images/{i}.png under {self.base}")
        return self._from_rgd(i, p, self._grasps(i))

    @staticmethod
    def _from_rgd(i: str, path: Path, grasps: list[Grasp]) -> GraspSample:
        rgd = cv2.cvtColor(read_image_file(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        depth = rgd_to_depth_m(rgd[..., 2])
        rgb = rgd.copy()
        rgb[..., 2] = rgd[..., 1]
        return GraspSample(i, rgb, depth, grasps)
