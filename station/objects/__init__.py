"""Objects for the table: household shapes, seeded random shapes, user meshes, and their SDF files.

Modules, lowest first: spec (ObjectSpec, ids, contact constants, cache root), meshes (convex parts,
their union), household, categories (seeded generators of new instances per class),
random_shapes, user_meshes (files, V-HACD), sdf (Drake), resolve, sample_meshes (mesh files like
the ones users bring: the soak's and the tests').
"""

from station.objects.categories import CATEGORIES, category_object, category_objects
from station.objects.household import (
    HOUSEHOLD_MASS_RANGES,
    HOUSEHOLD_NAMES,
    household_object,
    household_objects,
)
from station.objects.random_shapes import random_object, random_objects
from station.objects.resolve import resolve_objects
from station.objects.sdf import add_object_to_plant, write_object_sdf
from station.objects.spec import (
    DEFAULT_MU_DYNAMIC,
    DEFAULT_MU_STATIC,
    HOUSEHOLD_ID_BASE,
    POINT_CONTACT_STIFFNESS_N_M,
    RANDOM_ID_BASE,
    USER_ID_BASE,
    ObjectSpec,
    cache_root,
)
from station.objects.user_meshes import convex_decomposition_cached, load_user_meshes

__all__ = [
    "ObjectSpec", "HOUSEHOLD_NAMES", "HOUSEHOLD_MASS_RANGES", "household_objects", "household_object",
    "random_objects", "random_object", "load_user_meshes", "resolve_objects", "add_object_to_plant",
    "write_object_sdf", "cache_root", "convex_decomposition_cached", "DEFAULT_MU_STATIC",
    "DEFAULT_MU_DYNAMIC", "POINT_CONTACT_STIFFNESS_N_M", "HOUSEHOLD_ID_BASE", "USER_ID_BASE",
    "RANDOM_ID_BASE", "CATEGORIES", "category_object", "category_objects",
]
