"""Worksheet mapping: the seed's homography, colour segmentation and circle ordering."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.common import seed001
from pipeline.common.projective import apply_homography, normalize_homography
from pipeline.errors import DegenerateGeometryError
from pipeline.render.raycast import SensorModel
from pipeline.render.worksheet import build_worksheet
from pipeline.vision.geometry import compute_homography
from pipeline.vision.worksheet import (
    color_mask,
    find_shapes,
    fit_sheet_homography,
    order_reference_circles,
)

PX = np.asarray(seed001.REFERENCE_PX_MATLAB)
CM = np.asarray(seed001.REFERENCE_CM)


def test_homography_of_the_seed_pairs_agrees_with_opencv():
    ours = compute_homography(PX, CM)
    theirs, _ = cv2.findHomography(PX, CM, 0)
    grid = np.array([[x, y] for x in range(100, 900, 100) for y in range(50, 700, 100)], float)
    gap = np.linalg.norm(apply_homography(ours, grid) - apply_homography(theirs, grid), axis=1)
    # both fit the same nine pairs whose residuals are ~0.25 cm; they agree to a fraction of that
    assert gap.max() < 0.05


def test_seed_printed_homography_matches_up_to_scale():
    """The seed prints H to 4 decimals; an OpenCV least-squares fit of its pairs reproduces
    every entry within that rounding (after scaling to its H[2,2] = 1.0053)."""
    printed = np.asarray(seed001.H_PRINTED)
    H, _ = cv2.findHomography(PX, CM, 0)
    H = normalize_homography(H) * printed[2, 2]
    np.testing.assert_allclose(H, printed, atol=6e-4)


def test_ordering_by_geometry_undoes_any_shuffle(rng):
    H = compute_homography(CM, PX)
    for _ in range(5):
        shuffled = apply_homography(H, CM)[rng.permutation(9)]
        ordered = order_reference_circles(shuffled, CM, x_dir_px=(1.0, 0.0), y_dir_px=(0.0, -1.0))
        np.testing.assert_allclose(ordered, apply_homography(H, CM))


def test_wrong_orientation_is_caught_by_the_residual_check():
    H = compute_homography(CM, PX)
    px = apply_homography(H, CM)
    flipped = order_reference_circles(px, CM, x_dir_px=(-1.0, 0.0), y_dir_px=(0.0, -1.0))
    with pytest.raises(DegenerateGeometryError, match="x_dir_px"):
        fit_sheet_homography(flipped, CM, max_residual_cm=0.6)


@pytest.mark.parametrize(
    "turn, x_dir, y_dir",
    [
        (lambda x, y: (719 - y, x), [0, 1], [1, 0]),  # the webcam's photograph turned a quarter turn clockwise
        (lambda x, y: (1279 - x, 719 - y), [-1, 0], [0, 1]),  # half a turn
        (lambda x, y: (1279 - x, y), [-1, 0], [0, -1]),  # mirrored left-right
    ],
)
def test_a_turned_photograph_is_refused_with_the_orientation_that_fits(turn, x_dir, y_dir):
    """The seed's nine circle centres (its printed pixels, x right and y up on the sheet) in a
    photograph turned or mirrored: with the seed's orientation the fit is refused, and the
    message names the orientation the turn itself gives (where the sheet's axes went), with
    which the same call fits."""
    from pipeline.vision.worksheet import Shape, fit_reference_circles

    px = np.array([turn(x, y) for x, y in apply_homography(compute_homography(CM, PX), CM)], float)
    shapes = [Shape("blue", "circle", tuple(p), 300, 0.9) for p in px]
    kw = dict(max_residual_cm=0.6, source="sheet.jpg")
    with pytest.raises(DegenerateGeometryError) as err:
        fit_reference_circles(shapes, CM, x_dir_px=(1.0, 0.0), y_dir_px=(0.0, -1.0), **kw)
    assert str(err.value).startswith("sheet.jpg: reference circle")
    assert f"The circles do fit with worksheet.x_dir_px: {x_dir}, worksheet.y_dir_px: {y_dir} (" in str(err.value)
    ordered, est = fit_reference_circles(shapes, CM, x_dir_px=x_dir, y_dir_px=y_dir, **kw)
    assert np.max(est.residuals_px) < 0.6


@pytest.fixture(scope="module")
def sheet():
    return build_worksheet(seed=1, sensor=SensorModel(noise_sigma=2.0, supersample=2, vignetting=0.15))


@pytest.mark.parametrize("color", ["red", "green", "blue"])
def test_segmentation_finds_every_printed_shape(sheet, color):
    shapes = find_shapes(color_mask(sheet.images["sheet"], color, 0.45), color, min_area_px=150, rectangle_fill_min=0.875)
    truth = [s for s in sheet.truth["shapes"] if s["color"] == color]
    assert len(shapes) == len(truth)
    H = np.asarray(sheet.truth["H_px_from_sheet"])
    for s in truth:
        px = apply_homography(H, [s["center_cm"]])[0]
        near = min(shapes, key=lambda d: np.hypot(d.uv[0] - px[0], d.uv[1] - px[1]))
        assert (
            np.hypot(near.uv[0] - px[0], near.uv[1] - px[1]) < 1.0
        )  # px; perspective bias of a centroid is far smaller
        assert near.kind == s["kind"]


#: lights of other colours than the renderer's (linear-RGB gains): a warm lamp (about 3000 K),
#: a stronger one, a cool daylight, a fluorescent's green
CASTS = {"warm": (1.25, 1.0, 0.7), "strong warm": (1.4, 1.0, 0.55), "very warm": (1.6, 1.0, 0.4),
         "cool": (0.8, 1.0, 1.25), "green": (0.85, 1.15, 0.85)}  # fmt: skip


def _under(image: np.ndarray, cast) -> np.ndarray:
    """The photograph as under a light of another colour: each linear channel times its gain,
    the gains scaled so that the largest is 1 (as an automatic exposure keeps the paper from
    clipping; where it clips, its white is underestimated in that channel)."""
    from pipeline.common.colour import linear_to_srgb, srgb_to_linear

    lin = srgb_to_linear(image / 255.0) * (np.asarray(cast) / max(cast))
    return np.clip(np.round(linear_to_srgb(np.clip(lin, 0.0, 1.0)) * 255), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("cast", sorted(CASTS))
def test_segmentation_relative_to_the_paper_finds_every_shape_under_another_light(sheet, cast):
    """Under each light every printed shape is found once, of its kind, within 1 px of the
    renderer's true centre, when the colours are taken relative to the paper's white; the
    paper's white found is the light's colour (up to scale: it multiplied the paper's)."""
    from pipeline.vision.worksheet import detect_shapes, paper_white

    image = _under(sheet.images["sheet"], CASTS[cast])
    white = paper_white(image)
    expected = np.asarray(CASTS[cast]) * paper_white(sheet.images["sheet"])
    assert np.allclose(white, expected / expected.mean(), rtol=0.03), (white, expected / expected.mean())
    shapes = detect_shapes(image, {"red": 0.45, "green": 0.45, "blue": 0.45}, min_area_px=150, rectangle_fill_min=0.875, white=white)
    H = np.asarray(sheet.truth["H_px_from_sheet"])
    assert len(shapes) == len(sheet.truth["shapes"])
    for s in sheet.truth["shapes"]:
        px = apply_homography(H, [s["center_cm"]])[0]
        mine = [d for d in shapes if d.color == s["color"]]
        near = min(mine, key=lambda d: np.hypot(d.uv[0] - px[0], d.uv[1] - px[1]))
        assert np.hypot(near.uv[0] - px[0], near.uv[1] - px[1]) < 1.0 and near.kind == s["kind"], (cast, s)


@pytest.mark.parametrize("scale, cast", [(0.5, None), (0.35, None), (0.5, (0.8, 1.0, 0.7)), (0.5, (1.0, 0.8, 0.55))])
def test_every_shape_keeps_its_kind_in_a_smaller_photograph(sheet, scale, cast):
    """The sheet photographed from farther away (the image shrunk: a 1.6 cm disc of ~500 px,
    or ~250 px) under the renderer's light or another: every printed shape is found once and
    of its kind, within 1 px of its true centre (the renderer's, scaled with the image); the
    kind is read from the share of its enclosing rectangle a shape fills, which a small
    region's pixels measure as well as a large one's, unlike its perimeter."""
    from pipeline.vision.worksheet import detect_shapes, paper_white

    image = sheet.images["sheet"] if cast is None else _under(sheet.images["sheet"], cast)
    small = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    shapes = detect_shapes(small, {"red": 0.45, "green": 0.45, "blue": 0.45}, min_area_px=int(150 * scale**2),
                           rectangle_fill_min=0.875, white=paper_white(small))  # fmt: skip
    H = np.asarray(sheet.truth["H_px_from_sheet"])
    assert len(shapes) == len(sheet.truth["shapes"])
    for s in sheet.truth["shapes"]:
        px = scale * (apply_homography(H, [s["center_cm"]])[0] + 0.5) - 0.5
        mine = [d for d in shapes if d.color == s["color"]]
        near = min(mine, key=lambda d: np.hypot(d.uv[0] - px[0], d.uv[1] - px[1]))
        assert np.hypot(near.uv[0] - px[0], near.uv[1] - px[1]) < 1.0 and near.kind == s["kind"], (s, near)


def test_the_seeds_segmentation_alone_loses_the_red_shapes_under_a_warm_light(sheet):
    """Why the paper's white is taken out: with the seed's thresholds on the raw chromaticity, a
    warm light turns the paper red and the red shapes' chromaticity toward the paper's."""
    image = _under(sheet.images["sheet"], CASTS["very warm"])
    red = find_shapes(color_mask(image, "red", 0.45), "red", min_area_px=150, rectangle_fill_min=0.875)
    truth = [s for s in sheet.truth["shapes"] if s["color"] == "red"]
    assert [d.kind for d in red].count("circle") != sum(s["kind"] == "circle" for s in truth) or len(red) != len(truth)


def test_a_neutral_papers_white_changes_nothing():
    from pipeline.vision.worksheet import chromaticity, paper_white

    img = np.array([[[230, 230, 230], [220, 30, 30], [30, 150, 60], [35, 60, 215]]] * 4, np.uint8)
    assert np.allclose(paper_white(img), 1.0)
    assert np.allclose(chromaticity(img, paper_white(img)), chromaticity(img))


def test_getcolor_threshold_on_known_pixels():
    img = np.array([[[230, 230, 225], [220, 30, 30], [30, 150, 60], [35, 60, 215]]], np.uint8)
    assert color_mask(img, "red", 0.45).tolist() == [[False, True, False, False]]
    assert color_mask(img, "green", 0.45).tolist() == [[False, False, True, False]]
    assert color_mask(img, "blue", 0.45).tolist() == [[False, False, False, True]]


def test_a_triangle_or_two_touching_circles_is_no_circle():
    """Shapes drawn with OpenCV: a disc, one with a glare hole or a ragged edge, and ellipses
    (5:2, and 9 x 4 px) are circles, a square a rectangle; a triangle and two discs that touch
    (one region) are neither, so that no target circle is taken from them. The moment ellipse of
    a disc is the disc, of any ellipse the ellipse (a mathematical identity, up to sampling)."""
    import cv2

    rng = np.random.default_rng(0)

    def kinds(draw):
        mask = np.zeros((200, 200), np.uint8)
        draw(mask)
        return [s.kind for s in find_shapes(mask > 0, "red", min_area_px=50, rectangle_fill_min=0.875)]

    def ragged(m):
        cv2.circle(m, (100, 100), 30, 255, -1)
        edge = (cv2.dilate(m, np.ones((3, 3))) - cv2.erode(m, np.ones((3, 3)))) > 0
        flip = edge & (rng.random(m.shape) < 0.5)
        m[flip] = 255 - m[flip]

    assert kinds(lambda m: cv2.circle(m, (100, 100), 25, 255, -1)) == ["circle"]
    assert kinds(lambda m: (cv2.circle(m, (100, 100), 30, 255, -1), cv2.circle(m, (105, 95), 3, 0, -1))) == ["circle"]
    assert kinds(ragged) == ["circle"]
    assert kinds(lambda m: cv2.ellipse(m, (100, 100), (50, 20), 30, 0, 360, 255, -1)) == ["circle"]
    assert kinds(lambda m: cv2.ellipse(m, (100, 100), (9, 4), 30, 0, 360, 255, -1)) == ["circle"]
    assert kinds(lambda m: cv2.rectangle(m, (70, 70), (130, 120), 255, -1)) == ["rectangle"]
    tri = np.array([[100, 50], [143, 125], [57, 125]], np.int32)
    assert kinds(lambda m: cv2.fillPoly(m, [tri], 255)) == ["other"]
    assert kinds(lambda m: (cv2.circle(m, (75, 100), 25, 255, -1), cv2.circle(m, (124, 100), 25, 255, -1))) == ["other"]
