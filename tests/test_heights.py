"""Object heights from floor6 and floor7 (pipeline.vision.heights and the heights stage): the
plane homographies and floor7's pose against the true cameras (identities), the height
estimator on known samples, and the stage on the default world against the renderer's truth."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

from pipeline.common.camera import PinholeCamera, project_points
from pipeline.errors import DegenerateGeometryError
from pipeline.vision.heights import (
    highest_mode,
    homography_at_height,
    second_view_pose,
    working_camera,
)


def _cameras(dist=(0.0, 0.0, 0.0, 0.0, 0.0)):
    """Two views of a floor from about 0.6 m, as floor6 and floor7 of the default world."""
    from pipeline.common.camera import intrinsics, look_at

    K = intrinsics(460.0, 460.0, 322.5, 237.5)
    R1, t1 = look_at((0.95, -0.55, 0.62), (1.0, 0.6, 0.0))
    R2, t2 = look_at((1.30, -0.50, 0.60), (1.2, 0.6, 0.0))
    d = np.asarray(dist, float)
    return (PinholeCamera(K=K, R=R1, t=t1, width=640, height=480, dist=d),
            PinholeCamera(K=K, R=R2, t=t2, width=640, height=480, dist=d))  # fmt: skip


@pytest.mark.parametrize("up", [1.0, -1.0], ids=["z up", "z down"])
@pytest.mark.parametrize("h", [0.0, 0.05, 0.2, 0.38])
def test_plane_homography_maps_the_projections_of_points_at_that_height(rng, h, up):
    """Points ``h`` above the floor, projected by each camera (pipeline.common.camera), are
    mapped from view 1 to view 2 by the homography of that height: a projective identity. With
    ``z down`` the floor frame is turned half about its x axis (a board whose Z points into the
    floor), the cameras with it, and the points are at z = -h."""
    c1, c2 = _cameras()
    X = np.column_stack([rng.uniform(0.6, 1.5, 50), rng.uniform(0.2, 1.2, 50), np.full(50, h)])
    x1, x2 = project_points(c1, X), project_points(c2, X)
    F = np.diag([1.0, up, up])  # frame turned: X_frame = F X_world, so R_frame = R F
    (R1, t1), (R2, t2) = (c1.R @ F, c1.t), (c2.R @ F, c2.t)
    G = homography_at_height(c1.K, R1, t1, R2, t2, h, up=up)
    mapped = cv2.perspectiveTransform(x1.reshape(-1, 1, 2), G).reshape(-1, 2)
    np.testing.assert_allclose(mapped, x2, atol=1e-8)
    if h > 0:  # the floor's homography does not map them: the parallax
        G0 = homography_at_height(c1.K, R1, t1, R2, t2, 0.0, up=up)
        assert np.linalg.norm(cv2.perspectiveTransform(x1.reshape(-1, 1, 2), G0).reshape(-1, 2) - x2, axis=1).min() > 1.0


def test_second_view_pose_recovers_the_true_camera_through_distortion(rng):
    """Floor points projected exactly (with lens distortion) by both true cameras give back
    the second camera's pose from the first's."""
    c1, c2 = _cameras(dist=(-0.015, 0.003, 0.0004, -0.0003, 0.0))
    X = np.column_stack([rng.uniform(0.6, 1.5, 12), rng.uniform(0.2, 1.2, 12), np.zeros(12)])
    R2, t2, rms = second_view_pose(project_points(c1, X), project_points(c2, X), c1.K, c1.dist, c1.R, c1.t)
    np.testing.assert_allclose(R2, c2.R, atol=1e-7)
    np.testing.assert_allclose(t2, c2.t, atol=1e-7)
    assert rms < 1e-4  # solvePnP's Levenberg-Marquardt stops at about 1e-5 px


def _turned(camera: PinholeCamera, degrees: float) -> PinholeCamera:
    """``camera`` turned on the spot about its own vertical axis: the same centre."""
    a = np.deg2rad(degrees)
    Ry = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
    R = Ry @ camera.R
    return PinholeCamera(K=camera.K, R=R, t=-R @ camera.center, width=camera.width, height=camera.height, dist=camera.dist)


def test_floor_parallax_is_the_baseline_and_vanishes_for_a_camera_turned_on_the_spot(rng):
    """Two positions: the distance between the true centres, and a parallax that resolves
    heights; the first camera turned on the spot by 8 degrees: no baseline, and a point 1 cm
    higher lands where the floor's homography puts it (identities of the pinhole model)."""
    from pipeline.vision.heights import floor_parallax

    c1, c2 = _cameras(dist=(-0.015, 0.003, 0.0004, -0.0003, 0.0))
    X = np.column_stack([rng.uniform(0.6, 1.5, 12), rng.uniform(0.2, 1.2, 12), np.zeros(12)])
    most, baseline = floor_parallax(c1.K, c1.dist, c1.R, c1.t, c2.R, c2.t, project_points(c1, X))
    assert baseline == pytest.approx(float(np.linalg.norm(c1.center - c2.center)), abs=1e-12)
    assert most > 1.0
    c3 = _turned(c1, 8.0)
    most, baseline = floor_parallax(c1.K, c1.dist, c1.R, c1.t, c3.R, c3.t, project_points(c1, X))
    assert baseline < 1e-12 and most < 1e-9


