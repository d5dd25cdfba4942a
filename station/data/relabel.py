"""Relabel a finished dataset in place: the labeller run again on every settled scene, images kept.

Labels are 3-D per scene and only re-projected per view, and each sample JSON records the settled
object poses and the camera, so a labeller change needs no new renders: the objects are rebuilt
from their ids and the dataset seed, labelled with the generator's own seed for the scene
(``generate.scene_labels``) and re-projected, and the label fields of every sample JSON are
rewritten. The result is byte for byte what ``grasp-station dataset`` would write with the same
code (tests/test_relabel.py), at about a tenth of the time (no settling, no rendering).

Interruptible: the manifest is removed first (a half-relabelled folder is not a dataset) and
``relabel.json`` lists the finished scenes with the code commit; the same command resumes, and at
the end the manifest, the splits and the card are rebuilt and ``relabel.json`` removed.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from perception.camera import CameraIntrinsics
from perception.reporting import write_json
from station.data import card, files
from station.data.generate import Engine, label_fields, scene_labels, write_manifest
from station.data.spec import GenConfig, image_id, object_spec
from station.labels.projection import project_labels
from station.runtime.jobs import map_jobs

PROGRESS = "relabel.json"


def dataset_config(root: Path) -> tuple[GenConfig, Engine]:
    """The settings a finished dataset was made with (from its manifest), ``out`` = ``root``."""
    m = files.load_manifest(root)
    g = dict(m["generator"])
    engine = Engine.from_dict(g.pop("engine"))
    return GenConfig(**{**g, "out": str(root), "command": m.get("command", "")}), engine


def relabel_scene(cfg: GenConfig, s: int) -> int:
    """Rewrite the label fields of scene ``s``'s sample JSONs; returns ``s``."""
    root = Path(cfg.out)
    ids = [image_id(cfg, s, v) for v in range(cfg.views)]
    metas = [files.load_meta(root, i) for i in ids]
    on_table = [(object_spec(int(o["object_id"]), cfg.seed), np.asarray(o["X_WO"], dtype=float))
                for o in metas[0]["objects"]]
    labels3d = scene_labels(cfg, s, on_table)
    for iid, meta in zip(ids, metas):
        intr = CameraIntrinsics.from_dict(meta["intrinsics"])
        proj = project_labels(labels3d, intr, np.asarray(meta["X_WC"], dtype=float), cfg.gripper_geometry(),
                              jaw_rule=cfg.jaw_rule(intr))
        meta.update(label_fields(proj))
        files.write_sample_json(root / "images" / f"{iid}.json", meta)
    return s


def _worker(args):
    cfg_dict, s = args
    return relabel_scene(GenConfig(**cfg_dict), s)


def relabel(root: Path, workers: int = 1, progress: bool = True, command: str = "") -> dict:
    """Relabel every scene of the dataset in ``root`` (resuming a stopped run); see the module."""
    from tqdm import tqdm

    root = Path(root)
    ppath = root / PROGRESS
    commit = card.code_commit()
    state = json.loads(ppath.read_text()) if ppath.is_file() else None
    if state is None:
        cfg, engine = dataset_config(root)
        state = {"config": cfg.to_dict(), "engine": engine.to_dict()}
    if state.get("commit") != commit:      # other code: its finished scenes do not count
        state.update(commit=commit, done=[])
        write_json(ppath, state)
    cfg, engine = GenConfig(**state["config"]), Engine.from_dict(state["engine"])
    (root / "manifest.json").unlink(missing_ok=True)   # rebuilt once every scene is relabelled
    done = set(state["done"])
    todo = [s for s in range(cfg.scenes) if s not in done]
    t0 = time.perf_counter()
    bar = tqdm(total=cfg.scenes, initial=len(done), unit="scene", disable=not progress)
    try:
        for _, s in map_jobs(_worker, [(cfg.to_dict(), s) for s in todo], workers,
                             maxtasksperchild=50):
            done.add(s)
            state["done"] = sorted(done)
            write_json(ppath, state)
            bar.update(1)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    manifest = write_manifest(cfg, engine)
    card.log_run(root, wall, 0, workers, command, kind="relabel")
    card.write_card(root, manifest)
    ppath.unlink()
    return {"wall_s": wall, "scenes": len(todo), "manifest": manifest}
