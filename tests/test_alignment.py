"""How well a homography lays one photograph of a plane onto another (pipeline/vision/alignment.py):
the exposure matched on the shared plane, the difference left, and the clicked pairs whose
columns are swapped."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from pipeline.vision.alignment import ExposureMatch, alignment_difference, fit_exposure


def _textured_pair(rng, gain, offset, outliers=0.2):
    """A reference view (a smooth random texture, 3 channels) and the other view of the same
    surface as a camera with another exposure would take it: ``(reference - offset) / gain``
    per channel, with square patches of other values (objects, ghosts) covering about
    ``outliers`` of it."""
    small = rng.uniform(40, 215, size=(30, 40, 3))
    ref = cv2.resize(small, (320, 240), interpolation=cv2.INTER_CUBIC)
    ref = np.clip(ref + rng.normal(0, 1.0, ref.shape), 1, 254)
    view = (ref - np.asarray(offset)) / np.asarray(gain)
    covered = np.zeros(ref.shape[:2], bool)
    while covered.mean() < outliers:
        r, c = rng.integers(0, 220), rng.integers(0, 300)
        view[r : r + 20, c : c + 20] = rng.uniform(0, 255, 3)
        covered[r : r + 20, c : c + 20] = True
    overlap = np.ones(ref.shape[:2], bool)
    overlap[:, :15] = False  # the warp's edge
    return np.clip(np.round(view), 0, 255).astype(np.uint8), np.round(ref).astype(np.uint8), overlap, covered


@pytest.mark.parametrize("gain, offset", [((1.0, 1.0, 1.0), (0.0, 0.0, 0.0)), ((1.25, 1.2, 1.3), (3.0, -2.0, 0.0)), ((0.8, 0.9, 0.75), (0.0, 5.0, -4.0))])
def test_the_exposure_fit_recovers_each_channels_gain_and_black_level(rng, gain, offset):
    """The map that made the other view (a mathematical identity of the test's own making) is
    found from the views alone, the patches that are not the surface left out."""
    view, ref, overlap, covered = _textured_pair(rng, gain, offset)
    m = fit_exposure(view, ref, overlap)
    assert np.allclose(m.gain, gain, atol=0.01), m.gain
    assert np.allclose(m.offset, offset, atol=1.5), m.offset
    surface = 1.0 - covered[overlap].mean()
    assert surface - 0.05 < m.agreement < surface + 0.02  # the surface, and few of the patches
    matched = m.apply(view)
    on_surface = overlap & ~covered & np.all((view > 0) & (view < 255), axis=2)  # not clipped in the view
    assert np.percentile(np.abs(matched.astype(int) - ref)[on_surface], 99) <= 3


def test_the_exposure_map_applied_is_its_affine_map_rounded_and_clipped(rng):
    image = rng.integers(0, 256, size=(50, 60, 3), dtype=np.uint8)
    m = ExposureMatch(gain=(1.3, 0.7, 1.0), offset=(-10.0, 4.6, 0.0), agreement=0.9, samples=100)
    expected = np.clip(np.round(image * np.array(m.gain) + np.array(m.offset)), 0, 255).astype(np.uint8)
    assert np.array_equal(m.apply(image), expected)
    assert np.array_equal(m.apply(image[..., 0]), expected[..., 0])
    assert np.array_equal(ExposureMatch.identity(3).apply(image), image)


def test_the_clipped_share_counts_the_pixels_clipped_in_one_view_only(rng):
    """Pixels white in both views are the same (a white sheet in both); those white in one only
    are lost (an over-exposed view): only they count."""
    ref = rng.integers(30, 200, size=(100, 100, 3), dtype=np.uint8)
    view = ref.copy()
    view[:30] = 255  # 30 % of the rows clipped in the view alone
    ref[90:], view[90:] = 255, 255  # 10 % white in both
    m = fit_exposure(view, ref, np.ones((100, 100), bool))
    assert abs(m.clipped - 0.30) < 0.003, m.clipped  # cv2.erode keeps the image's own edge: all 100 rows sampled


@pytest.fixture(scope="module")
def floor_pair():
    """The default world's floor6 and floor7 (rendered at 640 x 480, one sample per pixel), its
    clicked floor6 -> floor7 pairs and the true floor homography (the renderer's cameras)."""
    from tests.test_detection import _render_floore

    scene, imgs = _render_floore(0)
    pairs = scene.clicks["floor6_floor7"].rows
    H_true = np.asarray(scene.truth["homographies"]["floor7_from_floor6"])
    return imgs["floor6"], imgs["floor7"], pairs[:, :2], pairs[:, 2:], H_true


def test_the_true_homography_leaves_a_small_difference_and_its_inverse_a_large_one(floor_pair):
    """Under the renderer's own floor homography the two views differ by the noise and the
    objects (fewer than half the pixels): a median of a few levels; its inverse, which is what
    swapped columns give, lays the floor on another part of it."""
    img6, img7, _, _, H_true = floor_pair
    right = alignment_difference(img7, img6, H_true)
    wrong = alignment_difference(img7, img6, np.linalg.inv(H_true))
    assert right <= 3.0 and wrong >= 3 * right, (right, wrong)
    big6, big7 = (cv2.resize(i, (1920, 1440), interpolation=cv2.INTER_CUBIC) for i in (img6, img7))
    S = np.array([[3.0, 0, 1.0], [0, 3.0, 1.0], [0, 0, 1]])  # 640 -> 1920 px, pixel centres at integers
    assert abs(alignment_difference(big7, big6, S @ H_true @ np.linalg.inv(S)) - right) <= 1.0  # shrunk to 640 first


def test_clicked_pairs_with_their_columns_swapped_are_refused_and_as_given_pass(floor_pair, tmp_path):
    from pipeline.errors import InputFileError
    from pipeline.stages._inputs import check_pair_reading

    img6, img7, p6, p7, _ = floor_pair
    check_pair_reading(tmp_path / "floor6_floor7.csv", img6, img7, p6, p7)
    with pytest.raises(InputFileError, match=r"floor6_floor7\.csv: the columns look swapped"):
        check_pair_reading(tmp_path / "floor6_floor7.csv", img6, img7, p7, p6)


@pytest.mark.parametrize(
    "reading, message",
    [
        (lambda p: p[:, ::-1], "x and y look swapped in both images"),
        (lambda p: 0.5 * p, "clicked on a copy half the photographs' size"),
    ],
    ids=["x and y exchanged", "halved"],
)
@pytest.mark.parametrize("light", [1.0, 0.5], ids=["as rendered", "half as bright"])
def test_clicked_pairs_meant_another_way_are_refused_naming_the_mistake(floor_pair, tmp_path, reading, message, light):
    """The renderer's clicks written as a matrix's (row, column) or in the pixels of a copy half
    the size: each fits a homography as well as the clicks do, and the reading that undoes
    the mistake lays floor6 on floor7 far better than the numbers as written. Only the pairs
    whose undone reading lies in both images are kept, as a file that passes the in-image check
    would hold them."""
    from pipeline.errors import InputFileError
    from pipeline.stages._inputs import check_pair_reading

    img6, img7, p6, p7, _ = floor_pair
    img6, img7 = ((i * light).astype(np.uint8) for i in (img6, img7))  # a dim photograph's differences are all smaller
    h, w = img6.shape[:2]
    q6, q7 = reading(p6), reading(p7)
    keep = np.all((q6 >= 0) & (q6 <= [w - 1, h - 1]) & (q7 >= 0) & (q7 <= [w - 1, h - 1]), axis=1)
    assert keep.sum() >= 6
    with pytest.raises(InputFileError, match=message):
        check_pair_reading(tmp_path / "floor6_floor7.csv", img6, img7, q6[keep], q7[keep])
    check_pair_reading(tmp_path / "floor6_floor7.csv", img6, img7, p6[keep], p7[keep])


def test_honest_clicks_bunched_in_a_corner_are_not_read_another_way(floor_pair, tmp_path, rng):
    """Twenty sets of 4-8 clicks with 2 px of noise, all in floor6's top-left corner (the
    renderer's floor homography gives their floor7 points): their homography is poor away from
    them, and read another way they can lay a sliver of plain floor on plain floor (one of these
    sets was refused as misread before the other reading had to cover half as much of floor7);
    that is no evidence of the mistake, so none is refused as misread (the click checks that
    follow judge them)."""
    from pipeline.common.projective import apply_homography
    from pipeline.stages._inputs import check_pair_reading

    img6, img7, _, _, H_true = floor_pair
    for _ in range(20):
        n = rng.integers(4, 9)
        p6 = np.column_stack([rng.uniform(35, 90, n), rng.uniform(65, 145, n)])
        p7 = apply_homography(H_true, p6)
        p6, p7 = p6 + rng.normal(0, 2, p6.shape), p7 + rng.normal(0, 2, p7.shape)
        check_pair_reading(tmp_path / "floor6_floor7.csv", img6, img7, p6, p7)


def test_views_that_do_not_overlap_have_no_difference_to_give():
    image = np.full((120, 160, 3), 100, np.uint8)
    far = np.array([[1.0, 0.0, 5000.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    assert alignment_difference(image, image, far) == float("inf")


@pytest.mark.parametrize("noise", [0.0, 0.5, 2.0, 4.0])
def test_a_floor_of_one_colour_gets_its_gain_not_a_flat_line(rng, noise):
    """A plain floor (one colour, only sensor noise) photographed 1.1 times as bright: its
    values barely correlate, so a fitted slope would be mostly noise; the map is the ratio of
    the two views' means, 1 / 1.1 in each channel (the test's own change)."""
    ref = np.clip(np.round(np.array([120.0, 110.0, 100.0]) + rng.normal(0, noise, (200, 200, 3))), 0, 255).astype(np.uint8)
    view = np.clip(np.round(np.array([120.0, 110.0, 100.0]) * 1.1 + rng.normal(0, noise, (200, 200, 3))), 0, 255).astype(np.uint8)
    m = fit_exposure(view, ref, np.ones((200, 200), bool))
    assert np.allclose(m.gain, 1 / 1.1, atol=0.01) and np.allclose(m.offset, 0.0), (m.gain, m.offset)
    assert m.clipped == 0.0


def test_a_bright_floor_at_the_clip_is_not_counted_lost(rng):
    """A white floor (mean 250, texture spread 15) and the other view 5 % darker: many pixels
    sit at 255 in the brighter view, but the other view is close to the clip there too, so few
    count as lost; the same floor 40 % brighter in the view has lost most of it."""
    texture = cv2.resize(rng.normal(250, 15, (25, 25)), (200, 200), interpolation=cv2.INTER_CUBIC)[..., None] * np.ones(3)
    ref = np.clip(np.round(texture * 0.95), 0, 255).astype(np.uint8)
    view = np.clip(np.round(texture), 0, 255).astype(np.uint8)
    assert (view == 255).mean() > 0.2  # the brighter view is clipped on much of the floor
    assert fit_exposure(view, ref, np.ones((200, 200), bool)).clipped < 0.2
    darker = np.clip(np.round(texture * 0.6), 0, 255).astype(np.uint8)
    brighter = np.clip(np.round(texture * 0.6 * 1.4), 0, 255).astype(np.uint8)
    assert fit_exposure(np.clip(np.round(texture * 1.4), 0, 255).astype(np.uint8), darker, np.ones((200, 200), bool)).clipped > 0.5
    assert fit_exposure(brighter, darker, np.ones((200, 200), bool)).clipped == 0.0


def test_a_blur_beyond_the_setting_is_refused_naming_the_blurred_file():
    """refuse_blur: the file the match does not blur is the blurred one; the blur and the limit
    are stated at 640 wide (a 1280-wide view's 2.4 px is 1.2 px there, its 2 px limit 1 px); a
    blur at the search's end is refused whatever the limit, and no blur or one within passes."""
    from pipeline.errors import InputFileError
    from pipeline.vision.alignment import SharpnessMatch, refuse_blur

    names, why = ("a/floor6.jpg", "a/floor7.jpg"), "why it matters"
    over = SharpnessMatch(blurred="reference", sigma_px=2.4, before=10.0, after=5.0)
    with pytest.raises(InputFileError, match=r"^a/floor7\.jpg is blurred: a/floor6\.jpg must be blurred by a Gaussian of 1\.20 px "
                                             r"\(at 640 wide\).*beyond s\.max_blur_px 1: why it matters\. Take a/floor7\.jpg again"):
        refuse_blur(over, 2.0, 2.0, names=names, key="s.max_blur_px", why=why)
    view = SharpnessMatch(blurred="view", sigma_px=1.0, before=10.0, after=5.0, at_search_end=True)
    with pytest.raises(InputFileError, match=r"^a/floor6\.jpg is blurred: a/floor7\.jpg must be blurred by a Gaussian of at least 1\.00 px"):
        refuse_blur(view, 5.0, 1.0, names=names, key="s.max_blur_px", why=why)
    refuse_blur(dataclasses.replace(over, sigma_px=2.0), 2.0, 2.0, names=names, key="s.max_blur_px", why=why)
    refuse_blur(SharpnessMatch(blurred=None, sigma_px=0.0, before=1.0, after=1.0), 0.5, 1.0, names=names, key="k", why=why)
