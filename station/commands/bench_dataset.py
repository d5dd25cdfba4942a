"""``grasp-station bench dataset``: labelled images per second and where the time goes, against
the previous generator in the same run.

    grasp-station bench dataset [--scenes 8 --views 24 --workers 2 --seed 123]
                                [--baseline-views 4 | --no-baseline] [--out DIR] [--json FILE]
                                [--look cornell [--randomise NAME=VALUE ...]]

Two runs on the same scenes (same seed, same scene indices): the baseline is generator v1
(``station.data.generate.LEGACY``, ``--baseline-views`` views per scene, 4 = its default), then
today's default engine with ``--views``. With ``--look cornell`` the baseline is today's default
views and the second run that look's (both ``--views``; the look draws its own scenes from the
same seeds, mostly single objects, so compare the per-image stages too). Each prints the time per stage (build = object specs +
station diagram, settle, label = 3-D labelling, render, noise = RGB/depth augmentation, project
= labels drawn for the view + sample JSON, write = 3 PNGs + JSON) per scene, per image and as a
share of the workers' time, plus ``workers`` = what is left of workers x wall (process start-up,
imports, waiting for the last scene). The speed-up is the ratio of images/s. Machines shared with
other work give noisy numbers: the load average is printed and written with the results.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from station.commands.common import (
    Parser,
    add_json,
    add_seed,
    output_dir,
    output_file,
    positive_int,
    run,
)
from station.commands.dataset_generate import chosen_look

PROG = "grasp-station bench dataset"


def parser() -> Parser:
    from station.data.look import LookName

    p = Parser(prog=PROG, description="time dataset generation against the previous generator")
    p.add_argument("--scenes", type=positive_int, default=8, help="scenes per run (default 8)")
    p.add_argument("--views", type=positive_int, default=24, help="views per scene (default 24)")
    p.add_argument("--baseline-views", type=positive_int, default=4,
                   help="views per scene of the baseline run (generator v1; default 4)")
    p.add_argument("--no-baseline", action="store_true", help="time only today's generator")
    p.add_argument("--workers", type=positive_int, default=2, help="parallel processes (default 2)")
    p.add_argument("--look", choices=[n.value for n in LookName], default=LookName.STATION.value,
                   help="cornell: time that look's views against today's station views (the "
                        "baseline then), both with --views (default station: today's against v1)")
    p.add_argument("--randomise", action="append", default=[], metavar="NAME=VALUE",
                   help="a setting of the look, as for grasp-station dataset (repeatable)")
    add_seed(p, 123)
    p.add_argument("--out", default=None, help="dataset folder (default: a temporary folder)")
    add_json(p, "out/bench_dataset.json")
    return p


def _per_object(results: list[dict]) -> dict[str, list[int]]:
    """3-D grasp counts per object name (random shapes pooled as 'random', generated instances of
    a category, 'category/NAME/NNNN', as 'category/NAME')."""
    per_obj: dict[str, list[int]] = {}
    for r in results:
        for name, k in r.get("grasps_3d", []):
            parts = name.split("/")
            if parts[0] == "random":
                name = "random"
            elif len(parts) == 3 and parts[2].isdigit():
                name = "/".join(parts[:2])
            per_obj.setdefault(name, []).append(k)
    return per_obj


def summarise(res: dict, workers: int) -> dict:
    """images/s and the stage table of one ``generate`` result."""
    from station.data.generate import STAGES

    rs = res["results"]
    n_img, wall = res["written"], res["wall_s"]
    n_sc = max(len(rs), 1)
    busy = sum(r.get("t_total", 0.0) for r in rs)
    stages = {k: sum(r.get(f"t_{k}", 0.0) for r in rs) for k in STAGES}
    stages["other"] = max(busy - sum(stages.values()), 0.0)        # bookkeeping inside a scene
    stages["workers"] = max(wall * min(workers, n_sc) - busy, 0.0)  # start-up, imports, idle
    total = sum(stages.values())
    cpu = sum(r.get("cpu_s", 0.0) for r in rs)
    return {
        "images": n_img, "scenes": len(rs), "views": rs[0]["images"] if rs else 0,
        "workers": workers, "wall_s": wall,
        "images_per_s": n_img / wall if wall > 0 else None,
        # CPU seconds per image inside the scenes (less sensitive to a shared machine's load than
        # the wall clock; excludes start-up), and the images/s that makes on ``workers`` free cores
        "cpu_s_per_image": cpu / max(n_img, 1),
        "images_per_s_free_cores": workers * n_img / cpu if cpu > 0 else None,
        "objects_per_scene": float(np.mean([r.get("objects", 0) for r in rs])) if rs else 0.0,
        "stages": {k: {"s_per_scene": v / n_sc, "s_per_image": v / max(n_img, 1),
                       "share": v / total if total > 0 else 0.0} for k, v in stages.items()},
        "positives_per_image": float(np.mean([r.get("positives", 0) / max(r.get("written", 1), 1)
                                              for r in rs])) if rs else 0.0,
    }


def main(argv: list[str]) -> int:
    a = parser().parse_args(argv)

    def body() -> int:
        from perception.reporting import print_table, write_json
        from station.data.generate import LEGACY, Engine, generate
        from station.data.spec import LATEST_CATEGORY_SET, GenConfig

        look = chosen_look(a.look, a.randomise)
        if a.out is not None:
            output_dir(a.out)
        output_file(a.json)
        if look is None:
            base, base_name = (LEGACY, a.baseline_views, None), "generator v1"
        else:
            base, base_name = (Engine(), a.views, None), "today's station views"
        runs = ([] if a.no_baseline else [("baseline", *base)]) + [("new", Engine(), a.views, look)]
        load = {"before": list(os.getloadavg())}
        out: dict = {}
        results: dict = {}
        with tempfile.TemporaryDirectory() as tmp:
            for name, engine, views, run_look in runs:
                root = Path(a.out or tmp) / name
                # the classes a new `dataset` folder draws, for both runs (the same scenes)
                cfg = GenConfig(out=str(root), scenes=a.scenes, seed=a.seed, views=views,
                                command="bench", look=run_look, category_set=LATEST_CATEGORY_SET)
                res = generate(cfg, workers=a.workers, progress=False, engine=engine)
                results[name] = res["results"]
                out[name] = {"engine": engine.to_dict(), **summarise(res, a.workers),
                             **({"look": run_look.to_dict()} if run_look else {})}
                load[f"after_{name}"] = list(os.getloadavg())
        names = [n for n, *_ in runs]
        rows = []
        for k in out[names[-1]]["stages"]:
            row = {"stage": k}
            for n in names:
                st = out[n]["stages"][k]
                row[f"{n} s/scene"] = st["s_per_scene"]
                row[f"{n} s/img"] = st["s_per_image"]
                row[f"{n} share"] = f"{100 * st['share']:.0f}%"
            rows.append(row)
        for key, label in (("images", "images"), ("views", "views/scene"), ("wall_s", "wall s"),
                           ("objects_per_scene", "objects/scene"), ("cpu_s_per_image", "CPU s/img"),
                           ("images_per_s_free_cores", "images/s, free cores"),
                           ("images_per_s", "images/s")):
            row = {"stage": label}
            for n in names:
                row[f"{n} s/scene"] = out[n][key]
                row[f"{n} s/img"] = ""
                row[f"{n} share"] = ""
            rows.append(row)
        ratio = cpu_ratio = None
        if "baseline" in out and out["baseline"]["images_per_s"]:
            ratio = out["new"]["images_per_s"] / out["baseline"]["images_per_s"]
            cpu_ratio = out["baseline"]["cpu_s_per_image"] / max(out["new"]["cpu_s_per_image"], 1e-9)
        print_table(f"dataset generation, {a.scenes} scenes, {a.workers} workers, {os.cpu_count()} CPUs "
                    f"(load average before: {load['before'][0]:.2f})", rows)
        if ratio is not None:
            print(f"images/s: {out['new']['images_per_s']:.2f} vs {out['baseline']['images_per_s']:.2f} "
                  f"({base_name}, same seeds): x{ratio:.2f}; CPU s per image: x{cpu_ratio:.2f} "
                  f"(load average after: {os.getloadavg()[0]:.2f})")
        per_obj = _per_object(results[names[-1]])
        obj_rows = [{"object": k, "instances": len(v), "grasps_mean": float(np.mean(v)),
                     "grasps_min": int(np.min(v)), "zero_grasp_frac": float(np.mean(np.asarray(v) == 0))}
                    for k, v in sorted(per_obj.items())]
        print_table("grasps per object (3-D, after spacing)", obj_rows)
        all_k = [k for v in per_obj.values() for k in v]
        new = out["new"]
        summary = {
            # today's generator at the top level (the fields of the previous bench)
            "images": new["images"], "scenes": a.scenes, "views": a.views, "workers": a.workers,
            "cpu_count": os.cpu_count(), "wall_s": new["wall_s"], "images_per_s": new["images_per_s"],
            "positives_per_image": new["positives_per_image"],
            "grasps_3d_per_object_mean": float(np.mean(all_k)) if all_k else 0.0,
            "per_object": obj_rows,
            "ratio_vs_baseline": ratio, "cpu_ratio_vs_baseline": cpu_ratio,
            "load_average": load, "runs": out,
        }
        write_json(a.json, summary)
        print(f"wrote {a.json}")
        return 0

    return run(PROG, body)
