"""``grasp-station dataset validate``: the free-gripper check of a dataset's labels.

    grasp-station dataset validate DIR [--positives 40 --negatives 40] [--seed S] [--json FILE]

Closes a free-floating WSG at randomly drawn labelled positives and negatives, lifts 15 cm and
reports how often each kind is held (ROOT/validation.json by default). Works on a dataset still
being generated (the samples finished so far).
"""

from __future__ import annotations

from pathlib import Path

from station.commands.common import (
    Parser,
    UsageError,
    add_json,
    add_seed,
    existing_dir,
    non_negative_int,
    output_file,
    run,
)

PROG = "grasp-station dataset validate"


def parser() -> Parser:
    p = Parser(prog=PROG, description="free-gripper check of labelled positives and negatives")
    p.add_argument("root", metavar="DIR", help="a dataset folder written by 'grasp-station dataset'")
    p.add_argument("--positives", type=non_negative_int, default=40, help="positives to try (default 40)")
    p.add_argument("--negatives", type=non_negative_int, default=40, help="negatives to try (default 40)")
    add_seed(p)
    add_json(p, None)
    return p


def main(argv: list[str]) -> int:
    a = parser().parse_args(argv)

    def body() -> int:
        from perception.reporting import print_table, write_json
        from station.data.validate import validate_free_gripper

        root = existing_dir(a.root, "dataset folder")
        if not ((root / "manifest.json").is_file() or (root / "generator.json").is_file()):
            raise UsageError(f"{root}: not a dataset folder (no manifest.json or generator.json)")
        out = output_file(a.json or root / "validation.json")
        res = validate_free_gripper(root, a.positives, a.negatives, a.seed)
        if res["positives"] + res["negatives"] == 0 and a.positives + a.negatives > 0:
            raise UsageError(f"{root}: no labelled grasps (3-D positives or negatives) to try; "
                             f"{out} not written")
        rows = [{"labels": "positives", "n": res["positives"], "held": res["positive_hold_rate"]},
                {"labels": "negatives", "n": res["negatives"], "held": res["negative_hold_rate"]}]
        rows += [{"labels": f"  {k}", "n": v["n"], "held": v["held"]}
                 for k, v in sorted(res["negative_hold_rate_by_reason"].items())]
        print_table("free-floating gripper: close at the label, lift 15 cm", rows)
        write_json(Path(out), res)
        return 0

    return run(PROG, body)
