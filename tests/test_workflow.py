"""The real Snakefile end to end: deliverables, metrics, recordings, reruns, scenes, errors."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import rerun.chunk as rrc
import scipy.io
import yaml

from pipeline import io
from pipeline.common.projective import apply_homography
from tests.conftest import SMALL_CONFIG, copy_workflow, snakemake, write_config

pytestmark = pytest.mark.workflow

DELIVERABLES = (
    "sec2_3.mat",
    "floor_2_to_3.jpg",
    "floor1_h1.jpg",
    "floor1_h2.jpg",
    "floor1_h3.jpg",
    "floor2_to_top.jpg",
    "sec2_1.pdf",
)
STAGES = ("correspondences", "homography", "warps", "overhead", "theory")


def run_smk(flow: Path, work: Path, *args, configfile=None, check=True):
    """Run the copied workflow's Snakefile in ``work``."""
    return snakemake(work, *args, configfile=configfile, check=check, snakefile=flow / "Snakefile")


def planned_jobs(proc) -> dict[str, int]:
    """Rule -> job count from a dry run's "Job stats" table (empty when nothing is to be done)."""
    text = proc.stdout + proc.stderr
    if "Nothing to be done" in text:
        return {}
    table = text.split("Job stats:")[1].split("total")[0]
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\w+)\s+(\d+)\s*$", table, re.M)}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A copy of the workflow and one complete build of the small config with it."""
    root = tmp_path_factory.mktemp("flow")
    flow = copy_workflow(root / "flow")
    work = root / "work"
    work.mkdir()
    cfg = write_config(work / "config.yaml", SMALL_CONFIG)
    run_smk(flow, work, configfile=cfg)
    return flow, work, cfg


def test_every_deliverable_metric_and_recording_is_built(built):
    _, work, _ = built
    res = work / "results" / "mini"
    for name in DELIVERABLES:
        assert (res / "deliverables" / name).stat().st_size > 0, name
    for stage in STAGES:
        assert (res / "metrics" / f"{stage}.json").is_file()
        assert (res / "recordings" / f"{stage}.rrd").is_file()
    assert (res / "recordings" / "scene.rrd").is_file()
    for stage in STAGES:  # each log ends with the stage's time and peak memory
        last = (work / "logs" / "mini" / f"{stage}.log").read_text().strip().splitlines()[-1]
        peak = re.search(r"done in [0-9.]+ s, peak memory ([0-9]+) MB$", last)
        assert peak and 20 < int(peak.group(1)) < 1000, last


def test_recordings_verify(built):
    _, work, _ = built
    exe = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    for rrd in sorted((work / "results" / "mini" / "recordings").glob("*.rrd")):
        proc = subprocess.run(
            [exe, "rrd", "verify", str(rrd)], capture_output=True, text=True, env=dict(os.environ, CI="1")
        )
        assert proc.returncode == 0, f"{rrd}: {proc.stderr}"


