"""Checkerboard calibration: corner order, the geometry helpers, the default world's goals, and
OpenCV's own calibration photographs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.common.board import board_points
from pipeline.render.board import rotation_xyz
from pipeline.vision.calibration import (
    CalibrationError,
    backproject_to_plane,
    calibrate,
    fit_rigid_2d,
    order_by_marker,
    project,
    rotation_angle_deg,
)


def test_board_points_are_row_major_along_x():
    pts = board_points((4, 6), 30.0)
    assert pts.shape == (24, 3)
    np.testing.assert_array_equal(pts[:5], [[0, 0, 0], [30, 0, 0], [60, 0, 0], [90, 0, 0], [0, 30, 0]])


@pytest.mark.parametrize("flip_rows, flip_cols", [(False, False), (True, False), (False, True), (True, True)])
def test_marker_fixes_corner_1_whatever_end_opencv_starts_at(flip_rows, flip_cols):
    nx, ny = 4, 6
    j, i = np.mgrid[0:ny, 0:nx]
    true = np.column_stack([100 + 20.0 * i.ravel(), 50 + 20.0 * j.ravel()])
    grid = true.reshape(ny, nx, 2)
    if flip_rows:
        grid = grid[::-1]
    if flip_cols:
        grid = grid[:, ::-1]
    marker = np.array([[100 - 25.0, 50 - 25.0]])  # beside corner 1, on the margin
    np.testing.assert_array_equal(order_by_marker(grid.reshape(-1, 2), (nx, ny), marker, "test"), true)


def test_missing_or_far_marker_is_an_error():
    corners = board_points((4, 6), 20.0)[:, :2] + 100
    with pytest.raises(CalibrationError, match="no corner-1 marker"):
        order_by_marker(corners, (4, 6), None, "check_ext.jpg")
    with pytest.raises(CalibrationError, match="cannot fix corner 1"):
        order_by_marker(corners, (4, 6), np.array([[1000.0, 1000.0]]), "check_ext.jpg")


def test_fewer_than_three_views_refused():
    obj = board_points((4, 6), 30.0)
    with pytest.raises(CalibrationError, match="at least 3"):
        calibrate([obj, obj], [obj[:, :2], obj[:, :2]], (640, 480), "k1k2")


def test_rigid_fit_recovers_a_known_transform(rng):
    a = rng.uniform(-1, 1, (30, 2))
    th = 0.3
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    b = a @ R.T + [0.5, -0.2]
    Rf, tf = fit_rigid_2d(a, b)
    np.testing.assert_allclose(Rf, R, atol=1e-12)
    np.testing.assert_allclose(tf, [0.5, -0.2], atol=1e-12)


def test_backprojection_inverts_projection():
    K = np.array([[460.0, 0, 320], [0, 460.0, 240], [0, 0, 1]])
    dist = np.array([-0.02, 0.004, 0.0005, -0.0003, 0.0])
    R = rotation_xyz(120.0, 10.0, 5.0)
    t = np.array([-50.0, 80.0, 900.0])
    X = np.column_stack([np.random.default_rng(1).uniform(-200, 400, (20, 2)), np.zeros(20)])
    px = project(X, R, t, K, dist)
    np.testing.assert_allclose(backproject_to_plane(px, K, dist, R, t), X[:, :2], atol=1e-3)


def test_rotation_angle():
    assert rotation_angle_deg(np.eye(3), rotation_xyz(0, 0, 30)) == pytest.approx(30.0)


@pytest.fixture(scope="module")
def default_calibration(tmp_path_factory):
    """The calibration stage on the default world's check images (default render config)."""
    import json

    from pipeline import io, layout
    from pipeline.render.checks import build_checks
    from pipeline.render.floore import floor_camera
    from pipeline.render.raycast import SensorModel
    from pipeline.stages.render_scene import RenderConfig
    from tests.conftest import run_stage

    r = RenderConfig()
    folder = tmp_path_factory.mktemp("checks")
    cam = floor_camera("floor6", r.image_width, r.image_height, r.focal_px, r.distortion)
    sensor = SensorModel(vignetting=r.vignetting, noise_sigma=r.noise_sigma, supersample=r.supersample)
    scene = build_checks(seed=0, camera=cam, tile_size_m=0.31, sensor=sensor)
    for name, img in scene.images.items():
        io.write_image(folder / f"{name}.jpg", img, jpeg_quality=r.jpeg_quality)
    io.write_json(folder / layout.TRUTH_CALIBRATION, scene.truth)
    out = tmp_path_factory.mktemp("calibration_out")
    run_stage(
        "calibration",
        {"views": sorted(folder.glob("check[0-9]*.jpg")), "truth": folder / layout.TRUTH_CALIBRATION},
        {"k": out / "sec4_1.mat", "metrics": out / "calibration.json", "rrd": out / "c.rrd"},
    )
    return json.loads((out / "calibration.json").read_text())


def test_default_world_intrinsics_meet_the_goals(default_calibration):
    m = default_calibration
    assert m["n_views"] == 8 and m["skipped_views"] == []
    assert m["fx_rel_error"] <= 0.005 and m["fy_rel_error"] <= 0.005
    assert m["cx_error_px"] <= 2.0 and m["cy_error_px"] <= 2.0


def _reference_calibration(files):
    """A direct OpenCV calibration, as the shared data's README describes it."""
    obj = np.zeros((9 * 6, 3), np.float32)
    obj[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2)
    objs, imgs, size = [], [], None
    for f in files:
        g = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        size = g.shape[::-1]
        ok, c = cv2.findChessboardCorners(g, (9, 6))
        if ok:
            c = cv2.cornerSubPix(
                g,
                c.reshape(-1, 1, 2),
                (11, 11),
                (-1, -1),
                (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3),
            )
            objs.append(obj)
            imgs.append(c)
    rms, K, *_ = cv2.calibrateCamera(objs, imgs, size, None, None)
    return rms, K


def test_opencv_sample_photographs_through_the_pipeline(tmp_path):
    """A user's folder of real photographs: kind calibration, a glob, the board in config, with
    the detector and window the direct calibration of the data's README uses (quad detector,
    cornerSubPix winSize 11). The result agrees with that direct cv2.calibrateCamera on the same
    images within 0.5 %."""
    from tests.conftest import shared_data, snakemake, write_config

    folder = shared_data("opencv_chessboard")
    files = sorted(folder.glob("left*.jpg"))
    cfg = write_config(
        tmp_path / "c.yaml",
        {
            "scenes": {"opencv": {"source": "folder", "kind": "calibration", "path": str(folder)}},
            "calibration": {
                "images_glob": "left*.jpg",
                "squares_x": 10,
                "squares_y": 7,
                "square_mm": 1.0,
                "corner_order": "opencv",
                "detector": "classic",
                "winx": 11,
                "winy": 11,
            },
        },
    )
    snakemake(tmp_path, configfile=cfg)
    from pipeline import io

    m = io.read_json(tmp_path / "results" / "opencv" / "metrics" / "calibration.json")
    assert m["n_views"] == len(files)
    K = np.asarray(m["k"])
    _, K_ref = _reference_calibration(files)
    for i, j in ((0, 0), (1, 1), (0, 2), (1, 2)):
        assert abs(K[i, j] - K_ref[i, j]) <= 0.005 * abs(K_ref[i, j]), (i, j, K[i, j], K_ref[i, j])
    # a calibration-only scene makes no extrinsics
    assert not (tmp_path / "results" / "opencv" / "deliverables" / "sec4_2.mat").exists()
