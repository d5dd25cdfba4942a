"""Sample files on disk: atomic image and sample-JSON writes, reading a sample and the manifest.

A sample ``images/NNNNNN`` is ``_rgb.png``, ``_depth.png`` (uint16 mm), ``_label.png`` (uint16
object ids) and ``.json`` (docs/dataset_format.md). Every file is written to a temporary name in
the same folder and renamed, so an interrupted run leaves whole files or none.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from perception.datasets.common import DatasetError, read_image_file
from perception.datasets.synthetic import read_json_file
from perception.reporting import atomic_path, write_json, write_text  # noqa: F401  (write_text: re-exported)

PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 3]
# The generator's PNG settings (lossless, plain PNG for any reader; bench dataset measured them):
# zlib level 1; Huffman-only coding for the noisy RGB and depth images (no LZ77 search: faster
# than level 1 or 3 with the default strategy, and smaller), run-length coding for the label
# image (large flat regions: smaller than the default at the same speed).
PNG_NOISY = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY]
PNG_FLAT = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]


def write_image(path: Path, img: np.ndarray, png_params: list[int] | None = None) -> None:
    """Write an image atomically; the format follows the suffix (PNG at compression 3 unless
    ``png_params`` says otherwise, TIFF, ...)."""
    path = Path(path)
    params = (PNG_PARAMS if png_params is None else png_params) if path.suffix.lower() == ".png" else []
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), img, params):
            raise OSError(f"cannot write {path}")


def write_sample_json(path: Path, meta: dict) -> None:
    """A sample's JSON, compact (the per-image files are the bulk of a dataset's JSON)."""
    write_json(path, meta, compact=True)


def sample_done(root: Path, iid: str) -> bool:
    """A sample's JSON is written last: its presence marks the sample as finished."""
    return (Path(root) / "images" / f"{iid}.json").is_file()


def load_meta(root: Path, iid: str) -> dict:
    """A sample's JSON; a missing, empty or corrupt one is a DatasetError naming the file."""
    return read_json_file(Path(root) / "images" / f"{iid}.json")


def load_sample(root: Path, iid: str) -> tuple[dict, np.ndarray, np.ndarray]:
    """(meta, RGB uint8, depth uint16 mm) of sample ``iid``."""
    d = Path(root) / "images"
    meta = load_meta(root, iid)
    rgb = cv2.cvtColor(read_image_file(d / f"{iid}_rgb.png", cv2.IMREAD_COLOR, "RGB image"), cv2.COLOR_BGR2RGB)
    depth_mm = read_image_file(d / f"{iid}_depth.png", cv2.IMREAD_UNCHANGED, "depth image")
    return meta, rgb, depth_mm


def load_manifest(root: Path) -> dict:
    return read_json_file(Path(root) / "manifest.json", "dataset manifest")


def check_samples(root: Path) -> int:
    """Every finished sample JSON of ``root/images`` readable (a resume rebuilds the manifest
    from them at the end: a corrupt one is refused now, naming it, before any work); their count."""
    d = Path(root) / "images"
    paths = sorted(d.glob("[0-9]*.json")) if d.is_dir() else []
    for p in paths:
        try:
            read_json_file(p)
        except DatasetError as e:
            raise DatasetError(f"{e}; delete it (and its images) and re-run to make that sample "
                               "again") from None
    return len(paths)