def test_second_view_pose_needs_four_points():
    c1, c2 = _cameras()
    X = np.array([[1.0, 0.5, 0.0], [1.2, 0.6, 0.0], [0.9, 0.8, 0.0]])
    with pytest.raises(DegenerateGeometryError, match="3 floor point pair"):
        second_view_pose(project_points(c1, X), project_points(c2, X), c1.K, c1.dist, c1.R, c1.t)


def test_highest_mode_finds_the_top_among_sides_and_floor(rng):
    """A box's pixels: its floor (0 m), its sides spread from 0 to the top, its top at 0.2 m
    with the matching noise of a few millimetres, and a few outliers above."""
    heights = np.concatenate([
        np.zeros(300), rng.uniform(0.0, 0.2, 400), rng.normal(0.2, 0.003, 500), rng.uniform(0.2, 0.5, 40),
    ])  # fmt: skip
    est = highest_mode(heights, bin_m=0.01, min_height_m=0.02, min_support=30, max_height_m=0.55, mode_fraction=0.3)
    assert est.height_m == pytest.approx(0.2, abs=0.002)
    assert est.support_px >= 500 and est.spread_m < 0.005


def test_highest_mode_prefers_the_top_to_a_fuller_mode_below(rng):
    """A box whose side has a stripe fuller than its top (at 9 cm, top at 25 cm), and stray
    matches above the top (at 40 cm, under a third of the fullest): the top is the highest
    strong mode."""
    heights = np.concatenate([
        np.zeros(200), rng.normal(0.09, 0.002, 300), rng.normal(0.25, 0.003, 250), rng.normal(0.40, 0.002, 40),
    ])  # fmt: skip
    est = highest_mode(heights, bin_m=0.01, min_height_m=0.02, min_support=30, max_height_m=0.55, mode_fraction=0.3)
    assert est.height_m == pytest.approx(0.25, abs=0.003)
    assert highest_mode(heights, bin_m=0.01, min_height_m=0.02, min_support=30, max_height_m=0.55,
                        mode_fraction=0.1).height_m == pytest.approx(0.40, abs=0.003)  # fmt: skip


def test_highest_mode_skips_a_top_that_cannot_stand(rng):
    """A strong stray mode above the top (36 cm over a 25-cm top) that ``stands`` refuses, as
    one whose pixels would overhang the object's base: the next mode down is the top."""
    heights = np.concatenate([np.zeros(100), rng.normal(0.25, 0.003, 200), rng.normal(0.36, 0.002, 150)])
    seen = []

    def stands(h, which):
        seen.append(h)
        return h < 0.3

    est = highest_mode(heights, bin_m=0.01, min_height_m=0.02, min_support=30, max_height_m=0.55, mode_fraction=0.3, stands=stands)
    assert est.height_m == pytest.approx(0.25, abs=0.003)
    assert seen[0] == pytest.approx(0.36, abs=0.003)  # the higher mode was asked first


