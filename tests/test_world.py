"""Generated rooms: drawn from the seed within their stated ranges, their truth consistent with
the images (checked with OpenCV), and the pipeline end to end on one of them."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline import io
from pipeline.common.camera import PinholeCamera, project_points
from pipeline.render.board import BoardSpec
from pipeline.render.checks import build_checks
from pipeline.render.floore import build_floore
from pipeline.render.raycast import SensorModel
from pipeline.render.skyline import build_panorama
from pipeline.render.world import REFERENCE, _gap, generate_world, make_world
from tests.conftest import SMALL_CONFIG, snakemake, write_config

W, H = 320, 240
F = 460.0 * W / 640
DIST = (-0.015, 0.003, 0.0004, -0.0003, 0.0)
SENSOR = SensorModel(noise_sigma=1.0, supersample=1, vignetting=0.0)


def _with(base, *primitives):
    """``base`` with ``primitives`` added: the same light and ambient."""
    from pipeline.render.raycast import Scene

    return Scene(base.primitives + primitives, base.light, base.ambient)


def test_the_same_seed_draws_the_same_room_and_other_seeds_other_rooms():
    a, b = generate_world(11), generate_world(11)
    assert a == b
    rooms = {tuple((o.kind, o.footprint) for o in generate_world(s).clutter) for s in range(10)}
    assert len(rooms) == 10
    assert make_world("reference", 5, 640, 480, 460.0) is REFERENCE
    with pytest.raises(ValueError, match="render.world: expected one of reference, generated, got 'random'"):
        make_world("random", 0, 640, 480, 460.0)


def test_generated_rooms_stay_within_the_stated_ranges():
    """What the module promises: 3-8 solids, 0-2 sheets, camera heights 0.40-0.65 m looking
    down, objects that never overlap, and now and then a floor-coloured or touching solid."""
    worlds = [generate_world(s) for s in range(40)]
    floor_coloured = touching = 0
    for w in worlds:
        solids = [o for o in w.clutter if o.kind != "flat"]
        sheets = [o for o in w.clutter if o.kind == "flat"]
        assert 3 <= len(solids) <= 8 and 0 <= len(sheets) <= 2
        assert len({o.name for o in w.clutter}) == len(w.clutter)
        for eye, target in w.views.values():
            assert 0.40 <= eye[2] <= 0.65 and target[2] == 0.0
        for i, a in enumerate(w.clutter):
            for b in w.clutter[i + 1 :]:
                ax0, ax1, ay0, ay1 = a.bounds()
                bx0, bx1, by0, by1 = b.bounds()
                assert not (ax0 < bx1 and bx0 < ax1 and ay0 < by1 and by0 < ay1), (a.name, b.name)
        floor_coloured += any(o.color_srgb == w.floor_base_srgb for o in solids)
        touching += any(_gap(a, b) < 0.01 for i, a in enumerate(solids) for b in solids[i + 1 :])
        turn = w.pano_yaw_deg["right"] - w.pano_yaw_deg["left"]
        assert 20 <= turn <= 36
    assert floor_coloured >= 3 and touching >= 3
    assert len({w.floor_base_srgb for w in worlds}) == len(worlds)


@pytest.fixture(scope="module")
def rendered():
    world = generate_world(7, width=W, height=H, focal_px=F, dist=DIST)
    floor = build_floore(
        seed=7, width=W, height=H, focal_px=F, tile_size_m=0.27, sensor=SENSOR, n_points=10, click_noise_px=0.5,
        margin_px=6, dist=DIST, world=world,
    )  # fmt: skip
    cam6 = world.camera("floor6", W, H, F, DIST)
    checks = build_checks(seed=7, camera=cam6, tile_size_m=0.27, sensor=SENSOR, world=world)
    return world, floor, checks


def test_plane_homographies_agree_with_opencv_on_the_true_cameras(rendered):
    """The truth's floor7_from_floor6 against cv2.getPerspectiveTransform of four floor points
    projected by the ideal cameras (provenance: OpenCV)."""
    _, floor, _ = rendered
    views = floor.truth["views"]
    for a, b, key in (("floor6", "floor7", "floor7_from_floor6"), ("floor2", "floor3", "floor3_from_floor2")):
        ca, cb = (PinholeCamera.from_dict({**views[v], "dist": [0.0] * 5}) for v in (a, b))
        floor_pts = np.array([[0.9, 0.4, 0], [1.3, 0.45, 0], [1.25, 0.9, 0], [0.85, 0.8, 0]], float)
        H_cv = cv2.getPerspectiveTransform(
            project_points(ca, floor_pts).astype(np.float32), project_points(cb, floor_pts).astype(np.float32)
        )
        np.testing.assert_allclose(np.asarray(floor.truth["homographies"][key]), H_cv / H_cv[2, 2], rtol=1e-4, atol=1e-6)


def test_every_object_is_in_both_cluttered_views(rendered):
    """Footprints inside the views, and every solid visible in both (its truth mask)."""
    world, floor, _ = rendered
    for view in ("floor6", "floor7"):
        cam = PinholeCamera.from_dict(floor.truth["views"][view])
        for o in world.clutter:
            xy = project_points(cam, o.corners_3d())
            assert np.all((xy >= 0) & (xy <= [W - 1, H - 1])), (view, o.name)
            if o.kind != "flat":
                assert floor.masks[view][o.name].sum() >= 20, (view, o.name)
    assert {o["name"] for o in floor.truth["objects"]} == {o.name for o in world.clutter}
    assert floor.truth["world"]["kind"] == "generated"


def test_every_board_is_found_whole_by_opencv_where_the_truth_puts_it(rendered):
    """cv2.findChessboardCornersSB finds all inner corners in check1..8 and check_ext, each
    within 1.5 px of the truth pose projected with cv2.projectPoints (provenance: OpenCV)."""
    world, floor, checks = rendered
    spec = BoardSpec()
    cam = world.camera("floor6", W, H, F, DIST)
    images = {**checks.images, **floor.images}  # check_ext is rendered over floor6
    assert set(checks.truth["poses"]) == {f"check{k}" for k in range(1, 9)} | {"check_ext"}
    for name, pose in checks.truth["poses"].items():
        gray = cv2.cvtColor(images[name], cv2.COLOR_RGB2GRAY)
        ok, found = cv2.findChessboardCornersSB(gray, spec.inner)
        assert ok, name
        rvec, _ = cv2.Rodrigues(np.asarray(pose["R_cam_from_board"]))
        true, _ = cv2.projectPoints(spec.object_points(), rvec, np.asarray(pose["t_cam_from_board_m"]), cam.K, cam.dist)
        true = true.reshape(-1, 2)
        found = found.reshape(-1, 2)
        # OpenCV's corner order is the board's up to its symmetries (the pipeline reads the red
        # dot for that): match each found corner to its nearest true one, one to one
        d = np.linalg.norm(found[:, None] - true[None], axis=2)
        assert len(set(d.argmin(axis=1))) == len(true), name
        assert d.min(axis=1).max() < 1.5, (name, d.min(axis=1).max())


def test_the_panorama_turns_by_the_rooms_yaw():
    """The truth's H_left_from_right is K R_L R_R^T K^-1 for the room's headings: a pure turn
    about the vertical maps the horizon's centre by f tan(yaw difference) (pitch 0 here)."""
    from dataclasses import replace

    world = replace(generate_world(4), pano_pitch_deg=0.0)
    rendered = build_panorama(
        seed=4, width=W, height=H, focal_px=F, sensor=SENSOR, n_points=8, click_noise_px=0.0, margin_px=6, world=world
    )
    Hm = np.asarray(rendered.truth["H_left_from_right"])
    cx, cy = (W - 1) / 2, (H - 1) / 2
    p = Hm @ [cx, cy, 1.0]
    turn = np.radians(world.pano_yaw_deg["right"] - world.pano_yaw_deg["left"])
    assert p[0] / p[2] - cx == pytest.approx(F * np.tan(turn), rel=1e-9)
    assert p[1] / p[2] == pytest.approx(cy, abs=1e-9)


