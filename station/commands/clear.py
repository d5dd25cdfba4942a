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

import station.loop.sources  # noqa: F401  (registers the station's grasp sources)
from perception.reporting import write_json
from planning.grasp_source import source_names
from station.commands import common
from station.commands.pick import sources_weights
from station.sim.meshcat import save_recording, start_recording
from station.trials.clearing import (
    ClearJob,
    clear_table,
    clear_tables,
    clear_total,
    make_clear_environment,
    print_clear,
    print_clear_total,
)

PROG = "grasp-station clear"


def parser() -> argparse.ArgumentParser:
    p = common.Parser(prog=PROG, description="Clear a table: pick the objects one at a time and "
                      "drop them into a bin (closed loop).")
    p.add_argument("--count", type=common.int_in(1, 10), default=5,
                   help="objects on the table, 1-10 (default 5)")
    p.add_argument("--source", default="detector", choices=source_names(),
                   help="grasp source (default: detector = the shipped weights)")
    common.add_weights(p)
    common.add_objects(p)
    common.add_seed(p)
    p.add_argument("--seeds", nargs="+", type=common.non_negative_int, default=None, metavar="S",
                   help="one table per seed, run as jobs (overrides --seed)")
    common.add_workers(p)
    common.add_ray(p)
    p.add_argument("--policy", default="center", choices=("center", "top1"))
    p.add_argument("--max-picks", type=common.positive_int, default=None, help="default 2 x count")
    common.add_json(p)
    p.add_argument("--config", default=None, help="StationConfig YAML")
    common.add_viewer(p)
    p.add_argument("--wall-limit", type=common.float_in(1.0), default=900.0,
                   help="seconds (default 900)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    return common.run(PROG, lambda: _run(args))


def _run(args) -> int:
    cfg = common.load_station_config(args.config)
    objects = common.objects_arg(args.objects)
    if args.json:
        common.output_file(args.json)
    source_options = sources_weights([args.source], args.weights).get(args.source, {})
    if args.seeds is not None or args.ray:
        return _run_jobs(args, cfg, objects, source_options)
    meshcat = common.start_viewer(args.meshcat, args.record)
    env = make_clear_environment(args.count, args.source, objects, args.seed, args.policy,
                                 args.max_picks, cfg, meshcat,
                                 realtime_rate=1.0 if args.meshcat else None,
                                 source_options=source_options)
    if args.record:
        start_recording(env.station)
    res = clear_table(env, args.seed, wall_limit_s=args.wall_limit, progress=True)
    print_clear(res)
    if args.record:
        print(f"recording: {save_recording(env.station, args.record)}")
    if args.json:
        write_json(args.json, {**common.result_header("clear", args), "result": res.to_dict()})
        print(f"wrote {args.json}")
    return 0 if res.stop_reason != "error" else 1


def _run_jobs(args, cfg, objects, source_options) -> int:
    """``--seeds`` / ``--ray``: one table per seed, each a job (built where it runs)."""
    seeds = args.seeds if args.seeds is not None else [args.seed]
    ray = common.ray_address(args.ray, ("--meshcat", args.meshcat), ("--record", args.record))
    if args.meshcat or args.record:
        raise common.UsageError("--seeds cannot be combined with --meshcat or --record (one table only)")
    jobs = [ClearJob(args.count, args.source, objects, s, args.policy, args.max_picks, cfg.to_yaml(),
                     args.wall_limit, source_options or None) for s in seeds]
    results = clear_tables(jobs, common.default_workers(args.workers), ray_address=ray)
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
