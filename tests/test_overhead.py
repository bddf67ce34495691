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
    from pipeline.common.projective import apply_homography, rms
    from pipeline.errors import InputFileError
    from pipeline.stages.overhead import check_corners
    from pipeline.vision.overhead import fit_top_view

    H_img_from_floor = np.array([[900.0, 120.0, 100.0], [-40.0, 300.0, 400.0], [0.05, 0.9, 1.0]])
    ij = np.array([(i, j) for i in range(4) for j in range(3)])
    xy = apply_homography(H_img_from_floor, ij * 0.31)

    def fit_rms(indices):
        view = fit_top_view(xy, indices, tile_size_m=0.31, px_per_m=100.0, margin_m=0.0, max_pixels=10**8, refine=True)
        return rms(view.fit.residuals_px)

    check_corners(fit_rms(ij), xy, ij, 0.31, 0.1, "t.csv")
    wrong = ij.copy()
    wrong[5, 0] += 1
    with pytest.raises(InputFileError, match=r"^t.csv: .*max_corner_rms_tiles = 0.1; without the corner at "
                       rf"x, y = {xy[5, 0]:g}, {xy[5, 1]:g} \(i, j = {wrong[5, 0]}, {wrong[5, 1]}\) the other 11 agree to "
                       r"\d(\.\d+)?e-\d+ tiles RMS"):  # fmt: skip
        check_corners(fit_rms(wrong), xy, wrong, 0.31, 0.1, "t.csv")
