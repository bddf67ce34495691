"""Overhead view from tile corners: exact corners give exact squares."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.common.camera import PinholeCamera, intrinsics, look_at, project_points
from pipeline.common.projective import apply_homography
from pipeline.errors import CanvasTooLargeError
from pipeline.vision.overhead import fit_top_view, top_from_world
from pipeline.vision.scoring import tile_squareness


@pytest.fixture
def camera():
    R, t = look_at((0.5, -0.6, 0.5), (0.6, 0.4, 0.0))
    return PinholeCamera(K=intrinsics(460, 460, 320, 240), R=R, t=t, width=640, height=480)


def corners(camera, span=range(0, 4)):
    ij = np.array([(i, j) for i in span for j in span], float)
    return ij, project_points(camera, np.column_stack([ij * 0.31, np.zeros(len(ij))]))


def test_exact_corners_rectify_to_exact_squares(camera):
    ij, xy = corners(camera)
    view = fit_top_view(xy, ij, tile_size_m=0.31, px_per_m=200, margin_m=0.1, max_pixels=10**7, refine=False)
    top = apply_homography(view.H_top_from_img, xy)
    ideal = apply_homography(view.A_top_from_world, ij * 0.31)
    np.testing.assert_allclose(top, ideal, atol=1e-6)
    err, n = tile_squareness({(int(i), int(j)): p for (i, j), p in zip(ij, top)})
    assert n == 9 and err < 1e-9
    raw, _ = tile_squareness({(int(i), int(j)): p for (i, j), p in zip(ij, xy)})
    assert raw > 0.1  # the perspective image itself is far from square: the metric can fail


def test_top_view_is_not_mirrored():
    A = top_from_world(0.0, 1.0, 100.0)
    # world X grows to the right, world Y grows up the image (smaller row)
    p = apply_homography(A, np.array([[0.0, 1.0], [1.0, 1.0], [0.0, 0.0]]))
    np.testing.assert_allclose(p, [[0, 0], [100, 0], [0, 100]])
    assert np.linalg.det(A[:2, :2]) < 0  # y flips, as image rows run downward


def test_too_fine_a_resolution_is_refused(camera):
    ij, xy = corners(camera)
    with pytest.raises(CanvasTooLargeError, match="more than the limit of"):
        fit_top_view(xy, ij, tile_size_m=0.31, px_per_m=5000, margin_m=0.1, max_pixels=10**7)


def test_a_tile_corner_given_its_neighbours_indices_is_refused_and_named():
    """check_corners on the exact image positions of a 4 x 3 grid of tile corners (a homography
    of the floor): they fit the tiles exactly and pass; with one corner's i one tile off, that
    corner is named, without which the others agree exactly."""
    from pipeline.errors import InputFileError
    from pipeline.stages.overhead import check_corners

    H_img_from_floor = np.array([[900.0, 120.0, 100.0], [-40.0, 300.0, 400.0], [0.05, 0.9, 1.0]])
    ij = np.array([(i, j) for i in range(4) for j in range(3)])
    xy = apply_homography(H_img_from_floor, ij * 0.31)
    check_corners(xy, ij, 0.31, 640, 3.0, "t.csv")
    wrong = ij.copy()
    wrong[5, 0] += 1
    with pytest.raises(InputFileError, match=r"^t.csv: .*overhead.max_corner_rms_px = 3; without the corner at "
                       rf"x, y = {xy[5, 0]:g}, {xy[5, 1]:g} \(i, j = {wrong[5, 0]}, {wrong[5, 1]}\) the other 11 agree to "
                       r"0.00 px RMS: is a corner given the i, j of a neighbouring one\?"):  # fmt: skip
        check_corners(xy, wrong, 0.31, 640, 3.0, "t.csv")


@pytest.mark.parametrize("pitch_deg", [15.0, 20.0, 30.0])
def test_right_corners_far_down_an_oblique_floor_are_not_refused(pitch_deg):
    """Tile corners out to 9 m, seen by a 640 x 480 camera 0.5 m up and pitched down 15-30 deg
    (projected by cv2.projectPoints), clicked with 1 px of noise: 50 draws each, none refused.
    Measured on the floor instead, the far corners, a few pixels per tile there, made most such
    sets look a fifth of a tile off."""
    import cv2

    from pipeline.stages.overhead import check_corners

    K = np.array([[460.0, 0, 319.5], [0, 460.0, 239.5], [0, 0, 1]])
    p = np.radians(90.0 + pitch_deg)  # camera z ahead and down: x right, y down in the image
    R = np.array([[1.0, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    t = -R @ np.array([0.0, 0.0, 0.5])
    corners = np.array([(i, j) for i in range(-4, 5) for j in range(1, 30)])
    world = np.column_stack([corners * 0.31, np.zeros(len(corners))])
    img, _ = cv2.projectPoints(world, cv2.Rodrigues(R)[0], t, K, None)
    img = img.reshape(-1, 2)
    inside = (img[:, 0] > 5) & (img[:, 0] < 635) & (img[:, 1] > 5) & (img[:, 1] < 475) & ((world @ R.T + t)[:, 2] > 0)
    assert inside.sum() >= 40 and np.max(np.linalg.norm(world[inside], axis=1)) > 8.0
    rng = np.random.default_rng(int(pitch_deg))
    for _ in range(50):
        pick = rng.choice(np.flatnonzero(inside), 12, replace=False)
        check_corners(img[pick] + rng.normal(0, 1.0, (12, 2)), corners[pick], 0.31, 640, 3.0, "t.csv")


def test_one_stray_click_among_many_is_refused_however_diluted():
    """Sixty right pairs of a homography with 0.5 px of noise, one of them moved 20 px: its share
    of the RMS is under the limit, but it is more than 4 times the limit off the homography of
    all of them, and it is named; with none moved, nothing is refused."""
    from pipeline.errors import InputFileError
    from pipeline.stages._inputs import refuse_loose_clicks
    from pipeline.vision.geometry import click_error_px, estimate_homography

    rng = np.random.default_rng(3)
    H = np.array([[0.9, 0.2, 30.0], [-0.1, 1.1, 12.0], [3e-4, 2e-4, 1.0]])
    pts1 = rng.uniform([0, 0], [640, 480], size=(60, 2))
    pts2 = apply_homography(H, pts1) + rng.normal(0, 0.5, (60, 2))
    est = estimate_homography(pts1, pts2, refine=True)
    refuse_loose_clicks(pts1, pts2, est.residuals_px, 640, 3.0, "k", "f.csv", "pairs", lambda k: f"pair {k}")
    pts2[17] += [12.0, 16.0]
    est = estimate_homography(pts1, pts2, refine=True)
    assert click_error_px(est.residuals_px) < 3.0  # diluted: the RMS alone lets it through
    with pytest.raises(InputFileError, match=r"^f.csv: pair 17 is (1[3-9]|2[01])\.\d px off the homography of all 60 \(without it "
                       r"the other 59 agree to 0\.\d\d px RMS\), more than 4 x k = 12"):  # fmt: skip
        refuse_loose_clicks(pts1, pts2, est.residuals_px, 640, 3.0, "k", "f.csv", "pairs", lambda k: f"pair {k}")


def test_corners_three_of_them_on_one_line_of_tiles_are_refused_with_their_file():
    """Four clicked corners, three on one line of tiles ((4, 0), (5, 3), (6, 6)): no homography
    of the floor is determined, and the refusal names the file (it came from the top view's fit
    with none)."""
    from pipeline.errors import DegenerateGeometryError
    from pipeline.stages.overhead import check_corners

    xy = np.array([[100.0, 400.0], [200.0, 300.0], [300.0, 250.0], [500.0, 420.0]])
    ij = np.array([[4, 0], [5, 3], [6, 6], [2, 2]])
    with pytest.raises(DegenerateGeometryError, match=r"^c/floor2_tiles.csv: .*no three of them on one line of tiles"):
        check_corners(xy, ij, 0.31, 640, 3.0, "c/floor2_tiles.csv")


@pytest.mark.parametrize("complete", [False, True])
def test_the_stage_says_when_no_clicked_tile_is_whole(tmp_path, camera, rng, complete):
    """Clicked tile corners of which no four make one tile leave squareness unmeasured, and the
    stage's log says so in words (not "nan"); four corners of one tile more are scored."""
    import json
    import subprocess
    import sys

    from pipeline import io
    from pipeline.workflow.job import make_job
    from pipeline.workflow.registry import stages

    # tiles 1-4 along i and j: all in the view
    ij = 1 + np.array([(0, 0), (2, 0), (0, 2), (2, 2), (3, 1), (1, 3)] + ([(1, 1), (2, 1), (1, 2)] if complete else []), float)
    xy = project_points(camera, np.column_stack([ij * 0.31, np.zeros(len(ij))]))
    img = np.clip(rng.normal(150, 8, (480, 640, 3)), 0, 255).astype(np.uint8)
    io.write_image(tmp_path / "floor2.jpg", img)
    io.write_csv(tmp_path / "floor2_tiles.csv", ("x", "y", "i", "j"), np.column_stack([xy, ij]), fmt="%.12g")
    out = {"top": tmp_path / "out" / "top.jpg", "metrics": tmp_path / "out" / "m.json", "rrd": tmp_path / "out" / "r.rrd"}
    job = make_job(stages()["overhead"], "t", {"floor2": tmp_path / "floor2.jpg", "tiles": tmp_path / "floor2_tiles.csv"}, out,
                   scene_fields={"tile_size_m": 0.31})  # fmt: skip
    proc = subprocess.run([sys.executable, "-m", "pipeline.workflow.run", job], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads(out["metrics"].read_text())
    if complete:  # corners (2, 2), (3, 2), (2, 3), (3, 3): tile (2, 2), exact projections, a square
        assert metrics["tile_squareness_tiles"] == 1 and metrics["tile_squareness_error"] < 1e-6
        assert "tile squareness error" in proc.stderr
    else:
        assert metrics["tile_squareness_tiles"] == 0 and metrics["tile_squareness_error"] is None
        assert "no tile has all four of its corners among the clicked ones" in proc.stderr
    assert "nan" not in proc.stderr