def test_floor_distance_of_points_at_a_height(rng):
    """Points at height h seen by a camera: their horizontal distance from it, back from their
    pixels (an identity with pipeline.common.camera's projection)."""
    from pipeline.vision.heights import floor_distance

    c1, _ = _cameras()
    X = np.column_stack([rng.uniform(0.6, 1.5, 20), rng.uniform(0.2, 1.2, 20), np.full(20, 0.17)])
    d = floor_distance(c1.K, c1.R, c1.t, project_points(c1, X), 0.17, up=1.0)
    np.testing.assert_allclose(d, np.linalg.norm(X[:, :2] - c1.center[:2], axis=1), atol=1e-9)


def test_highest_mode_refuses_too_little_support():
    est = highest_mode(np.array([0.0, 0.0, 0.1, 0.11, 0.1]), bin_m=0.01, min_height_m=0.02, min_support=30, max_height_m=0.5, mode_fraction=0.3)
    assert est.height_m is None and "30 needed" in est.reason


def test_working_camera_keeps_pixel_centres():
    """A camera halved in resolution sees a point where the half-size image has it: the
    pixel-centre convention x' = s (x + 0.5) - 0.5."""
    c1, _ = _cameras()
    K2, size, s = working_camera(c1.K, (640, 480), 320)
    assert size == (320, 240) and s == 0.5
    X = np.array([[1.0, 0.6, 0.0]])
    x = project_points(c1, X)[0]
    half = PinholeCamera(K=K2, R=c1.R, t=c1.t, width=320, height=240)
    np.testing.assert_allclose(project_points(half, X)[0], 0.5 * (x + 0.5) - 0.5, atol=1e-9)


# --------------------------------------------------------------------------- the default world


@pytest.fixture(scope="module")
def default_world(tmp_path_factory):
    """The default world at 640 x 480 (one sample per pixel), through the objects stage and the
    heights stage's entry points. The camera file is the truth's camera (the calibration is
    tested on its own): K, distortion and floor6's pose on the floor."""
    from pipeline import io, layout
    from pipeline.render.floore import build_floore
    from pipeline.render.raycast import SensorModel
    from pipeline.stages.render_scene import RenderConfig
    from tests.conftest import run_stage

    r = RenderConfig()
    scene = build_floore(
        seed=0, width=r.image_width, height=r.image_height, focal_px=r.focal_px, tile_size_m=0.31,
        sensor=SensorModel(vignetting=r.vignetting, noise_sigma=r.noise_sigma, supersample=1),
        n_points=r.n_clicks, click_noise_px=r.click_noise_px, margin_px=r.click_margin_px, dist=r.distortion,
    )  # fmt: skip
    folder = tmp_path_factory.mktemp("heights_world")
    for v in ("floor6", "floor7"):
        io.write_image(folder / f"{v}.jpg", scene.images[v], jpeg_quality=r.jpeg_quality)
    for c in ("floor6_floor7", "floor6_world"):
        io.write_csv(folder / "correspondences" / f"{c}.csv", scene.clicks[c].columns, scene.clicks[c].rows)
    io.write_json(folder / layout.TRUTH_FLOORE, scene.truth)
    io.write_masks(folder / layout.TRUTH_MASKS, {f"{v}/{o}": m for v, ms in scene.masks.items() for o, m in ms.items()})
    out = folder / "out"
    names = ("warp_6_to_7", "warp_7_to_6", "diff", "binary", "worldmap", "topdown", "parallax", "mat")
    files = ("a.jpg", "b.jpg", "c.jpg", "d.jpg", "e.jpg", "f.jpg", "g.png", "sec3_3.mat")
    inputs = {
        "floor6": folder / "floor6.jpg", "floor7": folder / "floor7.jpg",
        "pairs": folder / "correspondences" / "floor6_floor7.csv", "world": folder / "correspondences" / "floor6_world.csv",
        "truth": folder / layout.TRUTH_FLOORE, "masks": folder / layout.TRUTH_MASKS,
    }  # fmt: skip
    outputs = {n: out / f for n, f in zip(names, files)}
    outputs.update(labels=out / "labels.png", floor_pairs=out / "pairs.csv", metrics=out / "objects.json", rrd=out / "objects.rrd")
    run_stage("objects", inputs, outputs, scene_fields={"tile_size_m": 0.31})
    v6 = scene.truth["views"]["floor6"]
    camera = {"K": v6["K"], "dist": v6["dist"], "image_size": [v6["width"], v6["height"]],
              "floor6_pose": {"R": v6["R"], "t_m": v6["t"], "frame": "truth"}}  # fmt: skip
    io.write_json(out / "camera.json", camera)
    # check_ext is floor6's camera position: floor6 itself stands in for it (the pose comes from
    # the truth, so its board is not needed; a moved view is refused below)
    h_inputs = {
        "floor6": inputs["floor6"], "floor7": inputs["floor7"], "ext": inputs["floor6"], "labels": out / "labels.png",
        "pairs": out / "pairs.csv",
        "camera": out / "camera.json", "truth": inputs["truth"], "masks": inputs["masks"],
    }  # fmt: skip
    h_outputs = {"csv": out / "object_heights.csv", "figure": out / "object_heights.png", "metrics": out / "heights.json",
                 "rrd": out / "heights.rrd"}  # fmt: skip
    run_stage("heights", h_inputs, h_outputs)
    return {"folder": folder, "out": out, "inputs": h_inputs, "outputs": h_outputs,
            "metrics": json.loads((out / "heights.json").read_text()), "truth": scene.truth}  # fmt: skip


