"""Checkerboard calibration: corner order, the geometry helpers, the default world's goals,
OpenCV's own calibration photographs, and how good a calibration is (the covariance of its
parameters against OpenCV, the projection uncertainty against a Monte Carlo of
re-calibrations, the corners' coverage, the differencing of two models, the cross-validation
of two halves of the views)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.common.board import board_points
from pipeline.render.board import rotation_xyz
from pipeline.vision.calibration import (
    Calibration,
    CalibrationError,
    FitLimits,
    backproject_to_plane,
    board_size_hint,
    calibrate,
    check_image_size,
    check_origin,
    fit_problems,
    fit_rigid_2d,
    order_by_marker,
    outlier_views,
    project,
    rotation_angle_deg,
)
from pipeline.vision.calibration_uncertainty import (
    REGIONS,
    alternate_halves,
    corner_counts,
    cross_validate,
    empty_regions,
    fit_rotation,
    parameter_covariance,
    projection_covariance,
    projection_difference,
    projection_jacobian,
    unproject,
    worst_direction_std,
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
def default_calibration_run(tmp_path_factory):
    """The calibration stage on the default world's check images (default render config): the
    folder of its outputs."""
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
        {
            "k": out / "sec4_1.mat",
            "metrics": out / "calibration.json",
            "rrd": out / "c.rrd",
            "uncertainty": out / "calibration_uncertainty.png",
            "residuals": out / "calibration_residuals.png",
            "camera": out / "camera.json",
        },
    )
    return out


@pytest.fixture(scope="module")
def default_calibration(default_calibration_run):
    import json

    return json.loads((default_calibration_run / "calibration.json").read_text())


def test_default_world_intrinsics_meet_the_goals(default_calibration):
    m = default_calibration
    assert m["n_views"] == 8 and m["skipped_views"] == []
    assert m["fx_rel_error"] <= 0.005 and m["fy_rel_error"] <= 0.005
    assert m["cx_error_px"] <= 2.0 and m["cy_error_px"] <= 2.0


def test_default_world_reports_how_good_the_calibration_is(default_calibration_run, default_calibration):
    """The uncertainty at the named pixels and the worst over the grid (which holds the image
    corners), the coverage (every corner counted once) and the cross-validation of the
    8 views' halves, with the figures written."""
    m = default_calibration
    u = m["projection_uncertainty_px"]
    assert u["distance_m"] == 1.0
    for where in ("at_infinity", "at_distance"):
        named = [u[where][n] for n in ("centre", "top-left", "top-right", "bottom-left", "bottom-right")]
        assert all(0 < v <= u[where]["worst"] for v in named), u[where]
    assert sum(m["corners_per_region"].values()) == m["n_views"] * 4 * 6
    assert m["regions_without_corners"] == [r for r, n in m["corners_per_region"].items() if n == 0]
    cv = m["cross_validation"]
    assert cv["views_a"] == ["check1.jpg", "check3.jpg", "check5.jpg", "check7.jpg"]
    assert cv["agrees"] == all(r <= cv["tolerance"] for r in cv["ratio"].values())
    for name in ("calibration_uncertainty.png", "calibration_residuals.png"):
        img = cv2.imread(str(default_calibration_run / name))
        assert img is not None and img.shape[0] > 400, name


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
    cornerSubPix winSize 11), and, as it does, every view kept: left02.jpg's misplaced corners
    (6 times the median view's RMS) would be refused at the default outlier_rms_factor of 3.
    The result agrees with that direct cv2.calibrateCamera on the same images within 0.5 %."""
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
                "outlier_rms_factor": 10.0,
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
    # a calibration-only scene makes no extrinsics, but says how good the intrinsics are
    assert not (tmp_path / "results" / "opencv" / "deliverables" / "sec4_2.mat").exists()
    for name in ("calibration_uncertainty.png", "calibration_residuals.png"):
        assert (tmp_path / "results" / "opencv" / "deliverables" / name).stat().st_size > 0, name
    assert m["projection_uncertainty_px"]["at_infinity"]["worst"] > 0
    assert m["cross_validation"]["views_a"] == [f.name for f in files[::2]]


# --- refusal of an implausible fit -------------------------------------------------------------

LIMITS = FitLimits(max_rms_px=2.0, max_view_rms_px=3.0, focal_range_widths=(0.2, 25.0))


def _cal(fx=460.0, fy=460.0, cx=320.0, cy=240.0, rms=0.3, views=(0.3, 0.3, 0.3)) -> Calibration:
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    z = np.zeros(3)
    return Calibration(K, np.zeros(5), rms, list(views), [z] * len(views), [z] * len(views), np.zeros(4), np.zeros(5))


@pytest.mark.parametrize(
    "cal, fragments",
    [
        (_cal(rms=2.5), ["RMS reprojection error 2.50 px", "calibration.max_rms_px = 2"]),
        (_cal(views=(0.3, 3.4, 0.3)), ["b.jpg 3.40 px", "calibration.max_view_rms_px = 3"]),
        (_cal(fx=640 * 30.0), ["fx = 19200 px = 30.00 x the image width 640 px", "calibration.focal_range_widths"]),
        (_cal(fy=640 * 0.1), ["fy = 64 px = 0.10 x", "calibration.focal_range_widths = [0.2, 25]"]),
        (_cal(cx=-5.0), ["principal point (-5, 240) px outside the 640 x 480 image"]),
        (_cal(cy=480.0), ["principal point (320, 480) px outside"]),
    ],
)
def test_an_implausible_fit_is_named_with_its_value_limit_and_key(cal, fragments):
    problems = fit_problems(cal, (640, 480), LIMITS, ["a.jpg", "b.jpg", "c.jpg"])
    assert len(problems) == 1, problems
    for f in fragments:
        assert f in problems[0], (f, problems[0])


def test_a_plausible_fit_has_no_problems_at_the_limits():
    # each value exactly at its limit is still plausible (the limits are inclusive)
    cal = _cal(fx=0.2 * 640, fy=25.0 * 640, cx=0.0, cy=479.0, rms=2.0, views=(3.0, 0.1, 0.1))
    assert fit_problems(cal, (640, 480), LIMITS, ["a", "b", "c"]) == []


def test_the_board_size_the_views_show_is_read_whatever_size_is_given():
    """OpenCV's samples show a board of 10 x 7 squares (the data's README); the larger-board
    search finds it in most views (9 of 12), as OpenCV's detector of the exact 9 x 6 inner
    corners does (10 of 12 with its default flags)."""
    from pipeline.vision.calibration import seen_board_sizes
    from tests.conftest import shared_data

    files = sorted(shared_data("opencv_chessboard").glob("left*.jpg"))
    seen = seen_board_sizes(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) for f in files)
    exact = sum(cv2.findChessboardCornersSB(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE), (9, 6))[0] for f in files)
    assert max(seen, key=seen.get) == (10, 7) and 2 * seen[(10, 7)] >= len(files) and 2 * exact >= len(files)


@pytest.mark.parametrize(
    "given, n_given, counts, expected",
    [
        (
            (9, 6),
            3,
            {(10, 7): 10, (9, 7): 2, (8, 6): 11},
            "these count squares, not inner corners: did you mean 10 x 7?",
        ),
        ((11, 8), 0, {(10, 7): 12}, "these count squares, not the lines between them: did you mean 10 x 7?"),
        ((5, 6), 1, {(5, 7): 8, (4, 6): 8}, "count the squares on each side again: did you mean 5 x 7?"),
        ((5, 7), 8, {(4, 6): 8, (6, 8): 0}, None),  # smaller sub-boards found as often: no hint
        ((9, 6), 0, {(10, 7): 2}, None),  # found in fewer than half of the 12 views: not "many"
    ],
)
def test_board_size_hint_names_the_largest_size_found_in_many_views(given, n_given, counts, expected):
    hint = board_size_hint(given, n_given, counts, 12 if given[0] > 6 else 8)
    if expected is None:
        assert hint is None
    else:
        assert hint is not None and hint.endswith(expected), hint
        assert f"{given[0]} x {given[1]} finds the board in {n_given} of" in hint


def test_outlier_views_exceed_the_factor_times_the_median():
    assert outlier_views([0.2, 0.21, 0.19, 0.2, 0.7], 3.0) == [4]  # median 0.2, limit 0.6
    assert outlier_views([0.2, 0.21, 0.19, 0.2, 0.59], 3.0) == []


def test_extrinsics_view_of_another_size_is_refused_naming_both_sizes():
    with pytest.raises(
        CalibrationError, match=r"check_ext.jpg: 1280 x 960 px, but the calibration views are 640 x 480 px"
    ):
        check_image_size((1280, 960), (640, 480), "check_ext.jpg")
    check_image_size((640, 480), (640, 480), "check_ext.jpg")
    with pytest.raises(CalibrationError, match=r"480 x 640 px, .*640 x 480 px; it is turned a quarter turn .*EXIF orientation"):
        check_image_size((480, 640), (640, 480), "check_ext.jpg")


def test_failed_origin_check_names_distance_key_and_cause():
    with pytest.raises(
        CalibrationError, match=r"805.0 px .* calibration.origin_check_tol_px = 1; .*fits none of its corners"
    ):
        check_origin(805.0, 1.0, 300.0, "check_ext.jpg")
    with pytest.raises(CalibrationError, match="corner 1 alone"):
        check_origin(3.0, 1.0, 0.2, "check_ext.jpg")
    check_origin(0.5, 1.0, 0.2, "check_ext.jpg")


# --- parameter uncertainty -------------------------------------------------------------------


def _synthetic_views(K, dist, noise_px, rng):
    """Exact projections of the seed's board at the rendered world's held poses, plus Gaussian
    noise of ``noise_px`` per coordinate."""
    from pipeline.render.board import HELD_POSES, BoardSpec, held_pose_in_camera

    spec = BoardSpec()
    obj = board_points(spec.inner, 30.0)
    views = []
    for pose in HELD_POSES:
        R, t = held_pose_in_camera(spec, pose)
        px = project(obj, R, 1000.0 * t, K, dist)
        views.append(px + rng.normal(0.0, noise_px, px.shape))
    return obj, views


def test_per_view_rms_is_the_reprojection_rms_of_each_view(rng):
    K = np.array([[460.0, 0, 322.5], [0, 460.0, 237.5], [0, 0, 1]])
    obj, views = _synthetic_views(K, np.zeros(5), 0.3, rng)
    cal = calibrate([obj] * len(views), views, (640, 480), "k1k2p1p2k3")
    for v, rv, tv, e in zip(views, cal.rvecs, cal.tvecs, cal.per_view_rms_px):
        R, _ = cv2.Rodrigues(rv)
        resid = project(obj, R, tv.ravel(), cal.K, cal.dist) - v
        assert e == pytest.approx(np.sqrt(np.mean(np.sum(resid**2, axis=1))), rel=1e-5)
    # the overall RMS is the root of the mean of the views' squared RMS (equal corner counts)
    assert cal.rms_px == pytest.approx(np.sqrt(np.mean(np.square(cal.per_view_rms_px))), rel=1e-5)


def test_standard_deviations_match_the_spread_over_repeated_noise():
    """The reported sigma (from one fit's residual) against the spread of the estimates over
    200 independent noise draws: with independent Gaussian corner noise, the linearised
    covariance is accurate, and the sample standard deviation of 200 draws is within 10 % of
    the true one (2 standard errors); 20 % allows for the linearisation."""
    K = np.array([[460.0, 0, 322.5], [0, 460.0, 237.5], [0, 0, 1]])
    dist = np.array([-0.015, 0.003, 0.0004, -0.0003, 0.0])
    rng = np.random.default_rng(7)
    est, sig = [], []
    for _ in range(200):
        obj, views = _synthetic_views(K, dist, 0.3, rng)
        cal = calibrate([obj] * len(views), views, (640, 480), "k1k2p1p2k3")
        est.append([cal.K[0, 0], cal.K[1, 1], cal.K[0, 2], cal.K[1, 2]])
        sig.append(cal.std_K)
    spread = np.std(est, axis=0, ddof=1)
    reported = np.sqrt(np.mean(np.square(sig), axis=0))
    np.testing.assert_allclose(reported, spread, rtol=0.2)


def test_true_K_within_3_sigma_over_rendered_seeds():
    """The calibration views rendered with seeds 0-9 (320 x 240, one sample per pixel, the
    default sensor and JPEG quality), calibrated with the default settings; the true K (the
    renderer's camera) against each fit's fx, fy, cx, cy and their standard deviations.

    If the corner errors were independent, zero-mean Gaussian noise, 3 sigma would cover 99.7 %
    of the 40 cases: 0.1 misses expected, and at most 1 allowed (P(2 or more) = 0.6 %). The seeds
    change the floor texture and the sensor noise, not the poses, so a systematic corner error
    (the sector detector's bias on an aliased render) repeats in every seed: it is covered only
    because it enters sigma through the residual."""
    from pipeline.render.checks import render_held_views
    from pipeline.render.floore import floor_camera
    from pipeline.render.raycast import SensorModel
    from pipeline.stages.calibration import CalibrationConfig
    from pipeline.stages.render_scene import RenderConfig
    from pipeline.vision.calibration import find_corners

    r = RenderConfig(image_width=320, image_height=240, supersample=1)
    cfg = CalibrationConfig()
    cam = floor_camera("floor6", r.image_width, r.image_height, r.focal_px * r.image_width / 640, r.distortion)
    sensor = SensorModel(vignetting=r.vignetting, noise_sigma=r.noise_sigma, supersample=r.supersample)
    inner = (cfg.squares_x - 1, cfg.squares_y - 1)
    obj = board_points(inner, cfg.square_mm)
    truth = np.array([cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]])
    z = []
    for seed in range(10):
        images, _ = render_held_views(seed=seed, camera=cam, tile_size_m=0.31, sensor=sensor)
        corners = []
        for img in images.values():
            _, buf = cv2.imencode(
                ".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, r.jpeg_quality]
            )
            gray = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
            corners.append(find_corners(gray, inner, (cfg.winx, cfg.winy), cfg.detector))
        assert all(c is not None for c in corners), seed
        cal = calibrate([obj] * len(corners), corners, (r.image_width, r.image_height), cfg.distortion_model)
        est = np.array([cal.K[0, 0], cal.K[1, 1], cal.K[0, 2], cal.K[1, 2]])
        z.append((est - truth) / cal.std_K)
    z = np.abs(np.array(z))
    assert np.count_nonzero(z > 3.0) <= 1, np.round(z, 2)


def _sample_config(**kw):
    from pipeline.stages.calibration import CalibrationConfig

    board = {"squares_x": 10, "squares_y": 7, **kw}  # the data's README: 10 x 7 squares
    return CalibrationConfig(images_glob="left*.jpg", square_mm=1.0, corner_order="opencv", **board)


def test_opencv_samples_with_inner_corners_for_squares_are_refused_with_the_hint():
    """OpenCV's sample board (10 x 7 squares, the data's README) given as its inner corners,
    9 x 6: OpenCV's sector-based detector does return 8 x 5 grids in some views, but each of
    them lies more than 5 px off the true corners (OpenCV's own 9 x 6 detection), so none is
    used; the refusal says so and the hint names the printed size."""
    from pipeline.stages.calibration import intrinsics
    from tests.conftest import shared_data

    files = sorted(shared_data("opencv_chessboard").glob("left*.jpg"))
    cfg = _sample_config(squares_x=9, squares_y=6)
    with pytest.raises(CalibrationError) as err:
        intrinsics(files, cfg)
    msg = str(err.value)
    assert "\n" not in msg
    wrong = 0
    for f in files:
        g = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        ok, c = cv2.findChessboardCornersSB(g, (8, 5))
        ok9, c9 = cv2.findChessboardCornersSB(g, (9, 6))
        if ok and ok9:
            d = np.linalg.norm(c.reshape(-1, 2)[:, None] - c9.reshape(-1, 2)[None], axis=2).min(axis=1)
            wrong += d.max() > 5.0
    assert wrong >= 1  # the detections the grid check turns away
    assert msg.startswith(f"0 usable view(s) of {len(files)}"), msg
    assert msg.endswith("these count squares, not inner corners: did you mean 10 x 7?"), msg


def _quad_views(files):
    """OpenCV's own calibration of its samples with the quad detector and an 11 x 11
    cornerSubPix window: the board points, each view's corners and each view's RMS
    (cv2.calibrateCameraExtended)."""
    obj = board_points((9, 6), 1.0).astype(np.float32)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    imgs = []
    for f in files:
        g = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        ok, c = cv2.findChessboardCorners(g, (9, 6))
        assert ok, f
        imgs.append(cv2.cornerSubPix(g, c, (11, 11), (-1, -1), crit))
    *_, per_view = cv2.calibrateCameraExtended([obj] * len(imgs), imgs, (640, 480), None, None)
    return obj, imgs, per_view.ravel()


def test_an_outlier_view_is_refused_when_not_dropped():
    """The same samples and detector without drop_outlier_views: the calibration is refused,
    naming each view whose RMS in a direct cv2.calibrateCameraExtended exceeds 3 x the median
    (and the floor of a sharp board's 0.5 px) and telling the way out."""
    from pipeline.stages.calibration import OUTLIER_FLOOR_PX, intrinsics
    from pipeline.vision.calibration import CalibrationError
    from tests.conftest import shared_data

    files = sorted(shared_data("opencv_chessboard").glob("left*.jpg"))
    *_, per_view = _quad_views(files)
    out = [f.name for f, e in zip(files, per_view) if e > 3.0 * np.median(per_view) and e > OUTLIER_FLOOR_PX]
    assert out  # else this test shows nothing
    with pytest.raises(CalibrationError) as err:
        intrinsics(files, _sample_config(detector="classic", winx=11, winy=11))
    msg = str(err.value)
    named = sorted(f.name for f in files if f"{f} (" in msg)
    assert named == sorted(out), msg
    assert "calibration.outlier_rms_factor = 3" in msg and "calibration.drop_outlier_views: true" in msg
    assert "calibration.detector: sb" in msg
    # the sector detector finds the same boards to within 1.5 times the median: nothing refused
    assert intrinsics(files, _sample_config()).cal.rms_px < 0.5


def test_drop_outlier_views_refits_without_the_views_above_the_factor():
    """The quad detector with an 11 x 11 window on OpenCV's samples: the views whose RMS in a
    direct cv2.calibrateCameraExtended exceeds 3 x the median (and a sharp board's 0.5 px) are
    dropped, and the re-fit equals a direct calibration of the rest."""
    from pipeline.stages.calibration import OUTLIER_FLOOR_PX, intrinsics
    from tests.conftest import shared_data

    files = sorted(shared_data("opencv_chessboard").glob("left*.jpg"))
    cfg = _sample_config(detector="classic", winx=11, winy=11, drop_outlier_views=True)
    obj, imgs, per_view = _quad_views(files)
    out = (per_view > 3.0 * np.median(per_view)) & (per_view > OUTLIER_FLOOR_PX)
    assert out.any()  # else this test shows nothing
    fit = intrinsics(files, cfg)
    assert sorted(fit.dropped) == sorted(f.name for f, o in zip(files, out) if o)
    keep = [c for c, o in zip(imgs, out) if not o]
    _, K_ref, *_ = cv2.calibrateCamera([obj] * len(keep), keep, (640, 480), None, None)
    np.testing.assert_allclose(fit.cal.K, K_ref, rtol=1e-6)


# --- projection uncertainty, coverage, differencing and cross-validation ------------------------

#: the synthetic camera: the rendered world's focal length at 640 x 480, a mild distortion
K_TRUE = np.array([[460.0, 0, 322.5], [0, 460.0, 237.5], [0, 0, 1]])
DIST_TRUE = np.array([-0.015, 0.003, 0.0004, -0.0003, 0.0])
SIZE = (640, 480)
MODEL = "k1k2p1p2k3"


def _true_poses():
    """The rendered world's held board poses (camera from board, translations in mm)."""
    from pipeline.render.board import HELD_POSES, BoardSpec, held_pose_in_camera

    spec = BoardSpec()
    poses = [held_pose_in_camera(spec, p) for p in HELD_POSES]
    return board_points(spec.inner, 30.0), [(R, 1000.0 * t) for R, t in poses]


def _noisy_views(obj, poses, noise_px, rng):
    """OpenCV's exact projections of the board at ``poses`` plus Gaussian noise of
    ``noise_px`` per coordinate: the stated noise model of the Monte Carlo."""
    views = []
    for R, t in poses:
        px = project(obj, R, t, K_TRUE, DIST_TRUE)
        views.append(px + rng.normal(0.0, noise_px, px.shape))
    return views


def test_parameter_covariance_gives_opencvs_standard_deviations(rng):
    """The diagonal of sigma^2 (J^T J)^-1 from this module's Jacobian equals OpenCV's
    stdDeviationsIntrinsics (calibrateCameraExtended's own Jacobian of the same fit)."""
    obj, poses = _true_poses()
    views = _noisy_views(obj, poses, 0.3, rng)
    cal = calibrate([obj] * len(views), views, SIZE, MODEL)
    std = parameter_covariance(obj, views, cal, MODEL).intrinsics_std()
    ours = [std[n] for n in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")]
    np.testing.assert_allclose(ours, np.concatenate([cal.std_K, cal.std_dist]), rtol=1e-3)


def test_opencv_samples_covariance_gives_opencvs_standard_deviations():
    """The same on OpenCV's sample photographs (the quad detector, an 11 x 11 window, the
    data's README board of 9 x 6 inner corners)."""
    from tests.conftest import shared_data

    obj, views = _sample_detections(shared_data("opencv_chessboard"))
    cal = calibrate([obj] * len(views), views, (640, 480), MODEL)
    std = parameter_covariance(obj, views, cal, MODEL).intrinsics_std()
    ours = [std[n] for n in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")]
    np.testing.assert_allclose(ours, np.concatenate([cal.std_K, cal.std_dist]), rtol=1e-3)


def _sample_detections(folder):
    obj = board_points((9, 6), 1.0)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    views = []
    for f in sorted(folder.glob("left*.jpg")):
        g = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        ok, c = cv2.findChessboardCorners(g, (9, 6))
        assert ok, f
        views.append(cv2.cornerSubPix(g, c, (11, 11), (-1, -1), crit).reshape(-1, 2).astype(np.float64))
    return obj, views


def _fixed_point_projections(cal, obj_poses, p_cam_true, at_infinity: bool):
    """The re-projection, by the calibration ``cal``, of camera-frame points ``p_cam_true``
    ``(M, 3)`` fixed to the true boards: carried into each true board frame, out through
    each fitted pose, averaged (mrcal's fixed frame), projected with the fitted intrinsics."""
    acc = np.zeros_like(p_cam_true)
    for (R_true, t_true), rv, tv in zip(obj_poses, cal.rvecs, cal.tvecs):
        R_fit, _ = cv2.Rodrigues(rv)
        if at_infinity:
            acc += (p_cam_true @ R_true) @ R_fit.T
        else:
            acc += ((p_cam_true - t_true) @ R_true) @ R_fit.T + tv.ravel()
    p_fit = acc / len(obj_poses)
    pts, _ = cv2.projectPoints(p_fit.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cal.K, cal.dist)
    return pts.reshape(-1, 2)


@pytest.mark.parametrize("distance_mm", [None, 1000.0], ids=["infinity", "1 m"])
def test_projection_uncertainty_matches_a_monte_carlo_of_recalibrations(distance_mm):
    """Monte Carlo of the stated model: the true camera (K_TRUE, DIST_TRUE), the rendered
    world's eight held board poses, Gaussian corner noise of 0.3 px per coordinate, 300
    re-calibrations. For pixels at the centre, beside a corner and between, the points on
    their true rays (at infinity and at 1 m) are fixed to the true boards and re-projected by
    each re-calibration as mrcal defines it; the spread of those projections (worst-direction
    standard deviation of their sample covariance) against the uncertainty predicted from each
    calibration alone (the RMS over the draws). The sample standard deviation of 300 draws is
    within 4 % of the true one (one standard error); 15 % allows 3 standard errors and the
    linearisation."""
    obj, poses = _true_poses()
    rng = np.random.default_rng(17)
    pixels = np.array([[319.5, 239.5], [40.0, 40.0], [600.0, 420.0], [480.0, 120.0]])
    rays = unproject(pixels, K_TRUE, DIST_TRUE)
    p_true = rays if distance_mm is None else distance_mm * rays
    q, predicted = [], []
    for _ in range(300):
        views = _noisy_views(obj, poses, 0.3, rng)
        cal = calibrate([obj] * len(views), views, SIZE, MODEL)
        q.append(_fixed_point_projections(cal, poses, p_true, distance_mm is None))
        pcov = parameter_covariance(obj, views, cal, MODEL)
        predicted.append(projection_covariance(projection_jacobian(pixels, distance_mm, cal, MODEL), pcov.cov))
    q = np.array(q)  # (draws, M, 2)
    spread = worst_direction_std(np.array([np.cov(q[:, m].T) for m in range(len(pixels))]))
    expected = worst_direction_std(np.mean(predicted, axis=0))
    np.testing.assert_allclose(expected, spread, rtol=0.15)
    # the board poses matter: the intrinsics' covariance alone predicts another spread
    J = np.array(projection_jacobian(pixels, distance_mm, cal, MODEL))
    n_i = 9
    alone = worst_direction_std(projection_covariance(J[:, :, :n_i], pcov.cov[:n_i, :n_i]))
    assert np.any(np.abs(alone / spread - 1.0) > 0.5), (alone, spread)


def test_worst_direction_is_the_root_of_the_larger_eigenvalue(rng):
    A = rng.normal(size=(50, 2, 2))
    C = A @ np.swapaxes(A, 1, 2)
    np.testing.assert_allclose(worst_direction_std(C), np.sqrt(np.linalg.eigvalsh(C)[:, -1]), rtol=1e-12)


def test_fit_rotation_recovers_a_known_rotation(rng):
    """Round trip: points projected after a known rotation give that rotation back."""
    obj, poses = _true_poses()
    cal = calibrate([obj] * 8, _noisy_views(obj, poses, 0.1, rng), SIZE, MODEL)
    p = 1000.0 * unproject(rng.uniform([0, 0], SIZE, (60, 2)), cal.K, cal.dist)
    rvec = np.array([0.004, -0.003, 0.002])
    q, _ = cv2.projectPoints(p.reshape(-1, 1, 3), rvec, np.zeros(3), cal.K, cal.dist)
    np.testing.assert_allclose(fit_rotation(p, q.reshape(-1, 2), cal), rvec, atol=1e-10)


def test_a_model_differs_from_itself_by_nothing(rng):
    obj, poses = _true_poses()
    cal = calibrate([obj] * 8, _noisy_views(obj, poses, 0.1, rng), SIZE, MODEL)
    px = rng.uniform([0, 0], SIZE, (40, 2))
    diff, rvec = projection_difference(cal, cal, px)
    assert np.abs(diff).max() < 1e-9 and np.linalg.norm(rvec) < 1e-12


def test_corner_counts_name_the_regions_without_corners():
    # corners only in the left third (x below 640 / 3 - 0.5), spread over all rows; one on the
    # last pixel edge of the image falls in the bottom-right region
    ys = np.linspace(0, 479, 30)
    left = np.column_stack([np.full(30, 100.0), ys])
    edge = np.array([[639.5, 479.5]])
    counts = corner_counts([left, edge], SIZE)
    assert counts.sum() == 31
    assert counts[:, 0].sum() == 30 and counts[2, 2] == 1
    assert empty_regions(counts) == ["top", "top-right", "centre", "right", "bottom"]
    assert [r for row in REGIONS for r in row][4] == "centre"


def test_alternate_halves_are_disjoint_and_cover_the_views():
    a, b = alternate_halves(7)
    assert a == [0, 2, 4, 6] and b == [1, 3, 5]


def test_cross_validation_is_skipped_with_too_few_views(rng):
    obj, poses = _true_poses()
    views = _noisy_views(obj, poses[:5], 0.3, rng)
    cv = cross_validate(obj, views, SIZE, MODEL, 1000.0, (8, 6), min_views=3, tolerance=2.0)
    assert not cv and not cv.agrees
    assert cv.skipped.startswith("5 views, fewer than 2 x calibration.min_views = 6")


def test_cross_validation_halves_are_direct_opencv_calibrations():
    """OpenCV's sample photographs: the halves are the alternate views, and each half's model
    is a direct cv2.calibrateCamera of those views."""
    from tests.conftest import shared_data

    obj, views = _sample_detections(shared_data("opencv_chessboard"))
    cv = cross_validate(obj, views, (640, 480), MODEL, 1000.0, (8, 6), min_views=3, tolerance=2.0)
    assert cv and cv.views_a == list(range(0, 12, 2)) and cv.views_b == list(range(1, 12, 2))
    for model, idx in zip(cv.models, (cv.views_a, cv.views_b)):
        direct = [views[k].astype(np.float32) for k in idx]
        _, K_ref, *_ = cv2.calibrateCamera([obj.astype(np.float32)] * len(direct), direct, (640, 480), None, None)
        np.testing.assert_allclose(model.K, K_ref, rtol=1e-6)


def test_cross_validation_ratio_stays_within_the_tolerance_under_the_noise_model():
    """Monte Carlo of the stated model (the true camera, the eight held poses twice, so that
    each half holds all eight poses, 0.3 px Gaussian noise, 100 draws): the halves' RMS
    difference over what their uncertainties predict. Its RMS over the draws is about 1 (the
    difference of two independent errors has E|d|^2 = trace(C_a + C_b); the fitted rotation
    takes out about what the boards' fixed frame takes out of the prediction), and
    calibration.cross_validation_tolerance (the 99 % quantile of 300 other draws) holds in at
    least 96 of 100 (P(5 or more misses) = 0.3 % at a 1 % miss rate)."""
    from pipeline.stages.calibration import CalibrationConfig

    tol = CalibrationConfig().cross_validation_tolerance
    obj, poses = _true_poses()
    poses = [p for p in poses for _ in (0, 1)]  # alternate halves: each pose once in each
    rng = np.random.default_rng(23)
    ratios = []
    for _ in range(100):
        views = _noisy_views(obj, poses, 0.3, rng)
        cv = cross_validate(obj, views, SIZE, MODEL, 1000.0, (16, 12), min_views=3, tolerance=tol)
        ratios.append([cv.difference.ratio(k) for k in ("at_infinity", "at_distance")])
    ratios = np.array(ratios)
    assert 0.75 <= np.sqrt(np.mean(ratios**2)) <= 1.25, np.sqrt(np.mean(ratios**2, axis=0))
    within = np.all(ratios <= tol, axis=1)
    assert np.count_nonzero(within) >= 96, np.round(ratios, 2)


def test_a_board_found_in_a_shrunk_copy_is_given_in_the_full_views_pixels():
    """OpenCV's sample photographs enlarged 2x by repeating each pixel, shrunk back to 640 wide
    by area averaging, are the photographs exactly: the board found in the shrunk copy must be
    the board found in the photograph, at ``2 x + 0.5`` (pixel centres at integers)."""
    from tests.conftest import shared_data

    from pipeline.vision.calibration import find_board

    compared = 0
    for f in sorted(shared_data("opencv_chessboard").glob("left*.jpg"))[1:4]:
        gray = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        big = np.repeat(np.repeat(gray, 2, axis=0), 2, axis=1)
        own, shrunk = find_board(gray, (9, 6)), find_board(big, (9, 6), max_width_px=640)
        assert own is not None and shrunk is not None, f.name
        np.testing.assert_allclose(shrunk, 2 * own + 0.5, atol=1e-4)
        compared += 1
    assert compared == 3


def test_the_subpixel_window_grows_with_the_photograph():
    """OpenCV's sample photographs enlarged 4x (2560 wide): with the toolbox's 5-px window
    stated for 640 wide and grown to 20 px, the corners, brought back to 640 px, are those
    found in the photographs themselves (OpenCV's detector and cornerSubPix at 640) within
    0.15 px RMS; a 5-px window on the enlarged views misses by 0.4-0.7 px."""
    from tests.conftest import shared_data

    from pipeline.vision.calibration import find_corners

    compared = 0
    for f in sorted(shared_data("opencv_chessboard").glob("left*.jpg"))[1:6]:
        gray = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        own = find_corners(gray, (9, 6), (5, 5), "sb")
        big = find_corners(cv2.resize(gray, None, fx=4, fy=4, interpolation=cv2.INTER_CUBIC), (9, 6), (5, 5), "sb", max_width_px=1280)
        assert own is not None and big is not None, f.name
        back = (big + 0.5) / 4 - 0.5
        assert np.sqrt(((back - own) ** 2).sum(axis=1).mean()) < 0.15, f.name
        compared += 1
    assert compared == 5


def test_red_marker_test_is_exact_in_saturating_uint8():
    """``r > 2 g`` with OpenCV's saturating uint8 sum equals the comparison in integers for
    every pair of 8-bit values (an identity: a saturated 2 g is 255, which no r exceeds), so
    the marker's pixels are those of the integer definition."""
    r, g = (v.astype(np.uint8) for v in np.meshgrid(np.arange(256), np.arange(256)))
    np.testing.assert_array_equal(r > cv2.add(g, g), r.astype(int) > 2 * g.astype(int))
    from pipeline.vision.calibration import red_marker

    img = np.zeros((60, 80, 3), np.uint8)
    img[10:20, 10:20] = (200, 99, 99)  # r > 2 g, 2 b: red
    img[30:40, 40:50] = (200, 100, 0)  # r = 2 g: not red
    img[40:50, 10:20] = (250, 130, 0)  # 2 g = 260 > r: not red (a wrapping uint8 sum gives 4)
    np.testing.assert_allclose(red_marker(img), [[14.5, 14.5]])


def test_the_views_glob_matches_letters_in_either_case(tmp_path):
    """``images_glob`` finds a camera's upper-case ``.JPG`` too: the pattern made any-case
    matches a name exactly where the lower-cased pattern matches the lower-cased name (fnmatch's
    own rule), and Path.glob with it finds those files and no others."""
    import fnmatch

    from pipeline.stages.calibration import any_case

    names = ["check1.jpg", "check2.JPG", "Check3.Jpg", "check4.png", "checkx.jpg", "IMG_0001.JPG", "notes.txt", "a[b.jpg"]
    for pattern in ("check[0-9]*.jpg", "*.jpg", "*.JPG", "IMG_*.jpg", "[!c]*", "[a-d]*", "[!A-C]*", "check?.jp*", "a[b.jpg"):
        for name in names:
            assert fnmatch.fnmatchcase(name, any_case(pattern)) == fnmatch.fnmatchcase(name.lower(), pattern.lower()), (
                pattern,
                name,
            )
    for name in names:
        (tmp_path / name).write_text("x")
    found = sorted(p.name for p in tmp_path.glob(any_case("check[0-9]*.jpg")))
    assert found == ["Check3.Jpg", "check1.jpg", "check2.JPG"]


def test_the_floor_frames_scale_is_the_ratio_of_their_units_and_a_wrong_unit_is_refused():
    """cross_check_frames on an exact image -> floor homography (K [r1 r2 t] of a camera looking
    down at the board's plane, in metres): frames_scale 1 and no disagreement; the same frame
    in centimetres, millimetres or feet gives 0.01, 0.001 or 0.3048 (a mathematical identity),
    which the hummingbird stage refuses, naming the unit; a scale within the tolerance passes."""
    from pipeline.stages.calibration import CalibrationConfig
    from pipeline.stages.hummingbird import check_frames_scale
    from pipeline.errors import InputFileError
    from pipeline.vision.calibration import cross_check_frames

    K = np.array([[460.0, 0, 319.5], [0, 460.0, 239.5], [0, 0, 1]])
    R = rotation_xyz(np.radians(-125.0), np.radians(4.0), np.radians(10.0))  # looking down and ahead
    t = np.array([-100.0, 150.0, 900.0])  # mm, the board's units
    H_px_from_m = K @ np.column_stack([R[:, 0], R[:, 1], t / 1000.0])
    H_m = np.linalg.inv(H_px_from_m)  # image -> floor (m), exact
    cfg = CalibrationConfig()
    for units_per_m, unit in ((1.0, None), (100.0, "centimetres"), (1000.0, "millimetres"), (1 / 0.3048, "feet")):
        out = cross_check_frames(np.diag([units_per_m, units_per_m, 1.0]) @ H_m, K, np.zeros(5), R, t, (480, 640), None, None)
        np.testing.assert_allclose(out["frames_scale"], 1.0 / units_per_m, rtol=1e-9)
        if unit is None:
            assert out["floor_frames_disagreement_rms_m"] < 1e-9
            check_frames_scale(out["frames_scale"], cfg, "clicks", "scene/correspondences/floor6_world.csv", "s")
            continue
        with pytest.raises(InputFileError, match=rf"floor6_world.csv: .*frames_scale_tol = 0.1; its numbers look like {unit}"):
            check_frames_scale(out["frames_scale"], cfg, "clicks", "scene/correspondences/floor6_world.csv", "s")
    check_frames_scale(1.09, cfg, "clicks", "f.csv", "s")  # within 10 %
    with pytest.raises(InputFileError, match=r"f.csv: one unit of its floor frame is 1.2 m.*calibration.square_mm") as e:
        check_frames_scale(1.2, cfg, "clicks", "f.csv", "s")  # no unit is near: none named
    assert "look like" not in str(e.value)
    with pytest.raises(InputFileError, match=r"objects.world: board.*objects.board_lattice"):
        check_frames_scale(1.2, cfg, "board", "f.csv", "s")
    with pytest.raises(InputFileError, match="one unit of its floor frame is nan m"):
        check_frames_scale(float("nan"), cfg, "clicks", "f.csv", "s")
    # a frame in the scene's tiles: 0.31 m is within 10 % of a foot as well, so both are named
    with pytest.raises(InputFileError, match=r"look like tiles \(0.31 m, the scene's tile_size_m\) or feet \(0.3048 m each\)"):
        check_frames_scale(0.31, cfg, "clicks", "f.csv", "s", tile_size_m=0.31)


def test_a_mirrored_floor_frame_disagrees_with_the_board_by_its_spread_and_is_refused():
    """cross_check_frames on the exact image -> floor homography of the test above: moved by a
    rigid motion the §3.3 frame agrees with the board's (relative disagreement 0), and scaled
    (a similarity) as well; mirrored (Y negated) no similarity takes one onto the other, and
    the residual of the best is of the order of the points' spread, refused by
    check_frames_agree, which names the file and the opencv corner order where it is used."""
    from pipeline.errors import InputFileError
    from pipeline.stages.calibration import CalibrationConfig
    from pipeline.stages.hummingbird import check_frames_agree
    from pipeline.vision.calibration import cross_check_frames

    K = np.array([[460.0, 0, 319.5], [0, 460.0, 239.5], [0, 0, 1]])
    R = rotation_xyz(np.radians(-125.0), np.radians(4.0), np.radians(10.0))
    t = np.array([-100.0, 150.0, 900.0])
    H_m = np.linalg.inv(K @ np.column_stack([R[:, 0], R[:, 1], t / 1000.0]))
    c, s_ = np.cos(0.7), np.sin(0.7)
    moved = np.array([[c, -s_, 2.0], [s_, c, -1.5], [0, 0, 1.0]]) @ H_m  # turned and shifted: rigid
    mirrored = np.diag([1.0, -1.0, 1.0]) @ H_m
    cfg = CalibrationConfig()
    out = cross_check_frames(moved, K, np.zeros(5), R, t, (480, 640), None, None)
    assert out["floor_frames_disagreement_rel"] < 1e-9
    check_frames_agree(out["floor_frames_disagreement_rel"], out["floor_frames_disagreement_rms_m"], cfg, "clicks", "w.csv", "s")
    # a frame 0.905 times the board's is for the scale check alone (within its 10 %): a
    # similarity, so no disagreement is left once the scale is taken out
    shrunk = np.diag([1 / 0.905, 1 / 0.905, 1.0]) @ H_m
    out = cross_check_frames(shrunk, K, np.zeros(5), R, t, (480, 640), None, None)
    np.testing.assert_allclose(out["frames_scale"], 0.905, rtol=1e-9)
    assert out["floor_frames_disagreement_rel"] < 1e-9
    out = cross_check_frames(mirrored, K, np.zeros(5), R, t, (480, 640), None, None)
    np.testing.assert_allclose(out["frames_scale"], 1.0, rtol=1e-9)  # a mirror keeps the scale: only this check sees it
    assert out["floor_frames_disagreement_rel"] > 0.5
    with pytest.raises(InputFileError, match=r"^w.csv: .*frames_disagreement_tol = 0.25: one of the two frames is mirrored") as e:
        check_frames_agree(out["floor_frames_disagreement_rel"], out["floor_frames_disagreement_rms_m"], cfg, "clicks", "w.csv", "s")
    assert "corner_order: opencv" not in str(e.value)
    with pytest.raises(InputFileError, match=r"corner_order: opencv, OpenCV may start the corners at another corner"):
        check_frames_agree(0.6, 0.3, CalibrationConfig(corner_order="opencv"), "clicks", "w.csv", "s")
    with pytest.raises(InputFileError, match="nan of the points' spread"):
        check_frames_agree(float("nan"), float("nan"), cfg, "clicks", "w.csv", "s")



@pytest.mark.parametrize("pitch_deg", [5.0, 2.0])
def test_frames_are_compared_on_the_near_floor_only(pitch_deg):
    """A camera 1 m up, pitched down only a few degrees (f = 500 px): the grid over floor6's
    lower half reaches to within a few rows of the horizon, where a point's floor position
    grows without bound. The §3.3 frame is exact, the board's pose 0.1 deg off: compared on
    the floor within 6 camera heights the two agree (scale within 1 %, no bend), and the points
    beyond are left out (on the whole grid the scale came out 4 % off at 5 deg, 0.957, from the
    0.1 deg alone: the few rows by the horizon decide it)."""
    from pipeline.stages.calibration import CalibrationConfig
    from pipeline.stages.hummingbird import check_frames_agree, check_frames_scale
    from pipeline.vision.calibration import FRAMES_MAX_RANGE, cross_check_frames

    K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    R = rotation_xyz(90.0 + pitch_deg, 0.0, 0.0)  # board plane = floor, z up; the camera looks along +y, down
    t = -R @ np.array([0.0, 0.0, 1000.0])  # 1 m above the floor (mm)
    H_m = np.linalg.inv(K @ np.column_stack([R[:, 0], R[:, 1], t / 1000.0]))  # exact image -> floor (m)
    R_off = rotation_xyz(0.1, 0.0, 0.0) @ R  # the calibrated pose, 0.1 deg off
    out = cross_check_frames(H_m, K, np.zeros(5), R_off, t, (480, 640), None, None)
    assert 8 <= out["frames_compared_points"] < 96  # the rows nearest the horizon left out
    assert abs(out["frames_scale"] - 1.0) < 0.01 and out["floor_frames_disagreement_rel"] < 0.02
    cfg = CalibrationConfig()
    check_frames_scale(out["frames_scale"], cfg, "clicks", "w.csv", "s")
    check_frames_agree(out["floor_frames_disagreement_rel"], out["floor_frames_disagreement_rms_m"], cfg, "clicks", "w.csv", "s")
    assert FRAMES_MAX_RANGE == 6.0


def test_a_mirrored_board_frame_puts_the_camera_behind_the_board_and_is_refused():
    """A camera above a board of 4 x 6 inner corners: solvePnP of its corners gives the camera on
    the printed side (Z > 0, its true height). The same image points read as a 6 x 4 board
    (squares_x and squares_y swapped: the grid transposed) fit just as well, with the frame
    mirrored: the camera comes out as far behind the board, and the pose is refused, naming
    the swap to try."""
    from pipeline.common.board import board_points
    from pipeline.common.camera import intrinsics, look_at
    from pipeline.vision.calibration import CalibrationError, board_pose, check_printed_side, project

    K, dist = intrinsics(460, 460, 320, 240), np.zeros(5)
    obj = board_points((4, 6), 30.0)
    centre = np.array([40.0, -300.0, 600.0])
    R, t = look_at(centre, (45.0, 75.0, 0.0))
    img = project(obj, R, t, K, dist)
    R1, t1 = board_pose(obj, img, K, dist)
    np.testing.assert_allclose(-R1.T @ t1, centre, atol=1e-6)
    check_printed_side(R1, t1, (5, 7), "ext.jpg")

    swapped = img.reshape(6, 4, 2).transpose(1, 0, 2).reshape(-1, 2)  # rows of 6 corners along X
    R2, t2 = board_pose(board_points((6, 4), 30.0), swapped, K, dist)
    c2 = -R2.T @ t2
    np.testing.assert_allclose(c2, [centre[1], centre[0], -centre[2]], atol=1e-6)  # x and y exchanged: a mirror
    with pytest.raises(CalibrationError, match=r"ext.jpg: the board's frame puts the camera 600 mm behind the board.*given 7 x 5.*try squares_x: 5, squares_y: 7"):
        check_printed_side(R2, t2, (7, 5), "ext.jpg")


def test_a_square_board_whose_frame_is_mirrored_names_the_board_not_a_swap():
    """The mirrored frame of a board with as many squares along both sides cannot be mended by
    swapping two equal numbers: the refusal says why, and what board to use."""
    from pipeline.vision.calibration import CalibrationError, check_printed_side

    R = np.diag([1.0, -1.0, -1.0])  # a camera looking down at the board from z = -600 mm
    t = -R @ np.array([0.0, 0.0, -600.0])
    with pytest.raises(CalibrationError, match=r"600 mm behind the board.*as many squares along both sides \(7 x 7\)") as e:
        check_printed_side(R, t, (7, 7), "ext.jpg")
    assert "try squares_x" not in str(e.value)


def test_a_calibration_view_turned_a_quarter_turn_is_refused_before_its_board_is_looked_for(tmp_path):
    """Views of one calibration have one size: a second view turned upright (or by its EXIF tag)
    is refused naming both sizes and the turn, whatever it shows (two blank views here)."""
    from pipeline import io
    from pipeline.stages.calibration import CalibrationConfig, intrinsics

    io.write_image(tmp_path / "check1.jpg", np.full((480, 640, 3), 128, np.uint8))
    io.write_image(tmp_path / "check2.jpg", np.full((640, 480, 3), 128, np.uint8))
    with pytest.raises(CalibrationError, match=r"check2.jpg: 480 x 640 px, but the calibration views are 640 x 480 px; "
                       r"it is turned a quarter turn"):  # fmt: skip
        intrinsics(sorted(tmp_path.glob("check*.jpg")), CalibrationConfig())


@pytest.mark.parametrize("rx, ry, rz", [(0, 0, 0), (12, 0, 0), (0, -30, 0), (0, 0, 70), (20, 0, 45), (0, 179, 0)])
def test_board_tilt_is_the_angle_of_its_normal_to_the_optical_axis(rx, ry, rz):
    """A board turned about the optical axis (z) keeps facing the camera; one turned by a about
    x or y is tilted by a; about x then y, by arccos(cos rx cos ry) (the normal's z component);
    a board seen from behind (179 degrees) is tilted 1 degree (mathematical identities)."""
    from pipeline.vision.calibration import board_tilts_deg

    R = rotation_xyz(rx, ry, rz)
    expected = np.degrees(np.arccos(abs(np.cos(np.radians(rx)) * np.cos(np.radians(ry)))))
    assert board_tilts_deg([cv2.Rodrigues(R)[0]])[0] == pytest.approx(expected, abs=1e-6)


def _board_photographs(folder, tilts_deg, f=800.0, size=(640, 480), seed=0, roll_deg=10.0):
    """Views of a 10 x 7 board of 25 mm squares, drawn by cv2.warpPerspective through a pinhole
    camera of focal ``f`` (principal point at the centre, no distortion) at the given tilts
    (about x, y) and rolls within ``roll_deg``, 0.45-0.6 m away, with sensor noise; the camera's K
    is the truth."""
    rng = np.random.default_rng(seed)
    px = 8  # texture pixels per mm
    sq, nx, ny, margin = 25, 10, 7, 25
    board = np.full(((ny * sq + 2 * margin) * px, (nx * sq + 2 * margin) * px), 255, np.uint8)
    for j in range(ny):
        for i in range(nx):
            if (i + j) % 2 == 0:
                y0, x0 = (margin + j * sq) * px, (margin + i * sq) * px
                board[y0 : y0 + sq * px, x0 : x0 + sq * px] = 30
    K = np.array([[f, 0, (size[0] - 1) / 2], [0, f, (size[1] - 1) / 2], [0, 0, 1.0]])
    centre = np.array([nx * sq / 2 + margin, ny * sq / 2 + margin])  # mm
    files = []
    for k, (ax, ay) in enumerate(tilts_deg):
        R = rotation_xyz(ax, ay, rng.uniform(-roll_deg, roll_deg))
        t = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.02, 0.02), rng.uniform(0.45, 0.6)]) * 1000.0  # mm
        # texture pixel -> board mm (centred) -> camera: H = K [r1 r2 t] S
        S = np.array([[1 / px, 0, -centre[0]], [0, 1 / px, -centre[1]], [0, 0, 1]])
        H = K @ np.column_stack([R[:, 0], R[:, 1], t]) @ S
        img = cv2.warpPerspective(board, H, size, flags=cv2.INTER_AREA, borderValue=150)
        img = np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
        path = folder / f"view{k + 1:02d}.png"
        cv2.imwrite(str(path), img)
        files.append(path)
    return files, K


def test_boards_facing_the_camera_square_on_are_refused_and_tilted_ones_calibrate(tmp_path):
    """Nine boards within 2 degrees of square-on leave the focal length and the distance
    interchangeable (Sturm and Maybank 1999): refused, naming the steepest view and the key.
    The same camera's boards tilted 20-40 degrees give fx within 1 % of the drawing camera's."""
    from pipeline.stages.calibration import CalibrationConfig, intrinsics

    cfg = CalibrationConfig(images_glob="view*.png", squares_x=10, squares_y=7, square_mm=25.0, corner_order="opencv")
    rng = np.random.default_rng(3)
    square_on = [tuple(rng.uniform(-1.4, 1.4, 2)) for _ in range(9)]
    (tmp_path / "flat").mkdir()
    files, _ = _board_photographs(tmp_path / "flat", square_on)
    with pytest.raises(CalibrationError, match=r"every view's board faces the camera within [0-9.]+ degrees of square-on "
                       r"\(the steepest: view\d\d\.png\), under calibration\.min_board_tilt_deg = 3"):
        intrinsics(files, cfg)
    tilted = [(25, 0), (-30, 5), (0, 35), (5, -40), (20, 20), (-25, -20), (35, -10), (-10, 30), (0, 0)]
    (tmp_path / "tilted").mkdir()
    files, K = _board_photographs(tmp_path / "tilted", tilted)
    fit = intrinsics(files, cfg)
    assert fit.cal.K[0, 0] == pytest.approx(K[0, 0], rel=0.01) and fit.cal.K[1, 1] == pytest.approx(K[1, 1], rel=0.01)


def test_boards_held_at_one_angle_are_refused_for_their_uncertain_focal_length(tmp_path):
    """Nine boards tilted 30 and 10 degrees (within 1) wherever they are held: parallel planes
    fix the focal length poorly (Sturm and Maybank 1999); OpenCV's own standard deviation says
    so (5-6 %), the stage refuses it, naming the key."""
    from pipeline.stages.calibration import CalibrationConfig, intrinsics

    cfg = CalibrationConfig(images_glob="view*.png", squares_x=10, squares_y=7, square_mm=25.0, corner_order="opencv")
    rng = np.random.default_rng(5)
    files, _ = _board_photographs(tmp_path, [(30 + rng.uniform(-1, 1), 10 + rng.uniform(-1, 1)) for _ in range(9)], roll_deg=1.0)
    with pytest.raises(CalibrationError, match=r"the views leave the focal length uncertain: fx [0-9.]+ \+- [0-9.]+ %.*"
                       r"more than calibration\.max_focal_std_pct = 2: boards held at one angle \(parallel planes\)"):
        intrinsics(files, cfg)
