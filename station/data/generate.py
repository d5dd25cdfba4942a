"""Generating a dataset: one scene's samples, the worker pool, the resume guard, manifest and splits.

Scenes of 0..5 objects (household set and/or seeded random shapes, ``station.data.spec``) are
placed and physically settled in the render-only station, labelled once in 3-D by the antipodal
labeller, then rendered in ``views`` variations each (a new camera pose, object and table
colours, image and depth-sensor noise, see ``station.data.appearance`` and ``Engine``; lights,
background and table colour change per scene: VTK's lights are fixed when its render engine is
made). Each view is one image sample; the labels are 3-D, each view only re-projects them, so a
scene's build, settle and labelling (most of its time) are shared by all its views.

Why one diagram per scene (not one per worker with the objects swapped): Drake fixes a plant's
geometry at Finalize, and building the render-only station (table, camera, a scene's objects
from their cached SDFs) is ~0.3 s against ~1-3 s of settling and labelling per scene, i.e.
~0.01-0.02 s per image at 24 views (``grasp-station bench dataset`` shows the stages).

Resumability: each sample's files are written to temporary names and renamed; the sample JSON is
written last, and its presence marks the sample as done; a re-run skips finished samples (a scene
is re-settled only if one of its views is missing). The manifest and split files are written at the
end, rebuilt from the per-image JSONs. ``generator.json`` guards a resume against other settings
(the engine included). Everything about a sample derives from (seed, scene, view): the bytes do
not depend on the worker count.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
from pydrake.geometry import RenderEngineVtkParams, Rgba

from perception.camera import CameraIntrinsics, depth_to_mm
from perception.grasp import Grasp
from perception.reporting import write_json
from station.data import appearance as ap
from station.data import card, closeups, files
from station.data.spec import (
    FORMAT,
    VERSION,
    GenConfig,
    image_id,
    object_spec,
    object_universe,
    scene_plan,
)
from station.data.views import BrokenViewError, check_view, recolour, set_camera
from station.labels.label_types import SceneLabels
from station.labels.labelling import label_objects_3d
from station.labels.projection import project_labels
from station.runtime.jobs import map_jobs
from station.sim.builder import build_station
from station.sim.config import RobotConfig, SceneConfig, StationConfig
from station.sim.scenario import default_camera, default_plant
from station.sim.placement import capture, new_scene, object_poses


class SettingsMismatchError(ValueError):
    """The output folder holds a dataset generated with other settings (resuming would mix data)."""

    bad_input = True    # the command line prints it as one line, exit status 2


def _grasp_record(g: Grasp, extra: dict) -> dict:
    d = g.to_dict()
    d.update(extra)
    return d


# ---------------------------------------------------------------------------------------------
# How views are made
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Engine:
    """How a settled scene's views are made; recorded in ``generator.json`` (a resume must match).

    ``Engine()`` is the default (generator v2): a new camera pose per view (``camera="orbit"``,
    ``appearance.sample_camera``: height ``height_m``, tilt up to ``tilt_deg``, turned up to
    +-``roll_deg`` about the optical axis, aimed at the objects' centre + N(0, ``target_sigma_m``)),
    then jittered by GenConfig's ``camera_jitter_*``; PNGs written with ``files.PNG_NOISY`` /
    ``files.PNG_FLAT``. ``LEGACY`` is generator v1 (the jitter around the nominal pose only, PNG
    level 3), kept as ``grasp-station bench dataset``'s baseline."""

    name: str = "v2"
    camera: str = "orbit"                      # orbit | jitter (v1)
    height_m: tuple[float, float] = (0.6, 1.0)
    tilt_deg: float = 18.0
    roll_deg: float = 180.0
    target_sigma_m: float = 0.03
    png: str = "fast"                          # fast | v1 (level 3)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["height_m"] = [float(h) for h in self.height_m]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Engine:
        return cls(**{**d, "height_m": tuple(d["height_m"])})


LEGACY = Engine(name="v1", camera="jitter", png="v1")
# a view that shows none of the objects on the table (check_view) is re-drawn with another
# camera pose (orbit only; attempt k draws from the seed (seed, scene, 100 + view, k))
CAMERA_ATTEMPTS = 4
STAGES = ("build", "settle", "label", "render", "noise", "project", "write")


def resume_key(cfg: GenConfig, engine: Engine) -> dict:
    """What ``generator.json`` holds: the dataset settings and the engine."""
    return {**cfg.resume_key(), "engine": engine.to_dict()}


# ---------------------------------------------------------------------------------------------
# One scene
# ---------------------------------------------------------------------------------------------
def generate_scene(cfg: GenConfig, s: int, engine: Engine | None = None) -> dict:
    """Write every missing view of scene ``s``; returns stats {images, written, grasps...,
    t_<stage> wall seconds for each of STAGES, t_total, cpu_s}."""
    engine = engine or Engine()
    t_start, c_start = time.perf_counter(), time.process_time()
    out = Path(cfg.out) / "images"
    out.mkdir(parents=True, exist_ok=True)
    ids = [image_id(cfg, s, v) for v in range(cfg.views)]
    todo = [v for v, i in enumerate(ids) if not files.sample_done(cfg.out, i)]
    stats = {"scene": s, "images": cfg.views, "written": 0, "objects": 0, "grasps_3d": [],
             "positives": 0, "negatives": 0, **{f"t_{k}": 0.0 for k in STAGES}, "t_total": 0.0,
             "cpu_s": 0.0}
    if not todo:
        return stats
    tm = {k: 0.0 for k in STAGES}
    t0 = time.perf_counter()
    is_test, oids = scene_plan(cfg, s)
    specs = [object_spec(i, cfg.seed) for i in oids]
    app_rng = np.random.default_rng([cfg.seed, s, 1])
    camera = default_camera()
    look = cfg.look
    if look is None:
        camera.renderer_class = RenderEngineVtkParams(lights=ap.random_lights(app_rng), cast_shadows=False)
    else:
        closeups.set_scene_camera(camera, look, app_rng)
    background = ap.random_background(app_rng)
    camera.background = Rgba(*background, 1.0)
    scene_cfg = SceneConfig(table_rgba=list(ap.random_table_rgba(app_rng)), cache_dir=cfg.cache_dir,
                            seed=int(np.random.default_rng([cfg.seed, s, 3]).integers(2**31)))
    # rendering only (no arm), point contact + SAP whatever the station's default
    config = StationConfig(scene=scene_cfg, plant_config=default_plant(), cameras={"camera": camera},
                           robot=RobotConfig(include=False))
    station = build_station(config, specs)
    t1 = time.perf_counter()
    tm["build"] = t1 - t0
    for attempt in range(4):
        try:
            scene = new_scene(station, seed=config.scene.seed + attempt)
            break
        except RuntimeError:
            # a contact-geometry failure while settling: re-place (deterministically) and retry
            if attempt == 3:
                raise
    ctx = scene.context
    poses = object_poses(station, ctx)
    on_table = [(sp, poses[sp.object_id]) for sp in specs if poses[sp.object_id][2, 3] > -0.02]
    t2 = time.perf_counter()
    tm["settle"] = t2 - t1
    labels3d = scene_labels(cfg, s, on_table)
    gripper = cfg.gripper_geometry()
    tm["label"] = time.perf_counter() - t2
    stats["objects"] = len(on_table)
    stats["grasps_3d"] = [(o.name, len(o.grasps)) for o in labels3d.objects]
    table_body = station.plant.GetBodyByName("table_top", station.table)
    intr: CameraIntrinsics = config.intrinsics
    jaw_rule = cfg.jaw_rule(intr)
    on_ids = [sp.object_id for sp, _ in on_table]
    # the orbit camera aims at the middle of the objects on the table (the workspace if none)
    aim = (np.mean([X[:2, 3] for _, X in on_table], axis=0) if on_table
           else np.asarray(config.scene.workspace_center, float))
    png_noisy, png_flat = ((files.PNG_NOISY, files.PNG_FLAT) if engine.png == "fast"
                           else (files.PNG_PARAMS, files.PNG_PARAMS))
    attempts = CAMERA_ATTEMPTS if look is not None or engine.camera == "orbit" else 1
    for v in todo:
        ta = time.perf_counter()
        for attempt in range(attempts):
            rng = np.random.default_rng([cfg.seed, s, 100 + v] + ([attempt] if attempt else []))
            if look is not None:
                X_nominal, aimed = closeups.aim_camera(rng, look, station, on_table, intr)
            elif engine.camera == "orbit":
                X_nominal = ap.sample_camera(rng, aim, engine.height_m, engine.tilt_deg,
                                             engine.roll_deg, engine.target_sigma_m)
            else:
                X_nominal = config.X_WC
            view = ap.sample_view(rng, [sp.object_id for sp in specs], X_nominal,
                                  trans_m=cfg.camera_jitter_m, rot_deg=cfg.camera_jitter_deg,
                                  **({} if look is None else {"dark_prob": look.dark_object_prob}))
            if rng.random() < 0.5:   # keep the scene's table colour half of the time
                view.table_rgba = tuple(config.scene.table_rgba)
            for obj in station.objects:
                recolour(station, ctx, obj.body, view.object_rgba[obj.object_id])
            recolour(station, ctx, table_body, view.table_rgba)
            set_camera(station, ctx, view.X_WC)
            cap = capture(station, ctx)
            try:
                check_view(cap.label, cap.depth_m, on_ids, s, v, view.X_WC)
                break
            except BrokenViewError:
                if attempt + 1 >= attempts:
                    raise
        tb = time.perf_counter()
        label = cap.label.astype(np.uint16)
        if look is None:
            rgb = ap.augment_rgb(cap.rgb, label, rng)
            depth = ap.depth_noise(np.nan_to_num(cap.depth_m, nan=0.0), cap.rgb, intr.fx, rng)
        else:
            rgb, depth = closeups.camera_images(look, cap, label, view.table_rgba, aimed, intr,
                                                view.X_WC, rng)
        tc = time.perf_counter()
        proj = project_labels(labels3d, intr, view.X_WC, gripper, jaw_rule=jaw_rule)
        iid = ids[v]
        meta = _sample_meta(iid, s, v, is_test, intr, view, config, on_table, proj, scene.report)
        td = time.perf_counter()
        files.write_image(out / f"{iid}_rgb.png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), png_noisy)
        files.write_image(out / f"{iid}_depth.png", depth_to_mm(depth), png_noisy)
        files.write_image(out / f"{iid}_label.png", label, png_flat)
        files.write_sample_json(out / f"{iid}.json", meta)     # last: marks the sample done
        te = time.perf_counter()
        tm["render"] += tb - ta
        tm["noise"] += tc - tb
        tm["project"] += td - tc
        tm["write"] += te - td
        stats["written"] += 1
        stats["positives"] += len(meta["positives"])
        stats["negatives"] += len(meta["negatives"])
    stats.update({f"t_{k}": v for k, v in tm.items()})
    stats["t_total"] = time.perf_counter() - t_start
    stats["cpu_s"] = time.process_time() - c_start       # this process's CPU time (all threads)
    return stats


def scene_labels(cfg: GenConfig, s: int, on_table) -> SceneLabels:
    """The 3-D labels of settled scene ``s`` (its objects on the table); seeded by (seed, s)."""
    return label_objects_3d(on_table, cfg.gripper_geometry(), rng=np.random.default_rng([cfg.seed, s, 2]),
                            table_z=0.0)


def label_fields(proj: SceneLabels) -> dict:
    """A sample JSON's label fields for one view's projected labels (docs/dataset_format.md)."""
    pos, neg, g3p, g3n = [], [], [], []
    for o in proj.objects:
        pos += [_grasp_record(g, {"quality": round(float(g3.quality), 4)})
                for g, g3 in zip(o.positives, o.grasps)]
        neg += [_grasp_record(g, {"reason": g3.reason}) for g, g3 in zip(o.negatives, o.negative_grasps)]
        g3p += [g3.to_dict() for g3 in o.grasps]
        g3n += [g3.to_dict() for g3 in o.negative_grasps]
    return {"positives": pos, "negatives": neg, "grasps_3d": g3p, "negatives_3d": g3n}


def _sample_meta(iid, s, v, is_test, intr, view, config, on_table, proj, settle) -> dict:
    """The sample JSON (docs/dataset_format.md, with the generator's added fields)."""
    bg = config.camera.background
    lab = label_fields(proj)
    return {
        "id": iid, "scene": s, "view": v,
        "intrinsics": intr.to_dict(),
        "X_WC": np.asarray(view.X_WC).tolist(),
        "depth_scale_m": 0.001,
        "objects": [{"object_id": int(sp.object_id), "name": sp.name, "source": sp.source,
                     "generator": sp.generator,
                     "X_WO": np.asarray(X).tolist()} for sp, X in on_table],
        "positives": lab["positives"],
        "negatives": lab["negatives"],
        # extra fields (docs/dataset_format.md, "Fields added by the generator")
        "split_object": "test" if is_test else "train",
        "grasps_3d": lab["grasps_3d"],
        "negatives_3d": lab["negatives_3d"],
        "appearance": {"object_rgba": {str(k): list(c) for k, c in view.object_rgba.items()},
                       "table_rgba": list(view.table_rgba),
                       "background_rgb": [bg.r(), bg.g(), bg.b()],
                       "lights": [ap.light_dict(light) for light in config.camera.renderer_class.lights],
                       **({"cast_shadows": True} if config.camera.renderer_class.cast_shadows else {})},
        "settle": {"settled": bool(settle.settled), "sim_time_s": float(settle.sim_time_s),
                   "max_speed": float(settle.max_speed), "off_table": list(settle.off_table)}
        if settle is not None else None,
    }


def _worker(args):
    cfg_dict, engine_dict, s = args
    cfg = GenConfig(**cfg_dict)
    try:
        return generate_scene(cfg, s, Engine.from_dict(engine_dict))
    except Exception as e:  # noqa: BLE001 - report the scene, keep the run going
        import traceback

        return {"scene": s, "error": f"{type(e).__name__}: {e}", "trace": traceback.format_exc(),
                "images": cfg.views, "written": 0}


# ---------------------------------------------------------------------------------------------
# The whole dataset
# ---------------------------------------------------------------------------------------------
def check_resume(cfg: GenConfig, engine: Engine | None = None) -> None:
    """Raise SettingsMismatchError if ``cfg.out`` was generated with other settings (or another
    engine: a v1 folder is not finished by v2); writes nothing."""
    p = Path(cfg.out) / "generator.json"
    if not p.is_file():
        return
    try:
        old = json.loads(p.read_text())
    except ValueError:
        raise SettingsMismatchError(f"{p}: not valid JSON; use another --out") from None
    new = resume_key(cfg, engine or Engine())
    diff = {k: (old.get(k), new.get(k)) for k in {**old, **new} if old.get(k) != new.get(k)}
    if diff:
        shown = ", ".join(f"{k} {a!r} (now {b!r})" for k, (a, b) in diff.items())
        raise SettingsMismatchError(f"{cfg.out} was generated with other settings: {shown}; "
                                    "use another --out or the same settings to resume")


def recorded_category_set(out) -> int | None:
    """The category set ``out``'s generator.json records (1 where it names none: a dataset made
    before the sets), None where ``out`` holds no readable one (a new dataset)."""
    p = Path(out) / "generator.json"
    try:
        return int(json.loads(p.read_text()).get("category_set", 1)) if p.is_file() else None
    except (ValueError, TypeError, AttributeError):     # check_resume reports the bad file
        return None


def generate(cfg: GenConfig, workers: int = 1, progress: bool = True,
             ray_address: str | None = None, engine: Engine | None = None) -> dict:
    """Generate (or finish) the dataset; write the manifest and splits at the end."""
    from tqdm import tqdm

    engine = engine or Engine()
    root = Path(cfg.out)
    check_resume(cfg, engine)
    files.check_samples(root)       # a resume: the finished samples must be readable
    (root / "images").mkdir(parents=True, exist_ok=True)
    for stale in (root / "images").glob(".*.tmp*"):
        stale.unlink()      # a killed run's half-written file (samples are renamed into place)
    if not (root / "generator.json").is_file():
        write_json(root / "generator.json", resume_key(cfg, engine))
    mpath = root / "manifest.json"
    if mpath.exists():
        mpath.unlink()   # it will be rebuilt from the per-image JSONs once every sample exists
    # the most expensive scenes (most objects) first, so no worker idles long at the end with
    # 24 views a scene (what a scene writes does not depend on when or where it runs)
    universe = object_universe(cfg)
    order = sorted(range(cfg.scenes), key=lambda s: -len(scene_plan(cfg, s, universe)[1]))
    jobs = [(cfg.to_dict(), engine.to_dict(), s) for s in order]
    results, errors = [], []
    t0 = time.perf_counter()
    bar = tqdm(total=cfg.scenes * cfg.views, unit="img", disable=not progress, smoothing=0.05)
    try:
        for _, r in map_jobs(_worker, jobs, workers, maxtasksperchild=50, ray_address=ray_address):
            results.append(r)
            if "error" in r:
                errors.append(r)
                print(f"scene {r['scene']}: {r['error']}\n{r.get('trace', '')}", file=sys.stderr)
            bar.update(r["images"])
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    if errors:
        raise RuntimeError(f"{len(errors)} scene(s) failed (first: scene {errors[0]['scene']}: "
                           f"{errors[0]['error']}); re-run the same command to retry them")
    manifest = write_manifest(cfg, engine)
    written = sum(r.get("written", 0) for r in results)
    card.log_run(root, wall, written, workers, cfg.command)   # timings: the only run-dependent bytes
    card.write_card(root, manifest)
    return {"wall_s": wall, "written": written, "images": len(manifest["images"]),
            "results": results, "manifest": manifest}


def write_manifest(cfg: GenConfig, engine: Engine | None = None) -> dict:
    """Rebuild ``manifest.json`` and ``splits/*.txt`` from the per-image JSONs."""
    root = Path(cfg.out)
    images, objects = [], {}
    obj_test, obj_train = [], []
    for s in range(cfg.scenes):
        for v in range(cfg.views):
            iid = image_id(cfg, s, v)
            if not files.sample_done(root, iid):
                raise RuntimeError(f"sample {iid} is missing: re-run to finish the dataset")
            meta = files.load_meta(root, iid)
            oids = [int(o["object_id"]) for o in meta["objects"]]
            images.append({"id": iid, "scene": s, "view": v, "object_ids": oids,
                           "positives": len(meta["positives"]), "negatives": len(meta["negatives"]),
                           "split_object": meta.get("split_object", "train")})
            for o in meta["objects"]:
                objects.setdefault(str(o["object_id"]), {"name": o["name"], "source": o.get("source", ""),
                                                         "generator": o.get("generator")})
            (obj_test if meta.get("split_object") == "test" else obj_train).append(iid)
    _, _, test_ids = object_universe(cfg)
    for k, o in objects.items():
        o["split"] = "test" if int(k) in test_ids else "train"
    # object-wise: test images contain only test objects, train images never contain one
    for im in images:
        bad = [o for o in im["object_ids"] if (o in test_ids) != (im["split_object"] == "test")]
        if bad:
            raise RuntimeError(f"image {im['id']} breaks the object-wise split: objects {bad}")
    ids = [im["id"] for im in images]
    rng = np.random.default_rng([cfg.seed, 7_000_002])
    perm = rng.permutation(len(ids))
    n_test = int(round(len(ids) * cfg.test_fraction))
    img_test = sorted(ids[i] for i in perm[:n_test])
    img_train = sorted(ids[i] for i in perm[n_test:])
    sp = root / "splits"
    sp.mkdir(exist_ok=True)
    for name, lst in (("image_train", img_train), ("image_test", img_test),
                      ("object_train", obj_train), ("object_test", obj_test)):
        files.write_text(sp / f"{name}.txt", "".join(f"{i}\n" for i in lst))
    manifest = {
        "format": FORMAT, "version": VERSION, "seed": cfg.seed, "command": cfg.command,
        "generator": {**{k: v for k, v in cfg.to_dict().items() if k != "command"},
                      "engine": (engine or Engine()).to_dict()},
        "objects": dict(sorted(objects.items(), key=lambda kv: int(kv[0]))),
        "test_object_ids": sorted(int(i) for i in test_ids),
        "images": [{"id": im["id"], "scene": im["scene"], "object_ids": im["object_ids"]} for im in images],
        "counts": {"images": len(images), "scenes": cfg.scenes,
                   "empty_images": sum(1 for im in images if not im["object_ids"]),
                   "positives": sum(im["positives"] for im in images),
                   "negatives": sum(im["negatives"] for im in images),
                   "image_train": len(img_train), "image_test": len(img_test),
                   "object_train": len(obj_train), "object_test": len(obj_test)},
    }
    write_json(root / "manifest.json", manifest)
    return manifest
