"""Loader for the Cornell grasping dataset layout (docs/dataset_format.md, 'Cornell').

Files, found anywhere under ``root`` (the release spreads them over folders 01..10):

* ``pcdNNNNr.png``         RGB image, 640x480
* ``pcdNNNNd.tiff``        depth image (GG-CNN / GR-ConvNet conversion), float32; used if present
* ``pcdNNNN.txt``          otherwise: the PCD v0.7 ASCII point cloud (``FIELDS x y z rgb index``);
                           pixel row = index // 640, col = index % 640; depth = the point's distance
                           to the sensor, sqrt(x^2 + y^2 + z^2) (as GG-CNN's conversion does)
* ``pcdNNNNcpos.txt``      positive rectangles, 4 lines ``x y`` each, p1->p2 = the opening (closing
                           axis); a rectangle with any NaN coordinate is skipped
* ``pcdNNNNcneg.txt``      negative rectangles (same layout)

Units: depth values (tiff or PCD) whose median exceeds 20 are taken as millimetres and divided by
1000; otherwise as metres. Override with ``depth_scale_m``.

Splits (docs/metric.md, 'Splits'): ``image`` = random 1/5 of images for test; ``object`` = 1/5 of objects
(all their images) for test. Cornell images do not name their object in the file name: the
object-wise split needs a mapping file, ``object_map`` (default ``root/z.txt`` if it exists), one
line per image: ``IMAGE OBJECT_ID [description ...]`` where IMAGE is the image number (``100``,
``0100`` or ``pcd0100``), whitespace separated; lines starting with ``#`` are ignored. Without a
mapping the object-wise split raises an error (it is never silently replaced by image-wise).
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from perception.datasets.common import (
    DatasetError,
    DataScan,
    GraspDatasetBase,
    GraspSample,
    ImageRecord,
    check_image_file,
    read_image_file,
    read_text_file,
    split_records,
)
from perception.grasp import Grasp

_NAME = re.compile(r"pcd(\d{4})r\.png$")


def read_rectangles(path: Path, skipped: list[str] | None = None) -> list[Grasp]:
    """Cornell rectangle file -> grasps; rectangles with NaN/inf corners, degenerate ones and a
    short tail are skipped (appended to ``skipped`` as 'FILE rectangle N: why')."""
    path = Path(path)
    if not path.is_file():
        return []
    pts = []
    for line in read_text_file(path).splitlines():
        tok = line.split()
        if len(tok) < 2:
            continue
        try:
            pts.append((float(tok[0]), float(tok[1])))
        except ValueError:
            pts.append((float("nan"), float("nan")))
    out = []
    for i in range(0, len(pts) - 3, 4):
        quad = np.array(pts[i:i + 4])
        if not np.all(np.isfinite(quad)):
            if skipped is not None:
                skipped.append(f"{path} rectangle {i // 4 + 1}: a corner is not a finite number")
            continue
        try:
            out.append(Grasp.from_corners(quad))
        except ValueError:  # degenerate (zero-size) rectangle
            if skipped is not None:
                skipped.append(f"{path} rectangle {i // 4 + 1}: zero size")
            continue
    if len(pts) % 4 and skipped is not None:
        skipped.append(f"{path}: {len(pts) % 4} corner line(s) after the last whole rectangle")
    return out


def read_pcd_depth(path: Path, shape=(480, 640)) -> np.ndarray:
    """Cornell PCD v0.7 ASCII -> (H, W) distance image in the file's units (0 = no point)."""
    depth = np.zeros(shape, np.float32)
    fields = None
    with open(path) as f:
        for line in f:
            if line.startswith("FIELDS"):
                fields = line.split()[1:]
            if line.startswith("DATA"):
                if "ascii" not in line:
                    raise ValueError(f"{path}: only ASCII PCD files are supported")
                break
        if fields is None:
            raise ValueError(f"{path}: no FIELDS line: not a PCD file")
        data = np.loadtxt(f, dtype=np.float64, ndmin=2)
    if data.size == 0:
        return depth
    ix, iy, iz, ii = (fields.index(n) for n in ("x", "y", "z", "index"))
    idx = data[:, ii].astype(np.int64)
    dist = np.sqrt(data[:, ix] ** 2 + data[:, iy] ** 2 + data[:, iz] ** 2)
    ok = np.isfinite(dist) & (idx >= 0) & (idx < shape[0] * shape[1])
    depth.reshape(-1)[idx[ok]] = dist[ok]
    return depth