@pytest.mark.workflow
def test_the_pipeline_builds_a_generated_room_and_scores_it(tmp_path):
    """A generated room at 320 x 240 through the Snakefile: every Floor-E deliverable, and the
    stages scored against that room's truth (not the reference room's)."""
    cfg = {
        "scenes": {"room": {"source": "synthetic", "kind": "floore", "seed": 12, "tile_size_m": 0.36}},
        "render": {**SMALL_CONFIG["render"], "world": "generated"},
    }
    snakemake(tmp_path, configfile=write_config(tmp_path / "config.yaml", cfg))
    res = tmp_path / "results" / "room"
    truth = io.read_json(res / "scene" / "truth" / "floore.json")
    world = generate_world(12, width=320, height=240, focal_px=230.0, dist=DIST, tile_size_m=0.36)
    assert [o["name"] for o in truth["objects"]] == [o.name for o in world.clutter]
    for name in ("sec2_3.mat", "floor2_to_top.jpg", "pittsburgh_panorama.jpg", "worldmap.jpg", "sec4_2.mat", "sec2_1.pdf"):
        assert (res / "deliverables" / name).stat().st_size > 0, name
    objects = io.read_json(res / "metrics" / "objects.json")
    assert set(objects["objects"]) == {o.name for o in world.clutter}
    calibration = io.read_json(res / "metrics" / "calibration.json")
    assert calibration["fx_rel_error"] < 0.05
    assert io.read_json(res / "metrics" / "hummingbird.json")["frames_rotation_error_deg"] < 2.0


