"""``grasp-station eval``: the paper's metric (docs/metric.md) on a held-out split.

* Top-1 accuracy: the highest-scoring grasp of each image (with at least one ground truth) is
  correct if some ground-truth rectangle has angle difference < 30 deg and Jaccard > J, for
  J in 0.25 / 0.30 / 0.35 / 0.40 (exact rotated-rectangle IoU, perception/grasp.py).
* Multi-grasp: miss rate vs false positives per image over a confidence threshold sweep. A
  detection is a true positive if it matches some ground truth (angle < 30 deg, J > 0.25), else a
  false positive; miss rate = ground truths matched by no detection at or above the threshold /
  all ground truths; FPPI = false positives / images (empty scenes included). "Miss rate at 1 FPPI"
  is the miss rate at the lowest threshold whose FPPI <= 1 (the curve's point nearest 1 FPPI from
  below). The reference code's coarse sweep [0.1, 0.3, 0.5, 0.7, 0.9] is reported too.
* Box fit: the top-1 grasp's opening and jaw over those of the nearest ground truth whose angle
  is within 30 deg (medians): whether the boxes are drawn too small or too large, which the
  Jaccard sweep shows only as a gap that grows with J.
* Per object: detections are assigned to the object under their centre (label image) or, without
  one, to the object of the nearest ground truth; per object we report top-1 at J 0.25 and the miss
  rate at the 1-FPPI threshold.
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from pathlib import Path
from typing import Sequence

import numpy as np

from perception.camera import pixel_at
from perception.grasp import Grasp, angle_difference_deg, jaccard
from perception.reporting import atomic_path, print_table, write_json

JACCARD_SWEEP = (0.25, 0.30, 0.35, 0.40)
PAPER_THRESHOLDS = (0.1, 0.3, 0.5, 0.7, 0.9)


def match_matrix(preds: Sequence[Grasp], truths: Sequence[Grasp], angle_tol: float = 30.0) -> np.ndarray:
    """(P, T) Jaccard of pairs whose angle difference < angle_tol (else 0)."""
    J = np.zeros((len(preds), len(truths)), np.float64)
    if not len(preds) or not len(truths):
        return J
    tc = np.array([t.center_px for t in truths])
    tr = np.array([math.hypot(t.opening_px, t.jaw_px) / 2 for t in truths])
    for i, p in enumerate(preds):
        pr = math.hypot(p.opening_px, p.jaw_px) / 2
        near = np.hypot(*(tc - np.array(p.center_px)).T) < pr + tr
        for j in np.where(near)[0]:
            t = truths[j]
            if angle_difference_deg(p.angle_deg, t.angle_deg) < angle_tol:
                J[i, j] = jaccard(p, t)
    return J


class Evaluation:
    """Accumulates per-image results; :meth:`summary` computes every number."""

    def __init__(self):
        self.n_images = 0
        self.top1 = []             # per image with GT: max Jaccard (angle-ok) of the top-1 vs GT
        self.det_scores, self.det_tp = [], []
        self.gt_best = []          # per GT: best score of a matching detection (J > 0.25), -1 if none
        self.box_fit = []          # per image: (opening, jaw) of the top-1 / the nearest angle-ok GT
        self.obj = defaultdict(lambda: {"images": 0, "top1": [], "gt_best": [], "det_scores": [], "det_tp": []})

    def add(self, preds: Sequence[Grasp], truths: Sequence[Grasp], label: np.ndarray | None = None,
            object_ids: Sequence[int] = ()) -> None:
        preds = sorted(preds, key=lambda g: -g.score)
        self.n_images += 1
        J = match_matrix(preds, truths)
        if truths:
            self.top1.append(float(J[0].max()) if preds else 0.0)
            if preds:
                self._add_box_fit(preds[0], truths)
        tp = (J > 0.25).any(axis=1) if len(truths) else np.zeros(len(preds), bool)
        self.det_scores += [g.score for g in preds]
        self.det_tp += tp.tolist()
        scores = np.array([g.score for g in preds])
        gt_best = [float(scores[J[:, j] > 0.25].max()) if (J[:, j] > 0.25).any() else -1.0
                   for j in range(len(truths))]
        self.gt_best += gt_best
        # ---- per object
        t_obj = [t.object_id for t in truths]
        d_obj = [self._assign(p, truths, label) for p in preds]
        objs = set(object_ids) | {o for o in t_obj if o is not None}
        for o in objs:
            rec = self.obj[o]
            rec["images"] += 1
            tj = [j for j, to in enumerate(t_obj) if to == o]
            di = [i for i, do in enumerate(d_obj) if do == o]
            if tj:
                rec["top1"].append(float(J[di[0], tj].max()) if di else 0.0)
            rec["gt_best"] += [gt_best[j] for j in tj]

    def _add_box_fit(self, top: Grasp, truths: Sequence[Grasp]) -> None:
        ok = [t for t in truths if angle_difference_deg(top.angle_deg, t.angle_deg) < 30.0
              and t.opening_px > 0 and t.jaw_px > 0]
        if ok:
            t = self._nearest(top, ok)
            self.box_fit.append((top.opening_px / t.opening_px, top.jaw_px / t.jaw_px))

    @staticmethod
    def _nearest(p: Grasp, truths: Sequence[Grasp]) -> Grasp:
        """The ground truth whose centre is nearest to ``p``'s."""
        return min(truths, key=lambda t: math.hypot(p.center_px[0] - t.center_px[0], p.center_px[1] - t.center_px[1]))

    @staticmethod
    def _assign(p: Grasp, truths: Sequence[Grasp], label: np.ndarray | None):
        under = pixel_at(label, p.center_px)
        if under:                                   # an object's label (0 = background)
            return under
        if not truths:
            return None
        return Evaluation._nearest(p, truths).object_id

    def curve(self, thresholds: Sequence[float] | None = None) -> list[dict]:
        scores = np.array(self.det_scores)
        tp = np.array(self.det_tp, bool)
        gt_best = np.array(self.gt_best)
        n_gt = max(len(gt_best), 1)
        if thresholds is None:
            qs = np.unique(np.concatenate([np.quantile(scores, np.linspace(0, 1, 200)) if scores.size else [],
                                           np.linspace(0, 1, 101)]))
            thresholds = np.sort(qs)[::-1]
        out = []
        for t in thresholds:
            fp = int(((scores >= t) & ~tp).sum())
            matched = int((gt_best >= t).sum())
            out.append({"threshold": float(t), "fppi": fp / max(self.n_images, 1),
                        "miss_rate": 1.0 - matched / n_gt, "false_positives": fp})
        return out

    @staticmethod
    def at_fppi(curve: list[dict], target: float = 1.0) -> dict:
        ok = [c for c in curve if c["fppi"] <= target]
        if not ok:
            return {"threshold": None, "fppi": None, "miss_rate": 1.0}
        return min(ok, key=lambda c: (c["miss_rate"], -c["fppi"]))

    def summary(self) -> dict:
        top1 = np.array(self.top1)
        res = {"images": self.n_images, "images_with_grasps": int(top1.size),
               "ground_truths": len(self.gt_best), "detections": len(self.det_scores)}
        for j in JACCARD_SWEEP:
            res[f"top1_j{j:.2f}"] = float((top1 > j).mean()) if top1.size else None  # undefined
        curve = self.curve()
        best = self.at_fppi(curve, 1.0)
        res["miss_rate_at_1fppi"] = best["miss_rate"]
        res["threshold_at_1fppi"] = best["threshold"]
        res["fppi_curve"] = curve
        res["paper_sweep"] = self.curve(PAPER_THRESHOLDS)
        fit = np.array(self.box_fit).reshape(-1, 2)
        res["box_fit"] = {"images": int(len(fit)),   # None without a comparable pair, never a NaN
                          "opening_ratio_median": float(np.median(fit[:, 0])) if len(fit) else None,
                          "jaw_ratio_median": float(np.median(fit[:, 1])) if len(fit) else None}
        thr = best["threshold"] if best["threshold"] is not None else float("inf")
        per = []
        for o, rec in sorted(self.obj.items(), key=lambda kv: (kv[0] is None, kv[0] or 0)):
            gb = np.array(rec["gt_best"])
            t1 = np.array(rec["top1"])
            # None where an object has no ground truth (undefined, never a NaN in eval.json)
            per.append({"object_id": o, "images": rec["images"], "ground_truths": int(gb.size),
                        "top1_images": int(t1.size),
                        "top1_j0.25": float((t1 > 0.25).mean()) if t1.size else None,
                        "miss_rate_at_1fppi_thr": float((gb < thr).mean()) if gb.size else None})
        res["per_object"] = per
        return res


