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
