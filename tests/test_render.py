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


def test_lattice_hashing_gives_the_hashes_themselves():
    """The texture's noise and per-tile hashes, gathered from a table of each lattice point's
    hash, equal hash01 at every point: a small span (the table) and a span wider than the
    samples (hashed point by point), with negative coordinates."""
    from pipeline.render import texture

    rng = np.random.default_rng(3)
    for lo, hi in ((-3.0, 2.0), (-1e4, 1e4)):
        u, v = rng.uniform(lo, hi, 5000), rng.uniform(lo, hi, 5000)
        for scale in (0.02, 0.5):
            x, y = u / scale, v / scale
            i0, j0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
            fx, fy = x - np.floor(x), y - np.floor(y)
            fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
            h = lambda di, dj: texture.hash01(i0 + di, j0 + dj, 7, 11)  # noqa: E731
            expected = (h(0, 0) * (1 - fx) + h(1, 0) * fx) * (1 - fy) + (h(0, 1) * (1 - fx) + h(1, 1) * fx) * fy
            np.testing.assert_array_equal(texture.value_noise(u, v, scale, 7, 11), expected)
            np.testing.assert_array_equal(texture.lattice_hash01(i0, j0, 7, 3), texture.hash01(i0, j0, 7, 3))
    np.testing.assert_array_equal(texture.lattice_hash01(np.arange(-5, 5), 2, 1, 0), texture.hash01(np.arange(-5, 5), 2, 1, 0))
    assert texture.value_noise(np.empty(0), np.empty(0), 0.1, 0).shape == (0,)
    assert texture.value_noise(np.array([0.5]), np.empty(0), 0.1, 0).shape == (0,)
    top = np.array([2**63 - 1])  # a span reaching the top of int64 is hashed point by point
    np.testing.assert_array_equal(texture.lattice_hash01(top, 0, 1, 0), texture.hash01(top, 0, 1, 0))
    # a 2-D block of samples within a few lattice cells: the table's path
    uu, vv = np.meshgrid(np.linspace(0.01, 0.09, 40), np.linspace(-0.05, 0.03, 30))
    x, y = uu / 0.02, vv / 0.02
    i0, j0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    assert texture._lattice_table(i0, j0, 1, 7, 11) is not None
    fx, fy = x - np.floor(x), y - np.floor(y)
    fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    h = lambda di, dj: texture.hash01(i0 + di, j0 + dj, 7, 11)  # noqa: E731
    expected = (h(0, 0) * (1 - fx) + h(1, 0) * fx) * (1 - fy) + (h(0, 1) * (1 - fx) + h(1, 1) * fx) * fy
    np.testing.assert_array_equal(texture.value_noise(uu, vv, 0.02, 7, 11), expected)


def test_exposure_in_bands_is_the_whole_image_formula():
    """expose works a band of rows at a time; the result is the camera response written for the
    whole image at once (vignetting, sRGB curve, the noise drawn in one go, 8-bit rounding),
    byte for byte, on an image taller than a band and one narrower than a row of a band."""
    from pipeline.common.colour import linear_to_srgb
    from pipeline.render import raycast

    rng = np.random.default_rng(0)
    for shape in ((300, 700, 3), (5, 3, 3), (2, 70_000, 3), (4, 0, 3)):
        radiance = rng.uniform(0.0, 1.3, shape)
        for sensor in (SensorModel(exposure=1.2, vignetting=0.1), SensorModel(noise_sigma=0.0, vignetting=0.28)):
            h, w = shape[:2]
            yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
            r2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2)
            srgb = linear_to_srgb(radiance * (sensor.exposure * (1.0 - sensor.vignetting * r2))[..., None]) * 255.0
            if sensor.noise_sigma > 0:
                srgb = srgb + np.random.default_rng(9).normal(0.0, sensor.noise_sigma, size=srgb.shape)
            expected = np.clip(np.rint(srgb), 0, 255).astype(np.uint8)
            np.testing.assert_array_equal(raycast.expose(radiance, sensor, np.random.default_rng(9)), expected)
    assert 300 * 700 > raycast.EXPOSE_PIXELS and 70_000 > raycast.EXPOSE_PIXELS  # several bands; one row per band


