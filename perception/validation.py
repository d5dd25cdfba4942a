"""Validation during training: the paper's numbers on a fixed sample of held-out images, every few
minutes of training, so a run's curves show what the loss alone does not (``--val-images``).

The sample is ``images`` test images spread evenly over the held-out part, the same ones at every
point and for every run on the same split, so two runs' curves compare. It is the held-out part of
the training split (no separate validation split exists in our datasets); the curves are for
watching a run, and the full held-out evaluation at the end is the figure to report.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path
from typing import Callable, Sequence

import torch

from perception.evaluate import spread_indices

VAL_FIELDS = ["step", "epoch", "elapsed_s", "images", "top1_j0.25", "top1_j0.40", "miss_rate_at_1fppi",
              "eval_s"]


class Strided(Sequence):
    """``count`` samples of ``dataset`` spread evenly over it (all of them if it has fewer)."""

    def __init__(self, dataset: Sequence, count: int):
        self.dataset = dataset
        self.index = spread_indices(len(dataset), count)
        self.object_names = getattr(dataset, "object_names", {}) or {}

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int):
        return self.dataset[self.index[i]]


class PeriodicValidation:
    """Every ``minutes`` of training time, evaluate the model on ``sample`` and append a row to
    ``path`` (val.csv). ``inference(model)``: a detector with ``Detector.detect``'s batch
    interface around the training model (it shares the weights). The model is put back in training
    mode and the torch RNG restored after each run, so validating does not change the training."""

    def __init__(self, sample: Sequence, minutes: float, path: Path, append: bool,
                 inference: Callable[[torch.nn.Module], object]):
        self.sample, self.minutes, self.path, self.inference = sample, minutes, Path(path), inference
        last = (read_val_log(self.path) or [None])[-1] if append else None
        if not append or not self.path.is_file():
            with open(self.path, "w", newline="") as f:
                csv.DictWriter(f, fieldnames=VAL_FIELDS).writeheader()
        # the last point written (resume: the run's), None before the first
        self.last_step = last["step"] if last else None
        self.last_elapsed = last["elapsed_s"] if last else None

    def due(self, elapsed_s: float) -> bool:
        return self.last_elapsed is None or elapsed_s - self.last_elapsed >= self.minutes * 60

    def run(self, model: torch.nn.Module, step: int, steps_per_epoch: int, elapsed_s: float) -> dict:
        """Evaluate now; the row written. Returns the row."""
        from perception.evaluate import evaluate

        rng = torch.get_rng_state()
        t0 = time.perf_counter()
        try:
            res = evaluate(self.inference(model), self.sample, progress=False)
        finally:
            model.train()
            torch.set_rng_state(rng)
        row = {"step": step, "epoch": round(step / steps_per_epoch, 3), "elapsed_s": elapsed_s,
               "images": res["images"], "top1_j0.25": res["top1_j0.25"], "top1_j0.40": res["top1_j0.40"],
               "miss_rate_at_1fppi": res["miss_rate_at_1fppi"], "eval_s": time.perf_counter() - t0}
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, fieldnames=VAL_FIELDS).writerow(row)
        self.last_step, self.last_elapsed = step, elapsed_s
        print(f"val step {step}: top-1 {_pct(row['top1_j0.25'])} (J>0.25), {_pct(row['top1_j0.40'])} "
              f"(J>0.40), miss rate {_pct(row['miss_rate_at_1fppi'])} @ 1 FPPI on {row['images']} "
              f"held-out images ({row['eval_s']:.0f} s)", flush=True)
        return row


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f} %"


def read_val_log(path: Path) -> list[dict]:
    """val.csv's rows with numbers (None where a figure is undefined); [] without the file."""
    path = Path(path)
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    num = {"step": int, "images": int}
    return [{k: (num.get(k, float)(v) if v not in ("", None) else None) for k, v in r.items()} for r in rows]
