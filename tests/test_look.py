"""The cornell look's settings, each on a seeded input: what each one changes, and its answers to
bad input (station/data/look.py, surfaces.py, closeups.py, appearance.py). No Drake rendering here;
the rendered views are tests/test_look_views.py."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from perception.camera import CameraIntrinsics, invert_pose, transform_points
from station.data import appearance as ap
from station.data import closeups, spec
from station.data.look import CORNELL, Look, look_preset, with_settings
from station.data.surfaces import paint_surfaces, table_xy


def test_no_look_records_nothing_new():
    d = spec.GenConfig(out="x").to_dict()
    assert "look" not in d and "look" not in spec.GenConfig(out="x").resume_key()
    assert look_preset("station") is None and look_preset("cornell") == CORNELL
    c = spec.GenConfig(out="x", look=CORNELL).to_dict()
    assert c["look"]["name"] == "cornell" and c["look"]["fill_fraction"] == [0.2, 0.5]
    assert spec.GenConfig(**c).look == CORNELL                       # a worker's copy: the same look


def test_settings_parse_and_refuse():
    look = with_settings(CORNELL, ["shadow_prob=0", "fill_fraction=0.3,0.6", "depth-sensor=realsense"])
    assert look.shadow_prob == 0 and look.fill_fraction == (0.3, 0.6) and look.depth_sensor == "realsense"
    for bad, text in ((["colour=1"], "expected NAME=VALUE"), (["shadow_prob"], "expected NAME=VALUE"),
                      (["shadow_prob=2"], "shadow_prob: expected a probability"),
                      (["shadow_prob=x"], "shadow_prob: expected a number"),
                      (["fill_fraction=0.3"], "fill_fraction: expected two numbers"),
                      (["fill_fraction=0.6,0.3"], "fill_fraction: expected 0 < low <= high"),
                      (["focal_px=nan,600"], "focal_px: expected finite numbers"),
                      (["depth_sensor=lidar"], "depth_sensor: one of realsense, kinect"),
                      (["objects_p=1,0"], "objects_p"),
                      (["blur_prob=0", "blur_prob=1"], "given twice")):
        with pytest.raises(ValueError, match=text):
            with_settings(CORNELL, bad)


def test_the_jaw_is_drawn_by_the_looks_convention():
    rule = CORNELL.jaw_rule(640, 480)
    assert rule(40.0) == pytest.approx(CORNELL.jaw_side_fraction * 480 + CORNELL.jaw_per_opening * 40.0)
    assert rule(80.0) > rule(40.0) > 0
    assert with_settings(CORNELL, ["jaw_side_fraction=0", "jaw_per_opening=0"]).jaw_rule(640, 480) is None
    # a manifest written before the setting existed: that look drew the projected finger width
    old = {k: v for k, v in CORNELL.to_dict().items() if not k.startswith("jaw_")}
    assert Look.from_dict(old).jaw_rule(640, 480) is None
    with pytest.raises(ValueError, match="jaw_per_opening: expected >= 0"):
        with_settings(CORNELL, ["jaw_per_opening=-1"])


def test_closeup_fills_the_asked_fraction():
    rng = np.random.default_rng(0)
    intr = CameraIntrinsics(fx=580.0, fy=580.0)
    centre = np.array([0.55, 0.0, 0.03])
    extent = 0.12
    ends = np.array([centre + [-extent / 2, 0, 0], centre + [extent / 2, 0, 0]])
    for _ in range(100):
        X = ap.closeup_camera(rng, centre, extent, intr.fx, 480, (0.2, 0.5), (0.1, 3.0), 20.0, 180.0, 0.0)
        assert np.degrees(np.arccos(-X[2, 2])) <= 20.0 + 1e-9
        uv = intr.project(transform_points(invert_pose(X), ends))
        assert np.allclose(intr.project(transform_points(invert_pose(X), centre[None]))[0],
                           [intr.cx, intr.cy], atol=1e-6)                # aimed at the object
        frac = np.hypot(*(uv[1] - uv[0])) / 480
        assert 0.15 < frac < 0.6                      # the fraction, give or take the tilt's foreshortening


def test_the_look_sets_the_image_pipeline():
    p = closeups.rgb_params(CORNELL)
    assert (p.exposure_range, p.jpeg_prob, p.blur_sigma_px) == (CORNELL.exposure_range, 0.6, CORNELL.blur_sigma_px)
    assert p.object_texture_prob == ap.RgbNoiseParams().object_texture_prob   # not a look setting


def test_dark_objects_as_often_as_asked():
    def dark_share(prob):
        cols = ap.sample_view(np.random.default_rng(0), range(400), np.eye(4), dark_prob=prob).object_rgba
        return np.mean([max(c[:3]) <= 0.15 for c in cols.values()])

    assert 0.07 < dark_share(0.12) < 0.17 and 0.19 < dark_share(CORNELL.dark_object_prob) < 0.31


def test_object_extent():
    pts = np.array([[-0.1, -0.02, 0.0], [0.1, 0.02, 0.05], [0.1, -0.02, 0.0], [-0.1, 0.02, 0.05]])
    X = np.eye(4)
    X[:3, 3] = [0.5, 0.1, 0.0]
    c, e = closeups.object_extent(pts, X)
    assert np.allclose(c, [0.5, 0.1, 0.025]) and e == pytest.approx(math.hypot(0.2, 0.04), rel=0.02)


def _grey(v=128):
    return np.full((96, 128, 3), v, np.uint8)


def _mean_rgb(params, seed):
    return ap.augment_rgb(_grey(), None, np.random.default_rng(seed), params).reshape(-1, 3).mean(0)


def test_white_balance_moves_the_mean_colour():
    base = ap.RgbNoiseParams(exposure_range=(1, 1), gamma_range=(1, 1), pixel_noise_sigma=0.0, blur_prob=0.0)
    off = dataclasses.replace(base, white_balance_sigma=0.0)
    on = dataclasses.replace(base, white_balance_sigma=CORNELL.white_balance_sigma)
    spread = [np.std([np.log(m[0] / m[2]) for m in (_mean_rgb(p, s) for s in range(20))]) for p in (off, on)]
    assert spread[0] < 0.03 and spread[1] > 0.08


def test_exposure_scales_the_brightness():
    dark = ap.RgbNoiseParams(exposure_range=(0.55, 0.55), white_balance_sigma=0.0)
    bright = ap.RgbNoiseParams(exposure_range=(1.5, 1.5), white_balance_sigma=0.0)
    assert _mean_rgb(bright, 0).mean() > 1.8 * _mean_rgb(dark, 0).mean()


def _pattern():
    img = np.zeros((96, 128, 3), np.uint8)
    img[:, ::4] = 220
    img[::6] = 40
    return img


def test_blur_and_jpeg_change_the_image():
    plain = ap.RgbNoiseParams(exposure_range=(1, 1), gamma_range=(1, 1), white_balance_sigma=0.0,
                              pixel_noise_sigma=0.0, blur_prob=0.0)
    sharp = ap.augment_rgb(_pattern(), None, np.random.default_rng(0), plain)
    blurred = ap.augment_rgb(_pattern(), None, np.random.default_rng(0),
                             dataclasses.replace(plain, blur_prob=1.0, blur_sigma_px=(1.5, 1.5)))
    sharpness = [cv2.Laplacian(cv2.cvtColor(x, cv2.COLOR_RGB2GRAY), cv2.CV_32F).var() for x in (sharp, blurred)]
    assert sharpness[1] < 0.2 * sharpness[0]
    jpeg = ap.augment_rgb(_pattern(), None, np.random.default_rng(0),
                          dataclasses.replace(plain, jpeg_prob=1.0, jpeg_quality=(30, 30)))
    diff = np.abs(jpeg.astype(int) - sharp.astype(int))
    assert 2 < diff.mean() < 40 and np.array_equal(jpeg, ap.jpeg_roundtrip(sharp, 30))
    assert np.array_equal(ap.augment_rgb(_pattern(), None, np.random.default_rng(0), plain), sharp)


def test_light_elevation_and_colour():
    lights = [lt for s in range(30) for lt in ap.random_lights(np.random.default_rng(s), (20, 30), 0.25)
              if lt.frame == "world"]
    elev = [np.degrees(np.arcsin(-lt.direction[2] / np.linalg.norm(lt.direction))) for lt in lights]
    assert min(elev) >= 20 - 1e-6 and max(elev) <= 30 + 1e-6
    assert min(lt.color.b() for lt in lights) < 0.85                 # warm lights (the station's: >= 0.92)


def test_kinect_depth_has_a_near_limit_and_a_wider_baseline():
    z = np.full((60, 80), 0.35, np.float32)
    assert (ap.depth_noise(z, None, 580.0, np.random.default_rng(0), ap.DEPTH_SENSORS["kinect"]) == 0).all()
    assert (ap.depth_noise(z, None, 580.0, np.random.default_rng(0), ap.DEPTH_SENSORS["realsense"]) > 0).mean() > 0.8
    box = np.full((120, 200), 0.8, np.float32)
    box[40:80, 60:140] = 0.7                                           # 10 cm proud: a stereo shadow on its right
    shadow = [(ap.depth_noise(box, None, 580.0, np.random.default_rng(0), ap.DEPTH_SENSORS[k])
               [50:70, 140:152] == 0).sum() for k in ("realsense", "kinect")]
    assert shadow[1] > shadow[0] + 20


def _top_view(h=240, w=320):
    """A camera 0.5 m above the table looking straight down (2.5 mm a pixel), a 30 px object
    square in the middle, the top rows showing nothing (the wall)."""
    intr = CameraIntrinsics(w, h, 200.0, 200.0, (w - 1) / 2, (h - 1) / 2)
    X = ap.look_at([0.0, 0.0, 0.5], [0.0, 0.0, 0.0])
    depth = np.full((h, w), 0.5, np.float32)
    depth[:10] = np.nan
    label = np.zeros((h, w), np.uint16)
    label[h // 2 - 15:h // 2 + 15, w // 2 - 15:w // 2 + 15] = 7
    rgb = np.full((h, w, 3), 100, np.uint8)
    rgb[label == 7] = (200, 30, 30)
    return rgb, label, depth, intr, X


def test_table_xy_back_projects_onto_the_plane():
    _, _, depth, intr, X = _top_view()
    xy = table_xy(depth, intr, X, np.array([120 * 320 + 160, 230 * 320 + 310]))
    assert np.allclose(xy[0], [0.0, 0.0], atol=0.002)
    assert np.hypot(*(xy[1] - xy[0])) == pytest.approx(0.5 * math.hypot(150, 110) / 200, rel=0.02)


def _paint(rgb, label, depth, intr, X, board_prob, side, wall_prob, seed=0):
    return paint_surfaces(rgb, label, depth, intr, X, (100 / 255,) * 3 + (1,), (0.0, 0.0),
                          np.random.default_rng(seed), board_prob, (side, side), wall_prob)


def test_board_floor_and_wall_are_painted_around_the_objects():
    rgb, label, depth, intr, X = _top_view()
    for seed in range(3):
        out = _paint(rgb, label, depth, intr, X, 1.0, 0.3, 1.0, seed)
        assert np.array_equal(out[label == 7], rgb[label == 7])       # objects untouched
        near = out[100:104, 140:180].reshape(-1, 3).astype(float)     # the board, beside the object
        corners = np.concatenate([out[200:, :40], out[200:, -40:]]).reshape(-1, 3).astype(float)
        assert near.std(0).max() < 8, seed                             # a plain board
        assert np.abs(near.mean(0) - corners.mean(0)).max() > 10 or corners.std(0).max() > 8
        assert not np.array_equal(out[:10], rgb[:10])                  # the wall
    assert np.array_equal(_paint(rgb, label, depth, intr, X, 0.0, 0.3, 0.0), rgb)   # probabilities 0
    shaded = rgb.copy()
    shaded[200:] //= 2                                                 # a shadow on the table
    half = _paint(shaded, label, depth, intr, X, 1.0, 2.0, 0.0)
    full = _paint(rgb, label, depth, intr, X, 1.0, 2.0, 0.0)
    assert half[200:].mean() == pytest.approx(full[200:].mean() / 2, rel=0.05)   # shading kept


def test_scene_plan_follows_the_look():
    cfg = spec.GenConfig(out="x", look=Look())
    sizes = [len(spec.scene_plan(cfg, s)[1]) for s in range(300)]
    assert min(sizes) >= 1 and max(sizes) <= 4
    assert 0.6 < np.mean(np.asarray(sizes) == 1) < 0.8
    single = spec.GenConfig(out="x", look=with_settings(CORNELL, ["objects_p=0,1"]))
    assert all(len(spec.scene_plan(single, s)[1]) == 1 for s in range(50))
