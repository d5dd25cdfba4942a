"""The free-gripper check of a dataset's labels: close a free-floating WSG at randomly drawn
labelled positives and negatives and lift. (The pick trials have their own label validation,
with the robot.)"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from perception.datasets.common import DatasetError
from station.data import files
from station.data.spec import object_spec

PER_IMAGE = 2   # grasps drawn per image and kind, so the trials spread over many images


def _dataset_ids(root: Path) -> tuple[int, list[str]]:
    """(generator seed, image ids with objects); a dataset still being generated: the samples
    finished so far."""
    if (root / "manifest.json").is_file():
        m = files.load_manifest(root)
        return int(m.get("seed", 0)), [im["id"] for im in m["images"] if im["object_ids"]]
    gen_seed = int(json.loads((root / "generator.json").read_text())["seed"])
    return gen_seed, sorted(p.stem for p in (root / "images").glob("[0-9]*.json"))


def validate_free_gripper(root: Path, n_pos: int = 40, n_neg: int = 40, seed: int = 0,
                          progress: bool = True) -> dict:
    """Close a free-floating WSG at up to ``n_pos`` positives and ``n_neg`` negatives drawn at random
    from the dataset at ``root``; returns ``summarize_free_gripper_validation`` of the trials."""
    from tqdm import tqdm

    from station.labels.free_gripper import simulate_grasp
    from station.labels.label_types import Grasp3D

    root = Path(root)
    gen_seed, ids = _dataset_ids(root)
    rng = np.random.default_rng(seed)
    rng.shuffle(ids)
    pos_trials, neg_trials = [], []
    for iid in ids:
        if len(pos_trials) >= n_pos and len(neg_trials) >= n_neg:
            break
        meta = files.load_meta(root, iid)
        try:
            objs = [(object_spec(int(o["object_id"]), gen_seed), np.asarray(o["X_WO"])) for o in meta["objects"]]
            g3p = [Grasp3D.from_dict(d) for d in meta.get("grasps_3d", [])]
            g3n = [Grasp3D.from_dict(d) for d in meta.get("negatives_3d", [])]
        except (KeyError, TypeError, ValueError, IndexError) as e:
            raise DatasetError(f"{root / 'images' / (iid + '.json')}: not a sample of a generated dataset "
                               f"({type(e).__name__}: {str(e)[:80]})") from None
        for lst, out, cap in ((g3p, pos_trials, n_pos), (g3n, neg_trials, n_neg)):
            if len(out) >= cap or not lst:
                continue
            for j in rng.choice(len(lst), size=min(PER_IMAGE, len(lst)), replace=False):
                if len(out) < cap:
                    out.append((iid, objs, lst[int(j)]))
    results = []
    bar = tqdm(total=len(pos_trials) + len(neg_trials), disable=not progress, unit="trial")
    for kind, trials in (("positive", pos_trials), ("negative", neg_trials)):
        for iid, objs, g in trials:
            r = simulate_grasp(objs, g)
            results.append({"kind": kind, "image": iid, "object_id": r.object_id, "reason": r.reason,
                            "held": r.held, "lift_m": round(r.lift_m, 4)})
            bar.update(1)
    bar.close()
    return summarize_free_gripper_validation(results)


def summarize_free_gripper_validation(results: list[dict]) -> dict:
    """Hold rates of positives and negatives (negatives also by reason), plus the trials."""
    pos = [r for r in results if r["kind"] == "positive"]
    neg = [r for r in results if r["kind"] == "negative"]
    by_reason: dict[str, list] = {}
    for r in neg:
        by_reason.setdefault(r["reason"], []).append(r["held"])
    return {
        "positives": len(pos), "positive_hold_rate": float(np.mean([r["held"] for r in pos])) if pos else None,
        "negatives": len(neg), "negative_hold_rate": float(np.mean([r["held"] for r in neg])) if neg else None,
        "negative_hold_rate_by_reason": {k: {"n": len(v), "held": float(np.mean(v))} for k, v in by_reason.items()},
        "trials": results,
    }
