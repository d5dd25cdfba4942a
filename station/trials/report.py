"""Pick-trial reports: the paper's table per object and policy, failures, timing, comparisons.

Every success rate comes with its Wilson score 95 % interval (``wilson_interval``): printed as
``87.0 % [79.1, 92.2]``, written to JSON as a ``rate_record`` (successes, n, rate, ci_low,
ci_high; rates as fractions). With a few trials per object the intervals are wide: two rates whose
intervals overlap are not separated at these trial counts.
"""

from __future__ import annotations

import math
from itertools import combinations

from perception.reporting import median, print_table
from station.trials.judge import DetectedBy, PickOutcome

Z_95 = 1.96


# ---------------------------------------------------------------------- rates with intervals
def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of ``successes`` out of ``n`` (z = 1.96: 95 %), clamped to
    [0, 1] and exact at the ends (0 successes: low = 0; n successes: high = 1). n = 0: (0, 1)."""
    successes, n = int(successes), int(n)
    if n < 0 or not 0 <= successes <= max(n, 0):
        raise ValueError(f"wilson_interval: {successes} successes out of {n}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n)) / denom
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


def rate_record(successes: int, n: int) -> dict:
    """A success rate for JSON: counts, the rate (a fraction; None when n = 0) and its Wilson
    95 % interval."""
    low, high = wilson_interval(successes, n)
    return {"successes": int(successes), "n": int(n), "rate": successes / n if n else None,
            "ci_low": low, "ci_high": high}


def format_rate(rec: dict | None) -> str:
    """``87.0 % [79.1, 92.2]`` (rate and Wilson 95 % interval in percent); ``-`` without trials."""
    if not rec or not rec.get("n"):
        return "-"
    return f"{100 * rec['rate']:.1f} % [{100 * rec['ci_low']:.1f}, {100 * rec['ci_high']:.1f}]"


def intervals_overlap(a: dict, b: dict) -> bool:
    return a["ci_low"] <= b["ci_high"] and b["ci_low"] <= a["ci_high"]


def printable(rows: list[dict]) -> list[dict]:
    """Rows for ``print_table``: every rate record formatted by ``format_rate``."""
    return [{k: format_rate(v) if isinstance(v, dict) and "ci_low" in v else v
             for k, v in row.items()} for row in rows]


def _rates(rs: list[dict]) -> tuple[dict, dict]:
    """(detected, physical) rate records of some trial results."""
    return (rate_record(sum(bool(r["detected"]) for r in rs), len(rs)),
            rate_record(sum(bool(r["success"]) for r in rs), len(rs)))


# ---------------------------------------------------------------------- one source
def summarize(results: list[dict]) -> dict:
    policies = list(dict.fromkeys(r["policy"] for r in results))
    names = list(dict.fromkeys(r["object_name"] for r in results))
    table = []
    for name in names:
        row = {"object": name.split("/", 1)[-1]}
        for pol in policies:
            rs = [r for r in results if r["object_name"] == name and r["policy"] == pol]
            row[f"{pol} detected"], row[f"{pol} physical"] = _rates(rs)
        row["trials"] = sum(1 for r in results if r["object_name"] == name) // max(len(policies), 1)
        table.append(row)
    avg = {"object": "average"}
    for pol in policies:
        avg[f"{pol} detected"], avg[f"{pol} physical"] = _rates([r for r in results if r["policy"] == pol])
    avg["trials"] = len(results) // max(len(policies), 1)
    table.append(avg)
    failures = {str(reason): sum(1 for r in results if r["reason"] == reason) for reason in PickOutcome}
    full_res = sum(1 for r in results if r.get("detected_by") == DetectedBy.FULL_RESOLUTION)
    tm = [r["timing"] for r in results]
    timing = {
        "detect_ms": median(t.get("detect_ms") for t in tm),
        "plan_ms": median(t.get("plan_ms") for t in tm),
        "plan_committed_ms": median(t.get("plan_committed_ms") for t in tm),
        "plan_cpu_ms": median(t.get("plan_cpu_ms") for t in tm),
        "label_ms": median(t.get("label_ms") for t in tm),
        "capture_ms": median(t.get("capture_ms") for t in tm),
        "trial_wall_s": median(t.get("wall_s") for t in tm),
        "trial_sim_s": median(t.get("sim_s") for t in tm),
        "wall_over_sim": median((t["wall_s"] / t["sim_s"]) if t.get("sim_s") else None for t in tm),
        "trial_cpu_s": median(t.get("cpu_s") for t in tm),
        "cpu_over_sim": median((t["cpu_s"] / t["sim_s"]) if t.get("sim_s") else None for t in tm),
        "station_build_s": median(t.get("build_s") for t in tm),
    }
    return {"table": table, "failures": failures, "detected_at_full_resolution": full_res,
            "timing": timing}


def print_summary(summary: dict, source: str) -> None:
    print_table(f"Physical grasping (source: {source}; detected = vision correct, physical = "
                f"picked and held; rate [Wilson 95 % interval])", printable(summary["table"]))
    n = summary.get("detected_at_full_resolution", 0)
    if n:
        print(f"{n} detected grasp(s) matched no label of the trial, only a positive of the labeller "
              "at full resolution (station/labels/matching.py)")
    print()
    print_table("Failure reasons", [{"reason": k, "trials": v} for k, v in summary["failures"].items()])
    print()
    t = summary["timing"]
    print_table("Timing (medians per trial)", [
        {"step": "detect (grasp source)", "value": t["detect_ms"], "unit": "ms"},
        {"step": "plan (select + back-project + IK + diff IK, all candidates tried)",
         "value": t["plan_ms"], "unit": "ms"},
        {"step": "plan, committed grasp only", "value": t["plan_committed_ms"], "unit": "ms"},
        {"step": "plan, CPU time of this process", "value": t["plan_cpu_ms"], "unit": "ms"},
        {"step": "ground-truth labelling (judge only)", "value": t["label_ms"], "unit": "ms"},
        {"step": "RGB-D capture", "value": t["capture_ms"], "unit": "ms"},
        {"step": "trial wall time", "value": t["trial_wall_s"], "unit": "s"},
        {"step": "trial simulated time", "value": t["trial_sim_s"], "unit": "s"},
        {"step": "wall / simulated", "value": t["wall_over_sim"], "unit": "x"},
        {"step": "trial CPU time (this process)", "value": t["trial_cpu_s"], "unit": "s"},
        {"step": "CPU / simulated", "value": t["cpu_over_sim"], "unit": "x"},
    ])


# ---------------------------------------------------------------------- several sources
def _by_source_policy(results: list[dict], keys: list[tuple[str, str]]) -> dict:
    """(detected, physical) rate records of ``results`` per (source, policy) in ``keys``."""
    return {(src, pol): _rates([r for r in results if r["source"] == src and r["policy"] == pol])
            for src, pol in keys}


def source_comparison(results: list[dict]) -> list[dict]:
    """One table for several grasp sources run on the same seeds: a row per object, a
    ``<source> <policy> det / phys`` rate-record pair per (source, policy), an average row
    (``printable`` formats it)."""
    keys = list(dict.fromkeys((r["source"], r["policy"]) for r in results))
    names = list(dict.fromkeys(r["object_name"] for r in results))
    rows = []
    for name in names + [None]:
        rs = results if name is None else [r for r in results if r["object_name"] == name]
        row = {"object": "average" if name is None else name.split("/", 1)[-1]}
        for (src, pol), (det, phys) in _by_source_policy(rs, keys).items():
            row[f"{src} {pol} det"], row[f"{src} {pol} phys"] = det, phys
        rows.append(row)
    return rows


def source_pairs(results: list[dict]) -> list[dict]:
    """Per policy and pair of sources: their overall detected and physical rates and whether the
    Wilson 95 % intervals overlap (overlapping = not separated at these trial counts)."""
    sources = list(dict.fromkeys(r["source"] for r in results))
    policies = list(dict.fromkeys(r["policy"] for r in results))
    out = []
    for pol in policies:
        rates = {s: dict(zip(("detected", "physical"),
                             _rates([r for r in results if r["source"] == s and r["policy"] == pol])))
                 for s in sources}
        for a, b in combinations(sources, 2):
            for measure in ("physical", "detected"):
                ra, rb = rates[a][measure], rates[b][measure]
                if not ra["n"] or not rb["n"]:
                    continue
                if intervals_overlap(ra, rb):
                    verdict = "intervals overlap: not separated at these trial counts"
                else:
                    verdict = f"intervals do not overlap: {a if ra['rate'] > rb['rate'] else b} is higher"
                out.append({"policy": pol, "measure": measure, "a": a, "b": b,
                            "rate_a": ra, "rate_b": rb, "overlap": intervals_overlap(ra, rb),
                            "verdict": verdict})
    return out


def print_source_comparison(results: list[dict]) -> None:
    print_table("Grasp sources compared (same seeds; rate [Wilson 95 % interval])",
                printable(source_comparison(results)))
    pairs = source_pairs(results)
    if pairs:
        print()
        print_table("Pairs of sources (all objects)", [
            {"policy": p["policy"], "measure": p["measure"], "pair": f"{p['a']} vs {p['b']}",
             "rates": f"{format_rate(p['rate_a'])} vs {format_rate(p['rate_b'])}",
             "verdict": p["verdict"]} for p in pairs])


def seed_table(results: list[dict]) -> list[dict]:
    """Several seed sets (``pick --seeds``): a row per seed set and a pooled row, each with a
    ``<source> <policy> phys`` rate record per (source, policy) (``printable`` formats them).
    Pooling is over trials: the pooled interval is the Wilson interval of all of them."""
    keys = list(dict.fromkeys((r["source"], r["policy"]) for r in results))
    seeds = list(dict.fromkeys(r["seed_set"] for r in results))
    rows = []
    for seed in seeds + [None]:
        rs = results if seed is None else [r for r in results if r["seed_set"] == seed]
        rows.append({"seed": "pooled" if seed is None else seed,
                     **{f"{src} {pol} phys": phys
                        for (src, pol), (_, phys) in _by_source_policy(rs, keys).items()}})
    return rows


def timing_by_source(results: list[dict]) -> list[dict]:
    """Median detect / select / plan / image-to-plan ms and trial wall / sim s, per source."""
    med = median
    out = []
    for src in dict.fromkeys(r["source"] for r in results):
        tm = [r["timing"] for r in results if r["source"] == src]
        out.append({"source": src, "detect_ms": med(t.get("detect_ms") for t in tm),
                    "select_ms": med(t.get("select_ms") for t in tm),
                    "plan_ms": med(t.get("plan_ms") for t in tm),
                    "image_to_plan_ms": med(t.get("image_to_plan_ms") for t in tm),
                    "trial_wall_s": med(t.get("wall_s") for t in tm),
                    "trial_sim_s": med(t.get("sim_s") for t in tm)})
    return out
