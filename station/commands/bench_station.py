"""``grasp-station bench station``: render time per RGB-D frame, simulation real-time factor.

For each contact model: build the full station (arm + gripper + objects), place and settle a seeded
scene, then simulate ``--duration`` seconds with the arm holding its pose (a) without reading the
camera and (b) reading RGB + depth + label at ``--camera-hz``. Reports the real-time factor of
both, the mean / max render time per frame, the settle time, and how far resting objects drift
during the hold ("objects rest still"). Prints a table and writes JSON.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from perception.reporting import print_table, write_json
from station.commands import common


def _drift_mm(a: dict, b: dict) -> float:
    return max((float(np.linalg.norm(a[k][:3, 3] - b[k][:3, 3])) * 1000 for k in a), default=0.0)


def bench_contact_model(contact_model: str, objects: str, count: int, seed: int, duration: float,
                        camera_hz: float, include_robot: bool = True,
                        time_step_s: float = 0.001) -> dict:
    from station.sim.builder import build_station
    from station.sim.config import StationConfig
    from station.sim.placement import capture, new_scene, object_poses

    cfg = StationConfig().with_scene(objects=[objects], count=count, seed=seed)
    cfg = cfg.with_robot(include=include_robot)
    cfg.plant.contact_model, cfg.plant.time_step = contact_model, time_step_s
    t = time.perf_counter()
    station = build_station(cfg)
    build_s = time.perf_counter() - t
    scene = new_scene(station, seed=seed)
    sim, ctx = scene.simulator, scene.context

    t = time.perf_counter()
    first = capture(station, ctx)  # first render (pipeline warm-up) is reported separately
    first_render_s = time.perf_counter() - t

    poses0 = object_poses(station, ctx)
    t0, w0 = ctx.get_time(), time.perf_counter()
    sim.AdvanceTo(t0 + duration)
    rtf_no_cam = duration / (time.perf_counter() - w0)
    poses1 = object_poses(station, ctx)

    renders = []
    dt = 1.0 / camera_hz
    t1, w1 = ctx.get_time(), time.perf_counter()
    while ctx.get_time() < t1 + duration - 1e-9:
        sim.AdvanceTo(ctx.get_time() + dt)
        r = time.perf_counter()
        capture(station, ctx)
        renders.append(time.perf_counter() - r)
    rtf_cam = duration / (time.perf_counter() - w1)
    del first
    return {
        "contact_model": contact_model,
        "time_step_ms": time_step_s * 1000,
        "robot": include_robot,
        "objects": f"{objects} x{count}",
        "build_s": round(build_s, 3),
        "settle_sim_s": round(scene.report.sim_time_s, 2),
        "settle_wall_s": round(scene.report.wall_s, 2),
        "settled": scene.report.settled,
        "rtf_no_camera": round(rtf_no_cam, 3),
        "rtf_camera": round(rtf_cam, 3),
        "camera_hz": camera_hz,
        "render_ms_mean": round(1000 * float(np.mean(renders)), 1),
        "render_ms_max": round(1000 * float(np.max(renders)), 1),
        "first_render_ms": round(1000 * first_render_s, 1),
        "rest_drift_mm": round(_drift_mm(poses0, poses1), 3),
    }


def parser() -> common.Parser:
    p = common.Parser(prog="grasp-station bench station", description=__doc__,
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default="household", choices=("household", "random"),
                   help="the objects of the scene (default household)")
    p.add_argument("--count", type=common.field_type("scene.count"), default=5,
                   help="objects on the table, 0-10 (default 5)")
    common.add_seed(p)
    p.add_argument("--duration", type=common.float_in(0.01), default=2.0,
                   help="simulated seconds per measurement")
    p.add_argument("--camera-hz", type=common.float_in(0.1), default=10.0,
                   help="camera frames per simulated second while timing renders (default 10)")
    p.add_argument("--contact", nargs="+", default=["point", "hydroelastic_with_fallback"],
                   choices=["point", "hydroelastic", "hydroelastic_with_fallback"],
                   help="contact models to time, each once (default point hydroelastic_with_fallback)")
    p.add_argument("--time-step", type=common.field_type("plant_config.time_step"), nargs="+", default=[0.001],
                   help="plant time step(s) in seconds, greater than 0 and at most 0.05 (default 0.001)")
    p.add_argument("--no-robot", action="store_true", help="render-only station (dataset setting)")
    common.add_json(p, "out/bench_station.json")
    return p


def main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    return common.run("grasp-station bench station", lambda: _run(args, argv))


def _run(args, argv: list[str]) -> int:
    common.output_file(args.json)
    common.no_duplicates("--contact", args.contact, "contact model")
    common.no_duplicates("--time-step", args.time_step, "time step")

    rows = [bench_contact_model(cm, args.objects, args.count, args.seed, args.duration,
                                args.camera_hz, include_robot=not args.no_robot, time_step_s=dt)
            for cm in args.contact for dt in args.time_step]
    print_table("station benchmark (SAP; render = RGB + depth + label, 640x480)",
                rows)
    write_json(args.json, {"benchmark": "station", "machine": platform.platform(),
                           "processor": platform.processor(), "argv": argv, "rows": rows})
    print(f"wrote {args.json}")
    return 0
