"""``grasp-station validate-labels``: execute labelled positives and negatives with the arm."""

from __future__ import annotations

import argparse
import time

from perception.reporting import write_json
from station.commands import common

PROG = "grasp-station validate-labels"


def parser() -> argparse.ArgumentParser:
    p = common.Parser(prog=PROG, description="Execute one random labelled positive and "
                                "one negative on each of N fresh placements per object (open "
                                "loop, the pick judge): positives should lift, negatives not.")
    p.add_argument("--placements", type=common.positive_int, default=3,
                   help="fresh placements per object (default 3)")
    common.add_objects(p)
    p.add_argument("--only", nargs="*", default=None, help="only objects whose name contains these")
    common.add_seed(p)
    common.add_config(p)
    p.add_argument("--wall-limit", type=common.float_in(1.0), default=120.0,
                   help="seconds per execution (timeout)")
    common.add_json(p, "out/validate_labels.json")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    return common.run(PROG, lambda: _run(args))


def _run(args) -> int:
    objects = common.objects_arg(args.objects)
    if args.json:
        common.output_file(args.json)
    config = common.load_station_config(args.config, args.package_path)
    common.check_meshes(objects)
    from station.trials.label_validation import (
        print_label_validation,
        summarize_label_validation,
        validate_labels,
    )

    t0 = time.perf_counter()
    rs = validate_labels(args.placements, objects, args.seed, args.only, args.wall_limit, True,
                         config.to_yaml())
    if not rs:
        raise common.UsageError(f"--only {' '.join(args.only or [])}: matches no object")
    summary = summarize_label_validation(rs)
    print_label_validation(summary)
    print(f"\n{common.plural(len(rs), 'execution')} in {time.perf_counter() - t0:.1f} s")
    if args.json:
        write_json(args.json, {"command": "validate-labels", "args": vars(args),
                               "summary": summary, "trials": rs})
        print(f"wrote {args.json}")
    return 0