def test_sec2_3_mat_holds_a_homography_that_maps_pts1_to_pts2(built):
    _, work, _ = built
    res = work / "results" / "mini"
    mat = scipy.io.loadmat(res / "deliverables" / "sec2_3.mat")
    pts1, pts2, H = mat["pts1"], mat["pts2"], mat["H"]
    assert pts1.shape == pts2.shape == (12, 2) and H.shape == (3, 3)
    mapped = cv2.perspectiveTransform(pts1.reshape(-1, 1, 2), H).reshape(-1, 2)  # independent of our code
    err = np.linalg.norm(mapped - pts2, axis=1)
    metrics = io.read_json(res / "metrics" / "homography.json")
    assert np.sqrt(np.mean(err**2)) == pytest.approx(metrics["residual_rms_px"], rel=1e-9)
    # clicks are the scene's own CSV rows
    csv = np.loadtxt(res / "scene" / "correspondences" / "floor2_floor3.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(np.hstack([pts1, pts2]), csv)


def test_homography_is_scored_against_the_truth(built):
    _, work, _ = built
    res = work / "results" / "mini"
    m = io.read_json(res / "metrics" / "homography.json")
    truth = io.read_json(res / "scene" / "truth" / "floore.json")
    np.testing.assert_allclose(m["H_true"], truth["homographies"]["floor3_from_floor2"])
    assert m["h_transfer_grid_points"] > 100
    # both least-squares fits of the same clicks; the ML fit should not be clearly worse
    assert m["h_transfer_rms_px"] <= 1.25 * m["cv2_h_transfer_rms_px"]
    o = io.read_json(res / "metrics" / "overhead.json")
    assert o["tile_squareness_source"] == "truth" and o["tile_squareness_tiles"] >= 4
    assert o["tile_squareness_error"] < 0.05  # perspective tiles in floor2 deviate by > 0.1


def test_recording_holds_the_points_and_images(built):
    _, work, _ = built
    res = work / "results" / "mini"
    chunks = list(rrc.RrdReader(res / "recordings" / "homography.rrd").stream())
    by_entity = {c.entity_path: c.to_record_batch() for c in chunks}
    pts = np.array(by_entity["/homography/floor2/image/pts1"].column("Points2D:positions")[0].as_py())
    mat = scipy.io.loadmat(res / "deliverables" / "sec2_3.mat")
    np.testing.assert_allclose(pts, mat["pts1"], atol=1e-4)  # float32 in the recording
    assert "/homography/floor_2_to_3/image" in by_entity
    assert "/world/camera/floor3" in by_entity
    store = rrc.RrdReader(res / "recordings" / "warps.rrd").recordings()[0]
    assert store.application_id == "floore_pipeline" and store.recording_id == "mini"


def test_no_op_rerun_does_nothing(built):
    flow, work, cfg = built
    assert planned_jobs(run_smk(flow, work, "-n", configfile=cfg)) == {}


def test_equivalent_configs_rerun_nothing(built, tmp_path):
    flow, work, _ = built
    same = {
        "render_worksheet": {"supersample": 1, "noise_sigma": 2},
        "render": {"supersample": 1, "image_height": 240, "image_width": 320, "noise_sigma": 1.5},
        "homography": {"refine": True, "grid_step_px": 8},
        "overhead": {"px_per_m": 400},
        "arm": {"L1_cm": 15, "elbow": "plus"},
        "scenes": {
            "sheet": {"kind": "worksheet", "source": "synthetic", "seed": 3},
            "mini": {"seed": 3, "kind": "floore", "source": "synthetic", "tile_size_m": 0.31},
        },
    }
    cfg = write_config(tmp_path / "same.yaml", same)
    assert planned_jobs(run_smk(flow, work, "-n", configfile=cfg)) == {}


@pytest.mark.parametrize(
    "patch, expected",
    [
        ({"warps": {"h1": [[1, 0, 0], [0, 3, 0], [0, 0, 1]]}}, {"warps"}),
        ({"overhead": {"px_per_m": 300}}, {"overhead"}),
        ({"homography": {"refine": False}}, {"homography", "theory"}),
        (
            {"correspondences": {"collinearity_tol": 0.002}},
            {"correspondences", "homography", "overhead", "objects", "hummingbird", "mosaic", "theory", "heights"},
        ),
        (
            {"render": {"noise_sigma": 2.0}},
            {
                "render_floore",
                "render_checks",
                "correspondences",
                "homography",
                "warps",
                "overhead",
                "objects",
                "calibration",
                "hummingbird",
                "render_panorama",
                "mosaic",
                "theory",
                "heights",
            },
        ),
        ({"objects": {"threshold": 35.0}}, {"objects", "hummingbird", "theory", "heights"}),
        ({"calibration": {"winx": 4}}, {"calibration", "hummingbird", "heights"}),
        ({"heights": {"bin_m": 0.02}}, {"heights"}),
        ({"mosaic": {"blending": "multiband"}}, {"mosaic"}),
        ({"arm": {"elbow": "minus"}}, {"worksheet", "control"}),
        ({"control": {"design_settling_time_s": 0.4}}, {"control"}),
        ({"render_worksheet": {"noise_sigma": 3.0}}, {"render_worksheet", "worksheet", "control"}),
    ],
    ids=[
        "warps.h1",
        "overhead.px_per_m",
        "homography.refine",
        "correspondences",
        "render",
        "objects",
        "calibration",
        "heights",
        "mosaic",
        "arm",
        "control",
        "render_worksheet",
    ],
)
def test_one_value_change_reruns_exactly_its_stages(built, tmp_path, patch, expected):
    flow, work, _ = built
    data = yaml.safe_load(yaml.safe_dump(SMALL_CONFIG))
    for key, value in patch.items():
        data.setdefault(key, {}).update(value)
    cfg = write_config(tmp_path / "changed.yaml", data)
    jobs = planned_jobs(run_smk(flow, work, "-n", configfile=cfg))
    # the summary table gathers every metric, so it follows any stage that reran
    assert set(jobs) - {"all", "metrics_table"} == expected
    assert "metrics_table" in jobs


def _imported_modules(flow: Path, module: str) -> set[str]:
    """Files of ``pipeline`` that ``module`` imports, at any depth, by the standard library's
    ``modulefinder`` (an independent reading of the imports from the compiled code)."""
    import modulefinder

    finder = modulefinder.ModuleFinder(path=[str(flow)])
    finder.run_script(str(flow / (module.replace(".", "/") + ".py")))
    found = {
        Path(m.__file__).resolve().relative_to(flow.resolve()).as_posix()
        for name, m in finder.modules.items()
        if m.__file__ and (name == "pipeline" or name.startswith("pipeline.") or name == "__main__")
    }
    # importing the module by its dotted name also runs its own packages' __init__.py
    parts = module.split(".")
    return found | {"/".join(parts[:k]) + "/__init__.py" for k in range(1, len(parts))}


def test_editing_any_module_reruns_exactly_the_jobs_that_import_it(built):
    """Every module of ``pipeline/`` edited in turn: ``snakemake -n`` plans exactly the jobs whose
    stage (with the entry point) imports that module, and the jobs downstream of them (Snakemake's
    own ``--forcerun`` of those rules gives that set)."""
    from pipeline.workflow.registry import stages

    flow, work, cfg = built
    runner = _imported_modules(flow, "pipeline.workflow.run")
    closures = {s.name: runner | _imported_modules(flow, s.module) for s in stages().values()}
    expected_by_rules: dict[tuple, dict] = {}
    failures = []
    for path in sorted((flow / "pipeline").rglob("*.py")):
        rel = path.relative_to(flow).as_posix()
        direct = tuple(sorted(n for n, files in closures.items() if rel in files))
        if direct not in expected_by_rules:
            forced = run_smk(flow, work, "-n", "--forcerun", *direct, configfile=cfg) if direct else None
            expected_by_rules[direct] = planned_jobs(forced) if forced else {}
        original, before = path.read_bytes(), path.stat()
        try:
            path.write_bytes(original + b"\n# an edit\n")
            jobs = planned_jobs(run_smk(flow, work, "-n", configfile=cfg))
        finally:
            path.write_bytes(original)
            os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns))
        if jobs != expected_by_rules[direct]:
            failures.append(f"{rel}: planned {jobs}, expected {expected_by_rules[direct]} (imported by {direct})")
    assert not failures, "\n".join(failures)
    # the layers show in the closures: the renderer never runs an estimator's code
    assert not any(f.startswith(("pipeline/vision/", "pipeline/arm/")) for f in closures["render_floore"])
    assert "pipeline/common/tiles.py" in closures["render_floore"] and "pipeline/common/tiles.py" in closures["overhead"]


def test_a_moved_project_has_nothing_to_be_done(built, tmp_path):
    """The built folders copied elsewhere with their modification times (``cp -a``)."""
    flow, work, cfg = built
    moved = tmp_path / "elsewhere"
    moved.mkdir()
    for d in (flow, work):
        subprocess.run(["cp", "-a", str(d), str(moved / d.name)], check=True)
    proc = run_smk(moved / flow.name, moved / work.name, "-n", configfile=moved / work.name / cfg.name)
    assert planned_jobs(proc) == {}, proc.stdout[-3000:]


def test_configfile_builds_exactly_its_scenes(built, tmp_path):
    flow, _, _ = built
    cfg = write_config(tmp_path / "other.yaml", {"scenes": {"other": {"source": "synthetic", "seed": 9}}})
    proc = run_smk(flow, tmp_path, "-n", configfile=cfg)
    text = proc.stdout + proc.stderr
    assert "results/other/" in text and "results/floore/" not in text


