"""Labels executed by the arm: random labelled positives and negatives, open loop, judged.

For each object and each of N placements (trial numbers from ``VALIDATION_TRIAL_OFFSET``, so not
the protocol's placements) the scene is labelled afresh and one random positive and one random
negative image rectangle are executed exactly like a detector's grasp (back-projection, planning,
the same judge). Positives should lift the object and negatives should not.
"""

from __future__ import annotations

import time

import numpy as np

from perception.reporting import print_table
from station.sim.config import StationConfig
from station.trials.driver import run_trial
from station.trials.executors import OpenLoopExecutor
from station.trials.protocol import object_set, print_progress


class LabelGraspSource:
    """One labelled image grasp of the scene, executed as it is (a positive, or a negative with the
    reason the labeller gave it), chosen at random from the fresh labels of the placement (seeded
    by the trial seed): the check that labels are real."""

    needs_ground_truth = True

    def __init__(self, negative: bool = False):
        self.negative = bool(negative)
        self.reads_negative_labels = self.negative   # the trial driver then judges them as executed
        self.name = "label_negative" if negative else "label_positive"
        self.last_reason = None

    def grasps(self, observation) -> list:
        truth = observation.ground_truth
        labels = truth.labels
        pool = []
        for ol in labels.objects:
            if self.negative:
                pool += [(g, g3.reason) for g, g3 in zip(ol.negatives, ol.negative_grasps)]
            else:
                pool += [(g, "ok") for g in ol.positives]
        self.last_reason = None
        if not pool:
            return []
        rng = np.random.default_rng([int(truth.seed or 0), int(self.negative)])
        g, self.last_reason = pool[int(rng.integers(len(pool)))]
        return [g]


VALIDATION_TRIAL_OFFSET = 1000   # placements disjoint from the protocol's (trials 0..N-1)


def validate_labels(n_per_object: int = 3, objects_arg="household", seed: int = 0,
                    object_filter=None, wall_limit_s: float = 120.0, progress: bool = True,
                    config_yaml: str | None = None) -> list[dict]:
    """Execute labelled grasps open loop with the arm and gripper.

    For each object and each of ``n_per_object`` placements (trial numbers from
    ``VALIDATION_TRIAL_OFFSET``, so not the protocol's placements) the scene is labelled afresh and
    one random positive and one random negative image rectangle are executed exactly like a
    detector's grasp (back-projection, planning, the same judge). Returns trial dicts with
    ``label`` = "positive" / "negative" and ``label_reason``."""
    specs = object_set(objects_arg, seed)
    cfg = StationConfig.from_yaml_text(config_yaml) if config_yaml else StationConfig()
    out: list[dict] = []
    t0 = time.perf_counter()
    total = sum(1 for s in specs if not object_filter or any(f in s.name for f in object_filter))
    total *= 2 * n_per_object
    for spec in specs:
        if object_filter and not any(f in spec.name for f in object_filter):
            continue
        executor = OpenLoopExecutor(cfg, [spec])
        for k in range(n_per_object):
            for negative in (False, True):
                src = LabelGraspSource(negative)
                r = run_trial(executor, src, 0, VALIDATION_TRIAL_OFFSET + k, seed, "top1", src.name,
                              wall_limit_s).to_dict()
                r["label"] = "negative" if negative else "positive"
                r["label_reason"] = src.last_reason
                out.append(r)
                if progress:
                    print_progress(r, len(out), total, t0)
    return out


def summarize_label_validation(results: list[dict]) -> dict:
    """Per object and overall: executed positives / negatives and how many lifted the object."""
    def frac(rs):
        rs = [r for r in rs if r["reason"] != "no_grasp"]
        return (100.0 * sum(r["success"] for r in rs) / len(rs)) if rs else None, len(rs)

    rows = []
    names = list(dict.fromkeys(r["object_name"] for r in results))
    for name in names + ["all"]:
        rs = [r for r in results if name == "all" or r["object_name"] == name]
        pp, npos = frac([r for r in rs if r["label"] == "positive"])
        pn, nneg = frac([r for r in rs if r["label"] == "negative"])
        rows.append({"object": name.split("/", 1)[-1], "positives lifted %": pp, "positives": npos,
                     "negatives lifted %": pn, "negatives": nneg})
    by_reason = {}
    for r in results:
        if r["label"] == "negative" and r["label_reason"]:
            d = by_reason.setdefault(r["label_reason"], {"negative reason": r["label_reason"],
                                                         "executed": 0, "lifted": 0})
            d["executed"] += 1
            d["lifted"] += int(r["success"])
    pos_fail = {}
    for r in results:
        if r["label"] == "positive" and not r["success"] and r["reason"] != "no_grasp":
            pos_fail[r["reason"]] = pos_fail.get(r["reason"], 0) + 1
    return {"table": rows, "negatives_by_reason": list(by_reason.values()),
            "positive_failures": pos_fail}


def print_label_validation(summary: dict) -> None:
    print_table("Label validation with the arm (open loop; lifted = the pick judge's success)",
                summary["table"])
    if summary["negatives_by_reason"]:
        print()
        print_table("Negatives by the labeller's reason", summary["negatives_by_reason"])
    print(f"\npositive failures: {summary['positive_failures'] or 'none'}")