def test_default_world_every_solid_height_within_two_centimetres(default_world):
    """#18's goal: each object's height within 2 cm of the renderer's, every solid given one."""
    m = default_world["metrics"]
    solids = {o["name"]: o["height_m"] for o in default_world["truth"]["objects"] if o["solid"]}
    got = {e["true_object"]: e for e in m["height_truth"].values() if e["true_object"]}
    assert set(got) == set(solids)
    for name, e in got.items():
        assert e["height_m"] is not None, name
        # the goal is 2 cm; measured at most 0.4 cm, so 1 cm also guards against a regression
        assert abs(e["height_m"] - solids[name]) <= 0.01, (name, e)
    assert m["n_estimated"] == len(solids)
    assert m["check_ext_shift_px"] < 0.5  # the same view


def test_default_world_heights_csv_matches_the_metrics(default_world):
    from pipeline import io

    table = io.read_csv_table(default_world["outputs"]["csv"], ("object", "height_m"))
    rows = default_world["metrics"]["objects"]
    assert table.shape[0] == len(rows)
    np.testing.assert_allclose(table[:, 1], [r["height_m"] for r in rows], atol=1e-4)


def _run_failing(stage: str, inputs: dict, outputs: dict) -> subprocess.CompletedProcess:
    from pipeline.workflow.registry import stages
    from pipeline.workflow.job import make_job

    job = make_job(stages()[stage], "t", inputs, outputs)
    proc = subprocess.run([sys.executable, "-m", "pipeline.workflow.run", job], capture_output=True, text=True,
                          env=dict(os.environ, CI="1"))  # fmt: skip
    assert proc.returncode != 0
    assert not any(p.exists() for p in outputs.values()), "a refused run leaves no output"
    return proc


def _outputs(tmp_path):
    return {k: tmp_path / f"{k}.out" for k in ("csv", "figure", "metrics", "rrd")}


def test_camera_without_floor6_pose_is_refused(default_world, tmp_path):
    from pipeline import io

    cam = io.read_json(default_world["inputs"]["camera"])
    cam["floor6_pose"] = None
    io.write_json(tmp_path / "camera.json", cam)
    proc = _run_failing("heights", {**default_world["inputs"], "camera": tmp_path / "camera.json"}, _outputs(tmp_path))
    assert "camera.json" in proc.stderr and "floor6's camera" in proc.stderr


