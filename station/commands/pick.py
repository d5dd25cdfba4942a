"""``grasp-station pick``: headless pick trials, the paper's physical-grasping protocol."""

from __future__ import annotations

import argparse
import time

from perception.reporting import print_table, write_json
from station.commands import common
from station.loop.sources import source_names

PROG = "grasp-station pick"


def run_protocol(*args, **kwargs):
    """station.trials.protocol.run_protocol, imported when first called: the trials' modules load
    Drake, so ``--help`` and the argument checks answer without it."""
    from station.trials.protocol import run_protocol as run

    return run(*args, **kwargs)


def parser() -> argparse.ArgumentParser:
    p = common.Parser(prog=PROG, description="Pick trials: the paper's physical-grasping "
                                "protocol (each object alone on the table, random placements).")
    p.add_argument("--source", default="detector", choices=source_names(),
                   help="grasp source (default: detector = the shipped weights)")
    p.add_argument("--sources", default=None,
                   help="comma-separated sources compared in one run on the same seeds, e.g. "
                        "detector,oracle,geometric (overrides --source)")
    common.add_weights(p)
    common.add_objects(p, default=None)
    p.add_argument("--only", nargs="*", default=None, help="only objects whose name contains these")
    p.add_argument("--trials", type=common.positive_int, default=10,
                   help="placements per object (default 10)")
    p.add_argument("--policy", default="both", choices=("top1", "center", "both"),
                   help="which detected grasp is executed: the best-scoring (top1), the one nearest the "
                        "object's centre (center), or each in turn (both, the default)")
    common.add_seed(p)
    p.add_argument("--seeds", nargs="+", type=common.seed_int, default=None, metavar="S",
                   help="several seed sets, run one after another and pooled: every table covers "
                        "all their trials, plus a row per seed set (overrides --seed)")
    common.add_workers(p)
    common.add_ray(p)
    common.add_json(p, "out/pick.json")
    common.add_config(p)
    common.add_viewer(p)
    p.add_argument("--open-loop", action="store_true",
                   help="execute with trajectory sources instead of the closed-loop diagram")
    p.add_argument("--wall-limit", type=common.float_in(1.0), default=120.0,
                   help="seconds per trial (timeout)")
    p.add_argument("--no-progress", action="store_true", help="no line per trial on stderr")
    p.add_argument("--hardware", default=None, metavar="SCENARIO",
                   help="hardware mode: one pick on the real cell of this scenario, through LCM on "
                        "its lcm_buses (station/commands/pick_hardware.py; tested against the "
                        "simulated cell only)")
    p.add_argument("--dry-run", action="store_true",
                   help="with --hardware: plan and print the motion, send no command")
    p.add_argument("--camera", default="lcm", choices=("lcm", "realsense"),
                   help="with --hardware: where the images come from: lcm (the default: "
                        "DRAKE_RGBD_CAMERA_IMAGES_<camera> on the bus) or realsense (a RealSense on "
                        "USB, read here; pip install -e '.[realsense]'; tested against a fake device only)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    return common.run(PROG, lambda: _run(args))


def _run(args) -> int:
    if args.hardware:
        from station.commands import pick_hardware

        common.existing_file(args.hardware, "scenario")
        return pick_hardware.run(args, PROG)
    if args.dry_run:
        raise common.UsageError("--dry-run: only with --hardware SCENARIO")
    if args.camera != "lcm":
        raise common.UsageError(f"--camera {args.camera}: only with --hardware SCENARIO")
    sources = [s.strip() for s in args.sources.split(",")] if args.sources else [args.source]
    unknown = [s for s in sources if s not in source_names()]
    if unknown:
        raise common.UsageError(f"--sources: unknown {unknown}; choose from {source_names()}")
    common.no_duplicates("--sources", sources, "source")
    seeds = common.no_duplicates("--seeds", args.seeds or [args.seed], "seed")
    if args.json:
        common.output_file(args.json)
    if args.record:
        common.output_file(args.record)
    config = common.load_station_config(args.config, args.package_path)
    objects = common.config_objects(args.objects, config, args.config)
    options = common.sources_weights(sources, args.weights, config.detector_weights)
    ray = common.ray_address(args.ray, ("--meshcat", args.meshcat), ("--record", args.record))
    common.check_meshes(objects, config.scene.object_scale)
    from station.trials.report import (
        print_source_comparison,
        print_summary,
        printable,
        seed_table,
        source_comparison,
        source_pairs,
        summarize,
        timing_by_source,
    )

    workers = common.default_workers(args.workers, serial=bool(args.meshcat or args.record))
    meshcat = common.start_viewer(args.meshcat, args.record)
    policies = ("top1", "center") if args.policy == "both" else (args.policy,)
    t0 = time.perf_counter()
    pooled = f"; seed sets {', '.join(map(str, seeds))} pooled" if len(seeds) > 1 else ""
    results, summaries = [], {}
    for source in sources:
        rs = []
        for seed in seeds:
            first = source == sources[0] and seed == seeds[0]
            got = run_protocol(objects, args.trials, policies, source, seed, workers,
                               config.to_yaml(), args.wall_limit, args.only, not args.no_progress, meshcat,
                               closed_loop=not args.open_loop,
                               record=args.record if first else None, ray_address=ray,
                               source_options=options.get(source))
            if not got:
                raise common.UsageError(f"--only {' '.join(args.only or [])}: matches no object")
            rs += [{**r, "seed_set": seed} for r in got]
        summaries[source] = summarize(rs)
        print_summary(summaries[source], source + pooled)
        print()
        results += rs
    if len(sources) > 1:
        print_source_comparison(results)
        print()
        print_table("Timing by source (medians per trial)", timing_by_source(results))
    by_seed = seed_table(results) if len(seeds) > 1 else None
    if by_seed:
        print()
        print_table("Seed sets (physical; rate [Wilson 95 % interval])", printable(by_seed))
    print(f"\n{common.plural(len(results), 'trial')} in {time.perf_counter() - t0:.1f} s with "
          f"{f'Ray ({ray})' if ray else f'{workers} worker(s)'}")
    if args.json:
        write_json(args.json, {**common.result_header("pick", args),
                               "summary": summaries[sources[0]], "summaries": summaries,
                               **({"comparison": {"table": source_comparison(results),
                                                  "pairs": source_pairs(results)}}
                                  if len(sources) > 1 else {}),
                               **({"by_seed": by_seed} if by_seed else {}),
                               "trials": results})
        print(f"wrote {args.json}")
    return 0
