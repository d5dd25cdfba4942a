"""``grasp-station scene``: render one settled table scene (RGB, depth, labels, poses, overview).

Writes to ``--out``: rgb.png, depth.png (uint16 mm, 0 = missing), depth.npy (float32 m, NaN =
missing), label.png (uint16 object id per pixel, 0 = table / background), scene.json (intrinsics,
X_WC, object poses, settle report, config) and overview.png (rgb | colourised depth | labels).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from station.commands import common


def colourise_depth(depth_m: np.ndarray) -> np.ndarray:
    import cv2

    valid = np.isfinite(depth_m)
    out = np.zeros(depth_m.shape + (3,), np.uint8)
    if valid.any():
        lo, hi = np.percentile(depth_m[valid], [1, 99])
        norm = np.clip((depth_m - lo) / max(hi - lo, 1e-6), 0, 1)
        img = cv2.applyColorMap((255 * (1 - np.nan_to_num(norm))).astype(np.uint8), cv2.COLORMAP_TURBO)
        out = img[..., ::-1].copy()
        out[~valid] = 0
    return out


def colourise_labels(label: np.ndarray) -> np.ndarray:
    out = np.zeros(label.shape + (3,), np.uint8)
    for oid in np.unique(label):
        if oid == 0:
            continue
        rng = np.random.default_rng(int(oid))
        out[label == oid] = rng.integers(60, 256, 3)
    return out


def write_capture(cap, out: Path, extra: dict | None = None) -> dict:
    """Write the scene files, each atomically (Ctrl-C leaves whole files); returns the JSON payload."""
    from perception.reporting import atomic_path, write_json
    from station.data.files import write_image

    out.mkdir(parents=True, exist_ok=True)
    write_image(out / "rgb.png", cap.rgb[..., ::-1])
    write_image(out / "depth.png", cap.depth_mm_uint16())
    with atomic_path(out / "depth.npy") as tmp:
        np.save(tmp, cap.depth_m.astype(np.float32))
    write_image(out / "label.png", cap.label.astype(np.uint16))
    overview = np.concatenate([cap.rgb, colourise_depth(cap.depth_m), colourise_labels(cap.label)],
                              axis=1)
    write_image(out / "overview.png", overview[..., ::-1])
    payload = cap.to_json()
    payload.update(extra or {})
    write_json(out / "scene.json", payload)
    return payload


PROG = "grasp-station scene"
MAX_OBJECTS = 10     # the 0.32 m workspace holds about ten household objects apart


def parser() -> argparse.ArgumentParser:
    p = common.Parser(prog=PROG, description=__doc__,
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", nargs="+", default=None,
                   help="household | random | categories | mesh files (OBJ/STL/PLY/GLB/glTF/OFF); "
                        "default from config (household)")
    p.add_argument("--count", type=common.field_type("scene.count"), default=None,
                   help=f"objects on the table, 0-{MAX_OBJECTS} (default from config: 5)")
    p.add_argument("--seed", type=common.field_type("scene.seed"), default=None,
                   help="placement seed (default from config: 0)")
    p.add_argument("--scale", type=common.field_type("scene.object_scale"), default=None,
                   help="scale for user meshes (default from config: 1 = metres, or millimetres "
                        "when a file is longer than 2 m)")
    p.add_argument("--out", default="out/scene", help="output folder (default out/scene)")
    common.add_config(p)
    p.add_argument("--no-robot", action="store_true", help="render-only scene (no arm)")
    common.add_viewer(p)
    p.add_argument("--meshcat-host", default="localhost",
                   help="interface Meshcat listens on (default localhost; 0.0.0.0 = every interface)")
    p.add_argument("--hold", type=common.non_negative_float, default=None, metavar="S",
                   help="with --meshcat: keep serving S seconds after the scene (default: until "
                        "Ctrl-C when interactive, else 0)")
    return p


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    return common.run(PROG, lambda: _run(args))


def _run(args) -> int:
    cfg = common.load_station_config(args.config, args.package_path)
    out = common.output_dir(args.out)
    changes = {}
    if args.objects is not None:
        objects = common.objects_arg(args.objects)
        changes["objects"] = [objects] if isinstance(objects, str) else objects
    if args.count is not None:
        changes["count"] = args.count
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.scale is not None:
        changes["object_scale"] = args.scale
    cfg = cfg.with_scene(**changes)
    if args.no_robot:
        cfg = cfg.with_robot(include=False)
    if cfg.scene.count > MAX_OBJECTS:
        raise common.UsageError(f"count: {cfg.scene.count} objects do not fit the workspace "
                                f"(at most {MAX_OBJECTS})")
    # the objects of --config get the checks of --objects (files exist, hold meshes; said once)
    objects = common.objects_arg(cfg.scene.objects,
                                 "--objects" if args.objects is not None else f"{args.config}: scene.objects")
    common.object_count(objects, cfg.scene.count,
                        "--count" if args.count is not None or args.config is None else "scene.count")
    common.check_meshes(objects, cfg.scene.object_scale)
    if args.record:
        common.output_file(args.record)
    # the simulator (Drake) only now: --help and the checks above answer at once
    from station.sim.builder import build_station
    from station.sim.meshcat import save_recording, start_meshcat, start_recording
    from station.sim.placement import capture, new_scene

    meshcat = None
    if args.meshcat or args.record:
        if args.record:
            common.output_file(args.record)
        meshcat = start_meshcat(args.meshcat_host)
        print(f"Meshcat: {meshcat.web_url()}", flush=True)

    t0 = time.perf_counter()
    station = build_station(cfg, meshcat=meshcat)
    if args.record:
        start_recording(station)
    scene = new_scene(station, seed=cfg.scene.seed)
    cap = capture(station, scene.context)
    r = scene.report
    write_capture(cap, out, {
        "seed": cfg.scene.seed,
        "objects_meta": [{"object_id": o.object_id, "name": o.name,
                          "source": getattr(o.spec, "source", "")} for o in station.objects],
        "settle": {"settled": r.settled, "sim_time_s": r.sim_time_s, "wall_s": r.wall_s,
                   "off_table": r.off_table},
        "config_yaml": cfg.to_yaml(),
    })
    print(f"scene: {common.plural(len(station.objects), 'object')} "
          f"({', '.join(o.name for o in station.objects)}), "
          f"seed {cfg.scene.seed}, settled={r.settled} after {r.sim_time_s:.2f} s sim "
          f"({time.perf_counter() - t0:.1f} s total) -> {out}/")
    if not r.settled:
        print(f"{PROG}: warning: the scene did not come to rest within "
              f"{cfg.scene.settle_max_time_s:.1f} s of simulated time", file=sys.stderr)
    if args.record:
        print(f"recording: {save_recording(station, args.record)}")
    if args.meshcat:
        station.diagram.ForcedPublish(scene.context)
        hold = args.hold
        if hold is None:
            hold = float("inf") if sys.stdin.isatty() else 0.0
        if hold > 0:
            print(f"serving Meshcat at {meshcat.web_url()} (Ctrl-C to quit)", flush=True)
            try:
                end = time.monotonic() + hold
                while time.monotonic() < end:
                    time.sleep(0.2)
            except KeyboardInterrupt:
                pass
    return 0
