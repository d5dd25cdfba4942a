"""What a synthetic dataset is made of: its settings, the object universe and the scene plan.

Everything about scene ``s`` derives from ``(seed, s)`` only, so the data do not depend on the
worker count or on interruptions.

Objects (``GenConfig.objects``): "categories" (the default) = seeded instances of the category
generators (``station.objects.categories``: ``category_pool`` instances of each class of the
config's ``category_set``) and the seeded random shapes (``random_pool``); the ten fixed household
instances and user meshes are never in it, so the pick trials measure unseen instances.
"household", "random" and "mixed" are the version-1 sets, unchanged (their scenes keep 0..5
objects). Every object is rebuilt from its id and the dataset seed alone (:func:`object_spec`); ``ObjectSpec.generator`` says what made it.

Splits: object-wise = 1/5 of the object ids of each group (household, random pool, and each
category's instances) are test objects; each scene is a test scene with probability 1/5 and then
uses only test objects, otherwise only train objects. Image-wise = a seeded random 1/5 of all
images (written with the manifest, see ``station.data.generate.write_manifest``).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import asdict, dataclass

import numpy as np

from station.data.look import Look

FORMAT = "grasp-station-dataset"
VERSION = 1
OBJECT_KINDS = ("categories", "household", "random", "mixed")
# household / random / mixed (version 1): probability of 0, 1, ..., 5 objects in a scene
N_OBJECTS_P = (0.07, 0.13, 0.17, 0.2, 0.21, 0.22)
# categories: probability of 0, 1, ..., 10 objects in a scene (cut at GenConfig.max_objects)
N_OBJECTS_P_CATEGORIES = (0.04, 0.06, 0.08, 0.1, 0.11, 0.12, 0.12, 0.11, 0.1, 0.08, 0.08)
# Object id ranges (station.objects.spec; repeated here so that importing this module, e.g. for
# the command line's choices, does not load the object code; tests/test_categories.py checks them)
HOUSEHOLD_ID_BASE, USER_ID_BASE, RANDOM_ID_BASE = 1, 100, 1000
CATEGORY_ID_BASE, CATEGORY_ID_STRIDE = 40_000, 1000
MAX_RANDOM_POOL = CATEGORY_ID_BASE - RANDOM_ID_BASE       # random ids stay below the category ids
# The category sets (station.objects.categories.CATEGORY_SETS, repeated like the id ranges): 1 = the
# first 16 classes, what a config without "category_set" was made with; 2 = + the YCB-scale
# classes, what the command line gives a new dataset
CATEGORY_SET_IDS = (1, 2)
LATEST_CATEGORY_SET = 2


@dataclass
class GenConfig:
    out: str
    scenes: int = 10
    seed: int = 0
    views: int = 24
    objects: str = "categories"       # categories | household | random | mixed
    household_fraction: float = 0.35  # mixed: chance that an object slot takes a household object
    random_pool: int = 1000           # random shapes 1000 .. 1000 + pool - 1
    max_objects: int = 10             # categories: 0..10; household/random/mixed keep 0..5
    category_pool: int = 200          # categories: instances 0 .. pool - 1 of every category
    category_fraction: float = 0.75   # categories: chance that a slot takes a category instance
    category_set: int = 1             # categories: the classes drawn (CATEGORY_SET_IDS)
    test_fraction: float = 0.2
    camera_jitter_m: float = 0.012
    camera_jitter_deg: float = 2.0
    cache_dir: str = ".cache/objects"
    command: str = ""
    look: Look | None = None          # None: the station's views (station.data.look)
    # the hand the labels are made for (GripperGeometry's fields, from a scenario's hand:
    # `dataset --config`); None: ours, models/wsg50.sdf
    gripper: dict | None = None

    def __post_init__(self) -> None:
        if isinstance(self.look, dict):
            self.look = Look.from_dict(self.look)

    def jaw_rule(self, intrinsics):
        """The look's jaw drawing for images of this camera (``Look.jaw_rule``); None: the
        projected finger width (the station's views)."""
        return None if self.look is None else self.look.jaw_rule(intrinsics.width, intrinsics.height)

    def gripper_geometry(self):
        """The labeller's ``GripperGeometry``."""
        from planning.gripper import WSG50, GripperGeometry

        if self.gripper is None:
            return WSG50
        g = dict(self.gripper)
        g["palm_size_m"] = tuple(g["palm_size_m"])
        return GripperGeometry(**g)

    def to_dict(self) -> dict:
        """The settings as plain JSON; ``look`` and ``gripper`` only when set, ``category_set``
        only when not 1 (a dataset made without them records exactly what earlier code did)."""
        d = asdict(self)
        for key in ("look", "gripper"):
            if d[key] is None:
                del d[key]
        if self.category_set == 1:
            del d["category_set"]
        if self.look is not None:
            d["look"] = self.look.to_dict()
        return d

    def resume_key(self) -> dict:
        """The settings a resumed run must share (``generator.json``): all but out/command/scenes."""
        return {k: v for k, v in self.to_dict().items() if k not in ("out", "command", "scenes")}


# ---------------------------------------------------------------------------------------------
# Objects and the object-wise split
# ---------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def _household() -> dict:
    from station.objects import household_objects

    return {o.object_id: dataclasses.replace(o, generator={"generator": "household",
                                                           "name": o.short_name})
            for o in household_objects()}


@functools.lru_cache(maxsize=4096)
def _random_spec(index: int, seed: int):
    from station.objects import random_object

    o = random_object(index, seed)
    return dataclasses.replace(o, generator={"generator": "random", "index": int(index),
                                             "seed": int(seed)})


def object_spec(object_id: int, seed: int):
    """The ObjectSpec of a global object id: household 1..99, random 1000 + index, category
    40_000 + 1000 * category + index (``station.objects.categories.category_id``), built for the
    dataset ``seed``. User meshes (100..999) are not generated objects: ValueError."""
    from station.objects.categories import (
        category_object,
        decode_category_id,
        is_category_id,
    )

    oid = int(object_id)
    if is_category_id(oid):
        category, index = decode_category_id(oid)
        return category_object(category, index, seed)
    if RANDOM_ID_BASE <= oid < CATEGORY_ID_BASE:
        return _random_spec(oid - RANDOM_ID_BASE, seed)
    if HOUSEHOLD_ID_BASE <= oid < USER_ID_BASE and oid in _household():
        return _household()[oid]
    raise ValueError(f"object id {oid} is not a generated object (household 1..99, random "
                     f"{RANDOM_ID_BASE}..{CATEGORY_ID_BASE - 1}, category {CATEGORY_ID_BASE}..)")


def object_kind(object_id: int) -> str:
    """"household", "user", "random" or "category" by id range."""
    oid = int(object_id)
    if oid >= CATEGORY_ID_BASE:
        return "category"
    if oid >= RANDOM_ID_BASE:
        return "random"
    return "user" if oid >= USER_ID_BASE else "household"


def category_ids(cfg: GenConfig) -> dict[str, list[int]]:
    """The category instance ids of a "categories" dataset, by category of its set ({} for other
    modes)."""
    if cfg.objects != "categories":
        return {}
    from station.objects.categories import CATEGORY_SETS, category_id

    return {c: [category_id(c, i) for i in range(cfg.category_pool)]
            for c in CATEGORY_SETS[cfg.category_set]}


def _check(cfg: GenConfig) -> None:
    if cfg.objects not in OBJECT_KINDS:
        raise ValueError(f"objects {cfg.objects!r}: one of {', '.join(OBJECT_KINDS)}")
    if not 0 <= cfg.random_pool <= MAX_RANDOM_POOL:
        raise ValueError(f"random_pool {cfg.random_pool}: at most {MAX_RANDOM_POOL}")
    if cfg.objects == "categories" and not 1 <= cfg.category_pool <= CATEGORY_ID_STRIDE:
        raise ValueError(f"category_pool {cfg.category_pool}: 1..{CATEGORY_ID_STRIDE}")
    if cfg.category_set not in CATEGORY_SET_IDS:
        raise ValueError(f"category_set {cfg.category_set}: one of {CATEGORY_SET_IDS}")


def object_universe(cfg: GenConfig) -> tuple[list[int], list[int], set[int]]:
    """(household ids, generated ids, test ids). Generated = the random pool, plus the category
    instances in "categories" mode (no household id then). 1/5 of each group's ids (household,
    random, each category) are test objects."""
    _check(cfg)
    hh = sorted(_household()) if cfg.objects in ("household", "mixed") else []
    rr = ([RANDOM_ID_BASE + i for i in range(cfg.random_pool)]
          if cfg.objects in ("random", "mixed", "categories") else [])
    cats = list(category_ids(cfg).values())
    rng = np.random.default_rng([cfg.seed, 7_000_001])
    test = set()
    for ids in (hh, rr, *cats):
        if ids:
            k = max(1, int(round(len(ids) * cfg.test_fraction)))
            test |= {int(i) for i in rng.choice(ids, size=k, replace=False)}
    return hh, rr + [i for c in cats for i in c], test


def scene_plan(cfg: GenConfig, s: int, universe=None) -> tuple[bool, list[int]]:
    """(is_test, object ids) of scene ``s``: a pure function of (seed, s)."""
    hh, gen, test = universe or object_universe(cfg)
    rng = np.random.default_rng([cfg.seed, s, 0])
    is_test = bool(rng.random() < cfg.test_fraction)
    if cfg.objects == "categories":
        return is_test, _plan_categories(cfg, rng, is_test, gen, test)
    p = np.asarray(objects_p(cfg, N_OBJECTS_P)[: cfg.max_objects + 1], float)
    n = int(rng.choice(len(p), p=p / p.sum()))
    pools = {"household": [i for i in hh if (i in test) == is_test],
             "random": [i for i in gen if (i in test) == is_test]}
    chosen: list[int] = []
    for _ in range(n):
        if cfg.objects == "household":
            kind = "household"
        elif cfg.objects == "random":
            kind = "random"
        else:
            kind = "household" if rng.random() < cfg.household_fraction else "random"
        pool = [i for i in pools[kind] if i not in chosen] or \
               [i for k in pools for i in pools[k] if i not in chosen]
        if not pool:
            break
        chosen.append(int(pool[int(rng.integers(len(pool)))]))
    return is_test, chosen


def objects_p(cfg: GenConfig, default: tuple[float, ...]) -> tuple[float, ...]:
    """The probabilities of 0, 1, 2, ... objects in a scene: the look's, or the mode's ``default``."""
    return default if cfg.look is None else cfg.look.objects_p


def _plan_categories(cfg: GenConfig, rng, is_test: bool, gen, test) -> list[int]:
    """Objects of a "categories" scene: each slot a category instance (probability
    category_fraction; category uniform, then instance) or a random shape; no repeats."""
    p = np.asarray(objects_p(cfg, N_OBJECTS_P_CATEGORIES)[: cfg.max_objects + 1], float)
    n = int(rng.choice(len(p), p=p / p.sum()))
    by_cat: dict[int, list[int]] = {}
    rand: list[int] = []
    for i in gen:
        if (i in test) != is_test:
            continue
        if i >= CATEGORY_ID_BASE:
            by_cat.setdefault((i - CATEGORY_ID_BASE) // CATEGORY_ID_STRIDE, []).append(i)
        else:
            rand.append(i)
    cats = sorted(by_cat)
    chosen: list[int] = []
    for _ in range(n):
        use_cat = bool(cats) and (rng.random() < cfg.category_fraction or not rand)
        pool = by_cat[cats[int(rng.integers(len(cats)))]] if use_cat else rand
        free = [i for i in pool if i not in chosen] or \
               [i for i in rand + [j for c in cats for j in by_cat[c]] if i not in chosen]
        if not free:
            break
        chosen.append(int(free[int(rng.integers(len(free)))]))
    return chosen


def image_id(cfg: GenConfig, s: int, v: int) -> str:
    """The six-digit id of view ``v`` of scene ``s``."""
    return f"{s * cfg.views + v:06d}"
