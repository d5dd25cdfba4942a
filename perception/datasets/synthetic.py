"""Loader for the grasp-station synthetic dataset (docs/dataset_format.md, version 1)."""

from __future__ import annotations

import json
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

FORMAT = "grasp-station-dataset"
SUPPORTED_VERSIONS = (1,)


def read_png_rgb(path: Path) -> np.ndarray:
    return cv2.cvtColor(read_image_file(path, cv2.IMREAD_COLOR, "RGB image"), cv2.COLOR_BGR2RGB)


def read_png_any(path: Path) -> np.ndarray:
    return read_image_file(path, cv2.IMREAD_UNCHANGED)


def read_json_file(path: Path, what: str = "sample JSON") -> dict:
    """A dataset JSON file as a dict, or DatasetError naming it (missing, empty, not JSON, not an
    object)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: {what} not found")
    text = read_text_file(path, what)
    if not text.strip():
        raise DatasetError(f"{path}: empty file, expected a {what}")
    try:
        d = json.loads(text)
    except ValueError as e:
        raise DatasetError(f"{path}: not valid JSON ({getattr(e, 'msg', e)} at line "
                           f"{getattr(e, 'lineno', '?')}), expected a {what}") from None
    if not isinstance(d, dict):
        raise DatasetError(f"{path}: expected a JSON object ({what}), got a {type(d).__name__}")
    return d


def sample_grasps(meta: dict, path: Path, key: str) -> list[Grasp]:
    """The grasps of a sample's ``key`` list ('positives', 'negatives'), or DatasetError."""
    items = meta.get(key, [])
    if not isinstance(items, list):
        raise DatasetError(f"{path}: {key!r} is a {type(items).__name__}, expected a list of grasps")
    try:
        return [Grasp.from_dict(g) for g in items]
    except (ValueError, TypeError, AttributeError) as e:
        raise DatasetError(f"{path}: a grasp of {key!r} is not valid ({str(e).splitlines()[0][:120]})") from None


class SyntheticDataset(GraspDatasetBase):
    """``SyntheticDataset(root, split="object"|"image"|None, part="train"|"test"|"all")``.

    Splits come from ``splits/{split}_{part}.txt`` written by the generator; if those files are
    missing they are computed from the manifest with :func:`split_records` (seed 0)."""

    def __init__(self, root: str | Path, split: str | None = "object", part: str = "all",
                 load_label: bool = True):
        self.root = Path(root)
        mpath = self.root / "manifest.json"
        if not mpath.is_file():
            raise FileNotFoundError(f"{mpath} not found: not a grasp-station dataset directory "
                                    "(or the generator has not finished)")
        m = read_json_file(mpath, "dataset manifest")
        if m.get("format") != FORMAT:
            raise ValueError(f"{mpath}: format {m.get('format')!r}, expected {FORMAT!r}")
        if m.get("version") not in SUPPORTED_VERSIONS:
            raise ValueError(f"{mpath}: dataset version {m.get('version')} not supported "
                             f"(this loader reads {SUPPORTED_VERSIONS})")
        self.manifest = m
        self.object_names = {int(k): v.get("name", str(k)) for k, v in m.get("objects", {}).items()}
        try:
            records = [ImageRecord(str(r["id"]), tuple(int(o) for o in r.get("object_ids", [])))
                       for r in m.get("images", [])]
        except (KeyError, TypeError, ValueError, AttributeError):
            raise DatasetError(f"{mpath}: an entry of 'images' is not {{id, object_ids}}") from None
        self.load_label = load_label
        if split is None or part == "all":
            self.records = records
        else:
            sfile = self.root / "splits" / f"{split}_{part}.txt"
            if sfile.is_file():
                ids = {l.strip() for l in read_text_file(sfile, "split file").splitlines() if l.strip()}
                self.records = [r for r in records if r.image_id in ids]
            else:
                self.records = split_records(records, split, part)
        self.split, self.part = split, part
        self.scan = self._scan()

    def _scan(self) -> DataScan:
        """Every sample JSON of the part parsed and its images present (not decoded): a corrupt
        file is refused now, naming it, not in the middle of a training or an evaluation."""
        scan = DataScan()
        d = self.root / "images"
        for rec in self.records:
            path = d / f"{rec.image_id}.json"
            meta = read_json_file(path)
            scan.add(len(sample_grasps(meta, path, "positives")), [])
            sample_grasps(meta, path, "negatives")
            for suffix in ("_rgb.png", "_depth.png"):
                check_image_file(d / f"{rec.image_id}{suffix}")
        return scan

    def load(self, rec: ImageRecord) -> GraspSample:
        d = self.root / "images"
        path = d / f"{rec.image_id}.json"
        meta = read_json_file(path)
        rgb = read_png_rgb(d / f"{rec.image_id}_rgb.png")
        depth_raw = read_png_any(d / f"{rec.image_id}_depth.png")
        depth = depth_raw.astype(np.float32) * float(meta.get("depth_scale_m", 0.001))
        label = None
        lp = d / f"{rec.image_id}_label.png"
        if self.load_label and lp.is_file():
            label = read_png_any(lp)
        pos = sample_grasps(meta, path, "positives")
        neg = sample_grasps(meta, path, "negatives")
        oids = tuple(int(o["object_id"]) for o in meta.get("objects", [])) or rec.object_ids
        return GraspSample(rec.image_id, rgb, depth, pos, oids, label, neg)
