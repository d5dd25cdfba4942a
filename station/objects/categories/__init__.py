"""Category generators: new, seeded instances of everyday object classes.

``category_object("mug", 7, seed=0)`` is instance 7 of the mug generator for dataset seed 0 (name
``category/mug/0007``, id ``40_000 + 1000 * CATEGORIES.index("mug") + 7``): sizes, proportions,
thicknesses, handle shapes and colour drawn within realistic ranges from a stream that depends
only on (category, index, seed). Each instance is built like the household set (convex parts,
visual mesh = their union, O at the centre of mass, modelled resting pose) and checked: watertight,
convex pieces, realistic mass and density, fits the workspace, something graspable within the
gripper's opening, centre of mass over the support polygon (draws that fail are redrawn).

The ten household classes have generators here too, but none reproduces the fixed household
instances (station.objects.household), which stay the pick-trial test set.

Families: everyday (banana, glasses, ball, mouse, box), kitchen (mug, bowl, spoon, can, bottle),
tools (screwdriver, scissors, clamp, stapler, tape roll, marker), real_scale (YCB-scale large box,
large can, large bottle, drill, hammer: the size of the YCB household objects); shared code in
common. CATEGORY_SETS says which classes a dataset draws from.
"""
from __future__ import annotations

import functools

from station.objects.categories import everyday, kitchen, real_scale, tools
from station.objects.categories.common import build_instance, problems
from station.objects.spec import CATEGORY_ID_BASE, CATEGORY_ID_STRIDE, ObjectSpec

# name: (builder, realistic mass range kg). The ORDER IS PART OF THE ID SCHEME: append only.
_REGISTRY = {
    "banana": (everyday.banana, (0.06, 0.30)),
    "glasses": (everyday.glasses, (0.01, 0.08)),
    "ball": (everyday.ball, (0.004, 0.30)),
    "tape_roll": (tools.tape_roll, (0.01, 0.45)),
    "screwdriver": (tools.screwdriver, (0.02, 0.30)),
    "stapler": (tools.stapler, (0.05, 0.60)),
    "spoon": (kitchen.spoon, (0.003, 0.12)),
    "bowl": (kitchen.bowl, (0.03, 0.80)),
    "scissors": (tools.scissors, (0.015, 0.25)),
    "mouse": (everyday.mouse, (0.03, 0.20)),
    "mug": (kitchen.mug, (0.12, 0.80)),
    "can": (kitchen.can, (0.01, 1.0)),
    "bottle": (kitchen.bottle, (0.01, 1.0)),
    "box": (everyday.box, (0.01, 0.80)),
    "marker": (tools.marker, (0.004, 0.06)),
    "clamp": (tools.clamp, (0.02, 0.90)),
    # YCB-scale (real_scale): what the drawn sizes and densities give (the YCB ones: 0.35-1.1 kg)
    "large_box": (real_scale.large_box, (0.04, 1.2)),
    "large_can": (real_scale.large_can, (0.005, 1.6)),
    "large_bottle": (real_scale.large_bottle, (0.008, 1.9)),
    "drill": (real_scale.drill, (0.3, 1.8)),
    "hammer": (real_scale.hammer, (0.15, 1.2)),
}
CATEGORIES = tuple(_REGISTRY)
# The classes a "categories" draw uses, by set: a prefix of the registry (append only). A dataset
# records its set (GenConfig.category_set), so that classes added later never change what an
# existing dataset draws. 1: the first sixteen (a config that names no set); 2: + YCB-scale.
CATEGORY_SETS = {1: CATEGORIES[:16], 2: CATEGORIES}
CATEGORY_MASS_RANGES = {k: v[1] for k, v in _REGISTRY.items()}
CATEGORY_ID_END = CATEGORY_ID_BASE + CATEGORY_ID_STRIDE * len(CATEGORIES)   # exclusive
assert CATEGORY_ID_BASE + CATEGORY_ID_STRIDE * 25 <= 65_536                 # room for 25 classes

__all__ = ["CATEGORIES", "CATEGORY_SETS", "CATEGORY_MASS_RANGES", "CATEGORY_ID_END", "category_id",
           "decode_category_id", "is_category_id", "category_object", "category_objects",
           "problems"]


def _short(category: str) -> str:
    c = category.split("/")[-1] if category.startswith("category/") else category
    if c not in _REGISTRY:
        raise ValueError(f"unknown category {category!r}; known: {', '.join(CATEGORIES)}")
    return c


def category_id(category: str, index: int) -> int:
    """The global object id of instance ``index`` (0 .. 999) of ``category``."""
    c = _short(category)
    if not 0 <= int(index) < CATEGORY_ID_STRIDE:
        raise ValueError(f"category instance index {index} outside 0..{CATEGORY_ID_STRIDE - 1}")
    return CATEGORY_ID_BASE + CATEGORY_ID_STRIDE * CATEGORIES.index(c) + int(index)


def is_category_id(object_id: int) -> bool:
    return CATEGORY_ID_BASE <= int(object_id) < CATEGORY_ID_END


def decode_category_id(object_id: int) -> tuple[str, int]:
    """(category, instance index) of a category object id."""
    if not is_category_id(object_id):
        raise ValueError(f"{object_id} is not a category object id "
                         f"({CATEGORY_ID_BASE}..{CATEGORY_ID_END - 1})")
    k, index = divmod(int(object_id) - CATEGORY_ID_BASE, CATEGORY_ID_STRIDE)
    return CATEGORIES[k], index


@functools.lru_cache(maxsize=1024)
def _cached(category: str, index: int, seed: int) -> ObjectSpec:
    builder, mass_range = _REGISTRY[category]
    return build_instance(category, index, seed, category_id(category, index), builder, mass_range)


def category_object(category: str, index: int, seed: int = 0, cached: bool = True) -> ObjectSpec:
    """Instance ``index`` of ``category`` ("mug" or "category/mug") for ``seed``: a pure function
    of (category, index, seed). Source "category/<name>", name "category/<name>/<index:04d>",
    ``generator`` = {"generator", "category", "index", "seed", "attempts", "params"}.
    ``cached=False`` builds it anew (the same bytes)."""
    c, i, s = _short(category), int(index), int(seed)
    return _cached(c, i, s) if cached else _cached.__wrapped__(c, i, s)


def category_objects(category: str, n: int, seed: int = 0, start_index: int = 0) -> list[ObjectSpec]:
    """Instances start_index .. start_index + n - 1 of ``category``."""
    return [category_object(category, start_index + i, seed) for i in range(int(n))]