def test_a_grid_shifted_onto_the_margin_is_not_a_checkerboard_and_find_board_recovers():
    """Generated room 1011's check4, a board tilted 45 degrees: OpenCV's sector-based detector
    with its default flags returned the grid shifted by a row onto the margin (40 px off the
    true corners). The grid check rejects that shift of the true grid, and find_board returns
    corners within 2 px of the truth (provenance: the renderer's pose, cv2.projectPoints)."""
    from pipeline.render.board import board_plane, held_pose_in_camera, pose_to_world
    from pipeline.render.floore import floor_scene
    from pipeline.render.raycast import render_image
    from pipeline.vision.calibration import find_board, is_checkerboard_grid

    w, h, f = 640, 480, 460.0
    world = generate_world(1011, width=w, height=h, focal_px=f, dist=DIST)
    cam = world.camera("floor6", w, h, f, DIST)
    spec = BoardSpec()
    R, t = held_pose_in_camera(spec, world.held_poses[3])
    Rw, ow = pose_to_world(R, t, cam.R, cam.t)
    scene = _with(floor_scene(0.3, 1011, world), board_plane(spec, Rw, ow))
    img, _ = render_image(scene, cam, SensorModel(noise_sigma=1.5, supersample=2), np.random.default_rng(0))
    gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    true, _ = cv2.projectPoints(spec.object_points(), cv2.Rodrigues(R)[0], t, cam.K, cam.dist)
    true = true.reshape(-1, 2)
    assert is_checkerboard_grid(gray, true.astype(np.float32), spec.inner)
    grid = true.reshape(spec.inner[1], spec.inner[0], 2)
    shifted = np.concatenate([grid[1:], 2 * grid[-1:] - grid[-2:-1]])  # one row towards the margin
    assert not is_checkerboard_grid(gray, shifted.reshape(-1, 2).astype(np.float32), spec.inner)
    found = find_board(gray, spec.inner, "sb")
    d = np.linalg.norm(found[:, None] - true[None], axis=2)
    assert len(set(d.argmin(axis=1))) == len(true) and d.min(axis=1).max() < 2.0


@pytest.mark.parametrize(
    "hummingbird_mm",
    [(50_000.0, 0.0, 0.0), (-50_000.0, 0.0, 0.0), (0.0, -5_000.0, 0.0)],
    ids=["beyond the right edge", "left of the image (a negative column)", "behind the camera"],
)
def test_a_hummingbird_outside_floor6_hides_nothing(hummingbird_mm):
    """The true object behind the hummingbird, where its point projects outside floor6 or lies
    behind the camera, is none (it crashed with an index error, or wrapped round to the other
    side of the mask)."""
    from pipeline.vision.calibration import hidden_object

    cam = REFERENCE.camera("floor6", 64, 48, 46.0)
    labels = np.zeros((48, 64), np.uint8)
    labels[20:30, 20:30] = 1
    masks = {"floor6/box": np.ones((48, 64), bool)}  # the object covers the whole view
    truth = {"objects": [{"name": "box"}], "views": {"floor6": cam.to_dict()}}
    cal_truth = {"ext_board_origin_floor_m": [0.95, -0.55, 0.0], "ext_board_R_floor_from_board": np.eye(3).tolist()}
    out = hidden_object((25.0, 25.0), hummingbird_mm, labels, truth, cal_truth, masks)
    assert out["hummingbird_true_object"] is None and out["hummingbird_correct"] is False
    assert out["hummingbird_object"] == "box"


