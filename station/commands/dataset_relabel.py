"""``grasp-station dataset relabel``: run the labeller again on a finished dataset, images kept.

    grasp-station dataset relabel DIR [--workers N]

After a labeller change: rewrites the labels of every sample JSON in place (the same bytes that a
new ``grasp-station dataset`` run would write with this code, at about a tenth of the time), then
the manifest, splits and card. Interrupted, the same command resumes (station/data/relabel.py).
"""

from __future__ import annotations

import shlex

from station.commands.common import (
    Parser,
    UsageError,
    add_workers,
    default_workers,
    existing_dir,
    run,
)

PROG = "grasp-station dataset relabel"


def parser() -> Parser:
    p = Parser(prog=PROG, description="run the labeller again on a finished dataset (images kept)")
    p.add_argument("dir", metavar="DIR", help="a dataset folder written by 'grasp-station dataset'")
    add_workers(p)
    return p


def main(argv: list[str]) -> int:
    a = parser().parse_args(argv)

    def body() -> int:
        from station.data.relabel import PROGRESS, relabel

        root = existing_dir(a.dir, "dataset folder")
        if not (root / "manifest.json").is_file() and not (root / PROGRESS).is_file():
            raise UsageError(f"{root / 'manifest.json'}: dataset manifest not found "
                             "(an unfinished dataset? finish it with 'grasp-station dataset' first)")
        from station.data.files import check_samples
        check_samples(root)                  # a corrupt sample is refused before any is rewritten
        command = "grasp-station dataset relabel " + " ".join(shlex.quote(x) for x in argv)
        r = relabel(root, default_workers(a.workers), progress=True,
                    command=command)
        c = r["manifest"]["counts"]
        print(f"{root}: {r['scenes']} scenes relabelled in {r['wall_s']:.1f} s: {c['images']} images, "
              f"{c['positives']} positives, {c['negatives']} negatives")
        return 0

    return run(PROG, body)
