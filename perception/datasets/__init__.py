"""Dataset loaders: our synthetic format, Cornell, the ivalab multi-object set, the augmented Cornell set."""

from __future__ import annotations

from perception.datasets.common import (
    AugmentConfig,
    DatasetError,
    DataScan,
    DetectionTrainSet,
    GraspDatasetBase,
    GraspSample,
    ImageRecord,
    MixedTrainSet,
    collate,
    split_records,
)

FORMATS = ("ours", "cornell", "ivalab", "cornell-aug")


def open_dataset(root, fmt: str = "ours", split: str | None = "object", part: str = "all", **kw):
    """Open a dataset directory in one of FORMATS ('ours' = docs/dataset_format.md)."""
    if fmt == "ours":
        from perception.datasets.synthetic import SyntheticDataset
        return SyntheticDataset(root, split, part, **kw)
    if fmt == "cornell":
        from perception.datasets.cornell import CornellDataset
        return CornellDataset(root, split or "image", part, **kw)
    if fmt == "ivalab":
        from perception.datasets.ivalab import IvalabDataset
        return IvalabDataset(root, split or "image", part, **kw)
    if fmt == "cornell-aug":
        from perception.datasets.cornell_aug import CornellAugDataset
        return CornellAugDataset(root, split or "image", part, **kw)
    raise ValueError(f"unknown dataset format {fmt!r}; choose from {FORMATS}")


__all__ = ["AugmentConfig", "DatasetError", "DataScan", "DetectionTrainSet", "MixedTrainSet", "GraspDatasetBase", "GraspSample", "ImageRecord",
           "collate", "split_records", "open_dataset", "FORMATS"]