@pytest.mark.parametrize("pt", [(64.0, 25.0), (-0.6, 25.0), (25.0, 1e6), (np.nan, 25.0)], ids=["right", "left", "below", "nan"])
def test_a_hummingbird_pixel_outside_floor6_hides_no_blob(pt):
    """The hummingbird's pixel outside floor6 (by the calibration: a wrong hummingbird_mm or
    board frame) falls on no blob: the answer is none and not the nearest blob, however near;
    right where the true point is outside the view as well."""
    from pipeline.vision.calibration import hidden_object

    cam = REFERENCE.camera("floor6", 64, 48, 46.0)
    labels = np.zeros((48, 64), np.uint8)
    labels[:, 40:] = 1  # a blob along the right edge, next to the first pixel
    masks = {"floor6/box": np.ones((48, 64), bool)}
    truth = {"objects": [{"name": "box"}], "views": {"floor6": cam.to_dict()}}
    cal_truth = {"ext_board_origin_floor_m": [0.95, -0.55, 0.0], "ext_board_R_floor_from_board": np.eye(3).tolist()}
    out = hidden_object(np.asarray(pt), (50_000.0, 0.0, 0.0), labels, truth, cal_truth, masks)
    assert out["hummingbird_in_view"] is False
    assert out["hummingbird_object"] is None and out["hummingbird_blob"] is None
    assert out["hummingbird_true_object"] is None and out["hummingbird_correct"] is True
    inside = hidden_object(np.array([63.0, 25.0]), (50_000.0, 0.0, 0.0), labels, None, None, None)
    assert inside["hummingbird_in_view"] is True and inside["hummingbird_blob"] == 1


def test_culling_gives_the_same_image_as_testing_every_ray(monkeypatch):
    """The ray caster intersects a bounded primitive only with the rays that can reach it; with
    every ray tested instead (the candidates forced to None), a generated room's cluttered view
    and a held board's view come out identical, labels included."""
    from pipeline.render import raycast
    from pipeline.render.board import board_plane, held_pose_in_camera, pose_to_world
    from pipeline.render.floore import cluttered_scene, floor_scene

    w, h, f = 120, 90, 460.0 * 120 / 640
    world = generate_world(5, width=w, height=h, focal_px=f, dist=DIST)
    cam = world.camera("floor6", w, h, f, DIST)
    R, t = held_pose_in_camera(BoardSpec(), world.held_poses[1])
    board = board_plane(BoardSpec(), *pose_to_world(R, t, cam.R, cam.t))
    scenes = [cluttered_scene(0.31, 5, world), _with(floor_scene(0.31, 5, world), board)]
    sensor = SensorModel(noise_sigma=0.0, supersample=1, vignetting=0.0)
    culled = [raycast.render_radiance(sc, cam, 1, edge_supersample=3) for sc in scenes]
    monkeypatch.setattr(raycast, "primary_candidates", lambda prims, *a: [None] * len(prims))
    monkeypatch.setattr(raycast, "shadow_candidates", lambda prims, *a: [None] * len(prims))
    for sc, (rad, lab) in zip(scenes, culled):
        rad_all, lab_all = raycast.render_radiance(sc, cam, sensor.supersample, edge_supersample=3)
        np.testing.assert_array_equal(rad, rad_all)
        np.testing.assert_array_equal(lab, lab_all)
    assert (culled[0][1] > 0).any() and (culled[1][1] > 0).any()  # objects and the board are in view


