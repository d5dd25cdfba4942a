"""``grasp-station detect`` (draw the ranked grasps of one image) and ``bench detector``.

    grasp-station detect --weights W --rgb A_rgb.png --depth A_depth.png --out vis.png [--top-k 5]

Depth files: 16-bit PNG in millimetres (``--depth-scale``, default 0.001 m per unit), float TIFF
(metres; a median above 20 is taken as millimetres), or ``.npy`` in metres. Drawing: the grasp
rectangle's opening edges (along the closing axis, p1->p2 and p3->p4) in blue, its jaw edges (where
the fingers sit, p2->p3 and p4->p1) in red, rank and score next to each; the top-1 is thickest.

    grasp-station bench detector [--images 50] [--paper-images 3] [--json runs/bench/detector.json]

End-to-end time per image (validation + crop/resize + RG-D + network + decoding to Grasp
objects), median over ``--images`` for the default preset (the shipped weights if present, else a
random init: say which), and the paper preset (random init) on fewer images in the same run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import cv2
import numpy as np

from perception.grasp import Grasp
from perception.reporting import print_table, write_json

OPENING_BGR = (255, 80, 0)     # blue
JAW_BGR = (0, 0, 255)          # red


def read_depth(path: str | Path, scale: float = 0.001) -> np.ndarray:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"depth image not found: {path}")
    if path.suffix == ".npy":
        return np.load(path).astype(np.float32)
    d = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if d is None:
        raise ValueError(f"cannot read depth image {path}")
    if d.ndim == 3:
        raise ValueError(f"depth image {path} has {d.shape[2]} channels; expected a single-channel "
                         "16-bit PNG (millimetres) or float TIFF")
    if np.issubdtype(d.dtype, np.integer):
        return d.astype(np.float32) * scale
    d = np.where(np.isfinite(d), d, 0).astype(np.float32)
    v = d[d > 0]
    return d / 1000.0 if v.size and float(np.median(v)) > 20 else d


def read_rgb(path: str | Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FileNotFoundError(f"cannot read rgb image {path}")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def draw_grasps(rgb: np.ndarray, grasps: list[Grasp], top_k: int = 5) -> np.ndarray:
    """BGR image with the top_k grasps drawn (opening edges blue, jaw edges red)."""
    img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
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


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="grasp-station detect", description="detect and draw grasps")
    p.add_argument("--weights", default=None, help="checkpoint (default: models/detector/default.pt)")
    p.add_argument("--rgb", required=True)
    p.add_argument("--depth", default=None, help="depth image (needed unless the detector is RGB-only)")
    p.add_argument("--depth-scale", type=float, default=0.001, help="metres per unit of integer depth")
    p.add_argument("--out", default="vis.png")
    p.add_argument("--top-k", type=int, default=5)
    p.add_argument("--score-threshold", type=float, default=None)
    p.add_argument("--json", default=None, help="also write all grasps as JSON")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    from perception.detector import Detector
    det = Detector.from_pretrained(args.weights, num_threads=args.threads)
    rgb = read_rgb(args.rgb)
    depth = read_depth(args.depth, args.depth_scale) if args.depth else None
    t = time.perf_counter()
    grasps = det.detect(rgb, depth, score_threshold=args.score_threshold)
    ms = (time.perf_counter() - t) * 1000
    cv2.imwrite(args.out, draw_grasps(rgb, grasps, args.top_k))
    print_table(f"{len(grasps)} grasps in {ms:.0f} ms (top {min(args.top_k, len(grasps))})", [
        {"rank": i + 1, "score": g.score, "x": g.center_px[0], "y": g.center_px[1], "angle_deg": g.angle_deg,
         "opening_px": g.opening_px, "jaw_px": g.jaw_px} for i, g in enumerate(grasps[: args.top_k])])
    if args.json:
        write_json(args.json, {"grasps": [g.to_dict() for g in grasps], "ms": ms})
    print(f"wrote {args.out}")
    return 0


# ---- benchmark ----------------------------------------------------------------------------------
def _bench_images(n: int, data: str | None, seed: int = 0):
    if data:
        from perception.datasets import open_dataset
        ds = open_dataset(data, "ours", None, "all")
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


def time_detector(det, images, warmup: int = 3) -> list[float]:
    for rgb, d in images[:warmup]:
        det.detect(rgb, d)
    ts = []
    for rgb, d in images:
        t = time.perf_counter()
        det.detect(rgb, d)
        ts.append((time.perf_counter() - t) * 1000)
    return ts


def bench_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="grasp-station bench detector")
    p.add_argument("--weights", default=None, help="default-preset weights (default: shipped file)")
    p.add_argument("--data", default=None, help="dataset dir for real images (default: toy scenes)")
    p.add_argument("--images", type=int, default=50)
    p.add_argument("--paper-images", type=int, default=3)
    p.add_argument("--threads", default="1,2", help="torch thread counts to time, comma separated")
    p.add_argument("--json", default="runs/bench/detector.json")
    args = p.parse_args(argv)
    import os
    import torch
    from perception.detector import DEFAULT_WEIGHTS, Detector
    threads = [int(t) for t in str(args.threads).split(",") if t.strip()]
    wpath = Path(args.weights) if args.weights else DEFAULT_WEIGHTS
    images, idesc = _bench_images(args.images, args.data)
    rows = []
    for n in threads:
        torch.set_num_threads(n)
        if wpath.is_file():
            det, wdesc = Detector.from_pretrained(wpath, num_threads=n), str(wpath)
        else:
            det, wdesc = Detector.from_config("default", num_threads=n), "random init (no weights file)"
        ts = time_detector(det, images)
        rows.append({"preset": "default", "threads": n, "weights": wdesc, "images": len(ts),
                     "median_ms": statistics.median(ts), "p90_ms": float(np.percentile(ts, 90)),
                     "min_ms": min(ts), "loadavg": os.getloadavg()[0]})
    best = min(rows, key=lambda r: r["median_ms"])
    paper_ms = None
    if args.paper_images > 0:
        n = best["threads"]
        torch.set_num_threads(n)
        pdet = Detector.from_config("paper", num_threads=n)
        pts = time_detector(pdet, images[: args.paper_images], warmup=1)
        paper_ms = statistics.median(pts)
        rows.append({"preset": "paper", "threads": n, "weights": "random init", "images": len(pts),
                     "median_ms": paper_ms, "p90_ms": float(np.percentile(pts, 90)), "min_ms": min(pts),
                     "loadavg": os.getloadavg()[0]})
    ratio = paper_ms / best["median_ms"] if paper_ms else None
    print_table(f"detector end to end, ms per image ({idesc})", rows)
    print(f"default best median {best['median_ms']:.1f} ms ({best['threads']} thread(s)); target <= 50 ms: "
          f"{'met' if best['median_ms'] <= 50 else 'NOT met'}" + (f"; paper / default = {ratio:.1f}x" if ratio else ""))
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (other processes sharing the "
          "cores slow every number here)")
    write_json(args.json, {"rows": rows, "paper_over_default": ratio, "default_best_ms": best["median_ms"],
                           "images": idesc, "target_ms": 50.0, "cpu_count": os.cpu_count()})
    print(f"wrote {args.json}")
    return 0
