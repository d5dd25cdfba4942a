"""``grasp-station soak``: many randomised closed-loop trials in worker processes, every failure recorded.

    grasp-station soak --trials 1000 [--seed S] [--max-count N] [--kinds household random user category]
                       [--sources oracle,geometric] [--json out/soak.json] [--jsonl out/soak.jsonl]
                       [--workers N] [--recycle-every N] [--resume]

Trial k draws its object kind, count (1 object: a pick trial; 2-N: a table clearing into the bin),
grasp source, policy and placement seed from (seed, k) alone (station/trials/soak.py). One line
per trial on stderr; each result is appended to --jsonl as it finishes (--resume skips the trials
already there); at the end --json gets the outcome and failure-reason histograms, the slowest
trials, timing per mode and the resident memory of each worker process (first, last, peak, growth).
Trials run in ``--workers`` spawned processes, each replaced after ``--recycle-every`` trials (a
pydrake diagram with a Python system is never freed: station/trials/soak.py); a worker that dies
or hangs costs only its trial (``error`` / ``timeout``). ``--workers 0``: all in this process.
Exit status 0 when every trial was recorded (failures included), 1 if any trial ended in ``error``.
"""

from __future__ import annotations

import argparse

from station.commands import common

PROG = "grasp-station soak"


def parser() -> argparse.ArgumentParser:
    from station.trials.soak import DEFAULT_SOURCES, OBJECT_KINDS

    p = common.Parser(prog=PROG, description=__doc__.split("\n")[0],
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trials", type=common.positive_int, default=1000, help="trials (default 1000)")
    common.add_seed(p)
    p.add_argument("--max-count", type=common.int_in(1, 10), default=10,
                   help="most objects on a table, 1-10 (default 10)")
    p.add_argument("--multi-fraction", type=common.float_in(0.0, 1.0), default=0.5,
                   help="share of trials that clear a table of 2+ objects (default 0.5)")
    p.add_argument("--kinds", nargs="+", choices=OBJECT_KINDS, default=list(OBJECT_KINDS),
                   help="object kinds to draw from (category: when station.objects has them)")
    p.add_argument("--sources", default=",".join(DEFAULT_SOURCES),
                   help=f"comma-separated grasp sources (default {','.join(DEFAULT_SOURCES)})")
    p.add_argument("--policies", default="top1,center", help="comma-separated (default top1,center)")
    p.add_argument("--wall-limit", type=common.float_in(1.0), default=300.0,
                   help="seconds per object on the table (a clearing of N: N times it), then the trial is a timeout (default 300)")
    p.add_argument("--mesh-dir", default=None, help="where the generated user meshes go "
                   "(default: the object cache's soak-meshes/)")
    common.add_json(p, "out/soak.json")
    p.add_argument("--jsonl", default=None, metavar="FILE.jsonl",
                   help="append-only per-trial results (default: --json with .jsonl)")
    p.add_argument("--resume", action="store_true", help="skip the trials already in --jsonl")
    p.add_argument("--rss-every", type=common.positive_int, default=1,
                   help="--workers 0: sample the resident memory every N trials (default 1; workers: every trial)")
    p.add_argument("--workers", type=common.non_negative_int, default=1,
                   help="worker processes (default 1; 0: run the trials in this process)")
    p.add_argument("--recycle-every", type=common.positive_int, default=50,
                   help="trials per worker process before a fresh one replaces it (default 50)")
    common.add_config(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    return common.run(PROG, lambda: _run(args))


def _run(args) -> int:
    from pathlib import Path

    from perception.reporting import print_table
    from station.loop.sources import source_names
    from station.trials.soak import SoakOptions, run_soak

    sources = tuple(s.strip() for s in args.sources.split(",") if s.strip())
    unknown = [s for s in sources if s not in source_names()]
    if not sources or unknown:
        raise common.UsageError(f"--sources: unknown {unknown}; choose from {source_names()}")
    common.no_duplicates("--sources", sources, "source")
    common.no_duplicates("--kinds", args.kinds, "kind")
    if "detector" in sources:
        common.detector_weights(None)
    policies = tuple(s.strip() for s in args.policies.split(",") if s.strip())
    if not policies or any(p not in ("top1", "center") for p in policies):
        raise common.UsageError(f"--policies: {args.policies!r}: choose from top1, center")
    common.no_duplicates("--policies", policies, "policy")
    json_path = args.json or "out/soak.json"
    jsonl = args.jsonl or str(Path(json_path).with_suffix(".jsonl"))
    common.output_file(jsonl)
    if args.json:
        common.output_file(args.json)
    if args.mesh_dir is not None:
        common.output_dir(args.mesh_dir)
    config = common.load_station_config(args.config, args.package_path)
    opts = SoakOptions(trials=args.trials, seed=args.seed, max_count=args.max_count,
                       kinds=tuple(args.kinds), sources=sources, policies=policies,
                       multi_fraction=args.multi_fraction, wall_limit_s=args.wall_limit,
                       mesh_dir=args.mesh_dir, jsonl=jsonl, json=args.json, resume=args.resume,
                       rss_every=args.rss_every, workers=args.workers,
                       recycle_every=args.recycle_every,
                       config_yaml=None if args.config is None else config.to_yaml())
    try:
        s = run_soak(opts)
    except ValueError as e:                 # a --resume of another soak's file
        raise common.UsageError(str(e)) from None
    print_table(f"Soak: {s['trials']} trials, seed {s['seed']}",
                [{"outcome": k, "trials": v} for k, v in s["outcomes"].items()])
    print()
    w = s["wall_s_per_trial"]
    print_table("Wall time per trial (s)", [
        {"mode": m, "n": w[m]["n"], "mean": w[m].get("mean"), "median": w[m].get("median"),
         "p90": w[m].get("p90"), "max": w[m].get("max")} for m in ("pick", "clear", "all")])
    mem = s["memory"]
    if mem.get("samples"):
        print(f"\nresident memory over {mem['workers']} worker process(es) of up to "
              f"{mem['longest_worker_trials']} trials: first {mem['first_mb']:.0f} MB, peak {mem['peak_mb']:.0f} MB; "
              f"growth within a worker at most {mem['growth_mb']:+.0f} MB "
              f"(mean {mem['growth_mean_per_worker_mb']:+.0f} MB, {mem['growth_per_100_trials_mb']:+.1f} MB "
              "per 100 trials)")
    if s["errors"]:
        print(f"\n{len(s['errors'])} trial(s) ended in error/timeout: first: trial "
              f"{s['errors'][0]['trial']}: {s['errors'][0]['message']}")
    if args.json:
        print(f"wrote {args.json} (per trial: {jsonl})")
    return 1 if s["outcomes"].get("error") else 0
