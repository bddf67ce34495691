"""Zero clicks end to end (#15): a folder holding only the photographs builds every Floor-E
deliverable with the automatic settings, and the same settings on the rendered default world,
whose stages score themselves against the renderer's truth, meet the goals."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from tests.conftest import snakemake, write_config

AUTO = {
    "correspondences": {"floor2_floor3": "auto", "floor6_floor7": "auto", "floor2_tiles": "auto"},
    "objects": {"world": "board"},
    "mosaic": {"correspondences": "auto"},
}


@pytest.fixture(scope="module")
def builds(tmp_path_factory):
    """The default world (default render settings) built with every automatic setting, and a
    folder of its photographs alone (no correspondences/, no truth/) built the same way."""
    work = tmp_path_factory.mktemp("zero_clicks")
    snakemake(work, configfile=write_config(work / "rendered.yaml", {"scenes": {"room": {"source": "synthetic", "kind": "floore", "seed": 0}}, **AUTO}))
    photos = work / "photos"
    shutil.copytree(work / "results" / "room" / "scene", photos, ignore=shutil.ignore_patterns("truth", "correspondences"))
    folder = tmp_path_factory.mktemp("zero_clicks_folder")
    snakemake(folder, configfile=write_config(folder / "mine.yaml", {"scenes": {"mine": {"source": "folder", "path": str(photos), "kind": "floore"}}, **AUTO}))
    return work / "results" / "room", folder / "results" / "mine", photos


def _metrics(res, stage):
    return json.loads((res / "metrics" / f"{stage}.json").read_text())


def test_the_folder_has_only_photographs_and_builds_every_deliverable(builds):
    rendered, mine, photos = builds
    assert not (photos / "correspondences").exists() and not (photos / "truth").exists()
    assert all(p.suffix == ".jpg" for p in photos.iterdir())
    expected = sorted(p.name for p in (rendered / "deliverables").iterdir())
    assert sorted(p.name for p in (mine / "deliverables").iterdir()) == expected
    assert "object_heights.csv" in expected and "floor2_to_top.jpg" in expected


def test_the_folder_computes_what_the_scored_scene_computes(builds):
    """Same photographs, same settings: the folder's homographies are the rendered scene's, so
    the rendered scene's scores below are the folder's too."""
    rendered, mine, _ = builds
    for stage, key in (("homography", "H"), ("overhead", "H_top_from_img"), ("objects", "H_7_from_6"), ("mosaic", "H_right_to_left")):
        np.testing.assert_allclose(_metrics(mine, stage)[key], _metrics(rendered, stage)[key], rtol=1e-9, atol=1e-9, err_msg=stage)


def test_zero_clicks_meet_the_goals_against_the_truth(builds):
    rendered, _, _ = builds
    c = _metrics(rendered, "correspondences")
    assert c["floor2_floor3"]["source"] == "auto" and _metrics(rendered, "overhead")["tiles"]["source"] == "auto"
    # the 12 clicks give 1.11 px (#15) and a squareness of 0.011 (overhead.json at the clicks)
    assert _metrics(rendered, "homography")["h_transfer_rms_px"] < 1.11
    o = _metrics(rendered, "overhead")
    assert o["tiles_method"] == "auto" and o["tile_squareness_source"] == "truth" and o["tile_squareness_error"] <= 0.011
    ob = _metrics(rendered, "objects")
    assert ob["floor_pairs"]["source"] == "auto" and ob["h_transfer_rms_px"] < 1.0  # under align_tolerance_px
    solids = {n: e for n, e in ob["objects"].items() if e["solid"]}
    assert ob["recall"] == 1.0 and all(e["n_entries"] == 1 for e in solids.values())
    assert ob["flat_object_reported"] is False and ob["false_blobs"] == 0
    assert max(e["contact_world_error_m"] for e in solids.values()) < 0.02  # #18's goal
    assert _metrics(rendered, "mosaic")["h_corner_error_px"] < 20.0  # the sweep's goal
    hb = _metrics(rendered, "hummingbird")
    assert hb["hummingbird_correct"] is True and hb["frames_translation_error_m"] < 0.02
    assert _metrics(rendered, "heights")["height_error_max_cm"] <= 2.0


def test_the_board_frame_agrees_with_the_clicked_frame(builds):
    """#15's goal for objects.world: board: the objects' world positions within 1 cm of the
    clicked frame's on the default world. The board frame (floor6's tile lattice placed by the
    board's corners) is moved into the tile frame by the rendered board's pose (the truth); the
    clicked frame is the homography of the scene's own floor6_world.csv; both map the same
    contact and centroid pixels."""
    from pipeline import io
    from pipeline.common.projective import apply_homography
    from pipeline.stages.objects import world_from_board_truth
    from pipeline.vision.geometry import estimate_homography

    rendered, _, _ = builds
    scene = rendered / "scene"
    ob = _metrics(rendered, "objects")
    assert ob["world_frame"] == "board" and ob["world_fit_method"] == "board + tile lattice"
    clicks = io.read_csv_table(scene / "correspondences" / "floor6_world.csv", ("x", "y", "X", "Y"))
    H_clicks = estimate_homography(clicks[:, :2], clicks[:, 2:], refine=True).H
    T = world_from_board_truth(io.read_json(scene / "truth" / "calibration.json"), io.read_json(scene / "truth" / "floore.json"))
    H_board = np.asarray(io.read_mat(rendered / "deliverables" / "sec3_3.mat")["H"])
    px = np.array([o[k] for o in ob["objects_found"] for k in ("contact_px", "centroid_px")], float)
    gap = np.linalg.norm(apply_homography(T @ H_board, px) - apply_homography(H_clicks, px), axis=1)
    assert gap.max() < 0.01, gap
