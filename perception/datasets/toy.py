"""A tiny stand-in dataset in our format (docs/dataset_format.md), for tests and development.

Flat coloured boxes and ellipses on a grey table seen from above (640x480, objects inside the
central 480x480 region), depth in millimetres (table at 700 mm, objects 20-60 mm tall), an object
label image, and positive grasps across each object's short axis at a few points along its long
axis. Object ids 1000 + prototype index; each prototype keeps its shape, size and colour.
"""

from __future__ import annotations

import json
import math
import random
from pathlib import Path

import cv2
import numpy as np

from perception.grasp import Grasp
from perception.reporting import write_json


def _prototypes(n: int, rng: random.Random) -> list[dict]:
    protos = []
    for i in range(n):
        protos.append({
            "object_id": 1000 + i,
            "shape": rng.choice(["box", "ellipse"]),
            "length": rng.uniform(70, 140), "width": rng.uniform(28, 55),
            "height_mm": rng.uniform(20, 60),
            "color": [rng.randint(30, 230) for _ in range(3)],
        })
    return protos


def write_toy_dataset(root: str | Path, n_images: int = 12, n_objects: int = 10, seed: int = 0,
                      max_objects_per_image: int = 3, empty_every: int = 0) -> Path:
    root = Path(root)
    (root / "images").mkdir(parents=True, exist_ok=True)
    (root / "splits").mkdir(exist_ok=True)
    rng = random.Random(seed)
    protos = _prototypes(n_objects, rng)
    # object-wise split: 1/5 of prototypes are test objects
    ids = [p["object_id"] for p in protos]
    test_objs = set(rng.sample(ids, max(1, n_objects // 5)))
    images = []
    for k in range(n_images):
        iid = f"{k:06d}"
        pool = [p for p in protos if (p["object_id"] in test_objs) == (k % 5 == 4)]
        n_obj = 0 if (empty_every and k % empty_every == empty_every - 1) else rng.randint(1, max_objects_per_image)
        chosen = rng.sample(pool, min(n_obj, len(pool)))
        rgb = np.full((480, 640, 3), 128, np.uint8)
        rgb += np.random.default_rng(seed * 1000 + k).integers(0, 12, (480, 640, 3), dtype=np.uint8)
        depth = np.full((480, 640), 700, np.uint16)
        label = np.zeros((480, 640), np.uint16)
        positives, objects = [], []
        placed: list[tuple[float, float, float]] = []
        for p in chosen:
            for _ in range(30):
                cx, cy = rng.uniform(80 + 120, 560 - 120), rng.uniform(120, 360)
                if all(math.hypot(cx - x, cy - y) > r + p["length"] / 2 + 10 for x, y, r in placed):
                    break
            placed.append((cx, cy, p["length"] / 2))
            phi = rng.uniform(-180, 180)
            mask = np.zeros((480, 640), np.uint8)
            if p["shape"] == "box":
                g = Grasp((cx, cy), phi, p["length"], p["width"])
                cv2.fillPoly(mask, [np.round(g.corners()).astype(np.int32)], 1)
            else:
                cv2.ellipse(mask, (int(round(cx)), int(round(cy))),
                            (int(p["length"] / 2), int(p["width"] / 2)), phi, 0, 360, 1, -1)
            m = mask.astype(bool)
            rgb[m] = p["color"]
            depth[m] = int(700 - p["height_mm"])
            label[m] = p["object_id"]
            u = np.array([math.cos(math.radians(phi)), math.sin(math.radians(phi))])
            for t in np.linspace(-0.3, 0.3, 4) * p["length"]:
                c = np.array([cx, cy]) + t * u
                w = p["width"] * (math.sqrt(max(0.0, 1 - (2 * t / p["length"]) ** 2)) if p["shape"] == "ellipse" else 1.0)
                positives.append(Grasp(tuple(c), phi + 90.0, w + 20.0, 16.0, object_id=p["object_id"]))
            objects.append({"object_id": p["object_id"], "name": f"toy/{p['shape']}_{p['object_id']}",
                            "X_WO": np.eye(4).tolist()})
        cv2.imwrite(str(root / "images" / f"{iid}_rgb.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(root / "images" / f"{iid}_depth.png"), depth)
        cv2.imwrite(str(root / "images" / f"{iid}_label.png"), label)
        meta = {"id": iid, "scene": k, "view": 0,
                "intrinsics": {"width": 640, "height": 480, "fx": 615.0, "fy": 615.0, "cx": 319.5, "cy": 239.5},
                "X_WC": np.eye(4).tolist(), "depth_scale_m": 0.001, "objects": objects,
                "positives": [g.to_dict() for g in positives], "negatives": []}
        (root / "images" / f"{iid}.json").write_text(json.dumps(meta))
        images.append({"id": iid, "scene": k, "object_ids": [o["object_id"] for o in objects]})
    # splits
    img_ids = [im["id"] for im in images]
    shuffled = img_ids[:]
    rng.shuffle(shuffled)
    img_test = set(shuffled[: max(1, len(img_ids) // 5)])
    (root / "splits" / "image_train.txt").write_text("".join(f"{i}\n" for i in img_ids if i not in img_test))
    (root / "splits" / "image_test.txt").write_text("".join(f"{i}\n" for i in img_ids if i in img_test))
    obj_test = [im["id"] for im in images if im["object_ids"] and set(im["object_ids"]) <= test_objs]
    obj_train = [im["id"] for im in images if not set(im["object_ids"]) & test_objs]
    (root / "splits" / "object_train.txt").write_text("".join(f"{i}\n" for i in obj_train))
    (root / "splits" / "object_test.txt").write_text("".join(f"{i}\n" for i in obj_test))
    write_json(root / "manifest.json", {
        "format": "grasp-station-dataset", "version": 1, "seed": seed,
        "command": f"perception.datasets.toy.write_toy_dataset(n_images={n_images}, seed={seed})",
        "objects": {str(p["object_id"]): {"name": f"toy/{p['shape']}_{p['object_id']}", "source": "toy"} for p in protos},
        "images": images})
    return root


if __name__ == "__main__":  # python -m perception.datasets.toy DIR [N]
    import sys
    write_toy_dataset(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 40)
