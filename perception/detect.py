"""Reading one RGB-D image pair, drawing ranked grasps, and timing the detector.

Used by ``grasp-station detect`` and ``grasp-station bench detector``; also by the notebooks (:func:`draw_grasps`).

Depth files (:func:`read_depth`): 16-bit PNG in millimetres (``scale``, default 0.001 m per unit),
float TIFF (metres; a median above 20 is taken as millimetres), or ``.npy`` in metres. A file that
cannot be decoded raises :class:`ImageReadError` naming it. Drawing: the grasp rectangle's opening
edges (along the closing axis, p1->p2 and p3->p4) in blue, its jaw edges (where the fingers sit,
p2->p3 and p4->p1) in red, rank and score next to each; the top-1 is thickest; ground truth, when
given, thin green underneath (:func:`example_grid` tiles such pictures for `eval --out`).

Benchmark (:func:`benchmark`): time per image end to end (validation + crop/resize + RG-D + network
+ decoding to Grasp objects) and per stage (preprocess, backbone, proposals, heads, decoding), the
torch and onnx backends interleaved in one run, medians over the images for the default preset
(the given weights if present, else a random init: said in the rows), and the paper preset (random
init, torch) on fewer images in the same run.
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from perception.grasp import Grasp, matches_any
from perception.reporting import atomic_path

OPENING_BGR = (255, 80, 0)     # blue
JAW_BGR = (0, 0, 255)          # red
TRUTH_BGR = (0, 200, 0)        # green: ground truth


class ImageReadError(ValueError):
    """An image or depth file that exists but cannot be decoded (or has the wrong layout)."""

    bad_input = True    # the command line prints it as one line, exit status 2


def _decode(path: Path, flags: int) -> np.ndarray | None:
    # np.fromfile + imdecode: a missing file is a Python FileNotFoundError, an undecodable one
    # None (cv2.imread would also print its own warning on stderr)
    data = np.fromfile(str(path), np.uint8)
    return cv2.imdecode(data, flags) if data.size else None


def read_depth(path: str | Path, scale: float = 0.001) -> np.ndarray:
    """(H, W) float32 depth in metres from a 16-bit PNG, a float TIFF or a .npy file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"depth image not found: {path}")
    if path.suffix == ".npy":
        try:
            d = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:
            raise ImageReadError(f"{path}: not a readable .npy depth array ({str(e).splitlines()[0]})") from None
        if d.ndim != 2 or not (np.issubdtype(d.dtype, np.floating) or np.issubdtype(d.dtype, np.integer)):
            raise ImageReadError(f"{path}: depth array of shape {d.shape} and dtype {d.dtype}, expected "
                                 "(H, W) numbers in metres")
        return d.astype(np.float32)
    d = _decode(path, cv2.IMREAD_UNCHANGED)
    if d is None:
        raise ImageReadError(f"cannot read depth image {path}: not a PNG/TIFF image (empty or corrupt file?)")
    if d.ndim == 3:
        raise ImageReadError(f"depth image {path} has {d.shape[2]} channels; expected a single-channel "
                             "16-bit PNG (millimetres) or float TIFF")
    if np.issubdtype(d.dtype, np.integer):
        return d.astype(np.float32) * scale
    d = np.where(np.isfinite(d), d, 0).astype(np.float32)
    v = d[d > 0]
    return d / 1000.0 if v.size and float(np.median(v)) > 20 else d


def read_rgb(path: str | Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB from an image file (PNG, JPEG, ...)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"rgb image not found: {path}")
    img = _decode(path, cv2.IMREAD_COLOR)
    if img is None:
        raise ImageReadError(f"cannot read rgb image {path}: not an image file (empty or corrupt file?)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def write_image(path: str | Path, bgr: np.ndarray) -> None:
    """Write an image atomically (encoded first, then tmp file + rename: never half-written)."""
    path = Path(path)
    ext = path.suffix.lower()
    try:
        ok, buf = cv2.imencode(ext, bgr) if ext else (False, None)
    except cv2.error:
        ok = False
    if not ok:
        raise ValueError(f"{path}: cannot encode an image as {ext!r} (use .png or .jpg)")
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.tobytes())


