"""Timing the peers beside our detector: one CPU thread, the same images, in the same run.

:func:`bench_peers` builds our detector (each requested backend) and each peer (a checkpoint, a
shipped name, or a random init of the architecture when a shipped name has no file yet: the row
says which), warms each up, then runs ``profile`` on every image for every network in turn
(the order rotating from image to image, so other processes' load weighs on all alike). Rows:
median milliseconds per stage, with our detector's backbone + proposals + heads summed as
``network`` so the stages compare (preprocess: validation, crop / resize, input encoding;
network; decoding: to ranked ``Grasp`` objects), end to end (median, p90), the process's CPU ms,
and the number of grasps returned.
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from perception.peers.config import ARCHS
from perception.peers.detector import STAGES, MapDetector
from perception.weights import resolve_weights

OUR_NETWORK_STAGES = ("backbone", "proposals", "heads")


def load_peer(spec: str, num_threads: int = 1) -> tuple[MapDetector, str]:
    """A peer to time and what it is: a checkpoint (path or shipped name), or, for a shipped
    name whose file is missing, a random init of that architecture."""
    path = resolve_weights(spec)
    if not path.is_file() and spec in ARCHS:
        return MapDetector.from_config(spec, num_threads=num_threads), f"random init (no {path})"
    return MapDetector.from_pretrained(path, num_threads=num_threads), str(path)


def _stages(ms: dict) -> dict:
    """Milliseconds per common stage (our detector's network stages summed)."""
    if "network" not in ms:
        ms = {**ms, "network": sum(ms.get(s, 0.0) for s in OUR_NETWORK_STAGES)}
    return {s: ms.get(s, 0.0) for s in (*STAGES, "total")}


def bench_peers(weights: str | Path, peers: Sequence[str], images: Sequence[tuple[np.ndarray, np.ndarray | None]],
                backends: Sequence[str] = ("torch",), onnx_path: str | Path | None = None,
                warmup: int = 3) -> dict:
    """Our detector (``weights``, or a random init without the file; each of ``backends``) and
    each of ``peers``, timed on one thread, interleaved image by image. Returns ``rows`` and
    ``skipped`` (backend -> why, e.g. onnxruntime missing)."""
    from perception.detect import _detector_or_random_init
    from perception.onnx_backend import OnnxUnavailable

    torch.set_num_threads(1)
    dets: dict[str, tuple[object, str]] = {}
    skipped: dict[str, str] = {}
    for b in backends:
        try:
            det, desc = _detector_or_random_init(Path(weights), 1, b, onnx_path)
            dets[f"detector ({b})"] = (det, desc)
        except OnnxUnavailable as e:
            skipped[b] = str(e)
    for spec in peers:
        det, desc = load_peer(spec)
        dets[f"{det.cfg.name} ({spec})" if spec not in ARCHS else det.cfg.name] = (det, desc)
    for det, _ in dets.values():
        for rgb, d in images[:warmup]:
            det.profile(rgb, d)
    names = list(dets)
    runs: dict[str, list[dict]] = {n: [] for n in names}
    for i, (rgb, d) in enumerate(images):
        k = i % len(names)
        for n in names[k:] + names[:k]:
            c = time.process_time()
            grasps, ms = dets[n][0].profile(rgb, d)
            runs[n].append({**_stages(ms), "cpu": (time.process_time() - c) * 1000, "grasps": len(grasps)})
    rows = []
    for n in names:
        ts = runs[n]
        tot = [t["total"] for t in ts]
        rows.append({"network": n, "threads": 1, "images": len(ts),
                     **{f"{s}_ms": statistics.median([t[s] for t in ts]) for s in STAGES},
                     "median_ms": statistics.median(tot), "p90_ms": float(np.percentile(tot, 90)),
                     "cpu_ms": statistics.median([t["cpu"] for t in ts]),
                     "grasps": statistics.median([t["grasps"] for t in ts]),
                     "loadavg": os.getloadavg()[0], "weights": dets[n][1]})
    return {"rows": rows, "skipped": skipped}