def test_floor_points_paired_wrongly_are_refused(default_world, tmp_path):
    """Floor pairs whose floor7 points are shuffled cannot be one floor seen by the calibrated
    camera: floor7's pose reprojects them badly, and the stage says so."""
    from pipeline import io

    pairs = io.read_csv_table(default_world["inputs"]["pairs"], ("x1", "y1", "x2", "y2"))
    pairs[:, 2:] = np.roll(pairs[:, 2:], 3, axis=0)
    io.write_csv(tmp_path / "pairs.csv", ("x1", "y1", "x2", "y2"), pairs)
    proc = _run_failing("heights", {**default_world["inputs"], "pairs": tmp_path / "pairs.csv"}, _outputs(tmp_path))
    assert "pairs.csv" in proc.stderr and "max_pose_rms_px" in proc.stderr


def test_mirrored_floor_points_are_refused(default_world, tmp_path):
    """floor7's points mirrored left to right fit exactly a camera under the floor (a planar
    scene's reflection): refused by the side of the floor, not by the residuals."""
    from pipeline import io

    pairs = io.read_csv_table(default_world["inputs"]["pairs"], ("x1", "y1", "x2", "y2"))
    pairs[:, 2] = 640 - pairs[:, 2]
    io.write_csv(tmp_path / "pairs.csv", ("x1", "y1", "x2", "y2"), pairs)
    proc = _run_failing("heights", {**default_world["inputs"], "pairs": tmp_path / "pairs.csv"}, _outputs(tmp_path))
    assert "pairs.csv" in proc.stderr and "other side" in proc.stderr


def test_check_ext_from_another_position_is_refused(default_world, tmp_path):
    """check_ext taken after the camera moved (floor6 zoomed by 2 % and shifted by 6 px, as a
    step along the optical axis would): its board cannot place floor6's camera, and every
    height would be scaled; refused, naming the file and the key."""
    from pipeline import io

    img = io.read_image(default_world["inputs"]["floor6"])
    moved = cv2.warpAffine(img, np.float32([[1.02, 0, -6], [0, 1.02, -5]]), (img.shape[1], img.shape[0]), borderMode=cv2.BORDER_REFLECT)
    io.write_image(tmp_path / "check_ext.jpg", moved)
    proc = _run_failing("heights", {**default_world["inputs"], "ext": tmp_path / "check_ext.jpg"}, _outputs(tmp_path))
    assert "check_ext.jpg" in proc.stderr and "max_position_shift_px" in proc.stderr


def test_floor7_from_floor6s_position_turned_is_refused(default_world, tmp_path):
    """floor7 taken with floor6's camera turned on the spot by 8 degrees (its floor points the
    true camera's projections of floor points): the floor homography moves the view, but the
    camera did not move, and no object stands out; refused, naming the views and the key."""
    from pipeline import io

    truth = default_world["truth"]
    cam6 = PinholeCamera.from_dict(truth["views"]["floor6"])
    cam7 = _turned(cam6, 8.0)
    rng = np.random.default_rng(3)
    X = np.column_stack([rng.uniform(0.7, 1.4, 40), rng.uniform(0.3, 1.4, 40), np.zeros(40)])
    p6, p7 = project_points(cam6, X), project_points(cam7, X)
    inside = np.all((p6 > 5) & (p6 < [635, 475]) & (p7 > 5) & (p7 < [635, 475]), axis=1)
    assert inside.sum() >= 8
    io.write_csv(tmp_path / "pairs.csv", ("x1", "y1", "x2", "y2"), np.hstack([p6, p7])[inside])
    proc = _run_failing("heights", {**default_world["inputs"], "pairs": tmp_path / "pairs.csv"}, _outputs(tmp_path))
    assert "floor6.jpg and" in proc.stderr and "too little parallax" in proc.stderr
    assert "heights.min_parallax_px_per_cm" in proc.stderr
    import re

    assert int(re.search(r"puts its camera (\d+) mm from floor6's", proc.stderr).group(1)) <= 1  # the same centre


