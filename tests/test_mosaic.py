"""Mosaics: canvas, gain compensation, blending, automatic matches (real photographs with a
published homography), and the rendered panorama's own truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.common.projective import apply_homography
from pipeline.errors import CanvasTooLargeError, DegenerateGeometryError
from pipeline.render.raycast import SensorModel
from pipeline.render.skyline import build_panorama
from pipeline.vision.mosaic import (
    BLENDINGS,
    MatchingError,
    apply_gain,
    auto_homography,
    create_mosaic,
    fit_model,
    fit_rotation_homography,
    overlap_gain,
    rotation_homography,
)
from pipeline.vision.scoring import psnr
from pipeline.vision.warp import Canvas, warp_to_canvas
from tests.conftest import shared_data

AUTO = dict(ratio=0.8, threshold_px=3.0, method="usac_magsac", min_matches=20, min_inliers=12, refine=True)


@pytest.fixture
def photo(rng):
    base = rng.uniform(0, 255, size=(24, 32, 3))
    return cv2.resize(base, (160, 120), interpolation=cv2.INTER_CUBIC).clip(0, 255).astype(np.uint8)


@pytest.mark.parametrize("mode", BLENDINGS)
def test_identity_mosaic_is_the_image(photo, mode):
    m = create_mosaic(photo, photo, np.eye(3), blending=mode, gain_compensation=False)
    assert m.image.shape == photo.shape
    assert np.abs(m.image.astype(int) - photo.astype(int)).max() <= 1


def test_canvas_covers_both_images(photo):
    H = np.array([[1.0, 0, 100.0], [0, 1.0, -30.0], [0, 0, 1.0]])  # img2 100 px right, 30 px up
    m = create_mosaic(photo, photo, H, blending="none", gain_compensation=False)
    assert (m.canvas.width, m.canvas.height) == (160 + 100, 120 + 30)
    assert (m.canvas.ox, m.canvas.oy) == (0, -30)
    np.testing.assert_array_equal(m.image[30:, :160], photo)  # img1 pasted on top, in place


def test_gain_compensation_recovers_an_exposure_change(photo):
    darker = apply_gain(photo, np.full(3, 0.8))
    gain = overlap_gain(photo, np.ones(photo.shape[:2], bool), darker, np.ones(photo.shape[:2], bool))
    # exposure is a linear gain: the estimate is its inverse (up to 8-bit rounding and clipping)
    np.testing.assert_allclose(gain, 1 / 0.8, rtol=0.02)


def test_table_conversions_equal_the_transfer_curve(rng):
    """The 8-bit tables give what the sRGB curve gives pixel by pixel (an identity)."""
    from pipeline.common.colour import linear_to_srgb, srgb8_to_linear, srgb_to_linear

    img = rng.integers(0, 256, size=(40, 50, 3), dtype=np.uint8)
    np.testing.assert_array_equal(srgb8_to_linear(img), srgb_to_linear(img / 255.0))
    gain = np.array([0.7, 1.0, 1.6])
    direct = np.clip(np.rint(linear_to_srgb(srgb_to_linear(img / 255.0) * gain) * 255), 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(apply_gain(img, gain), direct)
    np.testing.assert_array_equal(apply_gain(img[..., 2:], gain[2:]), direct[..., 2:])  # one channel keeps its axis
    with pytest.raises(TypeError, match="8-bit"):
        srgb8_to_linear(img.astype(np.float32))


def test_psnr_in_integers_equals_the_floating_point_formula(rng):
    """PSNR = 10 log10(255^2 / MSE), the MSE over the mask and the channels (the definition)."""
    a, b = (rng.integers(0, 256, size=(60, 70, 3), dtype=np.uint8) for _ in range(2))
    mask = rng.random((60, 70)) > 0.4
    mse = np.mean(((a.astype(float) - b) ** 2).mean(axis=2)[mask])
    assert psnr(a, b, mask) == pytest.approx(10 * np.log10(255.0**2 / mse), rel=1e-12)
    assert psnr(a, a) == float("inf") and np.isnan(psnr(a, b, np.zeros((60, 70), bool)))
    with pytest.raises(TypeError, match="8-bit"):
        psnr(a.astype(float), b)


def test_feather_is_the_distance_weighted_mean(rng):
    """The feathered canvas is (d1 w1 + d2 w2) / (d1 + d2), each image weighted by its pixels'
    distance to its own border, rounded to 8 bits (within half a level and single precision's
    error of the formula in double precision); each image where only it maps, zero where neither."""
    from pipeline.vision.mosaic import blend, feather_weights

    h, w = 300, 90
    w1, w2 = (rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8) for _ in range(2))
    m1, m2 = np.zeros((h, w), bool), np.zeros((h, w), bool)
    m1[:250, :60], m2[40:, 30:] = True, True
    w1[~m1], w2[~m2] = 0, 0
    d1, d2 = (feather_weights(m).astype(np.float64) for m in (m1, m2))
    a = np.divide(d1, d1 + d2, out=np.zeros_like(d1), where=d1 + d2 > 0)[..., None]
    exact = a * w1 + (1 - a) * w2
    out = blend(w1, m1, w2, m2, "feather")
    assert out.dtype == np.uint8
    assert np.abs(out - exact).max() <= 0.5 + 1e-3
    np.testing.assert_array_equal(out[m1 & ~m2], w1[m1 & ~m2])
    np.testing.assert_array_equal(out[m2 & ~m1], w2[m2 & ~m1])
    assert not out[~m1 & ~m2].any()
    with pytest.raises(TypeError, match="8-bit"):
        blend(w1.astype(np.float64), m1, w2, m2, "feather")


def test_feather_is_a_ramp_across_the_overlap():
    a = np.full((10, 100, 3), 200, np.uint8)
    b = np.full((10, 100, 3), 100, np.uint8)
    H = np.array([[1.0, 0, 50.0], [0, 1.0, 0], [0, 0, 1.0]])
    m = create_mosaic(a, b, H, blending="feather", gain_compensation=False)
    row = m.image[5, :, 0].astype(int)
    assert row[10] == 200 and row[140] == 100
    overlap = row[55:95]
    assert np.all(np.diff(overlap) <= 0)  # monotone from img1's value to img2's
    assert abs(int(row[75]) - 150) <= 6  # the middle of the overlap is the average


def test_bad_inputs_are_refused(photo):
    with pytest.raises(ValueError, match="same channels"):
        create_mosaic(photo, photo[..., 0], np.eye(3))
    with pytest.raises(DegenerateGeometryError, match="line at infinity"):
        create_mosaic(photo, photo, np.array([[1.0, 0, 0], [0, 1.0, 0], [-0.02, 0, 1.0]]))
    with pytest.raises(CanvasTooLargeError):
        create_mosaic(photo, photo, np.diag([200.0, 200.0, 1.0]), max_pixels=10**6)


def test_featureless_pair_reports_the_match_count():
    flat = np.full((120, 160, 3), 128, np.uint8)
    with pytest.raises(MatchingError, match=r"0 SIFT matches .*mosaic.min_matches = 20"):
        auto_homography(flat, flat, **AUTO)


@pytest.fixture(scope="module")
def pano():
    return build_panorama(
        seed=2,
        width=320,
        height=240,
        focal_px=230,
        sensor=SensorModel(noise_sigma=1.0, supersample=2),
        n_points=12,
        click_noise_px=0.5,
        margin_px=6,
    )


def test_rendered_pair_obeys_its_true_homography(pano):
    """Warping right by the truth's H onto left's frame reproduces left over the overlap, once
    the exposure difference is undone (provenance: the renderer's rotation-only cameras)."""
    H = np.asarray(pano.truth["H_left_from_right"])
    left, right = pano.images["left"], pano.images["right"]
    warped, valid = warp_to_canvas(right, H, Canvas(320, 240))
    gain = overlap_gain(left, np.ones((240, 320), bool), warped, valid)
    good = psnr(left, apply_gain(warped, gain), valid)
    shifted, v2 = warp_to_canvas(right, np.array([[1, 0, 2.0], [0, 1, 0], [0, 0, 1]]) @ H, Canvas(320, 240))
    bad = psnr(left, apply_gain(shifted, gain), valid & v2)
    assert good > bad + 3
    # the exposure the renderer gave the two shots
    np.testing.assert_allclose(gain, pano.truth["exposure"]["left"] / pano.truth["exposure"]["right"], rtol=0.1)


def test_auto_on_graffiti_meets_the_published_homography():
    """graf1 -> graf2 at half resolution (shared data README): the auto path's corner error
    against the published homography is at most 0.5 px (OpenCV's plain SIFT + RANSAC: ~0.49)."""
    folder = shared_data("oxford_affine")
    img1 = cv2.cvtColor(cv2.imread(str(folder / "graf1.png")), cv2.COLOR_BGR2RGB)
    img2 = cv2.cvtColor(cv2.imread(str(folder / "graf2.png")), cv2.COLOR_BGR2RGB)
    S = np.diag([0.5, 0.5, 1.0])
    H_true = S @ np.loadtxt(folder / "H1to2p_fullres.txt") @ np.linalg.inv(S)
    m = auto_homography(img1, img2, **AUTO)  # x2 ~ H x1
    h, w = img1.shape[:2]
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float)
    err = np.mean(np.linalg.norm(apply_homography(m.H, corners) - apply_homography(H_true, corners), axis=1))
    assert err <= 0.5


