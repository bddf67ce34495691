"""The calibration stage refuses a wrong fit or a wrong extrinsics view through the real
Snakefile: a non-zero exit, one line at the end of the stage's log naming what was measured,
the limit or the sizes and the config key, and none of the stage's deliverables."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import pytest

from pipeline import io
from tests.conftest import SMALL_CONFIG, shared_data, snakemake, write_config

pytestmark = pytest.mark.workflow

DELIVERABLES = ("sec4_1.mat", "sec4_2.mat", "sec4_3.mat")


def _double(path: Path) -> None:
    img = io.read_image(path)
    io.write_image(path, cv2.resize(img, (2 * img.shape[1], 2 * img.shape[0]), interpolation=cv2.INTER_LINEAR))


def _last_line(work: Path, scene: str) -> str:
    return (work / "logs" / scene / "calibration.log").read_text().strip().splitlines()[-1]


def _board(squares_x: int, squares_y: int):
    def mutate(folder: Path, cfg: dict) -> None:
        cfg["calibration"] = {"squares_x": squares_x, "squares_y": squares_y}

    return mutate


# (id, mutation of the scene folder and config, expected fragments of the message)
CASES = [
    (
        # the audit's case: check_ext at twice the calibration views' size (320 x 240 in SMALL_CONFIG)
        "check_ext at twice the views' size",
        lambda folder, cfg: _double(folder / "check_ext.jpg"),
        ["check_ext.jpg: 640 x 480 px", "the calibration views are 320 x 240 px"],
    ),
    (
        # the rendered board has 5 x 7 squares (pipeline.render.board.BoardSpec), 4 x 6 inner corners
        "inner corners given for squares",
        _board(4, 6),
        ["calibration.squares_x x squares_y = 4 x 6", "these count squares, not inner corners: did you mean 5 x 7?"],
    ),
]


@pytest.mark.parametrize("name, mutate, fragments", CASES, ids=[c[0] for c in CASES])
def test_rendered_scene_refused(small_run, tmp_path, name, mutate, fragments):
    folder = tmp_path / "scene"
    shutil.copytree(small_run / "results" / "mini" / "scene", folder, ignore=shutil.ignore_patterns("truth"))
    cfg = {"scenes": {"bad": {"source": "folder", "path": str(folder)}}, "render": dict(SMALL_CONFIG["render"])}
    mutate(folder, cfg)
    targets = [f"results/bad/deliverables/{d}" for d in DELIVERABLES]
    proc = snakemake(tmp_path, *targets, configfile=write_config(tmp_path / "c.yaml", cfg), check=False)
    assert proc.returncode != 0
    last = _last_line(tmp_path, "bad")
    assert last.startswith("ERROR calibration:"), last
    for fragment in fragments:
        assert fragment in last, (fragment, last)
    for t in targets:
        assert not (tmp_path / t).exists(), t


def test_opencv_samples_with_the_board_given_in_inner_corners(tmp_path):
    """OpenCV's sample photographs (10 x 7 squares, the data's README) with 9 x 6 given: before,
    a fit from 3 views to fx = 22177 px at 7.29 px RMS, exit 0; now refused with the hint. The
    3 views' 8 x 5 grids are mis-detections (off the true corners) that the grid check turns
    away, so the refusal is that no view is usable."""
    folder = shared_data("opencv_chessboard")
    cfg = write_config(
        tmp_path / "c.yaml",
        {
            "scenes": {"opencv": {"source": "folder", "kind": "calibration", "path": str(folder)}},
            "calibration": {
                "images_glob": "left*.jpg",
                "squares_x": 9,
                "squares_y": 6,
                "square_mm": 1.0,
                "corner_order": "opencv",
            },
        },
    )
    proc = snakemake(tmp_path, configfile=cfg, check=False)
    assert proc.returncode != 0
    last = _last_line(tmp_path, "opencv")
    assert last.startswith("ERROR calibration: 0 usable view(s) of 12"), last
    for fragment in ("calibration.min_views = 3", "9 x 6 finds the board in 0 of 12 views", "did you mean 10 x 7?"):
        assert fragment in last, (fragment, last)
    assert not (tmp_path / "results" / "opencv" / "deliverables" / "sec4_1.mat").exists()
    assert not (tmp_path / "results" / "opencv" / "metrics" / "calibration.json").exists()