@pytest.mark.parametrize("view, sharper", [("floor7", "floor6.jpg"), ("floor6", "floor7.jpg")])
def test_a_blurred_view_is_matched_before_the_sweep(default_world, tmp_path, view, sharper):
    """floor7 (or floor6) blurred by a Gaussian of 3 px (out of focus): the other is blurred to
    match it before the sweep (by about those 3 px; floor7 in its own pixels, times the warp's
    local scale) and every solid's height is within the 2-cm goal of the renderer's. Unmatched,
    floor7 blurred by 3 px left the can without a height."""
    import cv2

    from pipeline import io
    from tests.conftest import run_stage

    img = io.read_image(default_world["inputs"][view])
    io.write_image(tmp_path / f"{view}.jpg", cv2.GaussianBlur(img, (0, 0), 3.0), jpeg_quality=95)
    outputs = {"csv": tmp_path / "h.csv", "figure": tmp_path / "h.png", "metrics": tmp_path / "h.json", "rrd": tmp_path / "h.rrd"}
    run_stage("heights", {**default_world["inputs"], view: tmp_path / f"{view}.jpg"}, outputs)
    m = json.loads(outputs["metrics"].read_text())
    assert m["sharpness"]["sharper_view_blurred"] == sharper and abs(m["sharpness"]["sigma_px"] - 3.0) <= 0.5
    solids = {o["name"]: o["height_m"] for o in default_world["truth"]["objects"] if o["solid"]}
    got = {e["true_object"]: e["height_m"] for e in m["height_truth"].values() if e["true_object"]}
    assert set(got) == set(solids)
    for name, h in got.items():
        assert h is not None and abs(h - solids[name]) <= 0.02, (name, h)


def test_a_floor7_too_blurred_for_the_heights_is_refused(default_world, tmp_path):
    """floor7 blurred by 4.5 px: beyond heights.max_blur_px (3 px), refused, naming the file."""
    import cv2

    from pipeline import io

    img7 = io.read_image(default_world["inputs"]["floor7"])
    io.write_image(tmp_path / "floor7.jpg", cv2.GaussianBlur(img7, (0, 0), 4.5), jpeg_quality=95)
    proc = _run_failing("heights", {**default_world["inputs"], "floor7": tmp_path / "floor7.jpg"}, _outputs(tmp_path))
    assert "floor7.jpg is blurred" in proc.stderr and "heights.max_blur_px 3" in proc.stderr


@pytest.mark.parametrize("sigma", [2.0, 3.0])
def test_a_blurred_floor6_is_still_told_to_be_at_check_exts_position(default_world, tmp_path, sigma):
    """check_ext is floor6 itself (one position); floor6 blurred by ``sigma``: the sharper is
    blurred to match before SIFT, and the two still line up within 0.5 px (they are one view:
    the identity). Unmatched, 2 px of blur put them 1.1 px apart and 3 px found no homography."""
    import cv2

    from pipeline import io
    from pipeline.stages._inputs import same_position

    blurred = tmp_path / "floor6.jpg"
    img6 = io.read_image(default_world["inputs"]["floor6"])
    io.write_image(blurred, cv2.GaussianBlur(img6, (0, 0), sigma), jpeg_quality=95)
    shift = same_position(blurred, io.read_image(blurred), default_world["inputs"]["ext"], 1.5, "heights.max_position_shift_px")
    assert shift is not None and shift < 0.5


def test_images_of_another_size_than_the_calibration_are_refused(default_world, tmp_path):
    from pipeline import io

    cam = io.read_json(default_world["inputs"]["camera"])
    cam["image_size"] = [1280, 960]
    io.write_json(tmp_path / "camera.json", cam)
    proc = _run_failing("heights", {**default_world["inputs"], "camera": tmp_path / "camera.json"}, _outputs(tmp_path))
    assert "floor6.jpg" in proc.stderr and "1280 x 960" in proc.stderr