def test_bad_config_stops_before_any_job(built, tmp_path):
    flow, _, _ = built
    cfg = write_config(
        tmp_path / "bad.yaml", {"scenes": {"x": {"source": "synthetic"}}, "homography": {"refine": "perhaps"}}
    )
    proc = run_smk(flow, tmp_path, configfile=cfg, check=False)
    assert proc.returncode != 0
    text = proc.stdout + proc.stderr
    assert "homography.refine" in text and "perhaps" in text and "bad.yaml" in text
    assert not (tmp_path / "results").exists()


def test_folder_scene_builds_without_truth(built, tmp_path):
    """A user's own folder: the rendered scene copied without its truth."""
    _, work, _ = built
    flow = built[0]
    folder = tmp_path / "my_floor"
    shutil.copytree(work / "results" / "mini" / "scene", folder, ignore=shutil.ignore_patterns("truth"))
    cfg = write_config(
        tmp_path / "mine.yaml",
        {"scenes": {"mine": {"source": "folder", "path": str(folder)}}, "render": SMALL_CONFIG["render"]},
    )
    run_smk(flow, tmp_path, configfile=cfg)
    res = tmp_path / "results" / "mine"
    for name in DELIVERABLES:
        assert (res / "deliverables" / name).is_file()
    m = io.read_json(res / "metrics" / "homography.json")
    assert "h_transfer_rms_px" not in m and "H_true" not in m
    # same clicks, same images: the same homography as the synthetic scene's
    np.testing.assert_allclose(m["H"], io.read_json(work / "results" / "mini" / "metrics" / "homography.json")["H"])
    o = io.read_json(res / "metrics" / "overhead.json")
    assert o["tile_squareness_source"] == "clicked" and "top_view_corner_error_m" not in o
    t = io.read_json(res / "metrics" / "theory.json")
    assert t["has_truth"] is False and "views" not in t and t["parallax_figure"] is True
    assert not (res / "scene").exists()


def test_the_world_frame_from_the_board_needs_no_clicked_world_points(built, tmp_path):
    """objects.world: board on a folder scene without floor6_world.csv: the §3.3 fit is from the
    24 corners of check_ext's board, its world points the board's own (square_mm apart), and
    the objects' contact points, moved into the tile frame by the rendered board's pose
    (provenance: the renderer's truth), agree with the clicked frame's: within 3 cm up to 0.8 m
    from the board's centre."""
    from pipeline.common.board import board_points
    from pipeline.stages.objects import world_from_board_truth

    flow, work, _ = built
    scene = work / "results" / "mini" / "scene"
    folder = tmp_path / "no_world_clicks"
    shutil.copytree(scene, folder, ignore=shutil.ignore_patterns("truth", "floor6_world.csv"))
    cfg = write_config(
        tmp_path / "board.yaml",
        {"scenes": {"mine": {"source": "folder", "path": str(folder)}}, "objects": {"world": "board"}},
    )
    run_smk(flow, tmp_path, "results/mine/metrics/objects.json", configfile=cfg)
    m = io.read_json(tmp_path / "results" / "mine" / "metrics" / "objects.json")
    assert m["world_frame"] == "board"
    mat = scipy.io.loadmat(tmp_path / "results" / "mine" / "deliverables" / "sec3_3.mat")
    np.testing.assert_allclose(mat["worldpts"], board_points((4, 6), 0.030)[:, :2])
    clicked = io.read_json(work / "results" / "mini" / "metrics" / "objects.json")["objects_found"]
    assert len(m["objects_found"]) == len(clicked) > 0  # the same images: the same objects
    T = world_from_board_truth(io.read_json(scene / "truth" / "calibration.json"), io.read_json(scene / "truth" / "floore.json"))
    in_board = np.array([o["contact_world_m"] for o in m["objects_found"]])
    gap = np.linalg.norm(apply_homography(T, in_board) - np.array([o["contact_world_m"] for o in clicked]), axis=1)
    # a board 30 px wide extrapolated across the floor: near it the frames agree to 3 cm; at
    # 320 x 240 the farthest objects (0.9 m sideways) drift by up to 15 cm (at 640 x 480: 3 cm)
    near = np.linalg.norm(in_board - [0.045, 0.075], axis=1) < 0.8
    assert near.any() and gap[near].max() < 0.03 and gap.max() < 0.15, (gap, near)


def _board_world_scene(built, tmp_path, calibration=None, move_check_ext=False, turn=False, tile_size_m=0.31):
    """The mini scene as a folder scene with objects.world: board, its objects stage run."""
    flow, work, _ = built
    folder = tmp_path / "board_world"
    shutil.copytree(work / "results" / "mini" / "scene", folder, ignore=shutil.ignore_patterns("truth", "floor6_world.csv"))
    if turn:  # every view turned a quarter clockwise (a phone's photograph without its EXIF tag), the clicks with them
        rows = io.read_image(folder / "floor6.jpg").shape[0]
        for name in ("floor6.jpg", "floor7.jpg", "check_ext.jpg"):
            io.write_image(folder / name, np.ascontiguousarray(np.rot90(io.read_image(folder / name), -1)))
        csv = folder / "correspondences" / "floor6_floor7.csv"
        xy = io.read_csv_table(csv, ("x1", "y1", "x2", "y2"))
        turned = np.column_stack([rows - 1 - xy[:, 1], xy[:, 0], rows - 1 - xy[:, 3], xy[:, 2]])  # (x, y) -> (rows - 1 - y, x)
        io.write_csv(csv, ("x1", "y1", "x2", "y2"), turned.tolist())
    if move_check_ext:  # the camera stepped forward and sideways before check_ext (2 %, 3 px)
        img = io.read_image(folder / "check_ext.jpg")
        moved = cv2.warpAffine(img, np.float32([[1.02, 0, -3], [0, 1.02, -2.5]]), (img.shape[1], img.shape[0]), borderMode=cv2.BORDER_REFLECT)
        io.write_image(folder / "check_ext.jpg", moved)
    scene = {"source": "folder", "path": str(folder)} | ({} if tile_size_m is None else {"tile_size_m": tile_size_m})
    cfg = {"scenes": {"mine": scene}, "objects": {"world": "board"}}
    if calibration:
        cfg["calibration"] = calibration
    proc = run_smk(flow, tmp_path, "results/mine/metrics/objects.json", configfile=write_config(tmp_path / "board.yaml", cfg), check=False)
    return proc, tmp_path / "results" / "mine"