def test_rectangles_tested_together_give_each_rectangles_own_test():
    """_inside_rects compares only the points inside the rectangle bounding all of them; each
    mask equals _inside_rect's for its rectangle alone: overlapping, disjoint and degenerate
    rectangles, points on their edges and NaN points. shadow_candidates with a point above
    the light (projected nowhere, so a candidate of every bounded primitive) as well."""
    from pipeline.render import raycast
    from pipeline.render.floore import cluttered_scene

    rng = np.random.default_rng(4)
    xy = rng.uniform(-2, 2, (5000, 2))
    xy[:10] = np.nan
    xy[10:20] = [0.5, -1.0]  # on the first rectangle's corner
    rects = [(np.array([[0.5, -1.0], [1.5, 0.2]]), 0.0), (np.array([[1.0, 0.0], [1.2, 0.1]]), 0.05),
             (np.array([[-1.9, 1.0], [-1.0, 1.9], [-1.5, 1.2]]), 1e-3), (np.array([[0.3, 0.3], [0.3, 0.3]]), 0.0)]  # fmt: skip
    for got, (pts, pad) in zip(raycast._inside_rects(xy[:, 0], xy[:, 1], rects), rects):
        np.testing.assert_array_equal(got, raycast._inside_rect(xy, pts, pad))
    assert raycast._inside_rects(xy[:, 0], xy[:, 1], []) == []
    scene = cluttered_scene(0.31, 0)
    L = np.asarray(scene.light.position)
    points = np.column_stack([rng.uniform(0, 2.5, (400, 2)), rng.uniform(0, 0.3, 400)])
    points[0] = L + [0.1, 0.0, 0.5]
    masks = raycast.shadow_candidates(scene.primitives, L, points)
    for prim, mask in zip(scene.primitives[1:], masks[1:]):
        c = prim.corners()
        qc = L[:2] + (c[:, :2] - L[:2]) * (L[2] / (L[2] - c[:, 2]))[:, None]
        q = L[:2] + (points[:, :2] - L[:2]) * (L[2] / (L[2] - points[:, 2]))[:, None]
        expected = raycast._inside_rect(q, qc, 1e-6 * (1.0 + np.abs(qc).max()))
        expected[0] = True
        np.testing.assert_array_equal(mask, expected)
        assert 0 < mask.sum() < len(points)


def _over_and_whole(base, added, cam, supersample=2, edge=4):
    """render_over of ``added`` on ``base``'s backdrop, the whole scene's render, the backdrop
    and the pixels changed_pixels marks."""
    from pipeline.render import raycast

    backdrop = raycast.render_backdrop(base, cam, supersample, edge_supersample=edge)
    over = raycast.render_over(backdrop, added)
    whole = raycast.render_radiance(_with(base, *added), cam, supersample, edge_supersample=edge)
    changed = raycast.changed_pixels(base, cam, added, supersample).reshape(cam.height, cam.width)
    return over, whole, backdrop, changed