def read_object_map(path: Path) -> dict[str, tuple[int, str]]:
    """Mapping file -> {image number 'NNNN': (object id, description)}."""
    out = {}
    for line in read_text_file(Path(path), "object map").splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        tok = line.split()
        if len(tok) < 2:
            raise ValueError(f"{path}: expected 'IMAGE OBJECT_ID [description]', got {line!r}")
        num = re.sub(r"\D", "", tok[0])
        try:
            out[f"{int(num):04d}"] = (int(float(tok[1])), " ".join(tok[2:]))
        except (ValueError, OverflowError):
            raise DatasetError(f"{path}: expected 'IMAGE OBJECT_ID [description]' with numbers, "
                               f"got {line!r}") from None
    return out


class CornellDataset(GraspDatasetBase):
    def __init__(self, root, split: str = "image", part: str = "all", object_map=None,
                 depth_scale_m: float | None = None, seed: int = 0, test_fraction: float = 0.2):
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"Cornell directory not found: {self.root}")
        self.files = {}
        for p in sorted(self.root.rglob("pcd*r.png")):
            m = _NAME.search(p.name)
            if m:
                self.files[m.group(1)] = p.parent
        if not self.files:
            raise FileNotFoundError(f"no pcdNNNNr.png images under {self.root}: not a Cornell layout")
        if object_map is None and (self.root / "z.txt").is_file():
            object_map = self.root / "z.txt"
        self.object_map = read_object_map(object_map) if object_map else {}
        self.object_names = {oid: desc for oid, desc in self.object_map.values()}
        records = []
        for num in sorted(self.files):
            oid = self.object_map.get(num)
            records.append(ImageRecord(num, (oid[0],) if oid else ()))
        if split == "object" and part != "all":
            missing = [r.image_id for r in records if not r.object_ids]
            if not self.object_map:
                raise ValueError("the object-wise Cornell split needs an image -> object mapping: pass "
                                 "object_map=FILE (or --object-map) or put z.txt in the dataset root; "
                                 "lines 'IMAGE OBJECT_ID [description]'")
            if missing:
                raise ValueError(f"object map has no entry for {len(missing)} images, e.g. {missing[:5]}")
        self.depth_scale_m = depth_scale_m
        self.records = split_records(records, split, part, test_fraction, seed) if part != "all" else records
        self.split, self.part = split, part
        self.scan = DataScan(what="rectangle")
        for rec in self.records:          # the labels now (small files), the images when loaded
            d, stem = self.files[rec.image_id], f"pcd{rec.image_id}"
            check_image_file(d / f"{stem}r.png", "RGB image")
            skipped: list[str] = []
            self.scan.add(len(read_rectangles(d / f"{stem}cpos.txt", skipped)), skipped)

    def load(self, rec: ImageRecord) -> GraspSample:
        d = self.files[rec.image_id]
        stem = f"pcd{rec.image_id}"
        img = read_image_file(d / f"{stem}r.png", cv2.IMREAD_COLOR, "RGB image")
        rgb = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        tiff = d / f"{stem}d.tiff"
        if tiff.is_file():
            depth = read_image_file(tiff, cv2.IMREAD_UNCHANGED, "depth image").astype(np.float32)
        elif (d / f"{stem}.txt").is_file():
            depth = read_pcd_depth(d / f"{stem}.txt", rgb.shape[:2])
        else:
            raise FileNotFoundError(f"no depth for {stem}: expected {stem}d.tiff or {stem}.txt in {d}")
        depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0).astype(np.float32)
        scale = self.depth_scale_m
        if scale is None:
            v = depth[depth > 0]
            scale = 0.001 if v.size and float(np.median(v)) > 20 else 1.0
        depth *= scale
        oid = rec.object_ids[0] if rec.object_ids else None
        pos = [Grasp(g.center_px, g.angle_deg, g.opening_px, g.jaw_px, object_id=oid)
               for g in read_rectangles(d / f"{stem}cpos.txt")]
        neg = read_rectangles(d / f"{stem}cneg.txt")
        return GraspSample(rec.image_id, rgb, depth, pos, rec.object_ids, None, neg)