def test_a_board_whose_squares_disagree_with_the_tiles_is_refused(built, tmp_path):
    """objects.world: board with calibration.square_mm 25 for the rendered board's 30 mm: every
    position would shrink by a sixth. The tiles, measured by the board, are 0.31 x 25 / 30 m
    against the scene's 0.31 (the renderer's): refused, naming both sizes and the tolerance."""
    proc, res = _board_world_scene(built, tmp_path, calibration={"square_mm": 25.0})
    assert proc.returncode != 0
    line = next(ln for ln in proc.stderr.splitlines() if ln.startswith("ERROR objects:"))
    for fragment in ("check_ext.jpg", "calibration.square_mm", "tile_size_m is 0.31 m", "objects.tile_scale_tol"):
        assert fragment in line, (fragment, line)
    measured = float(re.search(r"tiles are ([0-9.]+) m", line).group(1))
    assert abs(measured - 0.31 * 25 / 30) < 0.31 * 25 / 30 * 0.03
    assert not (res / "deliverables" / "sec3_3.mat").exists() and not (res / "metrics" / "objects.json").exists()
    # a folder scene that gives no tile_size_m has nothing to check the board against (the
    # default 0.31 m says nothing of the user's floor): built, and the log says so
    other = tmp_path / "no_tile_size"
    other.mkdir()
    proc, res = _board_world_scene(built, other, calibration={"square_mm": 25.0}, tile_size_m=None)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "gives no tile_size_m to check" in (other / "logs" / "mine" / "objects.log").read_text()


def test_a_check_ext_from_another_position_is_refused_as_the_board_frame(built, tmp_path):
    """objects.world: board needs check_ext from floor6's camera position: taken after the
    camera moved, its board lies where floor6 does not see the floor, and every position
    would be off; refused (as the heights refuse it), naming the file and the key."""
    proc, res = _board_world_scene(built, tmp_path, move_check_ext=True)
    assert proc.returncode != 0
    line = next(ln for ln in proc.stderr.splitlines() if ln.startswith("ERROR objects:"))
    assert "check_ext.jpg" in line and "objects.max_position_shift_px" in line, line
    assert not (res / "deliverables" / "sec3_3.mat").exists()


def test_views_turned_a_quarter_are_refused_by_the_floors_horizon(built, tmp_path):
    """Every view turned 90 degrees clockwise: the objects' lowest image rows are then their
    left sides, not where they meet the floor. The floor's horizon shows the turn (-90
    degrees: the floor nearest the camera at the image's left), and the stage refuses,
    naming floor6 and the key; upright, the same scene reads within 5 degrees of 0 (the log)."""
    proc, res = _board_world_scene(built, tmp_path, turn=True)
    assert proc.returncode != 0
    line = next(ln for ln in proc.stderr.splitlines() if ln.startswith("ERROR objects:"))
    assert "floor6.jpg" in line and "objects.max_roll_deg" in line and "at the image's left" in line, line
    # the horizon from the board's corners alone, 30 px wide at 320 x 240: within 15 degrees
    assert abs(float(re.search(r"turned (-?[0-9]+) degrees", line).group(1)) + 90.0) < 15.0, line
    assert not (res / "deliverables" / "sec3_3.mat").exists()
    log = (built[1] / "logs" / "mini" / "objects.log").read_text()
    roll = float(re.search(r"floor6\.jpg is turned (-?[0-9.]+) degrees from upright", log).group(1))
    assert abs(roll) < 5.0


def test_folder_scene_missing_files_are_listed(built, tmp_path):
    flow = built[0]
    folder = tmp_path / "empty_scene"
    folder.mkdir()
    cfg = write_config(tmp_path / "c.yaml", {"scenes": {"e": {"source": "folder", "path": str(folder)}}})
    proc = run_smk(flow, tmp_path, configfile=cfg, check=False)
    assert proc.returncode != 0
    text = proc.stdout + proc.stderr
    # every missing file of the scene at once, named within the scene folder
    assert re.search(r"scene 'e': \d+ file\(s\) missing from [^\n]*empty_scene", text)
    for name in ("floor1.jpg", "floor7.jpg", "correspondences/floor6_world.csv", "check_ext.jpg", "left.jpg"):
        assert f"  {name}" in text, name
    # a clicked file whose folder is missing too still says which setting replaces it
    assert re.search(r"correspondences/floor2_floor3\.csv \(its folder [^\n]* does not exist; or set correspondences\.floor2_floor3: auto\)", text)
    assert "to build only some of its stages, name them: scenes.e.stages: [warps, homography, ...]" in text


def test_a_folder_of_some_photographs_builds_the_stages_it_names(built, tmp_path):
    """floor2, floor3 and their clicks alone, with ``stages: [homography]``: the homography's
    deliverables, the same H as the full scene's from the same files, and nothing else."""
    flow, work, _ = built
    folder = tmp_path / "part"
    (folder / "correspondences").mkdir(parents=True)
    scene = work / "results" / "mini" / "scene"
    for name in ("floor2.jpg", "floor3.jpg", "correspondences/floor2_floor3.csv"):
        shutil.copy(scene / name, folder / name)
    cfg = write_config(tmp_path / "c.yaml", {"scenes": {"part": {"source": "folder", "path": str(folder), "stages": ["homography"]}}})
    run_smk(flow, tmp_path, configfile=cfg)
    res = tmp_path / "results" / "part"
    assert sorted(p.name for p in (res / "deliverables").iterdir()) == ["floor_2_to_3.jpg", "sec2_3.mat"]
    assert sorted(p.name for p in (res / "recordings").glob("*.rrd")) == ["correspondences.rrd", "homography.rrd"]
    full = scipy.io.loadmat(work / "results" / "mini" / "deliverables" / "sec2_3.mat")["H"]
    assert np.allclose(scipy.io.loadmat(res / "deliverables" / "sec2_3.mat")["H"], full, rtol=0, atol=1e-9)

    # clicks that are now refused: what the homography built from the earlier ones goes too
    csv = folder / "correspondences" / "floor2_floor3.csv"
    csv.write_text("\n".join(csv.read_text().splitlines()[:4]) + "\n")  # header + 3 rows
    proc = run_smk(flow, tmp_path, configfile=cfg, check=False)
    assert proc.returncode != 0 and "at least 4" in proc.stderr
    assert not (res / "work" / "correspondences.json").exists()  # the failed stage's own
    for later in ("deliverables/sec2_3.mat", "deliverables/floor_2_to_3.jpg", "metrics/homography.json", "metrics/summary.tsv"):
        assert not (res / later).exists(), later
    assert re.search(r"removed 5 output\(s\) that later stages had built from the failed job's earlier outputs .*sec2_3\.mat", proc.stderr)