def test_rotation_model_recovers_a_turn_exactly(rng):
    """Noise-free points of a camera turned about its centre: the 4-parameter fit returns the
    generating focal length, angle and H (a mathematical identity), from a start it finds itself."""
    shape = (240, 320, 3)
    rotvec = np.radians([2.0, 25.0, -1.5])
    H_true = rotation_homography(270.0, rotvec, shape, shape)
    dst = rng.uniform([10, 10], [310, 230], size=(40, 2))
    src = apply_homography(np.linalg.inv(H_true), dst)
    ok = np.all((src >= 0) & (src <= [319, 239]), axis=1)
    fit = fit_rotation_homography(src[ok], dst[ok], shape, shape)
    assert fit.focal_px == pytest.approx(270.0, rel=1e-6)
    assert fit.angle_deg == pytest.approx(np.degrees(np.linalg.norm(rotvec)), abs=1e-6)
    np.testing.assert_allclose(fit.H, H_true, rtol=1e-6, atol=1e-9)
    assert fit.residuals_px.max() < 1e-6


def test_rotation_model_on_the_rendered_pair(pano):
    """On the renderer's pair, whose cameras only turn (truth: H = K R_L R_R^T K^-1), the fit's
    focal length and angle match the cameras' within 2 %."""
    clicks = pano.clicks["left_right"].rows
    left, right = pano.images["left"], pano.images["right"]
    fit = fit_rotation_homography(clicks[:, 2:4], clicks[:, 0:2], right.shape, left.shape)
    K = np.asarray(pano.truth["views"]["left"]["K"])
    R_l, R_r = (np.asarray(pano.truth["views"][n]["R"]) for n in ("left", "right"))
    turn = np.degrees(np.arccos((np.trace(R_l @ R_r.T) - 1) / 2))
    assert fit.focal_px == pytest.approx(K[0, 0], rel=0.02)
    assert fit.angle_deg == pytest.approx(turn, rel=0.02)


def test_fit_model_refuses_an_unknown_model_and_degenerate_points():
    pts = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    with pytest.raises(ValueError, match="model"):
        fit_model(pts, pts, (10, 10), (10, 10), model="affine", refine=False)
    with pytest.raises(DegenerateGeometryError):
        fit_model(pts, pts, (10, 10), (10, 10), model="rotation", refine=False)