def test_primitives_rendered_over_a_backdrop_give_the_whole_scenes_image():
    """render_over casts again only the pixels an added primitive can cover or shadow; the rest
    comes from the backdrop. In a generated room's floor6 view, a held board over the bare floor
    (render_checks' views), the board lying among the objects (check_ext) and each solid added
    to the others come out as the whole scene's image: the same exposed bytes and labels (the
    radiance to the last digits: the lens is inverted in other batches of samples), while most
    pixels are reused; and without a lens the very same radiance."""
    from pipeline.render import raycast
    from pipeline.render.board import board_plane, held_pose_in_camera, pose_to_world
    from pipeline.render.floore import cluttered_scene, floor_scene

    w, h, f = 120, 90, 460.0 * 120 / 640
    world = generate_world(5, width=w, height=h, focal_px=f, dist=DIST)
    cam = world.camera("floor6", w, h, f, DIST)
    floor, clutter = floor_scene(0.31, 5, world), cluttered_scene(0.31, 5, world)
    R, t = held_pose_in_camera(BoardSpec(), world.held_poses[1])
    held = board_plane(BoardSpec(), *pose_to_world(R, t, cam.R, cam.t))
    flat = board_plane(BoardSpec(), world.ext_rotation(), world.ext_origin())
    cases = [(floor, (held,)), (clutter, (flat,))]
    for k in range(len(floor.primitives), len(clutter.primitives)):
        others = clutter.primitives[:k] + clutter.primitives[k + 1 :]
        cases.append((raycast.Scene(others, clutter.light, clutter.ambient), (clutter.primitives[k],)))
    sensor = SensorModel(noise_sigma=1.5, vignetting=0.1)
    for base, added in cases:
        (rad, lab), (rad_all, lab_all), backdrop, changed = _over_and_whole(base, added, cam)
        np.testing.assert_allclose(rad, rad_all, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(lab, lab_all)
        exposed = [raycast.expose(r, sensor, np.random.default_rng(0)) for r in (rad, rad_all)]
        np.testing.assert_array_equal(*exposed)
        assert changed.mean() < 0.6
        differs = np.abs(rad_all - backdrop.radiance).max(axis=2) > 1e-9
        assert differs.any() and not (differs & ~changed).any()
    ideal = world.camera("floor6", w, h, f)  # no lens: the same arithmetic on every sample
    (rad, _), (rad_all, _), _, _ = _over_and_whole(floor, (held,), ideal)
    np.testing.assert_array_equal(rad, rad_all)


def test_a_shadow_cast_onto_a_taller_object_is_cast_again():
    """A pillar added beside a box, lit from the side, shadows the box's top away from the
    pillar's own outline: the shadow bound spans the base scene's heights, not the floor's
    alone, so render_over casts those pixels again and gives the whole scene's image."""
    import cv2

    from pipeline.render import raycast
    from pipeline.render.floore import floor_scene

    cam = REFERENCE.camera("floor6", 120, 90, 460.0 * 120 / 640)
    grey = lambda p: np.full((len(p), 3), 0.5)  # noqa: E731
    box = raycast.Box("box", 0.88, 1.12, 0.43, 0.67, 0.25, grey)
    pillar = raycast.Box("pillar", 0.82, 0.86, 0.53, 0.57, 0.5, grey)
    base = raycast.Scene(floor_scene(0.31, 0).primitives + (box,), raycast.PointLight((-0.5, 0.55, 1.2), 3.0), 0.35)
    (rad, lab), (rad_all, lab_all), backdrop, changed = _over_and_whole(base, (pillar,), cam)
    np.testing.assert_allclose(rad, rad_all, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(lab, lab_all)
    near_pillar = cv2.dilate((lab_all == 2).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    on_box = (lab_all == 1) & (rad_all.max(axis=2) < backdrop.radiance.max(axis=2) - 0.01) & ~near_pillar
    assert on_box.sum() >= 20 and changed[on_box].all()


def test_every_pixel_is_cast_again_where_no_bound_can_be_drawn():
    """A primitive around the camera (its corners behind it) or reaching the light changes
    every pixel as far as render_over can tell."""
    from pipeline.render import raycast
    from pipeline.render.floore import floor_scene

    cam = REFERENCE.camera("floor6", 64, 48, 46.0)
    floor = floor_scene(0.31, 0)
    cx, cy, cz = cam.center
    around = raycast.Box("around", cx - 1, cx + 1, cy - 1, cy + 1, cz + 1, lambda p: np.ones((len(p), 3)))
    lx, ly, lz = REFERENCE.light_position
    tall = raycast.Box("tall", lx + 0.5, lx + 0.6, ly, ly + 0.1, lz + 1, lambda p: np.ones((len(p), 3)))
    assert raycast.changed_pixels(floor, cam, (around,), 2).all()
    assert raycast.changed_pixels(floor, cam, (tall,), 2).all()
    # a base scene with an unbounded wall spans no bounded heights for the shadow bound
    small = raycast.Box("small", 1.0, 1.05, 0.5, 0.55, 0.05, lambda p: np.ones((len(p), 3)))
    assert not raycast.changed_pixels(floor, cam, (small,), 2).all()
    wall = raycast.TexturedPlane("wall", (0.0, 3.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0), lambda u, v: np.ones(u.shape + (3,)))
    walled = raycast.Scene(floor.primitives + (wall,), floor.light, floor.ambient)
    assert raycast.changed_pixels(walled, cam, (small,), 2).all()


def test_the_renderer_refuses_a_lens_it_cannot_invert():
    """distort_pixels is OpenCV's lens model (cv2.projectPoints of the same normalised points);
    Floor-E's lens inverts over its image to 1e-9 px, and a barrel that folds back within the
    image (k1 = -0.25 at 77 degrees across) is refused rather than rendered."""
    from pipeline.common.camera import distort_pixels, lens_round_trip_px, undistort_pixels
    from pipeline.render import raycast
    from pipeline.render.floore import floor_scene

    cam = REFERENCE.camera("floor6", 64, 48, 46.0, DIST)
    xy = np.array([[0.0, 0.0], [63.0, 47.0], [10.5, 40.25], [32.0, 24.0]])
    n = np.column_stack([xy, np.ones(4)]) @ np.linalg.inv(cam.K).T
    cv, _ = cv2.projectPoints(n, np.zeros(3), np.zeros(3), cam.K, np.asarray(DIST))
    np.testing.assert_allclose(distort_pixels(cam, xy), cv.reshape(-1, 2), atol=1e-9)
    np.testing.assert_allclose(distort_pixels(cam, undistort_pixels(cam, xy)), xy, atol=1e-9)
    assert lens_round_trip_px(cam) < 1e-9
    folding = REFERENCE.camera("floor6", 64, 48, 40.0, (-0.25, 0.0, 0.0, 0.0, 0.0))
    assert not lens_round_trip_px(folding) < 1.0
    with pytest.raises(ValueError, match="cannot be inverted over the 64 x 48 image"):
        raycast.render_radiance(floor_scene(0.31, 0), folding, 1)


def test_chunks_of_rays_do_not_change_the_image(monkeypatch):
    """Rays are cast a chunk at a time; the image does not depend on where the chunks end (a
    generated room's cluttered view in one chunk and in chunks of 7 rows: every ray and edge
    pixel is its own; the lens undistortion stops at a tolerance of 1e-15 per chunk, so the
    radiance may differ in the last digits, the labels not at all)."""
    from pipeline.render import raycast
    from pipeline.render.floore import cluttered_scene

    w, h, f = 120, 90, 460.0 * 120 / 640
    world = generate_world(5, width=w, height=h, focal_px=f, dist=DIST)
    cam = world.camera("floor6", w, h, f, DIST)
    scene = cluttered_scene(0.31, 5, world)
    whole, lab = raycast.render_radiance(scene, cam, 2, edge_supersample=4)
    monkeypatch.setattr(raycast, "CHUNK_SAMPLES", 7 * w * 4)
    assert raycast._chunk_rows(w, 4) == 7
    rad, lab7 = raycast.render_radiance(scene, cam, 2, edge_supersample=4)
    np.testing.assert_allclose(rad, whole, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(lab7, lab)


def test_a_board_frame_needs_the_marker_order():
    """objects.world: board with calibration.corner_order: opencv is refused, naming both keys:
    without the red dot the board's frame may be half-turned."""
    from pipeline.errors import InputFileError
    from pipeline.stages.objects import board_world_points

    board = {"squares_x": 5, "squares_y": 7, "square_mm": 30.0, "winx": 5, "winy": 5, "detector": "sb", "corner_order": "opencv"}
    with pytest.raises(InputFileError, match=r"objects.world: board needs calibration.corner_order: marker \(got 'opencv'\)"):
        board_world_points("check_ext.jpg", board, (480, 640, 3))


def test_a_board_over_a_backdrop_takes_its_own_edge_refinement():
    """render_over's ``edge_supersample`` refines the board's pixels on its own grid (the
    calibration board's 6 x 6 over a floor refined at 4 x 4): the pixels it casts again are the
    whole scene's render at 6 x 6 (to the last digits, as above), the others the backdrop's."""
    from pipeline.render import raycast
    from pipeline.render.board import board_plane, held_pose_in_camera, pose_to_world
    from pipeline.render.floore import floor_scene

    w, h, f = 120, 90, 460.0 * 120 / 640
    world = generate_world(5, width=w, height=h, focal_px=f, dist=DIST)
    cam = world.camera("floor6", w, h, f, DIST)
    floor = floor_scene(0.31, 5, world)
    R, t = held_pose_in_camera(BoardSpec(), world.held_poses[1])
    held = board_plane(BoardSpec(), *pose_to_world(R, t, cam.R, cam.t))
    backdrop = raycast.render_backdrop(floor, cam, 2, edge_supersample=4)
    rad, _ = raycast.render_over(backdrop, (held,), edge_supersample=6)
    fine, _ = raycast.render_radiance(_with(floor, held), cam, 2, edge_supersample=6)
    coarse, _ = raycast.render_radiance(_with(floor, held), cam, 2, edge_supersample=4)
    changed = raycast.changed_pixels(floor, cam, (held,), 2).reshape(h, w)
    np.testing.assert_allclose(rad[changed], fine[changed], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(rad[~changed], backdrop.radiance[~changed])
    assert (np.abs(fine - coarse).max(axis=2)[changed] > 1e-6).sum() > 20  # the grids differ on the board's edges
