"""``grasp-station dataset``: generate (or resume) the synthetic multi-object, multi-grasp dataset.

    grasp-station dataset --scenes N --out DIR [--seed S] [--workers W] [--ray [ADDRESS]] [--views V]
                          [--objects categories|household|random|mixed] [--category-set 1|2]
                          [--export cornell|ivalab]
                          [--look station|cornell [--randomise NAME=VALUE ...]]
                          [--config SCENARIO.yaml [--package-path NAME=DIR]]

The format is docs/dataset_format.md; how scenes, views and splits are made: ``station.data``.
``--config`` gives the hand the labels are made for (the scenario's WSG: Drake's closes to a 5 mm
gap, ours to 0); the views stay the generator's own. Re-running the same command into the same DIR finishes an interrupted dataset; a DIR made with
other settings is refused.
"""

from __future__ import annotations

import shlex

from station.commands.common import (
    Parser,
    UsageError,
    add_config,
    add_ray,
    add_seed,
    add_workers,
    default_workers,
    no_duplicates,
    output_dir,
    positive_int,
    ray_address,
    run,
)

PROG = "grasp-station dataset"


def parser(prog: str = PROG) -> Parser:
    from station.data.export import FORMATS
    from station.data.look import LookName
    from station.data.spec import CATEGORY_SET_IDS, OBJECT_KINDS

    p = Parser(prog=prog, description="generate the synthetic multi-grasp dataset",
               epilog="also: grasp-station dataset export --help, grasp-station dataset validate --help")
    p.add_argument("--scenes", type=positive_int, default=10, help="settled scenes (default 10)")
    p.add_argument("--out", required=True, help="dataset folder (created, or resumed)")
    add_seed(p)
    add_workers(p)
    add_ray(p)
    p.add_argument("--views", type=positive_int, default=24,
                   help="rendered views per settled scene (default 24: a new camera pose, "
                        "colours and noise each; the scene is settled and labelled once)")
    p.add_argument("--objects", choices=OBJECT_KINDS, default="categories",
                   help="categories (default: new instances of the category classes, see "
                        "--category-set, + random shapes, never the ten fixed household objects "
                        "of the pick trials), household, random or mixed (household + random, the "
                        "first generator's)")
    p.add_argument("--category-set", type=int, choices=CATEGORY_SET_IDS, default=None,
                   help="the classes of --objects categories: 2 (a new DIR's default) = 16 everyday "
                        "classes + 5 at the YCB household objects' scale (large box: cracker, "
                        "sugar, cereal; large can: soup, coffee; large bottle: mustard, bleach; "
                        "drill; hammer); 1 = the 16 alone, what datasets made before the YCB-scale "
                        "classes draw from. A resumed DIR keeps the set it was made with")
    p.add_argument("--random-pool", type=positive_int, default=1000,
                   help="random shapes to draw from (default 1000)")
    p.add_argument("--look", choices=[n.value for n in LookName], default=LookName.STATION.value,
                   help="what the camera sees: station (default: small objects on the table from "
                        "0.6-1.0 m) or cornell (close-ups of one object on a board, harder light, "
                        "shadows, a consumer camera's image and a Kinect's depth; station/data/look.py)")
    p.add_argument("--randomise", action="append", default=[], metavar="NAME=VALUE",
                   help="change one setting of the look (repeatable; a range as LOW,HIGH), e.g. "
                        "shadow_prob=0 or fill_fraction=0.3,0.6; the dataset's card records them")
    add_config(p)
    p.add_argument("--export", choices=FORMATS, action="append", default=[],
                   help="also write DIR/export_FORMAT in this layout (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    return p


def _recorded(argv: list[str]) -> list[str]:
    """The command as the manifest records it: without the options that change how the work is
    spread (--workers, --ray, --no-progress), so the files are the same bytes however it ran."""
    out, skip = [], False
    for i, x in enumerate(argv):
        if skip:
            skip = False
            continue
        if x in ("--workers",):
            skip = True
            continue
        if x.startswith("--workers=") or x == "--no-progress" or x.startswith("--ray="):
            continue
        if x == "--ray":
            skip = i + 1 < len(argv) and not argv[i + 1].startswith("-")
            continue
        out.append(x)
    return out


def chosen_look(name: str, settings: list[str]):
    """The Look of ``--look NAME`` with its ``--randomise`` settings (None: the station's views);
    UsageError naming the option for a setting that does not fit."""
    from station.data.look import look_preset, with_settings

    look = look_preset(name)
    if look is None:
        if settings:
            raise UsageError(f"--randomise {settings[0]}: the station look has no settings to "
                             "change; expected --look cornell")
        return None
    try:
        return with_settings(look, settings)
    except ValueError as e:
        raise UsageError(f"--randomise {e}") from None


def labelled_gripper(config_path: str | None, package_path: list) -> dict | None:
    """The GripperGeometry fields of ``--config``'s hand (None without ``--config``: ours)."""
    if config_path is None:
        if package_path:
            raise UsageError("--package-path: only with --config (the scenario that names the package)")
        return None
    from dataclasses import asdict

    from station.commands.common import load_station_config
    from station.sim.gripper_model import hand_grasp_frame

    return asdict(hand_grasp_frame(load_station_config(config_path, package_path))[2])


def main(argv: list[str]) -> int:
    argv = list(argv)
    a = parser().parse_args(argv)

    def body() -> int:
        from station.data.export import export
        from station.data.generate import (
            SettingsMismatchError,
            check_resume,
            generate,
            recorded_category_set,
        )
        from station.data.spec import LATEST_CATEGORY_SET, GenConfig

        look = chosen_look(a.look, a.randomise)
        gripper = labelled_gripper(a.config, a.package_path)
        out = output_dir(a.out)
        no_duplicates("--export", a.export, "format")
        ray = ray_address(a.ray)
        category_set = a.category_set or recorded_category_set(a.out) or LATEST_CATEGORY_SET
        cfg = GenConfig(out=a.out, scenes=a.scenes, seed=a.seed, views=a.views,
                        objects=a.objects, random_pool=a.random_pool, category_set=category_set,
                        look=look, gripper=gripper,
                        command=f"{PROG} " + " ".join(shlex.quote(x) for x in _recorded(argv)))
        try:
            check_resume(cfg)
        except SettingsMismatchError as e:
            raise UsageError(str(e)) from None
        res = generate(cfg, workers=default_workers(a.workers), progress=not a.no_progress,
                       ray_address=ray)
        c = res["manifest"]["counts"]
        print(f"{a.out}: {c['images']} images ({res['written']} written now in {res['wall_s']:.1f} s), "
              f"{c['positives']} positives, {c['negatives']} negatives, {c['empty_images']} empty")
        for fmt in a.export:
            dst = out / f"export_{fmt}"
            print(f"exported {export(fmt, out, dst)} images to {dst} ({fmt} layout)")
        return 0

    return run(PROG, body)
