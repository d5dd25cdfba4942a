"""Objects for a scene from a command-line style choice: household, random, categories or files."""
from __future__ import annotations

import os

import numpy as np

from station.objects.categories import CATEGORY_SETS, category_object
from station.objects.household import household_objects
from station.objects.random_shapes import random_objects
from station.objects.spec import ObjectSpec
from station.objects.user_meshes import load_user_meshes

KINDS = ("household", "random", "categories")
# "categories" scenes and pick trials keep the first sixteen classes: the scenes of a config and the
# pick figures made with them stay reproducible (datasets choose their set: GenConfig.category_set)
SCENE_CATEGORIES = CATEGORY_SETS[1]


def resolve_objects(kind_or_paths, count: int, seed: int, scale: float = 1.0,
                    density_kg_m3: float = 600.0) -> list[ObjectSpec]:
    """Objects for a scene.

    "household": `count` of the ten, sampled without replacement by `seed` (all ten, in order,
    when count >= 10). "random": random_objects(count, seed). "categories": new instances of the
    category generators (the SCENE_CATEGORIES in turn from a seeded start, instance ``seed``),
    never one of the fixed household ten. Anything else: mesh paths (a str or a list); when count
    exceeds the number of files they repeat cyclically, otherwise every file is used once."""
    if isinstance(kind_or_paths, (list, tuple)) and len(kind_or_paths) == 1:
        kind_or_paths = kind_or_paths[0]
    if isinstance(kind_or_paths, (str, os.PathLike)) and str(kind_or_paths) in KINDS:
        kind = str(kind_or_paths)
        if kind == "household":
            objs = household_objects()
            if count >= len(objs):
                return objs
            rng = np.random.default_rng(int(seed))
            idx = rng.choice(len(objs), size=max(int(count), 0), replace=False)
            return [objs[i] for i in idx]
        if kind == "categories":
            n = len(SCENE_CATEGORIES)
            first = int(np.random.default_rng(int(seed)).integers(n))
            return [category_object(SCENE_CATEGORIES[(first + k) % n], int(seed) % 1000 + k // n,
                                    seed) for k in range(max(int(count), 0))]
        return random_objects(count, seed)
    paths = [kind_or_paths] if isinstance(kind_or_paths, (str, os.PathLike)) else list(kind_or_paths)
    specs = load_user_meshes(paths, scale=scale, density_kg_m3=density_kg_m3)
    if count > len(specs):
        specs = [specs[i % len(specs)] for i in range(int(count))]
    return specs

