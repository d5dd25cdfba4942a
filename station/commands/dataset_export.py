"""``grasp-station dataset export``: write a finished dataset in the Cornell or ivalab layout.

    grasp-station dataset export --format cornell|ivalab --src DIR --out DIR2 [--images 200 --seed 0]
"""

from __future__ import annotations

from station.commands.common import (
    Parser,
    existing_dir,
    existing_file,
    output_dir,
    positive_int,
    run,
    seed_int,
)

PROG = "grasp-station dataset export"


def parser() -> Parser:
    from station.data.export import FORMATS

    p = Parser(prog=PROG, description="write a dataset in the Cornell or ivalab layout")
    p.add_argument("--format", choices=FORMATS, required=True, help="the layout to write (docs/dataset_format.md)")
    p.add_argument("--src", required=True, help="a dataset folder written by 'grasp-station dataset'")
    p.add_argument("--out", required=True, help="the folder to write (created)")
    p.add_argument("--images", type=positive_int, default=None,
                   help="a seeded sample of this many images (default: all)")
    p.add_argument("--seed", type=seed_int, default=0, help="the sample's seed (default 0)")
    return p


def main(argv: list[str]) -> int:
    a = parser().parse_args(argv)

    def body() -> int:
        from station.data.export import export

        src = existing_dir(a.src, "dataset folder")
        existing_file(src / "manifest.json", "dataset manifest (an unfinished dataset? re-run it)")
        dst = output_dir(a.out)
        from perception.datasets.synthetic import SyntheticDataset
        SyntheticDataset(src, None, "all")   # every sample JSON readable, its images there: nothing half-exported
        print(f"exported {export(a.format, src, dst, a.images, a.seed)} images to {dst} ({a.format} layout)")
        return 0

    return run(PROG, body)
