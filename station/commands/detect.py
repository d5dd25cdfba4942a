"""``grasp-station detect``: run the detector on one RGB + depth image and draw the ranked grasps.

    grasp-station detect --weights W --rgb A_rgb.png --depth A_depth.png --out vis.png [--top-k 5]
    grasp-station detect --camera models/cameras/realsense_d415_640x480.yaml --rgb A.png --depth A.png

Depth files: integer images (16-bit PNG / TIFF, integer ``.npy``) in depth steps, times the depth
scale (``--depth-scale``, default 0.001 m per step = millimetres, or the ``--camera`` profile's
``depth.scale_m``); float images (32-bit TIFF, float ``.npy``) in metres (a median above 20 is
taken as millimetres). The command prints which unit it assumed and a sanity line (median depth,
missing pixels, share outside the profile's depth range) so that a wrong scale shows at once.
With ``--camera`` (a camera profile, perception/camera_profile.py) the rgb image must have the
profile's size, and each listed grasp is back-projected with its intrinsics (``z_m`` and, in the
JSON, ``p_C`` and, when the profile has ``X_WC``, ``p_W``).
Drawing: opening edges blue, jaw edges red, rank and score next to each, the top-1 thickest
(perception/detect.py). ``--out`` (and ``--json``) are written atomically after the detection:
bad input (a missing or unreadable image, a bad checkpoint or camera profile, an output path
under a file) is one line and exit status 2, and an existing output file is left as it was.
"""

from __future__ import annotations

import argparse
import time

from station.commands.common import (
    Parser,
    UsageError,
    add_json,
    add_weights,
    existing_file,
    float_in,
    non_negative_int,
    output_file,
    plural,
    positive_float,
    positive_int,
    run,
)

PROG = "grasp-station detect"


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, description="Run the detector on one RGB (+ depth) image: print the ranked "
               "grasps and draw them into --out (default: vis.png in the current directory).")
    add_weights(p)
    p.add_argument("--rgb", required=True, metavar="IMAGE", help="the RGB image (PNG, JPG, ...)")
    p.add_argument("--depth", default=None,
                   help="depth image: 16-bit PNG / TIFF / integer .npy in depth steps, or float TIFF / "
                        ".npy in metres (needed unless the detector is RGB-only)")
    p.add_argument("--depth-scale", type=positive_float, default=None,
                   help="metres per step of integer depth (default 0.001, or the --camera profile's)")
    p.add_argument("--camera", default=None, metavar="PROFILE.yaml",
                   help="camera profile: intrinsics, depth scale and range (models/cameras/*.yaml)")
    p.add_argument("--out", default="vis.png", metavar="IMAGE.png",
                   help="the drawing of the grasps, a .png or .jpg (default: vis.png in the current "
                        "directory; written atomically, after the detection)")
    p.add_argument("--top-k", type=non_negative_int, default=5,
                   help="grasps listed and drawn, best first (default 5)")
    p.add_argument("--score-threshold", type=float_in(0.0, 1.0), default=None,
                   help="keep only grasps scoring at least this, 0-1 (default: no threshold)")
    add_json(p)
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads (default 1)")
    return p


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)

    def body() -> int:
        from perception.camera import depth_at, transform_points
        from perception.camera_profile import (
            CameraProfileError,
            depth_sanity,
            load_profile,
            read_depth_file,
            sanity_line,
        )
        from perception.detect import ImageReadError, draw_grasps, read_rgb, write_image
        from perception.detector import CheckpointError, Detector, resolve_weights
        from perception.preprocess import InputError
        from perception.reporting import print_table, write_json

        existing_file(args.rgb, "rgb image")
        if args.depth:
            existing_file(args.depth, "depth image")
        if args.camera and args.depth_scale is not None:
            raise UsageError("--depth-scale: the --camera profile sets the depth scale; give one of them")
        out = output_file(args.out)
        import cv2
        if not cv2.haveImageWriter(str(out)):
            raise UsageError(f"{out}: cannot write this image format, expected a .png or .jpg path")
        js = output_file(args.json) if args.json else None
        profile = None
        if args.camera:
            existing_file(args.camera, "camera profile")
            try:
                profile = load_profile(args.camera)
            except CameraProfileError as e:
                raise UsageError(str(e).splitlines()[0]) from None
        weights = resolve_weights(args.weights)
        if args.weights is not None:
            existing_file(weights, "weights file")
        scale, source = ((profile.depth_scale_m, args.camera) if profile is not None
                         else (args.depth_scale or 0.001, "--depth-scale" if args.depth_scale else "the default"))
        try:
            rgb = read_rgb(args.rgb)
            if profile is not None and rgb.shape[:2] != (profile.height, profile.width):
                raise UsageError(f"{args.camera}: intrinsics are {profile.width}x{profile.height}, but the rgb "
                                 f"image {args.rgb} is {rgb.shape[1]}x{rgb.shape[0]}: another camera or resolution?")
            depth, check = None, None
            if args.depth:
                reading = read_depth_file(args.depth, scale, source)
                depth = reading.depth_m
                check = depth_sanity(depth, profile.depth_range_m if profile is not None else None)
                print(f"depth: {args.depth}: {reading.assumed}")
                print(sanity_line(check), flush=True)
            det = Detector.from_pretrained(weights, num_threads=args.threads)
            t = time.perf_counter()
            grasps = det.detect(rgb, depth, score_threshold=args.score_threshold)
            ms = (time.perf_counter() - t) * 1000
            vis = draw_grasps(rgb, grasps, args.top_k)
        except (CheckpointError, ImageReadError, InputError) as e:
            raise UsageError(str(e).splitlines()[0]) from None
        try:
            write_image(out, vis)
        except ValueError as e:  # an extension OpenCV cannot encode
            raise UsageError(str(e)) from None

        def located(g) -> dict:
            """The grasp centre back-projected with the profile (camera frame, and world with X_WC)."""
            z = depth_at(depth, g.center_px) if profile is not None else None
            if z is None:
                return {}
            p_C = profile.intrinsics.backproject(g.center_px, z)
            d = {"p_C": [float(v) for v in p_C]}
            if profile.X_WC is not None:
                d["p_W"] = [float(v) for v in transform_points(profile.X_WC, p_C)]
            return d

        rows = []
        for i, g in enumerate(grasps[: args.top_k]):
            row = {"rank": i + 1, "score": g.score, "x": g.center_px[0], "y": g.center_px[1], "angle_deg": g.angle_deg,
                   "opening_px": g.opening_px, "jaw_px": g.jaw_px}
            if profile is not None:
                loc = located(g)
                row["z_m"] = loc["p_C"][2] if loc else None
            rows.append(row)
        print_table(f"{plural(len(grasps), 'grasp')} in {ms:.0f} ms (top {min(args.top_k, len(grasps))})", rows)
        if js is not None:
            payload = {"grasps": [{**g.to_dict(), **located(g)} for g in grasps], "ms": ms}
            if profile is not None:
                payload["camera"] = {"profile": str(args.camera), **profile.to_dict()}
            if check is not None:
                payload["depth_check"] = check
            write_json(js, payload)
        print(f"wrote {args.out}")
        return 0

    return run(PROG, body)