def plot_curve(curve: list[dict], path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    pts = sorted((c["fppi"], c["miss_rate"]) for c in curve if c["fppi"] > 0)
    fig, ax = plt.subplots(figsize=(5, 4))
    if pts:
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "-", lw=2)
        ax.set_xscale("log")
    ax.axvline(1.0, color="grey", ls=":")
    ax.set_xlabel("false positives per image")
    ax.set_ylabel("miss rate")
    ax.set_ylim(0, 1)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:          # no half-written plot
            fig.savefig(tmp, dpi=100, format="png")
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)


def evaluate(detector, dataset: Sequence, max_images: int | None = None, progress: bool = True,
             batch_size: int = 4) -> dict:
    """The paper's numbers for ``detector`` (anything with Detector.detect's batch interface) on
    the first ``max_images`` samples of ``dataset`` (GraspSample sequence)."""
    ev = Evaluation()
    n = len(dataset) if max_images is None else min(len(dataset), max_images)
    t0 = time.time()
    i = 0
    while i < n:
        samples = [dataset[k] for k in range(i, min(n, i + batch_size))]
        preds = detector.detect([s.rgb for s in samples], [s.depth_m for s in samples], nan_as_missing=True)
        for s, p in zip(samples, preds):
            ev.add(p, s.grasps, s.label, s.object_ids)
        i += len(samples)
        if progress and (i % 50 < batch_size or i == n):
            print(f"  eval {i}/{n} images, {i / (time.time() - t0):.1f} img/s", flush=True)
    res = ev.summary()
    res["wall_s"] = time.time() - t0
    names = getattr(dataset, "object_names", {}) or {}
    for row in res["per_object"]:
        row["name"] = names.get(row["object_id"], "")
    res["per_class"] = per_class(res["per_object"])
    return res


