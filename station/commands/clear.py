"""``grasp-station clear``: clear a table, one object at a time, into a bin, in one closed loop.

    grasp-station clear --count 5 [--source detector|oracle|geometric|ggcnn|grconvnet]
                        [--objects household|random|PATH...]
                        [--seed S | --seeds S1 S2 ...] [--workers W] [--ray [ADDRESS]]
                        [--policy center|top1] [--max-picks N] [--json out.json]
                        [--meshcat] [--record FILE.html]

``--seeds`` clears one table per seed, as jobs (``--workers`` processes or Ray tasks): results per
seed and the total.
"""

from __future__ import annotations

import argparse

from perception.reporting import write_json
from station.commands import common
from station.loop.sources import source_names

PROG = "grasp-station clear"


def parser() -> argparse.ArgumentParser:
    p = common.Parser(prog=PROG, description="Clear a table: pick the objects one at a time and "
                      "drop them into a bin (closed loop).")
    p.add_argument("--count", type=common.int_in(1, 10), default=5,
                   help="objects on the table, 1-10 (default 5)")
    p.add_argument("--source", default="detector", choices=source_names(),
                   help="grasp source (default: detector = the shipped weights)")
    common.add_weights(p)
    common.add_objects(p, default=None)
    common.add_seed(p)
    p.add_argument("--seeds", nargs="+", type=common.seed_int, default=None, metavar="S",
                   help="one table per seed, run as jobs (overrides --seed; each seed once)")
    common.add_workers(p)
    common.add_ray(p)
    p.add_argument("--policy", default="center", choices=("center", "top1"),
                   help="which detected grasp is executed: nearest an object's centre (center, the "
                        "default) or the best-scoring (top1)")
    p.add_argument("--max-picks", type=common.positive_int, default=None, help="default 2 x count")
    common.add_json(p)
    common.add_config(p)
    common.add_viewer(p)
    p.add_argument("--wall-limit", type=common.float_in(1.0), default=900.0,
                   help="seconds (default 900)")
    p.add_argument("--no-progress", action="store_true", help="no line per pick (or table) on stderr")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    return common.run(PROG, lambda: _run(args))


def _run(args) -> int:
    if args.seeds is not None:
        common.no_duplicates("--seeds", args.seeds, "seed")
    if args.json:
        common.output_file(args.json)
    if args.record:
        common.output_file(args.record)
    cfg = common.load_station_config(args.config, args.package_path)
    objects = common.config_objects(args.objects, cfg, args.config)
    common.object_count(objects, args.count)
    source_options = common.sources_weights([args.source], args.weights, cfg.detector_weights).get(args.source, {})
    if args.seeds is not None and (args.meshcat or args.record):
        raise common.UsageError("--seeds cannot be combined with --meshcat or --record (one table only)")
    common.ray_address(args.ray, ("--meshcat", args.meshcat), ("--record", args.record))
    common.check_meshes(objects, cfg.scene.object_scale)
    if args.seeds is not None or args.ray:
        return _run_jobs(args, cfg, objects, source_options)
    # the clearing's modules (Drake) only now: --help and the checks above answer at once
    from station.sim.meshcat import save_recording, start_recording
    from station.trials.clearing import clear_table, make_clear_environment, print_clear

    meshcat = common.start_viewer(args.meshcat, args.record)
    env = make_clear_environment(args.count, args.source, objects, args.seed, args.policy,
                                 args.max_picks, cfg, meshcat,
                                 realtime_rate=1.0 if args.meshcat else None,
                                 source_options=source_options)
    if args.record:
        start_recording(env.station)
    res = clear_table(env, args.seed, wall_limit_s=args.wall_limit, progress=not args.no_progress)
    print_clear(res)
    if args.record:
        print(f"recording: {save_recording(env.station, args.record)}")
    if args.json:
        write_json(args.json, {**common.result_header("clear", args), "result": res.to_dict()})
        print(f"wrote {args.json}")
    return 0 if res.stop_reason != "error" else 1


def _run_jobs(args, cfg, objects, source_options) -> int:
    """``--seeds`` / ``--ray``: one table per seed, each a job (built where it runs)."""
    from station.trials.clearing import ClearJob, clear_tables, clear_total, print_clear, print_clear_total

    seeds = args.seeds if args.seeds is not None else [args.seed]
    ray = common.ray_address(args.ray, ("--meshcat", args.meshcat), ("--record", args.record))
    if args.meshcat or args.record:
        raise common.UsageError("--seeds cannot be combined with --meshcat or --record (one table only)")
    jobs = [ClearJob(args.count, args.source, objects, s, args.policy, args.max_picks, cfg.to_yaml(),
                     args.wall_limit, source_options or None) for s in seeds]
    results = clear_tables(jobs, common.default_workers(args.workers), ray_address=ray,
                           progress=not args.no_progress)
    if len(results) == 1:
        print_clear(results[0])
    else:
        print_clear_total(results)
    if args.json:
        body = ({"result": results[0].to_dict()} if args.seeds is None else
                {"results": [r.to_dict() for r in results], "total": clear_total(results)})
        write_json(args.json, {**common.result_header("clear", args), **body})
        print(f"wrote {args.json}")
    return 0 if all(r.stop_reason != "error" for r in results) else 1