def test_bad_correspondences_fail_the_stage_with_one_line_and_no_outputs(built, tmp_path):
    _, work, _ = built
    flow = built[0]
    folder = tmp_path / "scene"
    shutil.copytree(work / "results" / "mini" / "scene", folder, ignore=shutil.ignore_patterns("truth"))
    csv = folder / "correspondences" / "floor2_floor3.csv"
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join(lines[:4]) + "\n")  # header + 3 rows
    cfg = write_config(tmp_path / "c.yaml", {"scenes": {"bad": {"source": "folder", "path": str(folder)}}})
    proc = run_smk(flow, tmp_path, configfile=cfg, check=False)
    assert proc.returncode != 0
    log = (tmp_path / "logs" / "bad" / "correspondences.log").read_text().strip().splitlines()
    assert log[-1].startswith("ERROR correspondences:") and "floor2_floor3.csv" in log[-1] and "at least 4" in log[-1]
    assert not (tmp_path / "results" / "bad" / "work" / "correspondences.json").exists()
    assert not (tmp_path / "results" / "bad" / "deliverables" / "sec2_3.mat").exists()


def test_worksheet_targets_within_goal_of_the_truth(built):
    _, work, _ = built
    res = work / "results" / "sheet"
    m = io.read_json(res / "metrics" / "worksheet.json")
    for name in ("red_rectangle", "green_rectangle", "red_circle"):
        t = m["targets"][name]
        assert t["status"] == "ok"
        assert t["world_error_cm"] < 0.05  # the goal; the seed's own were 0.14 to 0.25 cm off
    for name in (
        "sheet_homography.txt",
        "shapes.csv",
        "joint_angles.csv",
        "paper_comparison.md",
        "arm_red_rectangle.png",
        "arm_green_rectangle.png",
        "arm_red_circle.png",
    ):
        assert (res / "deliverables" / name).stat().st_size > 0
    H = np.loadtxt(res / "deliverables" / "sheet_homography.txt")
    np.testing.assert_allclose(H, m["H_sheet_from_px"], rtol=1e-8)


