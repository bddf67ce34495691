"""Warps by inverse mapping: against scikit-image's warp, canvas placement, and the guards."""

from __future__ import annotations

import numpy as np
import pytest
from skimage.transform import ProjectiveTransform
from skimage.transform import warp as sk_warp

from pipeline.errors import CanvasTooLargeError, DegenerateGeometryError
from pipeline.vision.warp import (
    Canvas,
    image_corners,
    warp_image,
    warp_to_canvas,
    warped_canvas,
)


@pytest.fixture
def textured(rng):
    """A smooth random colour image (band-limited, so interpolation schemes agree)."""
    base = rng.uniform(0, 255, size=(12, 16, 3))
    import cv2

    return cv2.resize(base, (160, 120), interpolation=cv2.INTER_CUBIC).clip(0, 255).astype(np.uint8)


def test_matches_scikit_image_inverse_map(textured):
    H = np.array([[0.9, 0.1, 12.0], [-0.05, 1.05, 8.0], [2e-4, 1e-4, 1.0]])
    canvas = warped_canvas(textured.shape, H, max_pixels=10**7, include_frame=None)
    ours, valid = warp_to_canvas(textured, H, canvas)
    # skimage.warp takes the inverse map output -> input; shift by the canvas offset first
    T = canvas.translation()
    inverse = ProjectiveTransform(np.linalg.inv(T @ H))
    ref = sk_warp(textured, inverse, output_shape=(canvas.height, canvas.width), order=1, preserve_range=True)
    inner = valid.copy()
    import cv2

    inner = cv2.erode(inner.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    diff = np.abs(ours.astype(float) - ref)[inner]
    assert inner.sum() > 0.5 * valid.sum()
    assert np.max(diff) <= 2.0  # 8-bit rounding plus OpenCV's fixed-point bilinear weights


def test_vertical_stretch_doubles_height(textured):
    H = np.diag([1.0, 2.0, 1.0])
    out = warp_image(textured, H)
    h, w = textured.shape[:2]
    assert out.shape[:2] == (2 * (h - 1) + 1, w)
    # row 2r of the output is row r of the input (exact sample positions)
    np.testing.assert_array_equal(out[::2][:h], textured)


def test_shift_keeps_the_input_frame_when_asked(textured):
    H = np.array([[1.0, 0, 30.0], [0, 1.0, 20.0], [0, 0, 1.0]])
    out = warp_image(textured, H, keep_frame=True)
    h, w = textured.shape[:2]
    assert out.shape[:2] == (h + 20, w + 30)
    np.testing.assert_array_equal(out[20:, 30:], textured)
    assert not out[:20].any() and not out[:, :30].any()
    tight = warp_image(textured, H, keep_frame=False)
    np.testing.assert_array_equal(tight, textured)


def test_corner_beyond_the_horizon_is_refused(textured):
    h, w = textured.shape[:2]
    H = np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0 / (w / 2), 0, 1.0]])  # line at infinity at x = w/2
    with pytest.raises(DegenerateGeometryError, match="line at infinity"):
        warp_image(textured, H)


def test_canvas_guard_refuses_huge_outputs(textured):
    H = np.diag([100.0, 100.0, 1.0])
    with pytest.raises(CanvasTooLargeError, match="more than the limit of"):
        warp_image(textured, H, max_pixels=1_000_000)


def test_singular_h_is_refused(textured):
    with pytest.raises(DegenerateGeometryError, match="singular"):
        warp_image(textured, np.zeros((3, 3)) + np.eye(3) * [1, 1, 0])


def test_pixels_behind_the_horizon_stay_black():
    """An input that straddles H's horizon (rows > 50 here) must not be painted, mirrored,
    into the canvas region that only its far side reaches."""
    img = np.full((100, 60, 3), 200, np.uint8)
    H = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, -0.02, 1.0]])  # w = 1 - 0.02 y: horizon at y = 50
    canvas = Canvas(width=60, height=500, ox=0, oy=-300)
    plain, _ = warp_to_canvas(img, H, canvas, reference_point=(30, 25))
    # closed form: output y' = y / (1 - 0.02 y); input rows 51..99 land at y' <= -101
    rows = np.arange(500) - 300
    mirrored = rows <= -102
    near = (rows >= 0) & (rows < 100)
    assert not plain[mirrored].any()
    assert plain[near][:, 1:-1].min() == 200


def test_image_corners_are_pixel_centres():
    np.testing.assert_array_equal(image_corners((3, 4)), [[0, 0], [3, 0], [3, 2], [0, 2]])


def test_zero_outside_equals_masked_assignment(rng):
    """``zero_outside`` gives what ``image[~mask] = 0`` gives, of the same dtype and shape:
    colour, grey, one channel on a third axis, floating point and 64-bit integers."""
    from pipeline.vision.warp import zero_outside

    images = (
        rng.integers(0, 256, (30, 40, 3), dtype=np.uint8),
        rng.random((30, 40)).astype(np.float32),
        rng.integers(0, 256, (30, 40, 1), dtype=np.uint8),
        rng.integers(-(2**40), 2**40, (30, 40), dtype=np.int64),
    )
    for img in images:
        mask = rng.random((30, 40)) > 0.5
        want = img.copy()
        want[~mask] = 0
        got = zero_outside(img, mask)
        assert got.dtype == img.dtype and got.shape == img.shape
        np.testing.assert_array_equal(got, want)
    with pytest.raises(ValueError, match="mask of shape"):
        zero_outside(img, mask[:-1])
