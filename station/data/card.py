"""The dataset card (``CARD.md``): how a dataset was made and what is in it, from its manifest.

Written at the end of ``grasp-station dataset`` (and by ``grasp-station dataset card DIR`` for a
folder made earlier): the command, seed, code commit, generation time (every run of a resumed
dataset is logged in ``generation_runs.json``), counts, and per object class the instances, images and
positive labels on each side of the object-wise split.
"""

from __future__ import annotations

import json
import subprocess
import time
from collections import defaultdict
from pathlib import Path

from perception.reporting import write_json, write_text
from station.data import files

RUNS = "generation_runs.json"
CARD = "CARD.md"


def code_commit() -> str:
    """The project's git commit (``+dirty`` with local changes), or 'unknown' outside a checkout."""
    here = Path(__file__).resolve().parent
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                             text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return sha + ("+dirty" if dirty else "")


def log_run(root: Path, wall_s: float, written: int, workers: int, command: str,
            kind: str = "generate") -> list[dict]:
    """Append one run to ``root/generation_runs.json`` (a resumed dataset has several); ``kind``
    "relabel" for ``grasp-station dataset relabel``."""
    path = root / RUNS
    runs = json.loads(path.read_text()) if path.is_file() else []
    run = {"finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "wall_s": round(wall_s, 1),
           "written": written, "workers": workers, "command": command, "commit": code_commit()}
    if kind != "generate":
        run["kind"] = kind
    runs.append(run)
    write_json(path, runs)
    return runs


def class_table(manifest: dict, positives_by_object: dict[str, int]) -> list[dict]:
    """Per object class (its generator, e.g. ``category/mug``): instances, images and positives,
    object-wise train / test."""
    rows: dict[str, dict] = defaultdict(lambda: {"instances_train": 0, "instances_test": 0,
                                                 "images": 0, "positives": 0})
    cls_of = {}
    for oid, o in manifest["objects"].items():
        cls = o.get("source") or o["name"].rsplit("/", 1)[0]
        cls_of[int(oid)] = cls
        rows[cls]["instances_" + o.get("split", "train")] += 1
        rows[cls]["positives"] += positives_by_object.get(oid, 0)
    for im in manifest["images"]:
        for cls in {cls_of[o] for o in im["object_ids"] if o in cls_of}:
            rows[cls]["images"] += 1
    return [{"class": k, **v} for k, v in sorted(rows.items())]


def look_lines(look: dict | None) -> list[str]:
    """The card's line on what the camera saw: the look and every setting behind it (none for
    the station's views)."""
    if not look:
        return []
    shown = ", ".join(f"{k} {v}" for k, v in look.items() if k != "name")
    return [f"- Look `{look.get('name')}` (station/data/look.py): {shown}."]


def card_text(manifest: dict, classes: list[dict], runs: list[dict], name: str) -> str:
    c = manifest["counts"]
    gen = manifest["generator"]
    relabels = [r for r in runs if r.get("kind") == "relabel"]
    runs = [r for r in runs if r.get("kind", "generate") == "generate"]
    wall = sum(r["wall_s"] for r in runs)
    # a run killed before its record is not in ``runs``: its images are in the counts, not its time
    written = sum(r["written"] for r in runs)
    lines = [f"# Dataset card: {name}", "",
             "Synthetic multi-object RG-D grasp data made by grasp-station's generator "
             "(docs/dataset_format.md for the layout).", "",
             "## How it was made", "", "```", manifest.get("command") or "(command not recorded)", "```", "",
             f"- Seed {manifest['seed']}; objects `{gen.get('objects')}`, up to {gen.get('max_objects')} "
             f"per scene, {gen.get('views')} views per settled scene; engine `{gen['engine'].get('name')}`.",
             *look_lines(gen.get("look")),
             f"- Code: {', '.join(sorted({r['commit'] for r in runs})) or 'unknown'}.",
             f"- Generation time: {wall / 60:.1f} min over {len(runs)} run(s) "
             f"({written / max(wall, 1e-9):.2f} images/s written): "
             + "; ".join(f"{r['finished']} {r['wall_s'] / 60:.1f} min, {r['written']} images written, "
                         f"{r['workers']} workers" for r in runs) + ".",
             *[f"- Relabelled {r['finished']} by code {r['commit']} in {r['wall_s'] / 60:.1f} min "
               f"(`{r['command']}`): the labels below are this code's." for r in relabels],
             "", "## Counts", "",
             "| images | scenes | empty images | positives | negatives | image-wise train / test | "
             "object-wise train / test |", "|---|---|---|---|---|---|---|",
             f"| {c['images']} | {c['scenes']} | {c['empty_images']} | {c['positives']} | {c['negatives']} | "
             f"{c['image_train']} / {c['image_test']} | {c['object_train']} / {c['object_test']} |", "",
             "## Per class", "",
             "Object-wise split: a test instance never appears in a training image.", "",
             "| class | instances train | instances test | images | positives |", "|---|---|---|---|---|"]
    lines += [f"| {r['class']} | {r['instances_train']} | {r['instances_test']} | {r['images']} | "
              f"{r['positives']} |" for r in classes]
    return "\n".join(lines) + "\n"


def positives_by_object(root: Path, manifest: dict) -> dict[str, int]:
    """Positive labels per object id over every image (read from the per-image JSONs)."""
    counts: dict[str, int] = defaultdict(int)
    for im in manifest["images"]:
        for g in files.load_meta(root, im["id"])["positives"]:
            counts[str(g["object_id"])] += 1
    return dict(counts)


def write_card(root: Path, manifest: dict) -> Path:
    """Write ``root/CARD.md`` (and ``root/classes.json``) from the manifest and ``generation_runs.json``."""
    runs = json.loads((root / RUNS).read_text()) if (root / RUNS).is_file() else []
    classes = class_table(manifest, positives_by_object(root, manifest))
    write_json(root / "classes.json", classes)
    write_text(root / CARD, card_text(manifest, classes, runs, root.name))
    return root / CARD