def test_worksheet_angles_table_agrees_with_forward_kinematics(built):
    _, work, _ = built
    import csv

    with open(work / "results" / "sheet" / "deliverables" / "joint_angles.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["target"] for r in rows] == ["red_rectangle", "green_rectangle", "red_circle"]
    for r in rows:
        q1, q2 = np.radians(float(r["theta1_deg"])), np.radians(float(r["theta2_deg"]))
        x = 15 * np.cos(q1) + 15 * np.cos(q1 + q2)
        y = 15 * np.sin(q1) + 15 * np.sin(q1 + q2)
        assert (x, y) == pytest.approx((float(r["x_cm"]), float(r["y_cm"])), abs=1e-3)


def test_unreachable_targets_are_refused_without_angles(built, tmp_path):
    flow, work, _ = built
    data = {
        "scenes": {"sheet": SMALL_CONFIG["scenes"]["sheet"]},
        "render_worksheet": {"supersample": 1},
        "arm": {"L1_cm": 6.0, "L2_cm": 5.0},
        "control": {"seed_target_cm": [5.0, 5.0]},  # the seed's (10, 20) is out of this arm's reach
    }
    shutil.copytree(work / "results" / "sheet" / "scene", tmp_path / "results" / "sheet" / "scene")
    cfg = write_config(tmp_path / "short_arm.yaml", data)
    run_smk(flow, tmp_path, configfile=cfg)
    import csv

    with open(tmp_path / "results" / "sheet" / "deliverables" / "joint_angles.csv") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        assert r["status"] == "refused" and "outside the reachable annulus 1 <= r <= 11" in r["reason"]
        assert r["theta1_deg"] == "" and r["theta2_deg"] == ""
    m = io.read_json(tmp_path / "results" / "sheet" / "metrics" / "worksheet.json")
    assert all("q_deg" not in t for t in m["targets"].values())


def test_a_colour_with_no_blobs_fails_the_stage_naming_the_key(built, tmp_path):
    flow, work, _ = built
    shutil.copytree(work / "results" / "sheet" / "scene", tmp_path / "results" / "sheet" / "scene")
    data = {
        "scenes": {"sheet": SMALL_CONFIG["scenes"]["sheet"]},
        "render_worksheet": {"supersample": 1},
        "worksheet": {"thresholds": {"blue": 0.99}},
    }
    cfg = write_config(tmp_path / "c.yaml", data)
    proc = run_smk(flow, tmp_path, configfile=cfg, check=False)
    assert proc.returncode != 0
    last = (tmp_path / "logs" / "sheet" / "worksheet.log").read_text().strip().splitlines()[-1]
    assert (
        last.startswith("ERROR worksheet:") and "found 0 blue circles" in last and "worksheet.thresholds.blue" in last
    )
    assert not (tmp_path / "results" / "sheet" / "deliverables" / "joint_angles.csv").exists()


def test_control_scenarios_meet_the_goals_and_reproduce_the_seed(built):
    _, work, _ = built
    res = work / "results" / "sheet"
    m = io.read_json(res / "metrics" / "control.json")
    names = ["seed_untuned", "seed_designed", "target_red_rectangle", "target_green_rectangle", "target_red_circle"]
    assert sorted(m["scenarios"]) == sorted(names)
    for n in names:
        assert (res / "deliverables" / f"control_{n}.png").stat().st_size > 0
    designed = m["scenarios"]["seed_designed"]
    for axis in ("x", "y"):
        a = designed[axis]
        assert a["settling_time_s"] is not None and a["settling_time_s"] <= 1.0  # the goal for the designed gains
        assert a["overshoot_pct"] <= 2.0
        assert a["steady_state_error_cm"] <= 0.01
    untuned = m["scenarios"]["seed_untuned"]
    assert untuned["gains"] == {"Kp": [80.0, 80.0], "Kd": [5.0, 5.0]}
    # the seed reports overshoot, oscillation and not reaching the target before tuning
    assert max(untuned["x"]["overshoot_pct"], untuned["y"]["overshoot_pct"]) > 10
    assert untuned["x"]["settling_time_s"] is None or untuned["y"]["settling_time_s"] is None
    chunks = list(rrc.RrdReader(res / "recordings" / "control.rrd").stream())
    timelines = {tl for c in chunks for tl in c.timeline_names}
    assert "sim_time" in timelines
    assert any(c.entity_path == "/control/seed_designed/arm" for c in chunks)


def test_sec3_3_mat_holds_the_world_homography_and_stats(built):
    _, work, _ = built
    res = work / "results" / "mini"
    mat = scipy.io.loadmat(res / "deliverables" / "sec3_3.mat")
    m = io.read_json(res / "metrics" / "objects.json")
    imgpts, worldpts, H, stats = mat["imgpts"], mat["worldpts"], mat["H"], mat["stats"]
    assert imgpts.shape == worldpts.shape and imgpts.shape[1] == 2 and H.shape == (3, 3)
    assert stats.shape == (4, m["n_objects"])
    mapped = cv2.perspectiveTransform(imgpts.reshape(-1, 1, 2), H).reshape(-1, 2)
    err = np.linalg.norm(mapped - worldpts, axis=1)
    assert np.sqrt(np.mean(err**2)) == pytest.approx(m["world_fit_residual_rms_m"], rel=1e-9)
    centroids_world = cv2.perspectiveTransform(stats[:2].T.reshape(-1, 1, 2), H).reshape(-1, 2)
    np.testing.assert_allclose(centroids_world, stats[2:].T, atol=1e-9)
    assert m["flat_object_reported"] is False and m["false_blobs"] == 0


def test_sec2_1_checks_the_construction_on_the_true_cameras(built):
    """sec2_1.pdf's numbers: K2 (R + t n^T / d) K1^-1 from the true cameras equals the truth's
    plane homographies to machine precision, the opposite sign does not, and the homography
    stage's fitted H lies within three times the error its own residuals predict."""
    _, work, _ = built
    res = work / "results" / "mini"
    assert (res / "deliverables" / "sec2_1.pdf").read_bytes().startswith(b"%PDF")
    t = io.read_json(res / "metrics" / "theory.json")
    assert t["has_truth"] is True and set(t["views"]) == {"floor3_from_floor2", "floor7_from_floor6"}
    for name, c in t["views"].items():
        assert c["exact"] and c["transfer_rms_px"] < 1e-9, name
        assert c["opposite_sign_transfer_rms_px"] > 10.0, name
    fit = t["fitted"]["floor3_from_floor2"]
    h = io.read_json(res / "metrics" / "homography.json")
    assert fit["residual_rms_px"] == pytest.approx(h["residual_rms_px"], rel=1e-9)
    assert fit["agrees"] is True, fit


def test_views_of_different_sizes_are_refused(built, tmp_path):
    flow, work, _ = built
    folder = tmp_path / "scene"
    shutil.copytree(work / "results" / "mini" / "scene", folder, ignore=shutil.ignore_patterns("truth"))
    img = io.read_image(folder / "floor7.jpg")
    io.write_image(folder / "floor7.jpg", img[:-10])
    cfg = write_config(tmp_path / "c.yaml", {"scenes": {"odd": {"source": "folder", "path": str(folder)}}})
    proc = run_smk(flow, tmp_path, configfile=cfg, check=False, *["--keep-going"])
    assert proc.returncode != 0
    last = (tmp_path / "logs" / "odd" / "objects.log").read_text().strip().splitlines()[-1]
    assert last.startswith("ERROR objects:") and "floor7.jpg" in last and "differs" in last
    assert not (tmp_path / "results" / "odd" / "deliverables" / "sec3_3.mat").exists()
    # the other stages of the scene still built their deliverables
    assert (tmp_path / "results" / "odd" / "deliverables" / "sec2_3.mat").exists()


def test_calibration_deliverables_and_the_hummingbird(built):
    _, work, _ = built
    res = work / "results" / "mini"
    m = io.read_json(res / "metrics" / "calibration.json")
    k = scipy.io.loadmat(res / "deliverables" / "sec4_1.mat")["k"]
    np.testing.assert_allclose(k, m["k"])
    ext = scipy.io.loadmat(res / "deliverables" / "sec4_2.mat")
    R, t, M = ext["R"], ext["t"], ext["M"]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)  # a rotation
    np.testing.assert_allclose(M, k @ np.hstack([R, t]), rtol=1e-9)
    assert m["origin_check_passed"] is True
    pt = scipy.io.loadmat(res / "deliverables" / "sec4_3.mat")["pt"].ravel()
    # independent: OpenCV's projection of the hummingbird with the saved R, t, k and distortion
    rvec, _ = cv2.Rodrigues(R)
    ref, _ = cv2.projectPoints(
        np.asarray(m["hummingbird_mm"], float).reshape(1, 1, 3), rvec, t, k, np.asarray(m["distortion"])
    )
    np.testing.assert_allclose(pt, ref.ravel(), atol=1e-6)
    assert m["fx_rel_error"] < 0.02  # a 320 x 240 render with one sample per pixel; the goals hold at the default size
    # §4.3's answer, from the objects stage's blobs of floor6 (the hummingbird stage)
    hb = io.read_json(res / "metrics" / "hummingbird.json")
    assert hb["hummingbird_px"] == m["hummingbird_px"]
    assert hb["hummingbird_correct"] is True and hb["hummingbird_object"] == hb["hummingbird_true_object"]
    assert hb["floor_frames_disagreement_rms_m"] < 0.02


def test_board_never_found_and_too_few_views(built, tmp_path):
    flow, work, _ = built
    folder = tmp_path / "scene"
    shutil.copytree(work / "results" / "mini" / "scene", folder, ignore=shutil.ignore_patterns("truth"))
    blank = np.full((240, 320, 3), 128, np.uint8)
    for k in range(1, 7):  # six of the eight views show no board
        io.write_image(folder / f"check{k}.jpg", blank)
    cfg = write_config(tmp_path / "c.yaml", {"scenes": {"few": {"source": "folder", "path": str(folder)}}})
    proc = run_smk(flow, tmp_path, "--keep-going", configfile=cfg, check=False)
    assert proc.returncode != 0
    log = (tmp_path / "logs" / "few" / "calibration.log").read_text()
    assert "check1.jpg: board not found; view skipped" in log
    last = log.strip().splitlines()[-1]
    assert last.startswith("ERROR calibration:") and "2 usable view(s) of 8" in last and "min_views = 3" in last
    assert not (tmp_path / "results" / "few" / "deliverables" / "sec4_1.mat").exists()