def draw_grasps(rgb: np.ndarray, grasps: list[Grasp], top_k: int = 5,
                truths: Sequence[Grasp] = ()) -> np.ndarray:
    """BGR image with the top_k grasps drawn (opening edges blue, jaw edges red) over the
    ground-truth rectangles ``truths`` (thin, green)."""
    img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    for g in truths:
        cv2.polylines(img, [np.round(g.corners()).astype(np.int32)], True, TRUTH_BGR, 1, cv2.LINE_AA)
    for rank, g in reversed(list(enumerate(grasps[:top_k]))):
        p = np.round(g.corners()).astype(np.int32)
        t = 3 if rank == 0 else 1
        cv2.line(img, tuple(p[0]), tuple(p[1]), OPENING_BGR, t, cv2.LINE_AA)
        cv2.line(img, tuple(p[2]), tuple(p[3]), OPENING_BGR, t, cv2.LINE_AA)
        cv2.line(img, tuple(p[1]), tuple(p[2]), JAW_BGR, t + 1, cv2.LINE_AA)
        cv2.line(img, tuple(p[3]), tuple(p[0]), JAW_BGR, t + 1, cv2.LINE_AA)
        x, y = int(g.center_px[0]), int(g.center_px[1])
        cv2.putText(img, f"{rank + 1}:{g.score:.2f}", (x + 4, y - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    (255, 255, 255), 2, cv2.LINE_AA)
        cv2.putText(img, f"{rank + 1}:{g.score:.2f}", (x + 4, y - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "opening edges", (8, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, OPENING_BGR, 1, cv2.LINE_AA)
    cv2.putText(img, "jaw edges", (8, 32), cv2.FONT_HERSHEY_SIMPLEX, 0.45, JAW_BGR, 1, cv2.LINE_AA)
    return img


def example_grid(examples: Sequence[tuple[np.ndarray, list[Grasp], list[Grasp]]], title: str,
                 top_k: int = 3, cols: int = 4) -> np.ndarray:
    """One BGR picture of (rgb, ranked detections, ground truths) examples: ground truth thin green
    under the top_k detections (top-1 thickest), whether the top-1 is correct (the paper's metric at
    J > 0.25) below, tiles of the first image's size, ``title`` above."""
    h, w = examples[0][0].shape[:2]
    tiles = []
    for rgb, preds, truths in examples:
        tile = draw_grasps(rgb, preds, top_k, truths)
        hit = bool(preds) and matches_any(preds[0], truths)
        caption = "top-1 correct" if hit else ("top-1 wrong" if preds else "no grasp")
        cv2.putText(tile, caption, (8, tile.shape[0] - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    TRUTH_BGR if hit else JAW_BGR, 1, cv2.LINE_AA)
        tiles.append(cv2.resize(tile, (w, h)))
    tiles += [np.full_like(tiles[0], 255)] * (-len(tiles) % cols)
    grid = np.vstack([np.hstack(tiles[r:r + cols]) for r in range(0, len(tiles), cols)])
    band = np.full((28, grid.shape[1], 3), 255, np.uint8)
    cv2.putText(band, title, (8, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    return np.vstack([band, grid])


# ---- benchmark ----------------------------------------------------------------------------------
def bench_images(n: int, data: str | Path | None, seed: int = 0) -> tuple[list[tuple[np.ndarray, np.ndarray]], str]:
    """``n`` (rgb, depth) pairs: spread over the dataset ``data``, else toy scenes; and a description."""
    if data:
        from perception.datasets import open_dataset
        ds = open_dataset(data, "ours", None, "all")
        if not len(ds):
            raise ValueError(f"{data}: the dataset has no images")
        k = max(1, len(ds) // max(n, 1))
        return [(s.rgb, s.depth_m) for s in (ds[i * k % len(ds)] for i in range(n))], f"{data} ({n} images)"
    import tempfile

    from perception.datasets.synthetic import SyntheticDataset
    from perception.datasets.toy import write_toy_dataset
    with tempfile.TemporaryDirectory() as tmp:
        write_toy_dataset(tmp, n_images=min(n, 20), seed=seed)
        ds = SyntheticDataset(tmp, None, "all")
        imgs = [(s.rgb, s.depth_m) for s in (ds[i] for i in range(len(ds)))]
    return [imgs[i % len(imgs)] for i in range(n)], "toy scenes (perception/datasets/toy.py)"


def time_detector(det, images: Sequence[tuple[np.ndarray, np.ndarray | None]], warmup: int = 3) -> list[float]:
    """Milliseconds of ``det.detect`` per image, after ``warmup`` untimed calls."""
    for rgb, d in images[:warmup]:
        det.detect(rgb, d)
    ts = []
    for rgb, d in images:
        t = time.perf_counter()
        det.detect(rgb, d)
        ts.append((time.perf_counter() - t) * 1000)
    return ts


TARGET_MS = 30.0
BACKENDS = ("torch", "onnx")


def _detector_or_random_init(wpath: Path, n: int, backend: str, onnx_path: str | Path | None):
    from perception.detector import Detector
    if wpath.is_file():
        return Detector.from_pretrained(wpath, num_threads=n, backend=backend, onnx_path=onnx_path), str(wpath)
    return Detector.from_config("default", num_threads=n, backend=backend), "random init (no weights file)"


def benchmark(weights: str | Path, images: Sequence[tuple[np.ndarray, np.ndarray | None]],
              threads: Sequence[int] = (1, 2), paper_images: int = 3,
              backends: Sequence[str] = BACKENDS, onnx_path: str | Path | None = None,
              warmup: int = 3, baseline: str | Path | None = None) -> dict:
    """Time our detector (``weights`` if that file exists, else a random init of the default
    preset) with each backend at each thread count (torch threads = ONNX Runtime intra-op threads),
    the backends interleaved image by image in the same run (alternating which goes first) so that
    the load of other processes weighs on both alike; ``baseline`` (another checkpoint, e.g. the
    shipped ``default.pt``) is timed in the same interleaving, so that a candidate's cost is read
    as a ratio to it; then the paper preset (torch, random init) on ``paper_images`` images at the
    best count.

    The onnx backend loads ``onnx_path`` (None: the export cached beside the weights, written when
    missing; in memory for a random init; the baseline always its own cached export); without
    onnxruntime (or, when an export is needed, onnx + onnxscript) it is skipped and said so in
    ``skipped``.

    Returns ``rows`` (one per network x backend x threads, ``network`` ``weights`` / ``baseline``
    and ``preset`` its config's name: median ms per stage (Detector.profile), median / p90 / min end
    to end, median CPU ms of this process per image (less affected by other processes than the
    wall clock), load average; one for the paper preset, network ``paper``), ``onnx_speedup``
    (torch median / onnx median of ``weights``, per thread count), ``over_baseline`` (``weights``
    median / baseline median, per backend and thread count; empty without a baseline),
    ``paper_over_default``, ``default_best_ms`` (the best of ``weights``, and its backend and
    threads), ``target_ms``, ``cpu_count``, ``skipped``."""
    import torch

    from perception.detector import STAGES, Detector
    from perception.onnx_backend import OnnxUnavailable
    nets = [("weights", Path(weights), onnx_path)] + ([("baseline", Path(baseline), None)] if baseline else [])
    rows, skipped, speedup, over = [], {}, {}, {}
    for n in threads:
        torch.set_num_threads(n)
        dets = {}
        for role, wpath, onnx in nets:
            for b in backends:
                if b in skipped:
                    continue
                try:
                    dets[role, b] = _detector_or_random_init(wpath, n, b, onnx)
                except OnnxUnavailable as e:
                    skipped[b] = str(e)
        for det, _ in dets.values():
            for rgb, d in images[:warmup]:
                det.profile(rgb, d)
        runs = {k: [] for k in dets}
        order = list(dets)
        for i, (rgb, d) in enumerate(images):
            for k in (order if i % 2 == 0 else order[::-1]):
                c = time.process_time()
                ms = dets[k][0].profile(rgb, d)[1]
                runs[k].append({**ms, "cpu": (time.process_time() - c) * 1000})
        med = {}
        for (role, b), ts in runs.items():
            tot = [t["total"] for t in ts]
            med[role, b] = statistics.median(tot)
            rows.append({"network": role, "preset": dets[role, b][0].cfg.name, "backend": b, "threads": n,
                         "images": len(ts),
                         **{f"{s}_ms": statistics.median([t[s] for t in ts]) for s in STAGES},
                         "median_ms": med[role, b], "p90_ms": float(np.percentile(tot, 90)),
                         "min_ms": min(tot), "cpu_ms": statistics.median([t["cpu"] for t in ts]),
                         "loadavg": os.getloadavg()[0], "weights": dets[role, b][1]})
        if ("weights", "torch") in med and ("weights", "onnx") in med:
            speedup[n] = med["weights", "torch"] / med["weights", "onnx"]
        for b in backends:
            if ("weights", b) in med and ("baseline", b) in med:
                over.setdefault(b, {})[n] = med["weights", b] / med["baseline", b]
    best = min((r for r in rows if r["network"] == "weights"), key=lambda r: r["median_ms"])
    paper_ms = None
    if paper_images > 0:
        n = best["threads"]
        torch.set_num_threads(n)
        pdet = Detector.from_config("paper", num_threads=n)
        pts = time_detector(pdet, images[:paper_images], warmup=1)
        paper_ms = statistics.median(pts)
        rows.append({"network": "paper", "preset": "paper", "backend": "torch", "threads": n, "images": len(pts),
                     **{f"{s}_ms": None for s in STAGES},
                     "median_ms": paper_ms, "p90_ms": float(np.percentile(pts, 90)), "min_ms": min(pts),
                     "cpu_ms": None, "loadavg": os.getloadavg()[0], "weights": "random init"})
    ratio = paper_ms / best["median_ms"] if paper_ms else None
    return {"rows": rows, "onnx_speedup": speedup, "over_baseline": over, "paper_over_default": ratio,
            "default_best_ms": best["median_ms"], "default_best_backend": best["backend"],
            "default_best_threads": best["threads"], "target_ms": TARGET_MS, "cpu_count": os.cpu_count(),
            "skipped": skipped}
