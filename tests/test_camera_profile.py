"""Camera profiles (perception/camera_profile.py) and ``grasp-station detect --camera``.

Round trip save -> load, the shipped profiles (the station's default camera exactly), one-line
errors naming file and field, depth units (16-bit millimetres, float metres, .npy) and the
sanity line, on a synthetic image pair with a tiny random-weight detector.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from cli_errors import one_line_error as _one_line

from perception.camera import CameraIntrinsics, depth_at
from perception.camera_profile import (
    CameraProfile,
    CameraProfileError,
    depth_sanity,
    load_profile,
    pose_from_xyz_rpy,
    read_depth_file,
    rotation_to_rpy,
    rpy_to_rotation,
    sanity_line,
    save_profile,
)

ROOT = Path(__file__).resolve().parents[1]
CAMERAS = ROOT / "models" / "cameras"


# ---- the profile --------------------------------------------------------------------------------
@pytest.mark.parametrize("X_WC", [None, "rpy", "generic"])
def test_round_trip(tmp_path, X_WC):
    pose = {None: None, "rpy": pose_from_xyz_rpy([0.5, -0.1, 0.9], [180.0, 0.0, -90.0]),
            "generic": pose_from_xyz_rpy([0.1, 0.2, 0.3], [12.5, -33.0, 171.0])}[X_WC]
    prof = CameraProfile(640, 480, 612.3, 611.9, 321.7, 238.2, 0.00025, (0.2, 1.5), pose, "cam")
    path = save_profile(prof, tmp_path / "p.yaml")
    back = load_profile(path)
    assert back == prof
    assert back.intrinsics == CameraIntrinsics(640, 480, 612.3, 611.9, 321.7, 238.2)
    assert back.depth_unit == "0.00025 m"
    assert save_profile(back, tmp_path / "q.yaml").read_text() == path.read_text()


def test_rpy_matches_drake():
    from pydrake.math import RollPitchYaw

    rng = np.random.default_rng(0)
    for _ in range(20):
        rpy = rng.uniform(-3, 3, 3)
        rpy[1] = rng.uniform(-1.5, 1.5)
        R = RollPitchYaw(rpy).ToRotationMatrix().matrix()
        assert np.allclose(rpy_to_rotation(rpy), R, atol=1e-12)
        assert np.allclose(rpy_to_rotation(rotation_to_rpy(R)), R, atol=1e-12)


def test_shipped_profiles():
    from station.sim.config import StationConfig

    cfg = StationConfig()
    st = load_profile(CAMERAS / "station_default.yaml")
    assert st.intrinsics == cfg.intrinsics == CameraIntrinsics(640, 480, 615.0, 615.0, 319.5, 239.5)
    assert st.depth_range_m == cfg.depth_range_m == (0.1, 2.0)
    assert st.depth_scale_m == 0.001 and st.depth_unit == "mm"
    assert np.array_equal(st.X_WC, cfg.X_WC)
    rs = load_profile(CAMERAS / "realsense_d415_640x480.yaml")
    assert (rs.width, rs.height, rs.depth_unit, rs.X_WC) == (640, 480, "mm", None)


GOOD = """camera_profile: 1
intrinsics: {width: 640, height: 480, fx: 615.0, fy: 615.0, cx: 319.5, cy: 239.5}
depth: {unit: mm, range_m: [0.1, 2.0]}
"""


@pytest.mark.parametrize("text, field", [
    ("intrinsics: {width: 640, height: 480, fy: 615, cx: 319.5, cy: 239.5}\n", "intrinsics.fx: missing"),
    (GOOD.replace("fx: 615.0", "fx: -615.0"), "intrinsics.fx: expected a number > 0"),
    (GOOD.replace("fx: 615.0", "fx: fast"), "intrinsics.fx: expected a number"),
    (GOOD.replace("width: 640", "width: 640.5"), "intrinsics.width: expected a whole number"),
    (GOOD.replace("unit: mm", "unit: cm"), "depth.unit: expected one of mm, m"),
    (GOOD.replace("unit: mm", "unit: mm, scale_m: 1.0"), "depth.scale_m: 1 m per step contradicts"),
    (GOOD.replace("[0.1, 2.0]", "[2.0, 0.1]"), "depth.range_m"),
    (GOOD.replace("depth:", "dpeth:"), "unknown field 'dpeth'"),
    (GOOD + "X_WC: {translation: [0, 0], rpy_deg: [0, 0, 0]}\n", "X_WC.translation: expected a list of 3"),
    (GOOD + "X_WC: [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n", "X_WC: the rotation part"),
    (GOOD + "X_WC: {translation: [0, 0, 1], rpy: [0, 0, 0]}\n", "X_WC: unknown field 'rpy'"),
    ("intrinsics: [1, 2\n", "not valid YAML"),
    ("", "empty file"),
    ("camera_profile: 2\n" + GOOD.split("\n", 1)[1], "camera_profile: format version 2"),
])
def test_bad_profiles_name_file_and_field(tmp_path, text, field):
    p = tmp_path / "cam.yaml"
    p.write_text(text)
    with pytest.raises(CameraProfileError) as e:
        load_profile(p)
    msg = str(e.value)
    assert str(p) in msg and field in msg and "\n" not in msg


# ---- depth files --------------------------------------------------------------------------------
def _depth_m(h=480, w=640):
    d = np.full((h, w), 0.8, np.float32)
    d[200:280, 280:360] = 0.74                      # a box on the table
    d[:, :16] = 0.0                                 # a missing strip: 2.5 %
    return d


def test_depth_units(tmp_path):
    d = _depth_m()
    png = tmp_path / "d.png"
    cv2.imwrite(str(png), np.round(d * 1000).astype(np.uint16))
    r = read_depth_file(png)
    assert np.allclose(r.depth_m, d, atol=1e-6) and "16-bit integer image: millimetres" in r.assumed
    tif = tmp_path / "d.tiff"
    cv2.imwrite(str(tif), d)
    r = read_depth_file(tif)
    assert np.array_equal(r.depth_m, d) and "32-bit float image: metres" in r.assumed
    cv2.imwrite(str(tif), d * 1000)
    r = read_depth_file(tif)
    assert np.allclose(r.depth_m, d, atol=1e-6) and "millimetres" in r.assumed and "float" in r.assumed
    npy = tmp_path / "d.npy"
    np.save(npy, d.astype(np.float64))
    assert "64-bit float .npy array: metres" in read_depth_file(npy).assumed
    np.save(npy, np.round(d * 10000).astype(np.uint16))
    r = read_depth_file(npy, 0.0001, "cam.yaml")
    assert np.allclose(r.depth_m, d, atol=1e-6) and "0.0001 m per step" in r.assumed and "cam.yaml" in r.assumed


def test_sanity_line_catches_a_wrong_scale():
    d = _depth_m()
    ok = depth_sanity(d, (0.1, 2.0))
    assert ok["median_m"] == pytest.approx(0.8) and ok["missing_fraction"] == pytest.approx(0.025)
    assert ok["suspect"] is None and "median 0.800 m, 2.5 % missing" in sanity_line(ok)
    bad = depth_sanity(d * 1000, (0.1, 2.0))         # millimetres read as metres
    assert "wrong depth scale" in sanity_line(bad) and bad["outside_range_fraction"] == 1.0
    assert "wrong depth scale" in sanity_line(depth_sanity(d / 1000))     # no range: plausibility
    assert depth_at(d, (320, 240)) == pytest.approx(0.74) and depth_at(d, (5, 5)) is None


# ---- grasp-station detect --camera --------------------------------------------------------------
@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    import torch

    from perception.config import get_config
    from perception.detector import Detector

    torch.set_num_threads(1)
    path = tmp_path_factory.mktemp("w") / "w.pt"
    Detector.from_config(get_config("default", input_size=160, rpn_post_nms_top_n_test=50,
                                    detections_per_img=50), seed=0).save(path)
    return path


@pytest.fixture()
def pair(tmp_path):
    rgb = np.full((480, 640, 3), 180, np.uint8)
    rgb[200:280, 280:360] = (40, 90, 200)
    cv2.imwrite(str(tmp_path / "rgb.png"), rgb[..., ::-1])
    cv2.imwrite(str(tmp_path / "depth.png"), np.round(_depth_m() * 1000).astype(np.uint16))
    return tmp_path / "rgb.png", tmp_path / "depth.png"


def _detect(weights, rgb, depth, out, *extra):
    from station.commands import detect

    return detect.main(["--weights", str(weights), "--rgb", str(rgb), "--depth", str(depth), "--out", str(out),
                        "--top-k", "3", *extra])


def test_detect_with_a_camera_profile(capsys, weights, pair, tmp_path):
    out, js = tmp_path / "vis.png", tmp_path / "g.json"
    rc = _detect(weights, *pair, out, "--camera", str(CAMERAS / "station_default.yaml"), "--json", str(js),
                 "--score-threshold", "0")
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "16-bit integer image: millimetres (x 0.001 m, from" in cap.out and "station_default.yaml" in cap.out
    assert "depth check: median 0.800 m, 2.5 % missing, 0.0 % outside 0.1-2 m  (plausible)" in cap.out
    assert out.is_file()
    res = json.loads(js.read_text())
    assert res["camera"]["name"] == "station_default" and res["depth_check"]["median_m"] == pytest.approx(0.8)
    located = [g for g in res["grasps"] if "p_C" in g]
    assert located, "no grasp was back-projected"
    for g in located:
        assert 0.7 < g["p_C"][2] < 0.85 and -0.05 < g["p_W"][2] < 0.1   # on the table (z_W = 0) or the box


def test_detect_without_profile_says_what_it_assumed(capsys, weights, pair, tmp_path):
    tif = tmp_path / "d.tiff"
    cv2.imwrite(str(tif), _depth_m())
    rc = _detect(weights, pair[0], tif, tmp_path / "vis.png")
    out = capsys.readouterr().out
    assert rc == 0 and "32-bit float image: metres" in out and "depth check: median 0.800 m" in out


def test_detect_wrong_scale_warns(capsys, weights, pair, tmp_path):
    prof = tmp_path / "m.yaml"
    prof.write_text(GOOD.replace("unit: mm", "unit: m"))
    rc = _detect(weights, *pair, tmp_path / "vis.png", "--camera", str(prof))
    cap = capsys.readouterr()
    assert "WARNING: median 800 m is outside the camera's range 0.1-2 m: wrong depth scale?" in cap.out
    assert rc == 2 and "millimetres given as metres?" in cap.err     # and the detector refuses it


@pytest.mark.parametrize("text, expected", [
    (GOOD.replace("fx: 615.0", "fx: 0"), "intrinsics.fx"),
    ("intrinsics: [1, 2\n", "not valid YAML"),
    (GOOD.replace("width: 640", "width: 1280"), "intrinsics are 1280x480, but the rgb image"),
])
def test_detect_bad_profile_is_one_line(capsys, weights, pair, tmp_path, text, expected):
    prof = tmp_path / "bad.yaml"
    prof.write_text(text)
    out = tmp_path / "vis.png"
    out.write_bytes(b"precious")
    rc = _detect(weights, *pair, out, "--camera", str(prof))
    _one_line(capsys, rc, "grasp-station detect:", expected)
    assert out.read_bytes() == b"precious"


def test_detect_profile_and_scale_conflict(capsys, weights, pair, tmp_path):
    rc = _detect(weights, *pair, tmp_path / "vis.png", "--camera", str(CAMERAS / "station_default.yaml"),
                 "--depth-scale", "0.001")
    _one_line(capsys, rc, "--depth-scale")
    rc = _detect(weights, *pair, tmp_path / "vis.png", "--camera", str(tmp_path / "none.yaml"))
    _one_line(capsys, rc, "none.yaml", "camera profile not found")
