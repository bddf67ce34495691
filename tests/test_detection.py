"""Non-planar object detection: the homography-difference principle, clean-up and blobs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.common.camera import PinholeCamera
from pipeline.errors import DegenerateGeometryError
from pipeline.render.floore import CLUTTER, cluttered_scene, floor_camera
from pipeline.render.raycast import SensorModel, render_image
from pipeline.vision.detection import (
    Blob,
    channel_max,
    clean_difference,
    colour_contacts,
    contact_point,
    detect_non_planar_objects,
    distance_to_footprint,
    find_blobs,
    label_pixels,
    stats_matrix,
    tolerant_difference,
    warp_into,
)


@pytest.fixture(scope="module")
def views():
    scene = cluttered_scene(0.31, 0)
    out = {}
    for k, name in enumerate(("floor6", "floor7")):
        cam = floor_camera(name, 320, 240, 230)
        img, lab = render_image(scene, cam, SensorModel(noise_sigma=1.0, supersample=2), np.random.default_rng(k))
        out[name] = (cam, img, lab)
    return out


def _true_h(views):
    from pipeline.common.camera import homography_between_views

    return homography_between_views(views["floor6"][0], views["floor7"][0])


def test_floor_cancels_and_objects_remain_under_the_true_homography(views):
    """With the true floor homography, the difference is at noise level on bare floor and large
    on the objects (ground truth: the renderer's per-pixel labels)."""
    H76 = _true_h(views)
    _, img6, lab6 = views["floor6"]
    _, img7, lab7 = views["floor7"]
    diff, overlap = detect_non_planar_objects(img7, img6, np.linalg.inv(H76))
    warped, _ = warp_into(img7, np.linalg.inv(H76), img6.shape)
    # at 320 x 240 the far grout lines are finer than a pixel: forgive the one-pixel resampling
    g = tolerant_difference(img6, warped, overlap, 1)
    # where floor6 sees bare floor and floor7's warped pixel is bare floor too
    lab7_in_6, _ = warp_into(lab7.astype(np.float32), np.linalg.inv(H76), img6.shape)
    both_floor = (lab6 == 0) & (np.rint(lab7_in_6) == 0) & overlap
    both_floor = cv2.erode(both_floor.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    assert np.percentile(g[both_floor], 99) < 20
    # every solid stands out over a good part of its image (its sides and edges; the inside of a
    # uniformly coloured object can match its own misplaced image), the flat paper nowhere
    for k, o in enumerate(CLUTTER):
        on = (lab6 == k + 1) & overlap
        frac = float((g[on] > 30).mean())
        assert (frac > 0.1) if o.kind != "flat" else (frac < 0.01), (o.name, frac)


def test_flat_paper_does_not_stand_out(views):
    H76 = _true_h(views)
    _, img6, lab6 = views["floor6"]
    _, img7, _ = views["floor7"]
    diff, overlap = detect_non_planar_objects(img7, img6, np.linalg.inv(H76))
    paper = [k + 1 for k, o in enumerate(CLUTTER) if o.kind == "flat"]
    inner = cv2.erode(np.isin(lab6, paper).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool) & overlap
    assert inner.sum() > 50
    assert np.percentile(diff.max(axis=2)[inner], 95) < 20


def test_tolerant_difference_forgives_a_one_pixel_shift(rng):
    img = cv2.GaussianBlur(rng.integers(0, 255, (60, 80, 3), dtype=np.uint8), (0, 0), 1.0)
    shifted = np.roll(img, 1, axis=1)
    ov = np.ones(img.shape[:2], bool)
    plain = np.abs(img.astype(int) - shifted.astype(int)).max(axis=2)[:, 2:-2]
    tol = tolerant_difference(img, shifted, ov, 1)[:, 2:-2]
    assert plain.mean() > 3
    assert tol.max() == 0


@pytest.mark.parametrize("radius", [0, 1, 2, 3])
@pytest.mark.parametrize("channels", [3, None])
def test_tolerant_difference_is_its_definition(rng, radius, channels):
    """min over |dx|, |dy| <= radius of max over channels |img(x) - warped(x + d)|, the warped
    image's border repeated, zero outside the overlap: the docstring's formula in integers."""
    shape = (23, 31) + ((channels,) if channels else ())
    img, warped = (rng.integers(0, 256, shape, dtype=np.uint8) for _ in range(2))
    overlap = rng.random(shape[:2]) > 0.3
    pad = np.pad(warped.astype(int), [(radius, radius), (radius, radius)] + ([(0, 0)] if channels else []), mode="edge")
    best = np.full(shape[:2], 10**9)
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            d = np.abs(img.astype(int) - pad[radius + dy : radius + dy + shape[0], radius + dx : radius + dx + shape[1]])
            best = np.minimum(best, d.max(axis=2) if channels else d)
    best[~overlap] = 0
    np.testing.assert_array_equal(tolerant_difference(img, warped, overlap, radius), best)
    with pytest.raises(ValueError, match="uint8"):
        tolerant_difference(img.astype(np.int16), warped, overlap, radius)


def test_channel_max_and_label_pixels_equal_numpy(rng):
    """The fast forms give what ``max(axis=2)`` and ``nonzero(labels == k)`` give, in the same
    order, also for a label that is absent."""
    img = rng.integers(0, 256, (40, 50, 3), dtype=np.uint8)
    np.testing.assert_array_equal(channel_max(img), img.max(axis=2))
    labels = rng.integers(0, 4, (40, 50)).astype(np.int32)
    labels[labels == 2] = 0  # label 2 absent
    got = label_pixels(labels, 4)
    assert len(got) == 4
    for k, (rows, cols) in enumerate(got, start=1):
        want = np.nonzero(labels == k)
        np.testing.assert_array_equal(rows, want[0])
        np.testing.assert_array_equal(cols, want[1])


def test_views_that_do_not_overlap_are_refused(views):
    _, img6, _ = views["floor6"]
    H = np.array([[1.0, 0, 5000.0], [0, 1.0, 0], [0, 0, 1.0]])
    with pytest.raises(DegenerateGeometryError, match="do not overlap"):
        detect_non_planar_objects(img6, img6, H)


def test_clean_up_keeps_big_regions_and_drops_specks(rng):
    diff = np.zeros((100, 120), np.uint8)
    diff[20:50, 20:45] = 200  # an object
    diff[70:90, 80:110] = 200  # another
    specks = rng.integers(0, 100 * 120, 40)
    diff.flat[specks] = 255  # isolated noise pixels
    binary = clean_difference(
        diff,
        np.ones_like(diff, bool),
        threshold=30,
        median_ksize=3,
        open_radius=1,
        close_radius=3,
        min_area_px=50,
        border_px=2,
    )
    lab, blobs = find_blobs(binary, contact_band_px=0)
    assert len(blobs) == 2
    # the opening rounds off each rectangle's four corner pixels, nothing more
    assert sorted(b.area_px for b in blobs) == [20 * 30 - 4, 30 * 25 - 4]


def test_contact_point_is_the_bottom_of_the_region():
    rows, cols = np.mgrid[0:10, 0:10]
    tri = np.column_stack([rows[rows >= cols], cols[rows >= cols]])  # lower triangle
    x, y = contact_point(tri, band_px=0)
    assert y == 9 and x == pytest.approx(4.5)


def _floor_with_object(rng):
    """A beige floor with noise, a red box over rows 60-99 and columns 40-79, a darker shadow
    of the floor below it (rows 100-109) and a green box elsewhere (rows 20-49, columns
    150-179); the blob covers the red box's upper part and its ghost (rows 30-84)."""
    img = np.clip(rng.normal([200, 185, 160], 3.0, (160, 220, 3)), 0, 255).astype(np.uint8)
    img[60:100, 40:80] = (170, 30, 25)
    img[100:110, 40:80] = (120, 111, 96)  # the floor's colour at 60 % brightness
    img[20:50, 150:180] = (30, 150, 40)
    lab = np.zeros(img.shape[:2], np.int32)
    lab[30:85, 30:80] = 1
    blob = Blob(
        label=1, area_px=int((lab == 1).sum()), centroid=(55.0, 57.0), contact=(55.0, 84.0), bbox=(30, 30, 85, 80)
    )
    return img, lab, blob


def test_colour_contact_reaches_the_base_the_difference_misses(rng):
    """The grown region ends at the red box's last row (99, by construction), not in its
    shadow below, and leaves the green box alone."""
    img, lab, blob = _floor_with_object(rng)
    overlap = np.ones(lab.shape, bool)
    [(x, y)] = colour_contacts(img, lab, [blob], overlap, tol=6.0, band_px=2, max_extend_px=40)
    assert y == 99.0
    assert x == pytest.approx(59.5)  # the mean column of the box's bottom rows (40..79)


def test_colour_contact_keeps_the_blob_bottom_without_object_colour(rng):
    """An object of the floor's own colour gives nothing to grow: the blob's own bottom."""
    img, lab, blob = _floor_with_object(rng)
    img[60:100, 40:80] = (200, 185, 160)
    [(x, y)] = colour_contacts(img, lab, [blob], np.ones(lab.shape, bool), tol=6.0, band_px=2, max_extend_px=40)
    assert y == 84.0
    assert (x, y) == contact_point(np.argwhere(lab == 1), 2)


def test_colour_contact_is_bounded_below_the_blob(rng):
    img, lab, blob = _floor_with_object(rng)
    [(_, y)] = colour_contacts(img, lab, [blob], np.ones(lab.shape, bool), tol=6.0, band_px=2, max_extend_px=5)
    assert y == 84.0 + 5


def test_stats_is_four_by_n_and_empty_without_blobs():
    assert stats_matrix([], np.eye(3)).shape == (4, 0)
    binary = np.zeros((20, 20), bool)
    binary[2:6, 2:6] = True
    binary[10:14, 12:18] = True
    _, blobs = find_blobs(binary, contact_band_px=0)
    H = np.diag([0.01, 0.01, 1.0])
    stats = stats_matrix(blobs, H)
    assert stats.shape == (4, 2)
    np.testing.assert_allclose(stats[2:], stats[:2] * 0.01)


@pytest.mark.parametrize(
    "point, kind, fp, expected",
    [
        ((0.5, 0.5), "box", (0, 1, 0, 1), 0.0),
        ((2.0, 0.5), "box", (0, 1, 0, 1), 1.0),
        ((2.0, 2.0), "box", (0, 1, 0, 1), np.sqrt(2)),
        ((0.0, 0.0), "cylinder", (0, 0, 1), 0.0),
        ((3.0, 4.0), "cylinder", (0, 0, 1), 4.0),
    ],
)
def test_distance_to_footprint(point, kind, fp, expected):
    assert distance_to_footprint(np.array(point), kind, fp) == pytest.approx(expected)


def test_pinhole_round_trip(views):
    cam: PinholeCamera = views["floor6"][0]
    assert PinholeCamera.from_dict(cam.to_dict()).projection_matrix() == pytest.approx(cam.projection_matrix())


@pytest.fixture(scope="module")
def default_world_folder(tmp_path_factory):
    """A scene folder holding only what the objects stage reads, of the default world (default
    render config)."""
    from pipeline import io, layout
    from pipeline.render.floore import build_floore
    from pipeline.stages.render_scene import RenderConfig

    r = RenderConfig()
    folder = tmp_path_factory.mktemp("default_world")
    scene = build_floore(
        seed=0,
        width=r.image_width,
        height=r.image_height,
        focal_px=r.focal_px,
        tile_size_m=0.31,
        sensor=SensorModel(vignetting=r.vignetting, noise_sigma=r.noise_sigma, supersample=r.supersample),
        n_points=r.n_clicks,
        click_noise_px=r.click_noise_px,
        margin_px=r.click_margin_px,
        dist=r.distortion,
    )
    for v in ("floor6", "floor7"):
        io.write_image(folder / f"{v}.jpg", scene.images[v], jpeg_quality=r.jpeg_quality)
    for c in ("floor6_floor7", "floor6_world"):
        io.write_csv(folder / "correspondences" / f"{c}.csv", scene.clicks[c].columns, scene.clicks[c].rows)
    io.write_json(folder / layout.TRUTH_FLOORE, scene.truth)
    io.write_masks(folder / layout.TRUTH_MASKS, {f"{v}/{o}": m for v, ms in scene.masks.items() for o, m in ms.items()})
    return folder


def _objects_stage(folder, out) -> dict:
    """The objects stage through its entry point on ``folder`` (as :func:`default_world_folder`
    writes it); its metrics."""
    import json

    from pipeline import layout
    from tests.conftest import run_stage

    names = ("warp_6_to_7", "warp_7_to_6", "diff", "binary", "worldmap", "topdown", "parallax", "mat")
    files = ("floor6_to_7.jpg", "floor7_to_6.jpg", "diffImage.jpg", "binaryDiffImage.jpg", "worldmap.jpg",
             "topdown_map.jpg", "parallax.png", "sec3_3.mat")  # fmt: skip
    inputs = {
        "floor6": folder / "floor6.jpg",
        "floor7": folder / "floor7.jpg",
        "pairs": folder / "correspondences" / "floor6_floor7.csv",
        "world": folder / "correspondences" / "floor6_world.csv",
        "truth": folder / layout.TRUTH_FLOORE,
        "masks": folder / layout.TRUTH_MASKS,
    }
    outputs = {n: out / f for n, f in zip(names, files)}
    outputs.update(labels=out / "labels.png", floor_pairs=out / "pairs.csv", metrics=out / "objects.json", rrd=out / "objects.rrd")
    run_stage("objects", inputs, outputs, scene_fields={"tile_size_m": 0.31})
    return json.loads((out / "objects.json").read_text())


@pytest.fixture(scope="module")
def default_world_metrics(default_world_folder, tmp_path_factory):
    """The objects stage on the default world (default render and objects config)."""
    return _objects_stage(default_world_folder, tmp_path_factory.mktemp("default_world_out"))


def _soft_shadow(img, factor):
    """A person's soft shadow beside the objects: an ellipse (axes 35 x 110 px, centre (540,
    380)) blurred over 8 px, the light there ``factor`` times."""
    mask = np.zeros(img.shape[:2], np.float32)
    cv2.ellipse(mask, (540, 380), (35, 110), 0, 0, 360, 1.0, -1)
    mask = cv2.GaussianBlur(mask, (0, 0), 8.0)[..., None]
    return np.clip(img * (1.0 - (1.0 - factor) * mask), 0, 255).astype(np.uint8)


def _light_gradient(img, left, right):
    gain = np.linspace(left, right, img.shape[1], dtype=np.float32)[None, :, None]
    return np.clip(img * gain, 0, 255).astype(np.uint8)


@pytest.mark.parametrize(
    "view, change",
    [("floor6", lambda im: _soft_shadow(im, 0.55)), ("floor7", lambda im: _soft_shadow(im, 0.8)),
     ("floor7", lambda im: _light_gradient(im, 0.75, 1.2))],
    ids=["a shadow in floor6", "a lighter shadow in floor7", "a light gradient over floor7"],
)  # fmt: skip
def test_the_floor_under_another_light_is_no_object(default_world_folder, tmp_path, view, change):
    """A shadow that falls on the floor in one view only, or light that changes across it
    between the shots, differs from the other view like an object, without an object's colour:
    its texture lines up with the other view's, so it is dropped as the floor under another
    light, and the default world's objects are found as without it (truth: the renderer's
    objects and masks), every solid once and nothing else."""
    import shutil

    from pipeline import io

    folder = tmp_path / "scene"
    shutil.copytree(default_world_folder, folder)
    io.write_image(folder / f"{view}.jpg", change(io.read_image(folder / f"{view}.jpg")), jpeg_quality=92)
    m = _objects_stage(folder, tmp_path / "out")
    assert m["n_floor_blobs_under_other_light"] == 1
    assert m["recall"] == 1.0 and m["precision"] == 1.0 and m["false_blobs"] == 0


def test_default_world_every_solid_found_and_nothing_else(default_world_metrics):
    m = default_world_metrics
    assert m["recall"] == 1.0
    assert m["precision"] == 1.0 and m["false_blobs"] == 0
    assert m["flat_object_reported"] is False


def test_default_world_ground_contact_within_two_centimetres(default_world_metrics):
    """The goal: every object's ground-contact point within 2 cm of its true footprint (truth:
    the renderer's footprints), through the world homography fitted from 12 noisy clicks."""
    for name, o in default_world_metrics["objects"].items():
        if o["solid"]:
            assert o["contact_world_error_m"] < 0.02, (name, o["contact_world_error_m"])


def test_ground_contact_beats_the_centroid(default_world_metrics):
    """The seed notes a blob's centroid is not where an object stands; the contact point is
    much closer to the true footprint for every object (truth: the renderer's footprints)."""
    for name, o in default_world_metrics["objects"].items():
        if o["solid"]:
            assert o["contact_world_error_m"] < 0.25 * o["centroid_world_error_m"], name


def test_default_world_one_entry_per_solid_with_its_silhouette(default_world_metrics):
    """The goal on the default world: exactly one entry per solid, none for the flat sheet, and
    each entry's region overlapping the solid's true floor6 silhouette by an IoU of at least 0.6
    (truth: the renderer's masks)."""
    m = default_world_metrics
    for name, o in m["objects"].items():
        if o["solid"]:
            assert o["n_entries"] == 1, (name, o["n_entries"])
            assert o["mask_iou"] >= 0.6, (name, o["mask_iou"])
        else:
            assert o["n_entries"] == 0, name
    assert m["n_objects"] == sum(o["solid"] for o in m["objects"].values())


def test_default_world_parallax_is_measured_on_every_solid(default_world_metrics):
    """§2.1.1 on the default world: every solid's surface is off the floor homography by pixels,
    the tallest (the purple pillar, 0.38 m, renderer truth) by the most."""
    par = default_world_metrics["parallax"]
    assert par["source"] == "truth"
    heights = {o.name: o.height_m for o in CLUTTER if o.kind != "flat"}
    assert set(par["objects"]) == set(heights)
    assert all(v["max_px"] > 1.0 for v in par["objects"].values())
    tallest = max(heights, key=heights.get)
    assert max(par["objects"], key=lambda n: par["objects"][n]["max_px"]) == tallest


def _render_floore(seed):
    """The default world at the default 640 x 480 with texture and noise seed ``seed``, one
    sample per pixel (a quarter of the default's rays, to keep the test short), written as
    JPEGs the way the render stage writes them."""
    import cv2 as _cv2

    from pipeline.render.floore import build_floore
    from pipeline.stages.render_scene import RenderConfig

    r = RenderConfig()
    scene = build_floore(
        seed=seed, width=r.image_width, height=r.image_height, focal_px=r.focal_px, tile_size_m=0.31,
        sensor=SensorModel(vignetting=r.vignetting, noise_sigma=r.noise_sigma, supersample=1),
        n_points=r.n_clicks, click_noise_px=r.click_noise_px, margin_px=r.click_margin_px, dist=r.distortion,
    )  # fmt: skip
    imgs = {}
    for v in ("floor6", "floor7"):
        _, buf = _cv2.imencode(".jpg", scene.images[v][..., ::-1], [_cv2.IMWRITE_JPEG_QUALITY, r.jpeg_quality])
        imgs[v] = _cv2.imdecode(buf, _cv2.IMREAD_COLOR)[..., ::-1]
    return scene, imgs


@pytest.fixture(scope="module")
def seeds_0_to_9():
    """The objects core on renders of seeds 0-9 (one room; the seed changes the floor's and the
    objects' textures and the noise), with the stage's default config."""
    from pipeline.stages.objects import ObjectsConfig
    from pipeline.vision.detection import detect_objects, score_objects
    from pipeline.vision.geometry import estimate_homography

    cfg = ObjectsConfig().detection_settings()
    out = {}
    for seed in range(10):
        scene, imgs = _render_floore(seed)
        pairs, world = scene.clicks["floor6_floor7"].rows, scene.clicks["floor6_world"].rows
        H = estimate_homography(pairs[:, :2], pairs[:, 2:], refine=True).H
        Hw = estimate_homography(world[:, :2], world[:, 2:], refine=True).H
        det = detect_objects(imgs["floor6"], imgs["floor7"], H, Hw, **cfg)
        masks = {f"floor6/{o}": m for o, m in scene.masks["floor6"].items()}
        out[seed] = (det, score_objects(det.blobs, det.labels, Hw, scene.truth, masks))
    return out


def test_seeds_0_to_9_one_entry_per_solid_and_none_for_the_sheet(seeds_0_to_9):
    bad = []
    for seed, (det, m) in seeds_0_to_9.items():
        for name, o in m["objects"].items():
            want = 1 if o["solid"] else 0
            if o["n_entries"] != want:
                bad.append((seed, name, o["n_entries"]))
        if m["false_blobs"]:
            bad.append((seed, "false entries", m["false_blobs"]))
    assert not bad, bad


def test_seeds_0_to_9_contact_within_two_centimetres(seeds_0_to_9):
    bad = [
        (seed, name, round(o["contact_world_error_m"], 4))
        for seed, (_, m) in seeds_0_to_9.items()
        for name, o in m["objects"].items()
        if o["solid"] and o["detected"] and o["contact_world_error_m"] >= 0.02
    ]
    assert not bad, bad


def test_seeds_0_to_9_mask_iou_at_least_0_6(seeds_0_to_9):
    bad = [
        (seed, name, round(o["mask_iou"], 3))
        for seed, (_, m) in seeds_0_to_9.items()
        for name, o in m["objects"].items()
        if o["solid"] and o["detected"] and o["mask_iou"] < 0.6
    ]
    assert not bad, bad


def test_stats_has_one_column_per_object(seeds_0_to_9):
    for det, _ in seeds_0_to_9.values():
        assert det.stats.shape == (4, len(det.blobs))
        assert len(det.groups) == len(det.blobs)
        assert sorted(np.unique(det.labels[det.labels > 0]).tolist()) == list(range(1, len(det.blobs) + 1))


def test_hue_peaks_finds_each_colour_once_and_folds_a_tail(rng):
    """Two colours (hues 40 and 200 degrees) and a tail of the first at 62 degrees (within
    twice the tolerance: the same colour's spread, not an object of its own)."""
    from pipeline.vision.detection import hue_distance, hue_peaks

    hues = np.concatenate([rng.normal(40, 3, 300), rng.normal(62, 2, 30), rng.normal(200, 3, 100)]) % 360
    peaks = hue_peaks(hues, tol_deg=15.0, min_px=20)
    assert len(peaks) == 2
    assert min(hue_distance(peaks, 40.0)) < 2 and min(hue_distance(peaks, 200.0)) < 2
    assert hue_distance(359.0, 1.0) == pytest.approx(2.0)


def _two_boxes_and_a_ghost(rng):
    """A beige floor with noise, a red box (rows 40-79, cols 30-69) touching a blue box (rows
    40-79, cols 70-109), one blob over both, and a second blob on bare floor where the other
    view shows green (a ghost)."""
    img = np.clip(rng.normal([200, 185, 160], 2.0, (140, 200, 3)), 0, 255).astype(np.uint8)
    img[40:80, 30:70] = (170, 30, 25)
    img[40:80, 70:110] = (30, 45, 170)
    img[60:80, 30:70] = (100, 18, 15)  # the red box's shaded face: darker, same hue
    lab = np.zeros(img.shape[:2], np.int32)
    lab[35:70, 25:115] = 1  # the difference blob covers the upper parts of both boxes
    lab[100:125, 140:180] = 2
    other = np.zeros(img.shape[:2], bool)
    other[100:125, 140:180] = True
    blobs = find_blobs(lab > 0, contact_band_px=0)[1]
    return img, lab, blobs, other


def test_colour_parts_split_touching_objects_and_drop_a_ghost(rng):
    from pipeline.vision.detection import (
        colour_parts,
        hue_deg,
        merge_parts,
        object_colour_mask,
    )

    img, lab, blobs, other = _two_boxes_and_a_ghost(rng)
    ab, coloured = object_colour_mask(img, lab, np.ones(lab.shape, bool), 6.0)
    parts, ghosts, _ = colour_parts(lab, blobs, ab, coloured, other, min_seed_px=20, hue_tol_deg=15.0, min_chroma=15.0, max_extend_px=40)
    assert ghosts == [1]
    assert len(parts) == 2
    red_hue = float(np.median(hue_deg(ab[40:60, 30:70])))
    red = min(parts, key=lambda p: abs(p.hue - red_hue))
    # the red part grows over its shaded face (rows 60-79), which the blob misses, and stops at the blue box
    expected = np.zeros(lab.shape, bool)
    expected[40:80, 30:70] = True
    iou = (red.region & expected).sum() / (red.region | expected).sum()
    assert iou > 0.9
    # touching, but of different colours: two objects
    assert len(merge_parts(parts, merge_hue_deg=15.0, merge_gap_px=3)) == 2


def test_parts_of_one_colour_that_touch_merge_and_apart_they_do_not():
    from pipeline.vision.detection import ColourPart, merge_parts

    a = np.zeros((50, 50), bool)
    a[10:20, 10:20] = True
    b = np.zeros((50, 50), bool)
    b[21:30, 10:20] = True  # one pixel row apart from a
    c = np.zeros((50, 50), bool)
    c[10:20, 40:48] = True  # far from both
    parts = [ColourPart(0, 40.0, a), ColourPart(1, 48.0, b), ColourPart(2, 42.0, c)]
    assert merge_parts(parts, merge_hue_deg=15.0, merge_gap_px=3) == [[0, 1], [2]]
    assert merge_parts(parts, merge_hue_deg=5.0, merge_gap_px=3) == [[0], [1], [2]]
    assert merge_parts(parts, merge_hue_deg=15.0, merge_gap_px=0) == [[0], [1], [2]]


def test_labels_are_placed_apart_inside_the_image_and_off_the_objects():
    from pipeline.vision.world_map import place_labels

    occupied = np.zeros((480, 640), bool)
    occupied[200:260, 250:400] = True
    anchors = np.array([[260.0, 220.0], [300.0, 230.0], [340.0, 225.0], [380.0, 240.0]])
    boxes = place_labels(anchors, [(150, 60)] * 4, occupied)
    for k, b in enumerate(boxes):
        assert 0 <= b[0] < b[2] <= 640 and 0 <= b[1] < b[3] <= 480
        assert not occupied[b[1] : b[3], b[0] : b[2]].any(), k
        for j in range(k):
            o = boxes[j]
            assert min(b[2], o[2]) <= max(b[0], o[0]) or min(b[3], o[3]) <= max(b[1], o[1]), (k, j)


def test_front_edge_is_the_bottom_row_and_drops_a_steep_side():
    from pipeline.vision.world_map import front_edge

    mask = np.zeros((40, 40), bool)
    mask[10:21, 10:31] = True  # the object's base edge: row 20, columns 10-30
    mask[0:6, 9] = True  # a steep side at its left end: the lowest pixel climbs 15 rows
    edge = front_edge(mask, np.eye(3))
    np.testing.assert_array_equal(edge, np.column_stack([np.arange(10, 31), np.full(21, 20)]))


def test_front_edge_drops_a_jagged_leaning_side():
    """A leaning pillar's side climbs 3 rows per column on average, in steps of 0 and 6 rows (a
    rasterised slanted outline): it is trimmed as a whole, not kept from its first flat step."""
    from pipeline.vision.world_map import front_edge

    mask = np.zeros((60, 60), bool)
    mask[30:41, 20:41] = True  # the base edge: row 40, columns 20-40
    for k, c in enumerate(range(10, 20)):  # the side: bottoms 10, 10, 16, 16, 22, 22, ...
        mask[5 : 11 + 6 * (k // 2), c] = True
    edge = front_edge(mask, np.eye(3))
    np.testing.assert_array_equal(edge, np.column_stack([np.arange(20, 41), np.full(21, 40)]))


def test_front_edge_of_an_enlarged_label_map_is_the_working_one_enlarged():
    """The jagged side above, found at a working width and enlarged 3 x by repeating pixels (as
    the objects stage enlarges its labels to the photograph): with ``upsampled=3`` the trim
    drops the same side, and the edge is the working edge's columns, enlarged."""
    from pipeline.vision.world_map import front_edge

    mask = np.zeros((60, 60), bool)
    mask[30:41, 20:41] = True
    for k, c in enumerate(range(10, 20)):
        mask[5 : 11 + 6 * (k // 2), c] = True
    big = mask.repeat(3, axis=0).repeat(3, axis=1)
    edge = front_edge(big, np.eye(3), upsampled=3)
    np.testing.assert_array_equal(edge, np.column_stack([np.arange(60, 123), np.full(63, 122)]))
    assert len(front_edge(big, np.eye(3))) > 63  # counted in the enlarged columns, part of the side stays


def test_image_footprint_maps_back_onto_the_image_border():
    """The floor a view sees, mapped back into the image by the inverse homography, lies on the
    image's outline (a round trip through the true floor homography)."""
    from pipeline.common.camera import homography_image_from_plane
    from pipeline.common.projective import apply_homography
    from pipeline.vision.world_map import image_footprint

    cam = floor_camera("floor6", 640, 480, 460.0)
    H_img_from_floor = homography_image_from_plane(cam)
    poly = image_footprint(np.linalg.inv(H_img_from_floor), (480, 640), max_range_m=2.5)
    back = apply_homography(H_img_from_floor, poly)
    on_edge = np.minimum.reduce([np.abs(back[:, 0] + 0.5), np.abs(back[:, 0] - 639.5), np.abs(back[:, 1] - 479.5)])
    top = back[:, 1].min()
    assert np.all((on_edge < 1e-6) | (np.abs(back[:, 1] - top) < 1e-6))
    assert 0 <= top < 479.5


def test_grown_settings_keep_640_and_scale_lengths_and_areas():
    from pipeline.stages.objects import ObjectsConfig
    from pipeline.vision.detection import AREA_SETTINGS, LENGTH_SETTINGS, grown_settings

    base = ObjectsConfig().detection_settings()
    base.pop("max_width_px")
    assert grown_settings(base, 1.0) == base
    grown = grown_settings(base, 2.0)
    assert all(grown[k] == 2 * base[k] for k in LENGTH_SETTINGS)
    assert all(grown[k] == 4 * base[k] for k in AREA_SETTINGS)
    assert grown["median_ksize"] == 5 and grown_settings(base, 3.0)["median_ksize"] == 7
    assert grown["threshold"] == base["threshold"] and grown["hue_tol_deg"] == base["hue_tol_deg"]


@pytest.fixture(scope="module")
def seed0_640():
    return _render_floore(0)


def _assert_each_solid_once_within_two_centimetres(m: dict) -> None:
    """``score_objects``'s metrics: every solid found once, nothing else (the flat sheet not at
    all), each contact within the 640-px goal of 2 cm of its true footprint."""
    assert m["false_blobs"] == 0
    for name, o in m["objects"].items():
        assert o["n_entries"] == (1 if o["solid"] else 0), (name, o["n_entries"])
        if o["solid"]:
            assert o["contact_world_error_m"] < 0.02, (name, o["contact_world_error_m"])


@pytest.mark.parametrize("scale", [2, 3])
def test_larger_photographs_find_the_same_objects(seed0_640, scale):
    """The default world's floor6 and floor7 enlarged 2x (1280 wide: the clean-up's pixel sizes
    grow) and 3x (1920 wide: also shrunk to the 1280-px working width): every solid found once,
    nothing else, each contact within the 640-px goal of 2 cm of its true footprint (the
    renderer's), and positions given in the enlarged views' pixels (the true masks enlarged
    with them)."""
    from pipeline.stages.objects import ObjectsConfig
    from pipeline.vision.detection import detect_objects, score_objects
    from pipeline.vision.geometry import estimate_homography

    scene, imgs = seed0_640
    h, w = imgs["floor6"].shape[:2]
    big = {v: cv2.resize(imgs[v], (w * scale, h * scale), interpolation=cv2.INTER_CUBIC) for v in ("floor6", "floor7")}

    def up(p):  # a 640-px pixel position in the enlarged view (pixel centres at integers)
        return scale * (np.asarray(p, float) + 0.5) - 0.5

    pairs, world = scene.clicks["floor6_floor7"].rows, scene.clicks["floor6_world"].rows
    H = estimate_homography(up(pairs[:, :2]), up(pairs[:, 2:]), refine=True).H
    Hw = estimate_homography(up(world[:, :2]), world[:, 2:], refine=True).H
    det = detect_objects(big["floor6"], big["floor7"], H, Hw, **ObjectsConfig().detection_settings())
    assert det.labels.shape == big["floor6"].shape[:2] and det.binary.shape == det.labels.shape
    rows, cols = np.arange(h * scale) // scale, np.arange(w * scale) // scale
    masks = {f"floor6/{o}": m[rows[:, None], cols[None, :]] for o, m in scene.masks["floor6"].items()}
    m = score_objects(det.blobs, det.labels, Hw, scene.truth, masks)
    _assert_each_solid_once_within_two_centimetres(m)
    for b in det.blobs:  # each record describes its own region of the label image
        region = det.labels == b.label
        assert b.area_px == np.count_nonzero(region)
        r, c = np.nonzero(region)
        assert b.bbox == (r.min(), c.min(), r.max() + 1, c.max() + 1)
        assert abs(b.centroid[0] - c.mean()) < scale and abs(b.centroid[1] - r.mean()) < scale


def _resized_views(seed0_640, width: int):
    """The default world's floor6 and floor7 resized to ``width`` wide (area averaging), the
    homographies of their clicks moved with them (pixel centres at integers) and the renderer's
    floor6 masks resized alike: ``(views, H_7_from_6, H_world_from_6, masks)``."""
    from pipeline.vision.geometry import estimate_homography

    scene, imgs = seed0_640
    h, w = imgs["floor6"].shape[:2]
    s = width / w
    size = (width, int(round(h * s)))
    views = {v: cv2.resize(imgs[v], size, interpolation=cv2.INTER_AREA) for v in ("floor6", "floor7")}

    def moved(p):
        return s * (np.asarray(p, float) + 0.5) - 0.5

    pairs, world = scene.clicks["floor6_floor7"].rows, scene.clicks["floor6_world"].rows
    H = estimate_homography(moved(pairs[:, :2]), moved(pairs[:, 2:]), refine=True).H
    Hw = estimate_homography(moved(world[:, :2]), world[:, 2:], refine=True).H
    masks = {f"floor6/{o}": cv2.resize(m.astype(np.float32), size, interpolation=cv2.INTER_AREA) > 0.5
             for o, m in scene.masks["floor6"].items()}  # fmt: skip
    return views, H, Hw, masks


def _assert_each_solid_once_within(m: dict, limit_m: float) -> None:
    assert m["false_blobs"] == 0
    for name, o in m["objects"].items():
        assert o["n_entries"] == (1 if o["solid"] else 0), (name, o["n_entries"])
        if o["solid"]:
            assert o["contact_world_error_m"] < limit_m, (name, o["contact_world_error_m"])


@pytest.mark.parametrize("width", [320, 480, 560])
def test_smaller_photographs_find_the_same_objects(seed0_640, width):
    """The default world's floor6 and floor7 shrunk to ``width`` wide (area averaging), their
    clicks moved with them: every solid found once, nothing else (scored against the renderer's
    masks shrunk with them), each contact within the 640-px goal of 2 cm grown with the pixels
    (2 cm x 640 / width). Views kept at their own size with the 640-px pixel sizes dropped the
    yellow tin at 480 and 560 wide: its blobs were under ``min_area_px`` there."""
    from pipeline.stages.objects import ObjectsConfig
    from pipeline.vision.detection import detect_objects, score_objects

    scene, _ = seed0_640
    views, H, Hw, masks = _resized_views(seed0_640, width)
    det = detect_objects(views["floor6"], views["floor7"], H, Hw, **ObjectsConfig().detection_settings())
    assert det.labels.shape == views["floor6"].shape[:2] and det.work_scale == pytest.approx(640 / width)
    _assert_each_solid_once_within(score_objects(det.blobs, det.labels, Hw, scene.truth, masks), 0.02 * 640 / width)


def test_a_view_shrunk_to_its_own_pixels_gives_its_own_objects_in_the_larger_pixels(seed0_640):
    """The default world's views enlarged 2x by repeating each pixel, then shrunk back to 640
    wide by area averaging, are the 640-px views exactly; so the enlarged run must return the
    640-px run's objects in the larger pixels (the mapping's identities: labels repeated,
    areas x4, boxes x2, centroids and contacts at 2 c + 0.5, the contact's row the region's
    bottom one)."""
    from pipeline.stages.objects import ObjectsConfig
    from pipeline.vision.detection import detect_objects
    from pipeline.vision.geometry import estimate_homography

    scene, imgs = seed0_640
    pairs, world = scene.clicks["floor6_floor7"].rows, scene.clicks["floor6_world"].rows
    H = estimate_homography(pairs[:, :2], pairs[:, 2:], refine=True).H
    Hw = estimate_homography(world[:, :2], world[:, 2:], refine=True).H
    U = np.array([[2.0, 0, 0.5], [0, 2.0, 0.5], [0, 0, 1]])  # 640-px pixel -> enlarged pixel
    cfg = {**ObjectsConfig().detection_settings(), "max_width_px": 640}
    small = detect_objects(imgs["floor6"], imgs["floor7"], H, Hw, **cfg)
    big = {v: np.repeat(np.repeat(imgs[v], 2, axis=0), 2, axis=1) for v in ("floor6", "floor7")}
    large = detect_objects(big["floor6"], big["floor7"], U @ H @ np.linalg.inv(U), Hw @ np.linalg.inv(U), **cfg)
    assert large.work_scale == 0.5 and len(large.blobs) == len(small.blobs) == 5
    np.testing.assert_array_equal(large.labels, np.repeat(np.repeat(small.labels, 2, axis=0), 2, axis=1))
    for a, b in zip(small.blobs, large.blobs):
        assert b.area_px == 4 * a.area_px and b.bbox == tuple(2 * v for v in a.bbox)
        np.testing.assert_allclose(b.centroid, 2 * np.asarray(a.centroid) + 0.5, atol=1e-9)
        assert b.contact[1] == 2 * a.contact[1] + 1 == b.bbox[2] - 1
        assert b.contact[0] == pytest.approx(2 * a.contact[0] + 0.5, abs=1e-9)
    # the bottom row's centre in the larger pixels lies a quarter of a 640-px pixel lower (at
    # most 3 mm on the floor here)
    np.testing.assert_allclose(large.contacts_world, small.contacts_world, atol=0.004)


def test_the_world_map_draws_a_large_photograph_at_the_same_relative_size():
    """The labels, marks and lines of worldmap.jpg grow with the photograph: on a view enlarged
    6x (3840 wide) they cover about the same fraction of the image as at 640 wide (a drawing in
    fixed pixels would cover 36 times less)."""
    from pipeline.vision.world_map import draw_world_map

    img = np.full((480, 640, 3), 128, np.uint8)
    masks = np.zeros((480, 640), np.int32)
    masks[200:260, 150:210], masks[220:300, 400:450] = 1, 2
    cents = np.array([[179.5, 229.5], [424.5, 259.5]])
    conts = np.array([[179.5, 259.0], [424.5, 299.0]])
    world = np.array([[0.1, 0.5], [0.4, 0.3]])
    small = draw_world_map(img, cents, conts, world, world, masks)
    big_img = np.repeat(np.repeat(img, 6, axis=0), 6, axis=1)
    big_masks = np.repeat(np.repeat(masks, 6, axis=0), 6, axis=1)
    big = draw_world_map(big_img, 6 * cents + 2.5, 6 * conts + 2.5, world, world, big_masks)
    drawn_small = np.any(small != img, axis=2).mean()
    drawn_big = np.any(big != big_img, axis=2).mean()
    assert 0.7 < drawn_big / drawn_small < 1.4, (drawn_small, drawn_big)


def test_a_caption_reads_at_the_same_size_on_a_large_photograph():
    """draw.caption's band and text grow with the image: on a 3840-px view the band is 6 times
    as tall as on a 640-px one, and its text's ink covers about the same fraction of it."""
    from pipeline.common.draw import caption

    small, big = np.zeros((480, 640, 3), np.uint8), np.zeros((2880, 3840, 3), np.uint8)
    a, b = caption(small, "no objects detected"), caption(big, "no objects detected")
    band_a = int(np.any(a[:, 0] > 0, axis=1).sum())
    band_b = int(np.any(b[:, 0] > 0, axis=1).sum())
    assert band_a == 35 and band_b == 6 * 34 + 1  # cv2.rectangle fills rows 0 to 34 (6 x 34) inclusive
    ink_a = (a[:band_a].max(axis=2) > 128).mean()
    ink_b = (b[:band_b].max(axis=2) > 128).mean()
    assert 0.6 < ink_b / ink_a < 1.6, (ink_a, ink_b)


def test_a_caption_wider_than_the_image_is_broken_into_lines_that_fit():
    """A long caption (a refused target's reason) is written on as many lines as it needs,
    none running off the image, the band one line taller for each; a short one is unchanged."""
    from pipeline.common.draw import caption

    img = np.zeros((480, 640, 3), np.uint8)
    text = "red_rectangle: refused, the target (20.1, 15.6) cm is 25.6 cm from the base, beyond the arm's reach of 24 cm"
    out = caption(img, text)
    band = int(np.any(out[:, 0] > 0, axis=1).sum())
    width = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.65, 1)[0][0]
    lines = -(-width // 620)  # at least this many lines of at most 620 px
    assert band >= 35 + 26 * (lines - 1)
    ink = out[:band].max(axis=2) > 128
    assert not ink[:, -5:].any()  # no text reaches the right edge
    rows = np.flatnonzero(ink.any(axis=1))
    assert rows.max() - rows.min() > 26 * (lines - 1)  # text on more than one line
    short = caption(img, "no objects detected")
    assert int(np.any(short[:, 0] > 0, axis=1).sum()) == 35


def test_a_views_roll_is_read_from_its_floor_horizon():
    """floor_roll_deg of a camera rolled about its optical axis by r is r (the horizon turns with
    the image): 0 upright, 90 turned a quarter, 180 upside down, also for a camera held level
    (the image's centre on the horizon) or with its principal point below the centre; None
    looking straight down (mathematical identities of the pinhole model)."""
    from pipeline.common.camera import PinholeCamera, homography_image_from_plane, intrinsics, look_at, project_points
    from pipeline.vision.detection import floor_roll_deg

    def roll_of(K, eye, target, roll, up=(0.0, 0.0, 1.0)):
        R, t = look_at(eye, target, up=up)
        a = np.radians(roll)
        # turning the image by +roll (towards +x from +y) turns the camera's axes by -roll
        Rz = np.array([[np.cos(a), np.sin(a), 0.0], [-np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
        cam = PinholeCamera(K=K, R=Rz @ R, t=Rz @ t, width=640, height=480)
        g = np.stack(np.meshgrid(np.linspace(-3, 3, 31), np.linspace(-3, 6, 46)), -1).reshape(-1, 2)
        xy = project_points(cam, np.column_stack([g, np.zeros(len(g))]))
        seen = np.all(np.isfinite(xy), axis=1) & (xy[:, 0] >= 0) & (xy[:, 0] < 640) & (xy[:, 1] >= 0) & (xy[:, 1] < 480)
        assert seen.sum() > 20
        return floor_roll_deg(np.linalg.inv(homography_image_from_plane(cam)), xy[seen], (480, 640))

    K = intrinsics(500.0, 500.0, 319.5, 239.5)
    low = intrinsics(500.0, 500.0, 319.5, 300.0)  # principal point 60 px below the centre
    for K_, eye, target in ((K, (0.3, -0.2, 1.0), (0.5, 2.0, 0.0)),  # looking down and forward
                            (K, (0.0, 0.0, 0.5), (0.0, 5.0, 0.5)),  # level: the horizon through the centre
                            (low, (0.0, 0.0, 0.5), (0.0, 5.0, 0.5 - 5.0 * np.tan(np.radians(3.0))))):  # 3 degrees down
        for roll in (0.0, 12.0, -35.0, 90.0, -90.0, 180.0):
            got = roll_of(K_, eye, target, roll)
            assert got is not None and abs((got - roll + 180.0) % 360.0 - 180.0) < 1e-6, (eye, target, roll, got)
    # 2 degrees from straight down: the horizon 28 diagonals away, no side nearest
    assert roll_of(K, (0.0, 0.0, 1.0), (0.0, np.tan(np.radians(2.0)), 0.0), 0.0) is None


@pytest.mark.parametrize(
    "gain, clipped, refused",
    [((2.5, 2.4, 2.6), 0.0, "floor6.jpg is 2.60 times as bright as floor7.jpg in the blue channel"),
     ((0.45, 0.5, 0.5), 0.0, "floor7.jpg is 2.22 times as bright as floor6.jpg in the red channel"),
     ((1.6, 0.6, 1.0), 0.0, None), ((1.0, 1.0, 1.0), 0.0, None), ((0.8, 0.8, 0.8), 0.19, None),
     ((1.3, 1.0, 2.1), 0.0, "floor6.jpg is 2.10 times as bright as floor7.jpg in the blue channel"),
     ((0.8, 0.8, 0.8), 0.45, "45% of the floor floor6.jpg and floor7.jpg share is clipped")],
)  # fmt: skip
def test_a_pair_too_unlike_in_exposure_or_clipped_is_refused(gain, clipped, refused):
    """Beyond the ratio (either view the brighter, named as such) or the clipped share."""
    from pipeline.errors import InputFileError
    from pipeline.vision.alignment import ExposureMatch
    from pipeline.vision.detection import check_exposure

    m = ExposureMatch(gain=gain, offset=(0.0, 0.0, 0.0), agreement=0.8, samples=1000, clipped=clipped)
    if refused is None:
        check_exposure(m, 2.0, 0.2)
        return
    key = "max_exposure_ratio 2" if "bright" in refused else "max_clipped_fraction 20%"
    with pytest.raises(InputFileError, match=rf"{refused}.*objects\.{key}"):
        check_exposure(m, 2.0, 0.2)


@pytest.mark.parametrize("gain", [0.8, 1.25])
def test_a_second_photograph_of_another_exposure_finds_the_same_objects(seed0_640, gain):
    """The default world's floor7 darkened or brightened (an automatic exposure's 20-25 %):
    with its exposure matched every solid is found once, nothing else, each contact within the
    640-px goal of 2 cm of its true footprint (the renderer's truth), and the map found is the
    inverse of the change; with matching off, the difference reads the floor itself as
    objects."""
    from pipeline.stages.objects import ObjectsConfig
    from pipeline.vision.detection import detect_objects, score_objects
    from pipeline.vision.geometry import estimate_homography

    scene, imgs = seed0_640
    img7 = np.clip(np.round(imgs["floor7"].astype(float) * gain), 0, 255).astype(np.uint8)
    pairs, world = scene.clicks["floor6_floor7"].rows, scene.clicks["floor6_world"].rows
    H = estimate_homography(pairs[:, :2], pairs[:, 2:], refine=True).H
    Hw = estimate_homography(world[:, :2], world[:, 2:], refine=True).H
    masks = {f"floor6/{o}": m for o, m in scene.masks["floor6"].items()}
    det = detect_objects(imgs["floor6"], img7, H, Hw, **ObjectsConfig().detection_settings())
    assert np.allclose(det.exposure.gain, 1.0 / gain, rtol=0.02), det.exposure.gain
    m = score_objects(det.blobs, det.labels, Hw, scene.truth, masks)
    _assert_each_solid_once_within_two_centimetres(m)
    plain = detect_objects(imgs["floor6"], img7, H, Hw, **ObjectsConfig(match_exposure=False).detection_settings())
    assert plain.exposure is None
    p = score_objects(plain.blobs, plain.labels, Hw, scene.truth, masks)
    assert p["false_blobs"] > 0 or any(o["n_entries"] != (1 if o["solid"] else 0) for o in p["objects"].values())


def _loose_clicks(scene, sigma_px: float, seed: int):
    """The default world's floor6 -> floor7 clicks moved by ``sigma_px`` of noise in each
    coordinate, as a hand clicking without zooming in would place them."""
    rows = scene.clicks["floor6_floor7"].rows
    noisy = rows + np.random.default_rng(seed).normal(0.0, sigma_px, rows.shape)
    return noisy[:, :2], noisy[:, 2:]


def test_loose_clicks_are_refined_by_features_and_find_every_solid_once(seed0_640):
    """Clicks 3 px off (their fit leaves an RMS over objects.max_click_rms_px): the floor
    homography is refined by ASIFT features matched near it, within 1 px of the true one (the
    renderer's), while the clicks' own is several px off; with it every solid is found once
    and nothing else, each contact within 2 cm of its true footprint."""
    from types import SimpleNamespace

    from pipeline.common.projective import rms
    from pipeline.stages.correspondences import CorrespondencesConfig
    from pipeline.stages.objects import ObjectsConfig, _floor_homography
    from pipeline.vision.detection import detect_objects, score_floor_homography, score_objects
    from pipeline.vision.geometry import estimate_homography

    scene, imgs = seed0_640
    H_true = np.asarray(scene.truth["homographies"]["floor7_from_floor6"])
    p6, p7 = _loose_clicks(scene, 3.0, 20261221)
    clicked = estimate_homography(p6, p7, refine=True)
    cfg = ObjectsConfig()
    assert rms(clicked.residuals_px) > cfg.max_click_rms_px
    i = SimpleNamespace(pairs="floor6_floor7.csv")
    est, stats = _floor_homography(i, imgs["floor6"], imgs["floor7"], p6, p7, CorrespondencesConfig(), True, cfg.max_click_rms_px)
    assert stats["source"] == "manual, refined by features" and stats["n_inliers"] >= 100
    assert score_floor_homography(clicked.H, H_true, imgs["floor6"].shape) > 2.0
    assert score_floor_homography(est.H, H_true, imgs["floor6"].shape) < 1.0
    world = scene.clicks["floor6_world"].rows
    Hw = estimate_homography(world[:, :2], world[:, 2:], refine=True).H
    det = detect_objects(imgs["floor6"], imgs["floor7"], est.H, Hw, **cfg.detection_settings())
    masks = {f"floor6/{o}": m for o, m in scene.masks["floor6"].items()}
    _assert_each_solid_once_within_two_centimetres(score_objects(det.blobs, det.labels, Hw, scene.truth, masks))


def test_clicks_within_the_limit_are_used_as_they_are(seed0_640):
    from types import SimpleNamespace

    from pipeline.stages.correspondences import CorrespondencesConfig
    from pipeline.stages.objects import _floor_homography

    scene, imgs = seed0_640
    rows = scene.clicks["floor6_floor7"].rows
    est, stats = _floor_homography(SimpleNamespace(pairs="p.csv"), imgs["floor6"], imgs["floor7"], rows[:, :2], rows[:, 2:],
                                   CorrespondencesConfig(), True, 2.0)  # fmt: skip
    assert stats["source"] == "manual" and est.n_points == len(rows)


@pytest.mark.parametrize("case", ["no features", "small views", "another plane"])
def test_loose_clicks_that_cannot_be_refined_are_refused(seed0_640, case):
    """Loose clicks on a floor without features near where they put it (floor7 an even grey),
    on views under 640 px wide (where refining was measured not to help), or whose floor7
    points are all 10 px to the right of the floor's (the features' floor then leaves the
    clicks far off: they were not clicked on it): refused, naming the file, the clicks' error
    and objects.max_click_rms_px."""
    from types import SimpleNamespace

    from pipeline.errors import InputFileError
    from pipeline.stages.correspondences import CorrespondencesConfig
    from pipeline.stages.objects import _floor_homography

    scene, imgs = seed0_640
    img6, img7 = imgs["floor6"], imgs["floor7"]
    p6, p7 = _loose_clicks(scene, 3.0, 20261221)
    if case == "no features":
        img7 = np.full_like(img7, 128)
        fragment = "no features matched near the clicks"
    elif case == "another plane":
        p7 = p7 + [10.0, 0.0]
        fragment = "fits the clicks with an RMS of"
    else:
        img6, img7 = (cv2.resize(v, (320, 240), interpolation=cv2.INTER_AREA) for v in (img6, img7))
        p6, p7 = ((p + 0.5) / 2 - 0.5 for p in (p6, p7))  # the same points in the halved views
        fragment = "too small to refine"
    with pytest.raises(InputFileError) as err:
        _floor_homography(SimpleNamespace(pairs="floor6_floor7.csv"), img6, img7, p6, p7, CorrespondencesConfig(), True, 1.0)
    msg = str(err.value)
    assert msg.startswith("floor6_floor7.csv: ") and "objects.max_click_rms_px = 1" in msg and fragment in msg, msg


def test_four_pairs_are_refined_by_features_or_refused(seed0_640):
    """4 pairs fit any homography exactly, so nothing tells their error: they are refined by
    features where the views have them near the clicks' floor (closer to the true homography,
    the renderer's, than the clicks' own, several px off), and refused where not (floor7 an
    even grey)."""
    from types import SimpleNamespace

    from pipeline.errors import InputFileError
    from pipeline.stages.correspondences import CorrespondencesConfig
    from pipeline.stages.objects import _floor_homography
    from pipeline.vision.detection import score_floor_homography
    from pipeline.vision.geometry import estimate_homography

    scene, imgs = seed0_640
    H_true = np.asarray(scene.truth["homographies"]["floor7_from_floor6"])
    p6, p7 = (p[:4] for p in _loose_clicks(scene, 1.0, 20261221))
    i = SimpleNamespace(pairs="floor6_floor7.csv")
    est, stats = _floor_homography(i, imgs["floor6"], imgs["floor7"], p6, p7, CorrespondencesConfig(), True, 2.5)
    assert stats["source"] == "manual, refined by features" and stats["clicks_error_px"] is None
    clicked = score_floor_homography(estimate_homography(p6, p7).H, H_true, imgs["floor6"].shape)
    refined = score_floor_homography(est.H, H_true, imgs["floor6"].shape)
    assert clicked > 4.0 and refined < clicked / 2, (clicked, refined)
    with pytest.raises(InputFileError) as err:
        _floor_homography(i, imgs["floor6"], np.full_like(imgs["floor7"], 128), p6, p7, CorrespondencesConfig(), True, 2.5)
    msg = str(err.value)
    assert msg.startswith("floor6_floor7.csv: 4 clicked floor pairs") and "at least 5 pairs" in msg, msg


def _texture(rng, shape=(240, 320)):
    """A floor-like grey texture with edges at every scale (smoothed noise and tile lines)."""
    t = cv2.GaussianBlur(rng.normal(128.0, 40.0, shape), (0, 0), 1.2)
    t[::40, :] = 40.0
    t[:, ::40] = 40.0
    return np.clip(t, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("sigma", [1.0, 2.0, 3.0])
@pytest.mark.parametrize("blurred", ["reference", "view"])
def test_fit_sharpness_recovers_a_gaussian_blur(rng, sigma, blurred):
    """One view a copy of the other blurred by a Gaussian of ``sigma``: the match blurs the
    sharp one by the same Gaussian (the identity it fits), within the search's step."""
    from pipeline.vision.alignment import fit_sharpness

    sharp = _texture(rng)
    soft = cv2.GaussianBlur(sharp, (0, 0), sigma)
    reference, view = (sharp, soft) if blurred == "reference" else (soft, sharp)
    overlap = np.ones(sharp.shape, bool)
    m = fit_sharpness(reference, view, overlap, max_sigma_px=6.0, cap=30.0)
    assert m.blurred == blurred and abs(m.sigma_px - sigma) <= 0.25, m
    assert m.after < 0.5 * m.before


def test_fit_sharpness_leaves_two_copies_alone_and_searches_large_views_shrunk(rng):
    """A view and its own copy need no blur, nor does a copy of another exposure (the exposure
    match turned off); a pair 1280 wide blurred by 4 px is searched at 640 (2 px there) and
    the blur given in its own pixels."""
    from pipeline.vision.alignment import fit_sharpness

    sharp = _texture(rng)
    overlap = np.ones(sharp.shape, bool)
    m = fit_sharpness(sharp, sharp, overlap, max_sigma_px=6.0, cap=30.0)
    assert m.blurred is None and m.sigma_px == 0.0 and m.before == m.after == 0.0
    darker = np.round(sharp * 0.8 + 5).astype(np.uint8)  # another exposure, not matched: no blur for it
    m = fit_sharpness(sharp, darker, overlap, max_sigma_px=6.0, cap=30.0)
    assert m.blurred is None or m.sigma_px <= 0.25, m
    big = _texture(rng, (960, 1280))
    m = fit_sharpness(big, cv2.GaussianBlur(big, (0, 0), 4.0), np.ones(big.shape, bool), max_sigma_px=12.0, cap=30.0)
    assert m.blurred == "reference" and abs(m.sigma_px - 4.0) <= 0.5, m


@pytest.mark.parametrize("view", ["floor7", "floor6"])
def test_a_view_out_of_focus_finds_the_same_objects(seed0_640, view):
    """The default world's floor7 (or floor6) blurred by a Gaussian of 2 px: the sharper view is
    blurred to match (by about those 2 px), and every solid is found once, nothing else, each
    contact within 2 cm of its true footprint (the renderer's). Without the match, the blurred
    floor's edges come out as objects."""
    from pipeline.stages.objects import ObjectsConfig
    from pipeline.vision.detection import detect_objects, score_objects
    from pipeline.vision.geometry import estimate_homography

    scene, imgs = seed0_640
    views = dict(imgs)
    views[view] = cv2.GaussianBlur(imgs[view], (0, 0), 2.0)
    pairs, world = scene.clicks["floor6_floor7"].rows, scene.clicks["floor6_world"].rows
    H = estimate_homography(pairs[:, :2], pairs[:, 2:], refine=True).H
    Hw = estimate_homography(world[:, :2], world[:, 2:], refine=True).H
    masks = {f"floor6/{o}": m for o, m in scene.masks["floor6"].items()}
    cfg = ObjectsConfig().detection_settings()
    det = detect_objects(views["floor6"], views["floor7"], H, Hw, **cfg)
    assert det.sharpness.blurred == ("reference" if view == "floor7" else "view")
    assert abs(det.sharpness.sigma_px - 2.0) <= 0.5
    _assert_each_solid_once_within_two_centimetres(score_objects(det.blobs, det.labels, Hw, scene.truth, masks))
    if view == "floor7":
        plain = detect_objects(views["floor6"], views["floor7"], H, Hw, **{**cfg, "match_sharpness": False})
        assert plain.sharpness is None
        assert score_objects(plain.blobs, plain.labels, Hw, scene.truth, masks)["false_blobs"] > 0


def test_a_view_too_blurred_to_match_is_refused(seed0_640):
    """floor7 blurred by 5 px, beyond objects.max_blur_px (4): refused, naming the blurred file,
    the blur that would match it and the setting."""
    from pipeline.errors import InputFileError
    from pipeline.stages.objects import ObjectsConfig
    from pipeline.vision.detection import detect_objects
    from pipeline.vision.geometry import estimate_homography

    scene, imgs = seed0_640
    pairs, world = scene.clicks["floor6_floor7"].rows, scene.clicks["floor6_world"].rows
    H = estimate_homography(pairs[:, :2], pairs[:, 2:], refine=True).H
    Hw = estimate_homography(world[:, :2], world[:, 2:], refine=True).H
    with pytest.raises(InputFileError, match=r"floor7\.jpg is blurred: floor6\.jpg must be blurred by a Gaussian of [\d.]+ px .*objects\.max_blur_px 4") as e:
        detect_objects(imgs["floor6"], cv2.GaussianBlur(imgs["floor7"], (0, 0), 5.0), H, Hw, **ObjectsConfig().detection_settings())
    import re

    # the 5 px applied, found a little narrow (fit_sharpness: 5 as 4.5), within 0.75 px
    assert abs(float(re.search(r"Gaussian of ([\d.]+) px", str(e.value)).group(1)) - 5.0) <= 0.75


def test_a_blur_at_the_end_of_a_short_search_is_refused(seed0_640):
    """objects.max_blur_px at its least (0.5 px: the search goes to 0.75): floor7 blurred by
    2 px needs the widest blur searched, which says the view is at least that blurred: refused."""
    from pipeline.errors import InputFileError
    from pipeline.stages.objects import ObjectsConfig
    from pipeline.vision.detection import detect_objects
    from pipeline.vision.geometry import estimate_homography

    scene, imgs = seed0_640
    pairs, world = scene.clicks["floor6_floor7"].rows, scene.clicks["floor6_world"].rows
    H = estimate_homography(pairs[:, :2], pairs[:, 2:], refine=True).H
    Hw = estimate_homography(world[:, :2], world[:, 2:], refine=True).H
    with pytest.raises(InputFileError, match=r"floor7\.jpg is blurred: .* at least 0\.75 px .*objects\.max_blur_px 0\.5"):
        detect_objects(imgs["floor6"], cv2.GaussianBlur(imgs["floor7"], (0, 0), 2.0), H, Hw, **ObjectsConfig(max_blur_px=0.5).detection_settings())


def test_a_view_blurred_far_beyond_the_search_is_refused(seed0_640):
    """floor7 blurred by 40 px: no blur in the search's range makes the floors alike by a
    tenth, but the widest one helps most, and the view is at least that blurred: refused."""
    from pipeline.errors import InputFileError
    from pipeline.stages.objects import ObjectsConfig
    from pipeline.vision.detection import detect_objects
    from pipeline.vision.geometry import estimate_homography

    scene, imgs = seed0_640
    pairs, world = scene.clicks["floor6_floor7"].rows, scene.clicks["floor6_world"].rows
    H = estimate_homography(pairs[:, :2], pairs[:, 2:], refine=True).H
    Hw = estimate_homography(world[:, :2], world[:, 2:], refine=True).H
    with pytest.raises(InputFileError, match=r"floor7\.jpg is blurred: floor6\.jpg must be blurred by a Gaussian of at least 6\.00 px"):
        detect_objects(imgs["floor6"], cv2.GaussianBlur(imgs["floor7"], (0, 0), 40.0), H, Hw, **ObjectsConfig().detection_settings())


@pytest.mark.parametrize("length", [13, 20])
def test_a_view_shaken_along_one_direction_finds_the_same_objects(seed0_640, length):
    """floor7 shaken sideways: a box blur ``length`` px long along the rows. A longer Gaussian
    is applied (its long axis within 15 degrees of the rows, as the shake), and every solid is
    found once, nothing else, each contact within 2 cm (the renderer's truth). A round blur
    alone left 6 objects for 5 at 13 px and 9 at 20."""
    from pipeline.stages.objects import ObjectsConfig
    from pipeline.vision.detection import detect_objects, score_objects
    from pipeline.vision.geometry import estimate_homography

    scene, imgs = seed0_640
    kernel = np.zeros((length, length), np.float32)
    kernel[length // 2, :] = 1.0 / length
    shaken = cv2.filter2D(imgs["floor7"], -1, kernel)
    pairs, world = scene.clicks["floor6_floor7"].rows, scene.clicks["floor6_world"].rows
    H = estimate_homography(pairs[:, :2], pairs[:, 2:], refine=True).H
    Hw = estimate_homography(world[:, :2], world[:, 2:], refine=True).H
    det = detect_objects(imgs["floor6"], shaken, H, Hw, **ObjectsConfig().detection_settings())
    sh = det.sharpness
    assert sh.blurred == "reference" and sh.sigma_major_px is not None and sh.sigma_major_px > 2 * sh.sigma_minor_px
    assert min(sh.angle_deg, 180.0 - sh.angle_deg) <= 15.0, sh
    masks = {f"floor6/{o}": m for o, m in scene.masks["floor6"].items()}
    _assert_each_solid_once_within_two_centimetres(score_objects(det.blobs, det.labels, Hw, scene.truth, masks))


def test_a_shake_with_noise_is_matched_by_the_longer_gaussian(rng):
    """A texture and its copy shaken by 7 px along the rows, with noise of 6 levels: the round
    blur that matches them best (2 px) lowers their difference by under a tenth (7 %: the noise
    stays), the longer Gaussian by a quarter; it is the one used, along the rows (the shake's
    direction), and the match counts."""
    from pipeline.vision.alignment import fit_sharpness

    sharp = _texture(rng)
    kernel = np.zeros((7, 7), np.float32)
    kernel[3, :] = 1.0 / 7
    shaken = cv2.filter2D(sharp, -1, kernel) + np.random.default_rng(1).normal(0.0, 6.0, sharp.shape)
    m = fit_sharpness(sharp, np.clip(np.round(shaken), 0, 255).astype(np.uint8), np.ones(sharp.shape, bool), max_sigma_px=6.0, cap=30.0)
    assert m.blurred == "reference" and m.sigma_major_px is not None and m.sigma_major_px > 2 * m.sigma_minor_px, m
    assert min(m.angle_deg, 180.0 - m.angle_deg) <= 15.0 and m.after <= 0.9 * m.before
    assert m.after_round > 0.9 * m.before  # the premise: the round blur alone gains under a tenth


def test_blur_kernel_is_a_normalised_gaussian_along_its_direction():
    """The kernel sums to 1, and its second moments are the two variances along and across the
    direction (the definition), up to the truncation at 3 sigma."""
    from pipeline.vision.alignment import blur_kernel

    k = blur_kernel(4.0, 1.0, 30.0).astype(np.float64)
    assert k.sum() == pytest.approx(1.0, abs=1e-6)
    r = k.shape[0] // 2
    y, x = np.mgrid[-r : r + 1, -r : r + 1]
    a = np.radians(30.0)
    u, v = x * np.cos(a) + y * np.sin(a), -x * np.sin(a) + y * np.cos(a)
    assert (k * u**2).sum() == pytest.approx(16.0, rel=0.05) and (k * v**2).sum() == pytest.approx(1.0, rel=0.05)
    assert abs((k * u * v).sum()) < 0.05


def test_a_small_view_out_of_focus_is_matched_in_the_enlarged_pixels(seed0_640):
    """The default world's views shrunk to 480 wide, floor7 blurred there by 1.5 px: the views
    are enlarged to 640 for the clean-up, where that blur is 2 px, and the match (in working
    pixels) is about 2 px; every solid once, nothing else, contacts within 2 cm x 640 / 480."""
    from pipeline.stages.objects import ObjectsConfig
    from pipeline.vision.detection import detect_objects, score_objects

    scene, _ = seed0_640
    views, H, Hw, masks = _resized_views(seed0_640, 480)
    views["floor7"] = cv2.GaussianBlur(views["floor7"], (0, 0), 1.5)
    det = detect_objects(views["floor6"], views["floor7"], H, Hw, **ObjectsConfig().detection_settings())
    assert det.sharpness.blurred == "reference" and abs(det.sharpness.sigma_px - 2.0) <= 0.5, det.sharpness
    _assert_each_solid_once_within(score_objects(det.blobs, det.labels, Hw, scene.truth, masks), 0.02 * 640 / 480)


def test_a_contact_band_of_no_rows_on_an_enlarged_view_gives_finite_contacts(seed0_640):
    """``contact_band_px: 0`` (the bottom row alone) on views 320 wide, enlarged twice: the band
    in the input pixels is their bottom row (not an empty one), and every contact is finite."""
    from pipeline.stages.objects import ObjectsConfig
    from pipeline.vision.detection import detect_objects

    views, H, Hw, _ = _resized_views(seed0_640, 320)
    det = detect_objects(views["floor6"], views["floor7"], H, Hw, **ObjectsConfig(contact_band_px=0).detection_settings())
    assert len(det.blobs) >= 4 and np.isfinite(det.contacts).all() and np.isfinite(det.contacts_world).all()
    for b in det.blobs:  # the contact's row is the region's bottom one
        assert b.contact[1] == b.bbox[2] - 1


def test_noisy_views_find_the_same_objects(seed0_640):
    """Both of the default world's views with noise of 8 levels per channel (a camera in dim
    light): the floor's chroma spreads beyond objects.chroma_noisy_spread, and with the chroma
    smoothed (the default) every solid is found once, nothing else, each
    contact within 2 cm of its true footprint (the renderer's); unsmoothed, a region keeps only
    part of its object and its contact lies farther off."""
    from pipeline.stages.objects import ObjectsConfig
    from pipeline.vision.detection import detect_objects, score_objects
    from pipeline.vision.geometry import estimate_homography

    scene, imgs = seed0_640
    g = np.random.default_rng(8)
    noisy = {v: np.clip(np.round(imgs[v] + g.normal(0.0, 8.0, imgs[v].shape)), 0, 255).astype(np.uint8) for v in ("floor6", "floor7")}
    pairs, world = scene.clicks["floor6_floor7"].rows, scene.clicks["floor6_world"].rows
    H = estimate_homography(pairs[:, :2], pairs[:, 2:], refine=True).H
    Hw = estimate_homography(world[:, :2], world[:, 2:], refine=True).H
    masks = {f"floor6/{o}": m for o, m in scene.masks["floor6"].items()}
    det = detect_objects(noisy["floor6"], noisy["floor7"], H, Hw, **ObjectsConfig().detection_settings())
    _assert_each_solid_once_within_two_centimetres(score_objects(det.blobs, det.labels, Hw, scene.truth, masks))
    raw = detect_objects(noisy["floor6"], noisy["floor7"], H, Hw, **ObjectsConfig(chroma_smooth_px=0.0).detection_settings())
    m = score_objects(raw.blobs, raw.labels, Hw, scene.truth, masks)
    assert max(o["contact_world_error_m"] for o in m["objects"].values() if o["solid"] and o["n_entries"]) > 0.02


def test_a_clean_views_chroma_is_not_smoothed(seed0_640, rng):
    """The default world's floor6 as rendered: its floor's chroma spreads by less than
    objects.chroma_noisy_spread, so the colour mask is the unsmoothed one exactly; with noise of
    8 levels it spreads by more, and the mask differs."""
    from pipeline.stages.objects import ObjectsConfig
    from pipeline.vision.detection import floor_chroma, chroma, object_colour_mask

    _, imgs = seed0_640
    img = imgs["floor6"]
    lab = np.zeros(img.shape[:2], np.int32)
    overlap = np.ones(img.shape[:2], bool)
    cfg = ObjectsConfig()
    assert floor_chroma(chroma(img), overlap)[1] < cfg.chroma_noisy_spread
    for a, b in zip(object_colour_mask(img, lab, overlap, 6.0, cfg.chroma_smooth_px, cfg.chroma_noisy_spread),
                    object_colour_mask(img, lab, overlap, 6.0, 0.0, cfg.chroma_noisy_spread)):  # fmt: skip
        np.testing.assert_array_equal(a, b)
    noisy = np.clip(np.round(img + rng.normal(0.0, 8.0, img.shape)), 0, 255).astype(np.uint8)
    assert floor_chroma(chroma(noisy), overlap)[1] > cfg.chroma_noisy_spread
    smoothed = object_colour_mask(noisy, lab, overlap, 6.0, cfg.chroma_smooth_px, cfg.chroma_noisy_spread)[0]
    assert not np.array_equal(smoothed, chroma(noisy))


def _shadowed_floor(rng, box=False):
    """A beige floor with grout lines every 12 px (200 x 260) as the other view shows it, and the
    view: the same floor, darkened by a half under a soft-edged shadow (rows 30-169, cols
    40-219, blurred over 8 px), with (``box``) a box's top 14 px square under the shadow, lit
    by the lamp (95 % of the floor's brightness); both grey."""
    from pipeline.vision.detection import grey_float

    floor = np.clip(rng.normal([200, 185, 160], 3.0, (200, 260, 3)), 0, 255)
    floor[:, ::12] *= 0.6
    floor[::12, :] *= 0.6
    shade = np.zeros(floor.shape[:2], np.float32)
    shade[30:170, 40:220] = 1.0
    view = floor * (1.0 - 0.5 * cv2.GaussianBlur(shade, (0, 0), 8.0)[..., None])
    if box:
        view[90:104, 120:134] = floor[90:104, 120:134] * 0.95
    return grey_float(np.clip(view, 0, 255).astype(np.uint8)), grey_float(floor.astype(np.uint8)), floor


def test_the_floor_under_a_shadow_is_told_from_an_object_under_it(rng):
    """The light's change taken out (the views' ratio, median-filtered over 31 px), a shadow alone
    leaves nothing, and a box's top under it is what is left (its 196 pixels, to its edge's
    blur); where the texture does not line up (the other view shows other floor, shifted 5 and
    7 px: what stands out of the floor is seen displaced) the whole blob stays."""
    from pipeline.vision.detection import floor_texture, texture_correlation, under_other_light

    blob = np.zeros((200, 260), bool)
    blob[20:180, 30:230] = True
    view, other, floor = _shadowed_floor(rng)
    assert texture_correlation(floor_texture(view), floor_texture(other), blob) > 0.95
    assert under_other_light(view, other, blob, 0.9, 15.0, 150) is None
    view, other, _ = _shadowed_floor(rng, box=True)
    left = under_other_light(view, other, blob, 0.9, 15.0, 150)
    box = np.zeros(blob.shape, bool)
    box[90:104, 120:134] = True
    assert left is not None and (left & box).sum() / (left | box).sum() > 0.8
    displaced = np.roll(other, (5, 7), axis=(0, 1))
    assert texture_correlation(floor_texture(view), floor_texture(displaced), blob) < 0.3
    assert under_other_light(view, displaced, blob, 0.9, 15.0, 150) is blob


def test_a_colourless_blob_under_another_light_is_dropped_and_one_displaced_stays(rng):
    """colour_parts on two colourless blobs: the shadow of :func:`_shadowed_floor` is dropped as
    the floor under another light; a floor-coloured box's face, where the other view shows the
    floor shifted by 5 and 7 px, stays an object of its whole blob."""
    from pipeline.vision.detection import colour_parts, object_colour_mask

    view, other, floor = _shadowed_floor(rng)
    view = view.copy()
    face = np.roll(floor, (5, 7), axis=(0, 1))[60:100, 235:255].astype(np.uint8)
    view[60:100, 235:255] = cv2.cvtColor(face, cv2.COLOR_RGB2GRAY)
    lab = np.zeros(view.shape, np.int32)
    lab[20:180, 30:230] = 1
    lab[60:100, 235:255] = 2
    blobs = find_blobs(lab > 0, contact_band_px=0)[1]
    rgb = np.repeat(view.astype(np.uint8)[..., None], 3, axis=2)
    ab, coloured = object_colour_mask(rgb, lab, np.ones(lab.shape, bool), 6.0)
    no_colour = np.zeros(lab.shape, bool)
    parts, ghosts, lit = colour_parts(lab, blobs, ab, coloured, no_colour, min_seed_px=20, hue_tol_deg=15.0, min_chroma=15.0,
                                      max_extend_px=40, views=(view, other), shadow_texture_ncc=0.9, residual_levels=15.0,
                                      min_area_px=150)  # fmt: skip
    assert ghosts == [] and lit == [0]
    assert [p.blob for p in parts] == [1] and parts[0].hue is None
    np.testing.assert_array_equal(parts[0].region, lab == 2)