def test_mosaic_metrics_against_the_truth(built):
    _, work, _ = built
    m = io.read_json(work / "results" / "mini" / "metrics" / "mosaic.json")
    truth = io.read_json(work / "results" / "mini" / "scene" / "truth" / "panorama.json")
    assert m["n_inliers"] == m["n_matches"] == 12  # the simulated clicks
    assert m["h_corner_error_px"] < 20  # 12 clicks of 0.5 px noise, extrapolated to the far corners
    # gain compensation estimates the exposure ratio the renderer used
    np.testing.assert_allclose(m["gain"], truth["exposure"]["left"] / truth["exposure"]["right"], rtol=0.1)
    assert set(m["seam_visibility"]) == {"none", "feather", "multiband"}
    assert m["seam_visibility"]["feather"] < m["seam_visibility"]["none"]
    pano = io.read_image(work / "results" / "mini" / "deliverables" / "pittsburgh_panorama.jpg")
    assert (pano.shape[1], pano.shape[0]) == (m["canvas"]["width"], m["canvas"]["height"])


def test_rotation_model_through_the_stage(built, tmp_path):
    """`mosaic.model: rotation` on the rendered pair as a user's panorama folder (clicks, no
    truth): the stage reports the model, and its H is within the clicks' reach of the truth's."""
    _, work, _ = built
    flow = built[0]
    scene = work / "results" / "mini" / "scene"
    folder = tmp_path / "pano"
    (folder / "correspondences").mkdir(parents=True)
    for name in ("left.jpg", "right.jpg", "correspondences/left_right.csv"):
        shutil.copy2(scene / name, folder / name)
    cfg = write_config(
        tmp_path / "c.yaml",
        {
            "scenes": {"pano": {"source": "folder", "kind": "panorama", "path": str(folder)}},
            "mosaic": {"model": "rotation"},
        },
    )
    run_smk(flow, tmp_path, configfile=cfg)
    m = io.read_json(tmp_path / "results" / "pano" / "metrics" / "mosaic.json")
    assert m["model"] == "rotation" and "h_corner_error_px" not in m
    H, H_true = (
        np.asarray(m["H_right_to_left"]),
        np.asarray(io.read_json(scene / "truth" / "panorama.json")["H_left_from_right"]),
    )
    corners = np.array([[0, 0], [319, 0], [319, 239], [0, 239]], float)
    assert np.mean(np.linalg.norm(apply_homography(H, corners) - apply_homography(H_true, corners), axis=1)) < 20


@pytest.mark.parametrize("pair", [("wall1.png", "wall2.png"), ("leuven1.png", "leuven2.png")], ids=["wall", "leuven"])
def test_real_pairs_as_a_users_panorama_scene(built, tmp_path, pair):
    """A user's own pair, no clicks: a folder scene of kind panorama with automatic matches."""
    from tests.conftest import shared_data

    folder = shared_data("oxford_affine")
    flow = built[0]
    cfg = write_config(
        tmp_path / "c.yaml",
        {
            "scenes": {"pair": {"source": "folder", "kind": "panorama", "path": str(folder)}},
            "mosaic": {"left": pair[0], "right": pair[1], "correspondences": "auto", "blending": "multiband"},
        },
    )
    run_smk(flow, tmp_path, configfile=cfg)
    res = tmp_path / "results" / "pair"
    m = io.read_json(res / "metrics" / "mosaic.json")
    assert m["n_inliers"] >= 12 and "h_corner_error_px" not in m and "psnr_vs_truth_db" not in m
    pano = io.read_image(res / "deliverables" / "pittsburgh_panorama.jpg")
    left = io.read_image(folder / pair[0])
    assert pano.shape[0] >= left.shape[0] and pano.shape[1] >= left.shape[1]


def test_report_holds_every_deliverable_and_the_metric_tables(built, tmp_path):
    flow, work, cfg = built
    out = tmp_path / "report.html"
    run_smk(flow, work, "--report", str(out), configfile=cfg)
    html = out.read_text(errors="replace")
    for name in (
        "floor1_h1.jpg",
        "floor_2_to_3.jpg",
        "floor2_to_top.jpg",
        "pittsburgh_panorama.jpg",
        "diffImage.jpg",
        "worldmap.jpg",
        "topdown_map.jpg",
        "sec2_1.pdf",
        "arm_red_rectangle.png",
        "control_seed_designed.png",
        "summary.tsv",
    ):
        assert name in html, name
    table = (work / "results" / "mini" / "metrics" / "summary.tsv").read_text().splitlines()
    assert table[0] == "stage\tmetric\tvalue"
    m = io.read_json(work / "results" / "mini" / "metrics" / "homography.json")
    assert f"homography\tresidual_rms_px\t{m['residual_rms_px']}" in table


def test_one_blueprint_per_scene_for_the_viewer(built):
    _, work, _ = built
    for scene in ("mini", "sheet"):
        rbl = work / "results" / scene / "recordings" / "blueprint.rbl"
        stores = rrc.RrdReader(rbl).blueprints()
        assert stores and stores[0].application_id == "floore_pipeline"


def test_stages_run_the_code_beside_the_snakefile(tmp_path):
    """Whatever copy of the package is installed, a rule runs the `pipeline` package next to its
    Snakefile: the code its `code` inputs track is the code it runs."""
    flow = copy_workflow(tmp_path / "flow")
    init = flow / "pipeline" / "__init__.py"
    init.write_text(init.read_text() + '\nimport sys as _sys\n_sys.stderr.write(f"pipeline package: {__file__}\\n")\n')
    work = tmp_path / "work"
    cfg = write_config(
        tmp_path / "c.yaml", {"scenes": {"mini": SMALL_CONFIG["scenes"]["mini"]}, "render": SMALL_CONFIG["render"]}
    )
    run_smk(flow, work, "results/mini/deliverables/floor1_h1.jpg", configfile=cfg)
    log = (work / "logs" / "mini" / "warps.log").read_text()
    assert f"pipeline package: {init}" in log


def _planned_scenes(proc) -> set[tuple[str, str]]:
    """(rule, scene) of every job a dry run plans."""
    text = proc.stdout + proc.stderr
    found = set()
    for block in re.split(r"\n(?=(?:local)?rule )", text):
        m = re.match(r"(?:local)?rule (\w+):", block)
        w = re.search(r"wildcards: scene=([\w-]+)", block)
        if m and w:
            found.add((m.group(1), w.group(1)))
    return found