def test_the_skyline_does_not_depend_on_how_its_pixels_are_chunked(monkeypatch):
    """render_directions evaluates CHUNK_PIXELS pixels at a time; with chunks of an odd few
    pixels (less than a row) the radiance is the same to the last bit, known block included."""
    from pipeline.render import skyline

    cam = skyline.pano_camera("left", 64, 48, 46.0)
    block = skyline.render_directions(cam, 0, 2)
    canvas = skyline.render_directions(cam, 0, 2, shape=(60, 90), offset=(-10, -5), known=(block, (10, 5)))
    monkeypatch.setattr(skyline, "CHUNK_PIXELS", 37)
    np.testing.assert_array_equal(skyline.render_directions(cam, 0, 2), block)
    again = skyline.render_directions(cam, 0, 2, shape=(60, 90), offset=(-10, -5), known=(block, (10, 5)))
    np.testing.assert_array_equal(again, canvas)


def test_the_renderers_reductions_give_numpys_values():
    """row_norms and sample_mean_spread add in NumPy's order: they give np.linalg.norm's, the
    mean's and the max-less-min spread's values, for the sample counts the renderer uses (2 x 2
    to 6 x 6) on C-ordered arrays as it makes them, values of very different sizes, NaN and
    infinities among them."""
    from pipeline.render import raycast

    rng = np.random.default_rng(4)
    v = rng.normal(size=(5000, 3)) * rng.choice([1e-8, 1.0, 1e8], size=(5000, 3))
    v[:3] = [[np.nan, 1, 2], [np.inf, 0, 0], [0.0, -0.0, 0.0]]
    np.testing.assert_array_equal(raycast.row_norms(v), np.linalg.norm(v, axis=1))
    for ns in (1, 4, 9, 16, 36):
        rad = rng.uniform(0.0, 2.0, (700, ns, 3)) * rng.choice([1e-6, 1.0, 1e3], size=(700, ns, 3))
        rad[0, 0, 1] = np.inf
        with np.errstate(invalid="ignore"):  # one sample: inf less inf, NaN on both sides
            mean, spread = raycast.sample_mean_spread(rad)
            np.testing.assert_array_equal(mean, rad.mean(axis=1))
            np.testing.assert_array_equal(spread, (rad.max(axis=1) - rad.min(axis=1)).max(axis=1))


def test_tile_hashes_of_several_channels_are_each_channels_hashes():
    """lattice_hashes finds the span once for all channels; each channel's values are hash01's
    (a span of a few tiles, one wider than the samples, and none)."""
    from pipeline.render import texture

    rng = np.random.default_rng(5)
    for span in (3, 10**6):
        i, j = rng.integers(-span, span, 2000), rng.integers(-span, span, 2000)
        for c, got in zip((0, 1, 2, 3), texture.lattice_hashes(i, j, 9, (0, 1, 2, 3))):
            np.testing.assert_array_equal(got, texture.hash01(i, j, 9, c))
    assert [h.shape for h in texture.lattice_hashes(np.empty(0, int), np.empty(0, int), 9, (0, 1))] == [(0,), (0,)]


