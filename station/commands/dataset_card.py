"""``grasp-station dataset card``: (re)write a finished dataset's ``CARD.md`` from its manifest.

    grasp-station dataset card DIR [--log-run SECONDS --workers N]

``grasp-station dataset`` writes the card itself when it finishes; this rewrites it (after an edit
of the card code, or for a folder made before cards existed). ``--log-run`` first records a
generation run the card should count (its wall time in seconds), e.g. one made by an older version.
"""

from __future__ import annotations

from station.commands.common import Parser, existing_dir, existing_file, float_in, positive_int, run

PROG = "grasp-station dataset card"


def parser() -> Parser:
    p = Parser(prog=PROG, description="(re)write a dataset's CARD.md from its manifest")
    p.add_argument("dir", metavar="DIR", help="a dataset folder written by 'grasp-station dataset'")
    p.add_argument("--log-run", type=float_in(0.0), default=None, metavar="SECONDS",
                   help="first record a generation run of this wall time")
    p.add_argument("--workers", type=positive_int, default=1, help="that run's workers (default 1)")
    return p


def main(argv: list[str]) -> int:
    a = parser().parse_args(argv)

    def body() -> int:
        from station.data import card, files

        root = existing_dir(a.dir, "dataset folder")
        existing_file(root / "manifest.json", "dataset manifest (an unfinished dataset? re-run it)")
        manifest = files.load_manifest(root)
        if a.log_run is not None:
            card.log_run(root, a.log_run, manifest["counts"]["images"], a.workers, manifest.get("command", ""))
        print(f"wrote {card.write_card(root, manifest)}")
        return 0

    return run(PROG, body)