def test_per_scene_settings_in_one_config(built, tmp_path):
    """One config with two panorama scenes whose pairs have other file names, and two
    calibration-only scenes with other boards (OpenCV's sample photographs, 10 x 7 squares, and
    the rendered world's, 5 x 7): each scene's own settings are used, and changing one of them
    reruns only that scene's jobs."""
    from tests.conftest import shared_data

    flow, work, _ = built
    scene = work / "results" / "mini" / "scene"
    pano = {}
    for name, (left, right) in {"pano_a": ("a1.jpg", "a2.jpg"), "pano_b": ("west.jpg", "east.jpg")}.items():
        folder = tmp_path / name
        folder.mkdir()
        shutil.copy2(scene / "left.jpg", folder / left)
        shutil.copy2(scene / "right.jpg", folder / right)
        pano[name] = {"source": "folder", "kind": "panorama", "path": str(folder),
                      "mosaic": {"left": left, "right": right}}  # fmt: skip
    checks = tmp_path / "checks"
    checks.mkdir()
    for k in range(1, 9):
        shutil.copy2(scene / f"check{k}.jpg", checks / f"view_{k}.jpg")
    opencv_board = {"images_glob": "left*.jpg", "squares_x": 10, "squares_y": 7, "square_mm": 1.0,
                    "corner_order": "opencv", "detector": "classic", "winx": 11, "winy": 11,
                    "outlier_rms_factor": 10.0}  # every view, as the data's README: left02.jpg is 6 x the median  # fmt: skip
    data = {
        "scenes": {
            **pano,
            "cal_opencv": {"source": "folder", "kind": "calibration", "path": str(shared_data("opencv_chessboard")),
                           "calibration": opencv_board},
            "cal_floore": {"source": "folder", "kind": "calibration", "path": str(checks),
                           "calibration": {"images_glob": "view_*.jpg"}},
        },  # fmt: skip
        "mosaic": {"correspondences": "auto", "blending": "feather"},
    }
    cfg = write_config(tmp_path / "c.yaml", data)
    run_smk(flow, tmp_path, configfile=cfg)
    res = tmp_path / "results"
    for name in pano:
        assert (res / name / "deliverables" / "pittsburgh_panorama.jpg").is_file()
    m_cv = io.read_json(res / "cal_opencv" / "metrics" / "calibration.json")
    m_fe = io.read_json(res / "cal_floore" / "metrics" / "calibration.json")
    assert m_cv["n_views"] == 12 and m_fe["n_views"] == 8
    assert 500 < m_cv["k"][0][0] < 570  # the data's README: fx ~ 536
    assert m_fe["image_size"] == [320, 240]

    data["scenes"]["pano_b"]["mosaic"]["blending"] = "multiband"
    changed = write_config(tmp_path / "c2.yaml", data)
    proc = run_smk(flow, tmp_path, "-n", configfile=changed)
    assert _planned_scenes(proc) == {("mosaic", "pano_b"), ("metrics_table", "pano_b")}


def _dry_run_jobs(text: str) -> dict[tuple[str, str], dict]:
    """(rule, scene) -> the job's priority, input files and output files, from a dry run's job
    blocks."""
    jobs = {}
    for block in re.split(r"\n(?=(?:local)?rule \w+:)", text):
        rule = re.match(r"(?:local)?rule (\w+):", block)
        scene = re.search(r"wildcards: scene=([\w-]+)", block)
        if rule and scene:
            files = {k: set(re.search(rf"\n +{k}: ([^\n]*)", block).group(1).split(", ")) for k in ("input", "output")}
            prio = re.search(r"priority: ([\d.]+)", block)
            jobs[(rule.group(1), scene.group(1))] = {"priority": float(prio.group(1)) if prio else 0.0, **files}
    return jobs


def test_each_jobs_priority_is_the_work_of_the_longest_chain_it_starts(built, tmp_path, monkeypatch):
    """Snakemake receives, for every job, the expected CPU time of the longest chain of jobs that
    starts with it: its own declared work plus the largest priority among the jobs that read its
    outputs, checked on the files of Snakemake's own dry run (not the plan's). The run holds the
    small config's two scenes and a folder scene made of the rendered scene's own files, their
    headers claiming 12 MP: its jobs wait for the renders, and their chains are the longest."""
    from pipeline.workflow.configfiles import read_config
    from pipeline.workflow.plan import Plan
    from tests.conftest import png_header_only

    flow, work, _ = built
    copy = tmp_path / "work"
    shutil.copytree(work / "results", copy / "results")
    rendered = copy / "results" / "mini" / "scene"
    for image in rendered.glob("*.jpg"):
        png_header_only(image, 4000, 3000)
    scenes = {**SMALL_CONFIG["scenes"], "big": {"source": "folder", "path": str(rendered)}}
    cfg = write_config(tmp_path / "cfg.yaml", {**SMALL_CONFIG, "scenes": scenes})
    dry = run_smk(flow, copy, "-n", "-F", configfile=cfg)
    jobs = _dry_run_jobs(dry.stdout + dry.stderr)
    assert {s for _, s in jobs} == {"mini", "sheet", "big"} and len(jobs) > 30
    # the renders of "mini" feed "big": the check below follows chains across scenes
    assert any(jobs[("render_floore", "mini")]["output"] & job["input"] for (_, s), job in jobs.items() if s == "big")
    monkeypatch.chdir(copy)  # the plan reads the photographs' headers as Snakemake does, from there
    plan = Plan(read_config([cfg]), flow, copy)
    stage_of = {g.rule: st for st in plan.stages.values() for g in plan.rule_groups(st)}
    for key, job in jobs.items():
        after = [other["priority"] for other in jobs.values() if other is not job and job["output"] & other["input"]]
        expected = plan.work_s(stage_of[key[0]], key[1]) + max(after, default=0.0)
        assert job["priority"] == pytest.approx(expected, abs=2e-3), key
    prio = {key: job["priority"] for key, job in jobs.items()}
    # the 12 MP scene's mosaic is ranked before the short stages; at 320 x 240 not
    assert prio[("mosaic", "big")] > prio[("theory", "big")] > prio[("warps", "big")]
    assert prio[("mosaic", "mini")] < prio[("theory", "mini")]
    assert prio[("render_floore", "mini")] > prio[("objects", "big")] > prio[("objects", "mini")]
