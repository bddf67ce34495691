"""Automatic correspondences of a plane: against a known warp, against plain OpenCV on a real
pair with a published homography, and refusals that name the counts."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline import io
from pipeline.common.projective import apply_homography
from pipeline.vision.detection import score_floor_homography
from pipeline.vision.geometry import estimate_homography
from pipeline.vision.matching import (
    MatchingError,
    feature_matches,
    match_plane,
    robust_inliers,
)

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "oxford_affine"
SETTINGS = dict(ratio=0.8, contrast_threshold=0.04, max_pixels=None, method="usac_magsac", threshold_px=1.5)


def _texture(rng, h=360, w=480) -> np.ndarray:
    """A plane with texture at several scales (blobs of colour on a noisy ground)."""
    img = cv2.GaussianBlur(rng.integers(0, 256, (h, w, 3), dtype=np.uint8), (0, 0), 1.5)
    for _ in range(120):
        c = tuple(int(v) for v in rng.integers(0, 256, 3))
        cv2.circle(img, (int(rng.integers(0, w)), int(rng.integers(0, h))), int(rng.integers(4, 30)), c, -1)
    return cv2.GaussianBlur(img, (0, 0), 1.0)


#: a moderate viewpoint change (x_dst ~ H x_src)
H_TRUE = np.array([[0.92, 0.12, 18.0], [-0.06, 0.95, 12.0], [1.2e-4, 6e-5, 1.0]])


def _warp(img, H):
    # cv2.warpPerspective maps pixel centres at integer coordinates, the project's convention
    return cv2.warpPerspective(img, H, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


@pytest.mark.parametrize("detector", ["sift", "asift"])
def test_the_homography_of_a_warped_plane_is_recovered(rng, detector):
    src = _texture(rng)
    dst = _warp(src, H_TRUE)
    H, fit = match_plane(src, dst, detector=detector, min_matches=30, min_inliers=20, section="t", **SETTINGS)
    assert fit.n_inliers >= 20
    assert score_floor_homography(H, H_TRUE, src.shape) < 0.3  # the warp's own H is the truth


def test_features_off_the_plane_are_outliers(rng):
    """A patch that moves unlike the plane (an object standing on the floor) gives matches the
    fit must leave out."""
    src = _texture(rng)
    dst = _warp(src, H_TRUE)
    patch = _texture(np.random.default_rng(7), 80, 100)
    src[100:180, 60:160] = patch  # the "object" where it stands in the first view ...
    x, y = apply_homography(H_TRUE, [[60, 100]])[0]
    x, y = int(x) + 25, int(y) - 15  # ... and where parallax moves it in the second
    dst[y : y + 80, x : x + 100] = patch
    H, fit = match_plane(src, dst, detector="sift", min_matches=30, min_inliers=20, section="t", **SETTINGS)
    on_patch = (fit.src[:, 0] > 62) & (fit.src[:, 0] < 158) & (fit.src[:, 1] > 102) & (fit.src[:, 1] < 178)
    assert on_patch.sum() >= 5  # the patch was matched ...
    assert not np.any(on_patch & fit.inliers)  # ... and none of its matches is a floor inlier
    assert score_floor_homography(H, H_TRUE, src.shape) < 0.5


def test_shrunk_matching_returns_full_size_pixels(rng):
    """Matching a view and its 2x enlargement through ``max_pixels``: x2 = 2 (x1 + 0.5) - 0.5 for
    pixel centres at integers (the same identity the project's convention gives any resize)."""
    src = _texture(rng, 240, 320)
    big = cv2.resize(src, None, fx=2, fy=2, interpolation=cv2.INTER_CUBIC)
    a, b = feature_matches(src, big, detector="sift", ratio=0.8, max_pixels=src.shape[0] * src.shape[1])
    fit = robust_inliers(a, b, method="usac_magsac", threshold_px=1.0, min_matches=20, min_inliers=20, section="t")
    H = estimate_homography(a[fit.inliers], b[fit.inliers], refine=True).H
    H_scale = np.array([[2.0, 0.0, 0.5], [0.0, 2.0, 0.5], [0.0, 0.0, 1.0]])
    # within a tenth of a pixel everywhere: the 0.5 px of a corner-origin convention would show
    assert score_floor_homography(H, H_scale, src.shape) < 0.1


def test_shrinking_keeps_each_axis_its_own_factor(rng):
    """A 3x enlargement matched through a ``max_pixels`` that shrinks it to a size rounded
    differently in x and y (324 / 951 against 247 / 723): the homography is still the exact
    3x map, x' = 3 (x + 0.5) - 0.5, to a few tenths of a pixel of the large image."""
    src = _texture(rng, 241, 317)
    big = cv2.resize(src, (951, 723), interpolation=cv2.INTER_CUBIC)
    a, b = feature_matches(src, big, detector="sift", ratio=0.8, max_pixels=80_000)
    fit = robust_inliers(a, b, method="usac_magsac", threshold_px=1.5, min_matches=20, min_inliers=20, section="t")
    H = estimate_homography(a[fit.inliers], b[fit.inliers], refine=True).H
    H_scale = np.array([[3.0, 0.0, 1.0], [0.0, 3.0, 1.0], [0.0, 0.0, 1.0]])
    assert score_floor_homography(H, H_scale, src.shape) < 0.5  # one factor for both axes would be 1-2 px off


def test_too_few_matches_name_the_counts_and_keys():
    flat = np.full((200, 200, 3), 128, np.uint8)
    with pytest.raises(MatchingError, match=r"0 SIFT matches passed the ratio test; correspondences\.auto\.min_matches = 30"):
        match_plane(flat, flat, detector="sift", min_matches=30, min_inliers=20, section="correspondences.auto", **SETTINGS)
    # a check whose counts are its own (check_ext's position) names no setting that does not exist
    with pytest.raises(MatchingError, match=r"0 SIFT matches passed the ratio test; at least 30 are required \(the views share too little texture"):
        match_plane(flat, flat, detector="sift", min_matches=30, min_inliers=20, section=None, **SETTINGS)


@pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data/oxford_affine is not present")
def test_at_least_as_accurate_as_plain_opencv_on_the_graffiti_pair():
    """graf1 -> graf2 with the published homography (half size: S H S^-1, see the data's
    README): the refit on the inliers is at least as accurate as OpenCV's SIFT + ratio test +
    RANSAC (3 px), which the README puts at about 0.49 px mean corner error."""
    a, b = io.read_image(DATA / "graf1.png"), io.read_image(DATA / "graf2.png")
    S = np.diag([0.5, 0.5, 1.0])
    H_true = S @ np.loadtxt(DATA / "H1to2p_fullres.txt") @ np.linalg.inv(S)
    corners = np.float64([[0, 0], [a.shape[1] - 1, 0], [a.shape[1] - 1, a.shape[0] - 1], [0, a.shape[0] - 1]])

    def corner_error(H):
        return float(np.mean(np.linalg.norm(apply_homography(H, corners) - apply_homography(H_true, corners), axis=1)))

    src, dst = feature_matches(a, b, detector="sift", ratio=0.8)
    H_cv, _ = cv2.findHomography(src, dst, cv2.RANSAC, 3.0)
    H, _ = match_plane(a, b, detector="sift", min_matches=30, min_inliers=20, section="t", **SETTINGS)
    assert corner_error(H) <= corner_error(H_cv)
    assert corner_error(H_cv) < 1.0  # the reference itself is as the data's README says


def test_the_plane_filling_the_view_wins_over_a_richer_small_one(rng):
    """A faint floor filling the views and a small, strongly textured face moved by another
    homography (an object's side), which holds more matches: one robust fit takes the face;
    with ``planes=3`` the floor, whose homography lines up most of the views' edges, is kept
    (truth: the warps the views were made with)."""
    h, w = 360, 480
    floor = cv2.GaussianBlur(rng.integers(0, 256, (h, w, 3), dtype=np.uint8), (0, 0), 2.0)
    floor = (128 + (floor.astype(np.float32) - 128) * 0.3).astype(np.uint8)  # fainter than the face
    for x in range(0, w, 60):  # grout-like lines: edges all over the floor
        floor[:, x : x + 2] = 60
    for y in range(0, h, 60):
        floor[y : y + 2, :] = 60
    face = _texture(rng, 120, 140)
    H_face = np.array([[1.0, 0.0, 9.0], [0.0, 1.0, -7.0], [0.0, 0.0, 1.0]]) @ H_TRUE
    src, dst = floor.copy(), _warp(floor, H_TRUE)
    y0, x0 = 120, 170
    src[y0 : y0 + 120, x0 : x0 + 140] = face
    # the face in the second view: where H_face puts it
    big = np.zeros_like(src)
    big[y0 : y0 + 120, x0 : x0 + 140] = face
    mask = np.zeros((h, w), np.uint8)
    mask[y0 : y0 + 120, x0 : x0 + 140] = 255
    moved = cv2.warpPerspective(big, H_face, (w, h))
    where = cv2.warpPerspective(mask, H_face, (w, h)) > 128
    dst[where] = moved[where]
    faint = dict(SETTINGS, contrast_threshold=0.01)  # the pipeline's default for a plain floor
    H1, _ = match_plane(src, dst, detector="sift", min_matches=30, min_inliers=20, section="t", **faint)
    H3, _ = match_plane(src, dst, detector="sift", min_matches=30, min_inliers=20, section="t", planes=3, **faint)
    # the face holds the most matches (its H, fitted on a small patch, extrapolates by a pixel or so)
    assert score_floor_homography(H1, H_face, src.shape) < 3.0 < score_floor_homography(H1, H_TRUE, src.shape)
    assert score_floor_homography(H3, H_TRUE, src.shape) < 0.5


def test_guided_matching_locks_a_rough_homography_onto_a_repeated_pattern(rng):
    """A floor of identical tiles (every tile like its neighbour, so the global ratio test keeps
    few matches) and a homography 4 px off: matching again near where it puts the keypoints
    recovers the true warp (truth: the warp the second view was made with)."""
    from pipeline.vision.matching import guided_matches, keypoints

    tile = cv2.GaussianBlur(rng.integers(0, 256, (40, 40, 3), dtype=np.uint8), (0, 0), 1.2)
    src = np.tile(tile, (9, 12, 1))
    dst = _warp(src, H_TRUE)
    p1, d1 = keypoints(src, detector="sift", contrast_threshold=0.01, max_pixels=None)
    p2, d2 = keypoints(dst, detector="sift", contrast_threshold=0.01, max_pixels=None)
    rough = np.array([[1.0, 0.0, 4.0], [0.0, 1.0, -3.0], [0.0, 0.0, 1.0]]) @ H_TRUE
    s, d = guided_matches(p1, d1, p2, d2, rough, radius_px=9.0, ratio=0.9, detector="sift")
    fit = robust_inliers(s, d, method="usac_magsac", threshold_px=1.5, min_matches=20, min_inliers=20, section="t")
    H = estimate_homography(s[fit.inliers], d[fit.inliers], refine=True).H
    assert score_floor_homography(H, H_TRUE, src.shape) < 0.3
    assert fit.n_inliers > 100


def test_a_rough_homography_is_refined_near_where_it_puts_the_plane(rng):
    """A homography 4 px off (a dozen loose clicks) refined by the views' own features matched
    near it: within 0.3 px of the warp the second view was made with (the truth), on a floor of
    identical tiles where matching over the whole view finds few matches."""
    from pipeline.vision.matching import refine_near

    tile = cv2.GaussianBlur(rng.integers(0, 256, (40, 40, 3), dtype=np.uint8), (0, 0), 1.2)
    src = np.tile(tile, (12, 16, 1))
    dst = _warp(src, H_TRUE)
    rough = np.array([[1.0, 0.0, 4.0], [0.0, 1.0, -3.0], [0.0, 0.0, 1.0]]) @ H_TRUE
    found = refine_near(src, dst, rough, detector="sift", contrast_threshold=0.01, max_pixels=None, method="usac_magsac",
                        threshold_px=1.5, min_inliers=20, section="t", radius_px=12.0)  # fmt: skip
    assert found is not None
    H, fit = found
    assert fit.n_inliers > 100
    assert score_floor_homography(rough, H_TRUE, src.shape) > 4.0
    assert score_floor_homography(H, H_TRUE, src.shape) < 0.3


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("radius_px", [9.0, 15.0])
def test_no_refinement_where_the_views_share_no_features_near_the_homography(seed, radius_px):
    """The second view an unrelated texture: guided matching still pairs keypoints by chance,
    and a robust fit finds inliers among them, but none supported beyond chance, so there is
    nothing to refine with (``None``). The objects stage's settings: SIFT at contrast 0.01, a
    radius of 9 px and more, 1.5 px."""
    from pipeline.vision.matching import refine_near

    src = _texture(np.random.default_rng(seed), 480, 640)
    dst = _texture(np.random.default_rng(100 + seed), 480, 640)
    found = refine_near(src, dst, H_TRUE, detector="sift", contrast_threshold=0.01, max_pixels=None, method="usac_magsac",
                        threshold_px=1.5, min_inliers=20, section="t", radius_px=radius_px)  # fmt: skip
    assert found is None