def test_a_plane_hit_from_one_origin_gives_the_per_ray_values():
    """Rays from one broadcast origin (a camera's) are intersected with a plane with its
    distance computed once; the distances and normals agree with rays from a copied origin
    (to rounding for a tilted plane, exactly for the floor), and the normals face the rays."""
    from pipeline.render.raycast import TexturedPlane

    rng = np.random.default_rng(6)
    dirs = rng.normal(size=(3000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    centre = np.array([0.3, -0.2, 0.4])
    for u, v, exact in (((1, 0, 0), (0, 1, 0), True), ((0.6, 0.8, 0), (0, 0, 1), False)):
        plane = TexturedPlane("p", (0.1, 0.2, 0.0), u, v, lambda a, b: np.zeros(a.shape + (3,)))
        t_b, n_b = plane.intersect(np.broadcast_to(centre, dirs.shape), dirs)
        t_c, n_c = plane.intersect(np.tile(centre, (len(dirs), 1)), dirs)
        if exact:
            np.testing.assert_array_equal(t_b, t_c)
        else:
            np.testing.assert_allclose(t_b, t_c, rtol=1e-13, atol=0)
        np.testing.assert_array_equal(n_b, n_c)
        assert np.all(np.einsum("ij,ij->i", n_b, dirs) <= 0)  # every normal faces its ray
    # all rays from one side: the normals are one read-only row, the same values
    down = np.tile([0.0, 0.0, -1.0], (5, 1))
    _, n = TexturedPlane("f", (0, 0, 0), (1, 0, 0), (0, 1, 0), None).intersect(np.broadcast_to(centre, down.shape), down)
    np.testing.assert_array_equal(n, np.tile([0.0, 0.0, 1.0], (5, 1)))


def test_the_radial_factor_without_k3_is_the_full_polynomial():
    """Without k3 the lens's r^6 term is skipped: the distorted points are the full polynomial's
    to the last bit (the term adds zero), and undistorting them gives the points back."""
    from pipeline.common import camera

    rng = np.random.default_rng(7)
    xy = rng.uniform(-0.8, 0.8, (4000, 2))
    dist = np.array([-0.015, 0.003, 0.0004, -0.0003, 0.0])
    k1, k2, p1, p2, k3 = dist
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    expected = np.column_stack(
        [x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x), y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y]
    )
    np.testing.assert_array_equal(camera.distort_normalized(xy, dist), expected)
    np.testing.assert_allclose(camera.undistort_normalized(expected, dist), xy, rtol=0, atol=1e-14)


def test_a_skyline_direction_has_its_radiance_whatever_is_evaluated_with_it(monkeypatch):
    """skyline_radiance evaluates the sky, the buildings and the river each in its own
    directions: a direction's radiance is the same evaluated alone, in a shuffled batch or in a
    batch of one kind, for directions of all three kinds (the river's reflections included)."""
    from pipeline.render import skyline

    cam = skyline.pano_camera("left", 64, 48, 46.0)
    gx, gy = np.meshgrid(np.arange(64.0), np.arange(48.0))
    pix = np.column_stack([gx.ravel(), gy.ravel(), np.ones(gx.size)])
    d = (pix @ np.linalg.inv(cam.K).T) @ cam.R
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = np.vstack([d, [[0.0, 1.0, -0.3], [0.1, 1.0, 0.02], [0.0, 0.2, 1.0]]])  # river, roofline, zenith
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    seen = {}

    def counted(part):
        f = getattr(skyline, part)

        def g(az, *args):
            seen[part] = seen.get(part, 0) + len(az)
            return f(az, *args)

        monkeypatch.setattr(skyline, part, g)

    for part in ("_sky", "_buildings", "_river"):
        counted(part)
    whole = skyline.skyline_radiance(d, 2)
    assert all(seen.get(part, 0) > 0 for part in ("_sky", "_buildings", "_river")), seen  # all three kinds
    el = np.degrees(np.arcsin(d[:, 2]))
    perm = np.random.default_rng(0).permutation(len(d))
    np.testing.assert_array_equal(skyline.skyline_radiance(d[perm], 2), whole[perm])
    for k in (0, len(d) - 3, len(d) - 2, len(d) - 1):
        np.testing.assert_array_equal(skyline.skyline_radiance(d[k : k + 1], 2), whole[k : k + 1])
    low = el < 3.0
    np.testing.assert_array_equal(skyline.skyline_radiance(d[low], 2), whole[low])