def spread_indices(n: int, count: int) -> list[int]:
    """``count`` indices spread evenly over ``range(n)``, first and last included (all if n <= count)."""
    return sorted({int(k) for k in np.linspace(0, n - 1, min(count, n)).round()}) if n > 0 else []


def draw_examples(detector, dataset: Sequence, path: Path, title: str, count: int = 8,
                  max_images: int | None = None) -> None:
    """``path``: the ranked detections of ``count`` images spread evenly over the evaluated ones
    (the same images for any detector on the same split), with their ground truth
    (perception/detect.py ``example_grid``), written atomically."""
    from perception.detect import example_grid, write_image

    n = len(dataset) if max_images is None else min(len(dataset), max_images)
    if n == 0 or count < 1:
        return
    picks = spread_indices(n, count)
    samples = [dataset[k] for k in picks]
    preds = detector.detect([s.rgb for s in samples], [s.depth_m for s in samples], nan_as_missing=True)
    write_image(path, example_grid([(s.rgb, p, s.grasps) for s, p in zip(samples, preds)], title))


def object_class(name: str) -> str:
    """An object's class from its name: ``category/mug/0140`` -> ``category/mug``,
    ``random/000139`` -> ``random``; other names are their own class."""
    head, _, tail = name.rpartition("/")
    return head if head and tail.isdigit() else (name or "unnamed")


def per_class(per_object: list[dict]) -> list[dict]:
    """The per-object rows pooled by :func:`object_class` (rates weighted by their counts)."""
    pooled: dict[str, dict] = {}
    for r in per_object:
        c = pooled.setdefault(object_class(r.get("name", "")),
                              {"objects": 0, "images": 0, "ground_truths": 0, "_t1": 0.0, "_n1": 0, "_miss": 0.0})
        c["objects"] += 1
        c["images"] += r["images"]
        c["ground_truths"] += r["ground_truths"]
        if r.get("top1_j0.25") is not None:
            c["_t1"] += r["top1_j0.25"] * r.get("top1_images", 0)
            c["_n1"] += r.get("top1_images", 0)
        if r.get("miss_rate_at_1fppi_thr") is not None:
            c["_miss"] += r["miss_rate_at_1fppi_thr"] * r["ground_truths"]
    return [{"class": k, "objects": c["objects"], "images": c["images"], "ground_truths": c["ground_truths"],
             "top1_j0.25": c["_t1"] / c["_n1"] if c["_n1"] else None,
             "miss_rate_at_1fppi_thr": c["_miss"] / c["ground_truths"] if c["ground_truths"] else None}
            for k, c in sorted(pooled.items())]


def report(res: dict, out_dir: Path | None, title: str) -> None:
    """Print the tables; with ``out_dir``, write eval.json and the curve (atomically)."""
    row = {k: res[k] for k in ("images", "ground_truths")}
    row.update({f"top1@{j:.2f}": res[f"top1_j{j:.2f}"] for j in JACCARD_SWEEP})
    row["miss@1fppi"] = res["miss_rate_at_1fppi"]
    print_table(title, [row])
    print_table("miss rate vs FPPI (reference sweep)", [
        {"threshold": c["threshold"], "fppi": c["fppi"], "miss_rate": c["miss_rate"]} for c in res["paper_sweep"]])
    fit = res.get("box_fit") or {}
    if fit.get("images"):
        print(f"box fit: the top-1's opening is {fit['opening_ratio_median']:.2f} and its jaw "
              f"{fit['jaw_ratio_median']:.2f} of the nearest ground truth's (medians, {fit['images']} images)")
    if res.get("per_class"):
        print_table("per class (objects pooled by name)", res["per_class"])
    if out_dir is not None:
        write_json(out_dir / "eval.json", res)
        plot_curve(res["fppi_curve"], out_dir / "miss_rate_vs_fppi.png", title)
        print(f"wrote {out_dir / 'eval.json'} and {out_dir / 'miss_rate_vs_fppi.png'}")
