"""The embedded Floor-E world: determinism, and images that agree with their own truth."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.common.camera import (
    PinholeCamera,
    homography_between_views,
    project_points,
)
from pipeline.render.floore import build_floore
from pipeline.render.raycast import SensorModel
from pipeline.vision.scoring import psnr
from pipeline.vision.warp import Canvas, warp_to_canvas

KW = dict(
    width=240, height=180, focal_px=460 * 240 / 640, tile_size_m=0.31, n_points=10, click_noise_px=0.5, margin_px=6
)


@pytest.fixture(scope="module")
def scene():
    return build_floore(seed=5, sensor=SensorModel(noise_sigma=1.0, supersample=2, vignetting=0.0), **KW)


def test_same_seed_same_bytes(scene):
    again = build_floore(seed=5, sensor=SensorModel(noise_sigma=1.0, supersample=2, vignetting=0.0), **KW)
    for name in scene.images:
        np.testing.assert_array_equal(again.images[name], scene.images[name])
    for name in scene.clicks:
        np.testing.assert_array_equal(again.clicks[name].rows, scene.clicks[name].rows)


def test_other_seed_other_images(scene):
    other = build_floore(seed=6, sensor=SensorModel(noise_sigma=1.0, supersample=2, vignetting=0.0), **KW)
    assert not np.array_equal(other.images["floor2"], scene.images["floor2"])


def test_clicks_are_true_tile_corners_plus_click_noise(scene):
    """Clicked floor2 tile corners minus the true projections of their corners: zero-mean noise
    of the configured size (provenance: the renderer's cameras)."""
    cam = PinholeCamera.from_dict(scene.truth["views"]["floor2"])
    rows = scene.clicks["floor2_tiles"].rows
    world = np.column_stack([rows[:, 2:] * 0.31, np.zeros(len(rows))])
    err = rows[:, :2] - project_points(cam, world)
    assert np.all(np.abs(err) < 5 * 0.5)
    assert 0.2 < err.std() < 1.0


def test_grout_lines_appear_where_the_truth_puts_them(scene):
    """Pixels at projected tile corners (grout crossings) are darker than at tile centres."""
    cam = PinholeCamera.from_dict(scene.truth["views"]["floor2"])
    img = scene.images["floor2"].mean(axis=2)
    ii, jj = np.meshgrid(np.arange(-3, 8), np.arange(-3, 8), indexing="ij")
    ij = np.column_stack([ii.ravel(), jj.ravel()]).astype(float)
    corners = project_points(cam, np.column_stack([ij * 0.31, np.zeros(len(ij))]))
    centres = project_points(cam, np.column_stack([(ij + 0.5) * 0.31, np.zeros(len(ij))]))
    inside = lambda p: np.all(np.isfinite(p), 1) & (p[:, 0] > 2) & (p[:, 0] < 237) & (p[:, 1] > 60) & (p[:, 1] < 177)  # noqa: E731
    c = np.rint(corners[inside(corners)]).astype(int)
    t = np.rint(centres[inside(centres)]).astype(int)
    assert len(c) >= 4 and len(t) >= 4
    assert img[c[:, 1], c[:, 0]].mean() < img[t[:, 1], t[:, 0]].mean() - 25


def test_true_plane_homography_maps_floor2_onto_floor3(scene):
    """Warping floor2 by the truth's H reproduces floor3 where they overlap (up to noise,
    resampling and vignetting-free shading differences)."""
    cams = {n: PinholeCamera.from_dict(scene.truth["views"][n]) for n in ("floor2", "floor3")}
    H = homography_between_views(cams["floor2"], cams["floor3"])
    np.testing.assert_allclose(H, scene.truth["homographies"]["floor3_from_floor2"])
    warped, valid = warp_to_canvas(scene.images["floor2"], H, Canvas(240, 180))
    assert valid.mean() > 0.3
    good = psnr(warped, scene.images["floor3"], valid)
    # the same comparison with H off by a 2-pixel shift: the margin the test relies on
    shifted, valid_s = warp_to_canvas(
        scene.images["floor2"], np.array([[1, 0, 2.0], [0, 1, 0], [0, 0, 1]]) @ H, Canvas(240, 180)
    )
    bad = psnr(shifted, scene.images["floor3"], valid_s & valid)
    assert good > bad + 3


def test_spread_pick_spreads_the_clicks():
    """Points crowded in a strip (far tiles near the horizon) and a few spread below: the picks
    are all distinct and reach the spread part, where uniform picks would mostly miss it."""
    from pipeline.render.floore import spread_pick

    rng = np.random.default_rng(0)
    strip = np.column_stack([rng.uniform(0, 640, 400), rng.uniform(60, 110, 400)])
    below = np.column_stack([rng.uniform(0, 640, 20), rng.uniform(150, 470, 20)])
    pts = np.vstack([strip, below])
    pick = spread_pick(pts, 12, np.random.default_rng(1))
    assert len(set(pick.tolist())) == 12
    assert np.sum(pick >= len(strip)) >= 4  # uniform picks: 12 * 20 / 420 = 0.6 expected
    with pytest.raises(ValueError, match="cannot pick"):
        spread_pick(pts[:5], 12, np.random.default_rng(1))


def test_the_ideal_panorama_reuses_the_left_view_without_changing_a_pixel():
    """The ideal panorama's canvas holds the left view at an integer offset; copying the left
    view's radiance there gives the canvas the whole render gives."""
    from pipeline.render.skyline import pano_camera, render_directions

    cam = pano_camera("left", 48, 36, 40.0)
    shape, offset = (50, 90), (-30, -6)
    whole = render_directions(cam, 3, 2, shape=shape, offset=offset)
    left = render_directions(cam, 3, 2)
    reused = render_directions(cam, 3, 2, shape=shape, offset=offset, known=(left, (30, 6)))
    np.testing.assert_allclose(reused, whole, rtol=0, atol=1e-12)
    np.testing.assert_allclose(whole[6:42, 30:78], left, rtol=0, atol=1e-12)
