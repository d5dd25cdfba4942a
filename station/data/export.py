"""Writing a finished dataset in the Cornell and ivalab layouts (docs/dataset_format.md, "External
layouts read by the loaders")."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from perception.grasp import Grasp
from perception.preprocess import depth_mm_to_rgd_blue
from station.data import files

FORMATS = ("cornell", "ivalab")
IVALAB_CROP = (161, 81, 320, 320)           # x, y, w, h of the multi-object set's crop
IVALAB_SIZE = 227
CORNELL_MAX_IMAGES = 10000                  # pcdNNNN: four digits


def export(fmt: str, src: Path, dst: Path, max_images: int | None = None, seed: int = 0) -> int:
    """Export ``src`` in layout ``fmt`` (one of FORMATS) to ``dst``; returns the image count.
    ``max_images``: a seeded sample of that many images (in id order), for a small download."""
    if fmt == "cornell":
        return export_cornell(src, dst, max_images=max_images, seed=seed)
    if fmt == "ivalab":
        return export_ivalab(src, dst, max_images=max_images, seed=seed)
    raise ValueError(f"unknown export format {fmt!r}; choose from {', '.join(FORMATS)}")


def sample_images(images: list[dict], max_images: int | None, seed: int,
                  keep=lambda im: True) -> list[dict]:
    """``max_images`` of ``images`` for which ``keep(im)`` holds, drawn with ``seed`` (all when
    None), in their original order."""
    if max_images is None:
        return [im for im in images if keep(im)]
    chosen = []
    for i in np.random.default_rng(seed).permutation(len(images)):
        if len(chosen) == max_images:
            break
        if keep(images[i]):
            chosen.append(int(i))
    return [images[i] for i in sorted(chosen)]


def _corner_lines(grasps: list[Grasp]) -> str:
    """Cornell rectangle text: 4 lines 'x y' per rectangle, p1->p2 along the closing axis."""
    lines = []
    for g in grasps:
        for x, y in g.corners():
            lines.append(f"{x:.3f} {y:.3f}")
    return "".join(f"{line}\n" for line in lines)


def _inpaint_depth_m(depth_mm: np.ndarray) -> np.ndarray:
    """Metres, holes filled (as the GG-CNN / GR-ConvNet Cornell tiffs are)."""
    d = depth_mm.astype(np.float32) / 1000.0
    hole = (depth_mm == 0).astype(np.uint8)
    if hole.any() and not hole.all():
        dmax = float(d.max())
        norm = d / dmax
        filled = cv2.inpaint(norm, hole, 3, cv2.INPAINT_NS)
        d = np.where(hole > 0, filled * dmax, d).astype(np.float32)
    return d


def rgd_image(rgb: np.ndarray, depth_mm: np.ndarray) -> np.ndarray:
    """The ivalab RG-D image: blue channel = the encoded depth (perception.preprocess)."""
    out = rgb.copy()
    out[..., 2] = depth_mm_to_rgd_blue(depth_mm)
    return out


def export_cornell(src: Path, dst: Path, skip_empty: bool = True, max_images: int | None = None,
                   seed: int = 0) -> int:
    """Cornell layout: pcdNNNNr.png, pcdNNNNd.tiff (float32 metres, holes in-painted),
    pcdNNNNcpos.txt, pcdNNNNcneg.txt, z.txt (image -> primary object id) and
    export_index.txt (image number -> our image id)."""
    m = files.load_manifest(src)
    dst.mkdir(parents=True, exist_ok=True)
    n = 0
    index, zmap = [], []
    has_labels = lambda im: not skip_empty or bool(files.load_meta(src, im["id"])["positives"])
    for im in sample_images(m["images"], max_images, seed, has_labels):
        meta, rgb, depth_mm = files.load_sample(src, im["id"])
        if n >= CORNELL_MAX_IMAGES:
            raise ValueError(f"the Cornell layout names images with 4 digits: at most "
                             f"{CORNELL_MAX_IMAGES} images")
        stem = f"pcd{n:04d}"
        files.write_image(dst / f"{stem}r.png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        files.write_image(dst / f"{stem}d.tiff", _inpaint_depth_m(depth_mm))
        pos = [Grasp.from_dict(g) for g in meta["positives"]]
        neg = [Grasp.from_dict(g) for g in meta["negatives"]]
        (dst / f"{stem}cpos.txt").write_text(_corner_lines(pos))
        (dst / f"{stem}cneg.txt").write_text(_corner_lines(neg))
        counts: dict[int, int] = {}
        for g in pos:
            counts[g.object_id] = counts.get(g.object_id, 0) + 1
        primary = max(counts, key=counts.get) if counts else 0
        name = m["objects"].get(str(primary), {}).get("name", "none")
        zmap.append(f"{n:04d} {primary} {name}")
        index.append(f"{n:04d} {im['id']}")
        n += 1
    (dst / "z.txt").write_text("# image object_id name (the object with most positives; "
                               "multi-object images)\n" + "\n".join(zmap) + "\n")
    (dst / "export_index.txt").write_text("\n".join(index) + "\n")
    return n


def _ivalab_affine() -> np.ndarray:
    x, y, w, h = IVALAB_CROP
    s = IVALAB_SIZE / w
    return np.array([[s, 0, -x * s], [0, s, -y * s]], float)


def export_ivalab(src: Path, dst: Path, split: str = "image", max_images: int | None = None,
                  seed: int = 0) -> int:
    """Two ivalab layouts under ``dst``:

    * ``multiobject/``: the grasp_multiObject set's layout at full 640x480: ``rgbd/rgb_NNNN.png``,
      ``rgbd/depth_NNNN.png`` (uint16 mm), ``rgd/rgd_NNNN.png`` and
      ``annotations/rgb_NNNN_annotations.txt`` (Cornell 4-line rectangles);
    * ``devkit/data/``: the grasp_multiObject_multiGrasp training layout: ``Images/NAME.png`` (RG-D,
      crop x=161 y=81 320x320 resized to 227), ``Annotations/NAME.txt`` (``cls x1 y1 x2 y2`` per
      grasp, cls 1..19) and ``ImageSets/train.txt`` / ``test.txt`` (our ``split``-wise split).
    """
    m = files.load_manifest(src)
    mo, dk = dst / "multiobject", dst / "devkit" / "data"
    for d in (mo / "rgbd", mo / "rgd", mo / "annotations", dk / "Images", dk / "Annotations", dk / "ImageSets"):
        d.mkdir(parents=True, exist_ok=True)
    A = _ivalab_affine()
    x0, y0, cw, ch = IVALAB_CROP
    s = IVALAB_SIZE / cw
    n = 0
    for im in sample_images(m["images"], max_images, seed):
        iid = im["id"]
        meta, rgb, depth_mm = files.load_sample(src, iid)
        pos = [Grasp.from_dict(g) for g in meta["positives"]]
        rgd = rgd_image(rgb, depth_mm)
        files.write_image(mo / "rgbd" / f"rgb_{iid}.png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        files.write_image(mo / "rgbd" / f"depth_{iid}.png", depth_mm)
        files.write_image(mo / "rgd" / f"rgd_{iid}.png", cv2.cvtColor(rgd, cv2.COLOR_RGB2BGR))
        (mo / "annotations" / f"rgb_{iid}_annotations.txt").write_text(_corner_lines(pos))
        crop = cv2.resize(rgd[y0:y0 + ch, x0:x0 + cw], (IVALAB_SIZE, IVALAB_SIZE),
                          interpolation=cv2.INTER_AREA)
        files.write_image(dk / "Images" / f"{iid}.png", cv2.cvtColor(crop, cv2.COLOR_RGB2BGR))
        lines = []
        for g in pos:
            cx, cy = A @ np.array([*g.center_px, 1.0])
            if not (0 <= cx < IVALAB_SIZE and 0 <= cy < IVALAB_SIZE):
                continue
            gg = Grasp((cx, cy), g.angle_deg, g.opening_px * s, g.jaw_px * s)
            cls, x1, y1, x2, y2 = gg.to_ivalab()
            lines.append(f"{cls} {x1:.2f} {y1:.2f} {x2:.2f} {y2:.2f}")
        (dk / "Annotations" / f"{iid}.txt").write_text("".join(f"{line}\n" for line in lines))
        n += 1
    for part in ("train", "test"):
        f = src / "splits" / f"{split}_{part}.txt"
        (dk / "ImageSets" / f"{part}.txt").write_text(f.read_text() if f.is_file() else "")
    return n
