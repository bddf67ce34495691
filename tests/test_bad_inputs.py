"""Bad input through the real Snakefile: each case ends with a non-zero exit, a message naming
the file, key or value and what was expected, and no deliverable of the failed stage, while the
stages that do not read the bad input still build."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline import io
from tests.conftest import (
    SMALL_CONFIG,
    folder_held_by_another_process,
    jpeg_with_orientation,
    png_header_only,
    snakemake,
    write_config,
)

pytestmark = pytest.mark.workflow

D = "results/bad/deliverables"


def _blank(path: Path) -> None:
    io.write_image(path, np.full((240, 320, 3), 128, np.uint8))


def _csv(rows: str):
    def mutate(folder: Path, cfg: dict) -> None:
        (folder / "correspondences" / "floor2_floor3.csv").write_text(rows)

    return mutate


def _edit_csv(fn):
    def mutate(folder: Path, cfg: dict) -> None:
        path = folder / "correspondences" / "floor2_floor3.csv"
        lines = path.read_text().splitlines()
        path.write_text("\n".join(fn(lines)) + "\n")

    return mutate


def _move_pair(row: int, dx: float):
    """Move the x2 of one data row (from 0) of floor2_floor3.csv by ``dx`` px: a mis-click."""

    def fn(lines: list[str]) -> list[str]:
        c = lines[row + 1].split(",")
        c[2] = f"{float(c[2]) + dx:.4f}"
        return lines[: row + 1] + [",".join(c)] + lines[row + 2 :]

    return _edit_csv(fn)


def _tile_off_by_one(row: int):
    """Give one data row (from 0) of floor2_tiles.csv the i of its neighbour: i + 1."""

    def mutate(folder: Path, cfg: dict) -> None:
        path = folder / "correspondences" / "floor2_tiles.csv"
        lines = path.read_text().splitlines()
        c = lines[row + 1].split(",")
        c[2] = str(int(float(c[2])) + 1)
        lines[row + 1] = ",".join(c)
        path.write_text("\n".join(lines) + "\n")

    return mutate


def _grey_in_colour(path: Path) -> None:
    """A black-and-white filter's photograph: the same picture, grey, in three channels."""
    grey = io.read_image(path, color=False)
    io.write_image(path, np.repeat(grey[..., None], 3, axis=2))


def _swap_floor_columns(name: str):
    """Swap the last two columns (the floor coordinates) of every row of a clicked table."""

    def mutate(folder: Path, cfg: dict) -> None:
        path = folder / "correspondences" / name
        head, *rows = [r for r in path.read_text().splitlines() if r.strip()]
        path.write_text("\n".join([head] + [",".join((c := r.split(","))[:2] + [c[3], c[2]]) for r in rows]) + "\n")

    return mutate


def _scale_floor_columns(name: str, factor: float):
    """Multiply the floor coordinates (the last two columns) of every row by ``factor``."""

    def mutate(folder: Path, cfg: dict) -> None:
        path = folder / "correspondences" / name
        head, *rows = [r for r in path.read_text().splitlines() if r.strip()]
        scaled = [",".join((c := r.split(","))[:2] + [f"{float(v) * factor:.6f}" for v in c[2:]]) for r in rows]
        path.write_text("\n".join([head] + scaled) + "\n")

    return mutate


def _pairs_read_otherwise(name: str, how: str):
    """A clicked pairs file written as a common mistake: ``"yx"``, each point's x and y exchanged
    (the rows whose exchanged points still lie in the 320 x 240 images, as a file that passes
    the in-image check would hold), or ``"half"``, every coordinate halved (clicked on a copy
    half the size)."""

    def mutate(folder: Path, cfg: dict) -> None:
        path = folder / "correspondences" / name
        head, *rows = [r for r in path.read_text().splitlines() if r.strip()]
        values = np.array([[float(v) for v in r.split(",")] for r in rows])
        if how == "yx":
            values = values[(values[:, 0] < 239) & (values[:, 2] < 239)][:, [1, 0, 3, 2]]
            assert len(values) >= 6, len(values)
        else:
            values = values * 0.5
        path.write_text("\n".join([head] + [",".join(f"{v:.4f}" for v in r) for r in values]) + "\n")

    return mutate


def _fold_pairs(path: Path) -> None:
    """Keep the first four pairs of a pairs file, the last two second points swapped: a
    homography that folds the first view over its own horizon."""
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:3] + [",".join(lines[3].split(",")[:2] + lines[4].split(",")[2:]),
                                           ",".join(lines[4].split(",")[:2] + lines[3].split(",")[2:])]) + "\n")  # fmt: skip


def _cfg(patch: dict):
    def mutate(folder: Path, cfg: dict) -> None:
        for key, value in patch.items():
            cfg.setdefault(key, {}).update(value)

    return mutate


def _scene(**fields):
    def mutate(folder: Path, cfg: dict) -> None:
        cfg["scenes"]["bad"].update(fields)

    return mutate


def _file(name: str, action):
    def mutate(folder: Path, cfg: dict) -> None:
        action(folder / name)

    return mutate


def _same_view(folder: Path, cfg: dict) -> None:
    """floor7 a second shot from floor6's position (floor6 with other sensor noise), its points
    clicked where floor6's are."""
    img = io.read_image(folder / "floor6.jpg").astype(float)
    noise = np.random.default_rng(7).normal(0.0, 4.0, img.shape)
    io.write_image(folder / "floor7.jpg", np.clip(np.round(img + noise), 0, 255).astype(np.uint8))
    path = folder / "correspondences" / "floor6_floor7.csv"
    head, *rows = path.read_text().splitlines()
    path.write_text("\n".join([head] + [",".join(r.split(",")[:2] * 2) for r in rows if r.strip()]) + "\n")


def _loose_pairs(folder: Path, cfg: dict) -> None:
    """floor6_floor7.csv's points each moved by 3 px of noise (in the small scene's 320-px
    views: a hand clicking without zooming in)."""
    path = folder / "correspondences" / "floor6_floor7.csv"
    head, *rows = [r for r in path.read_text().splitlines() if r.strip()]
    pts = np.array([[float(v) for v in r.split(",")] for r in rows])
    pts += np.random.default_rng(5).normal(0.0, 3.0, pts.shape)
    path.write_text("\n".join([head] + [",".join(f"{v:.3f}" for v in p) for p in pts]) + "\n")


def _darker(factor: float):
    """The photograph at ``factor`` of its brightness (another exposure of the same view;
    above 1, brighter, and clipped)."""

    def action(path: Path) -> None:
        io.write_image(path, np.clip(np.round(io.read_image(path) * factor), 0, 255).astype(np.uint8))

    return action


def _blurred(sigma_px: float):
    """The photograph out of focus: a Gaussian blur of ``sigma_px`` (its own pixels)."""

    def action(path: Path) -> None:
        io.write_image(path, cv2.GaussianBlur(io.read_image(path), (0, 0), sigma_px))

    return action


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _zero_run(path: Path) -> None:
    """A run of zeroed bytes in the middle of the compressed data (the end marker intact)."""
    data = bytearray(path.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 800] = bytes(800)
    path.write_bytes(bytes(data))


def _shrink(path: Path) -> None:
    io.write_image(path, io.read_image(path)[:-8])


def _grey(path: Path) -> None:
    io.write_image(path.with_suffix(".png"), io.read_image(path, color=False))
    path.unlink()
    path.with_suffix(".png").rename(path)


def _all_checks_blank(folder: Path, cfg: dict) -> None:
    for k in range(1, 9):
        _blank(folder / f"check{k}.jpg")


def _six_checks_blank(folder: Path, cfg: dict) -> None:
    for k in range(1, 7):
        _blank(folder / f"check{k}.jpg")


GOOD_ROWS = None  # filled from the built scene

# (id, mutation, targets, expected fragments of the message, log of the failing rule or None)
CASES = [
    (
        "config unknown key",
        _cfg({"homography": {"refnie": True}}),
        [f"{D}/sec2_3.mat"],
        ["homography.refnie", "unknown key"],
        None,
    ),
    (
        "config wrong type",
        _cfg({"warps": {"keep_frame": "sometimes"}}),
        [f"{D}/floor1_h1.jpg"],
        ["warps.keep_frame", "boolean"],
        None,
    ),
    (
        "config out of range",
        _cfg({"objects": {"threshold": 400}}),
        [f"{D}/sec3_3.mat"],
        ["objects.threshold", "less than 255"],
        None,
    ),
    (
        "scene path missing",
        _scene(path="/nonexistent/floor"),
        [f"{D}/sec2_3.mat"],
        ["scenes.bad.path", "does not exist"],
        None,
    ),
    ("scene path is a file", None, [f"{D}/sec2_3.mat"], ["scenes.bad.path", "is a file"], None),
    (
        "image missing",
        _file("floor2.jpg", Path.unlink),
        [f"{D}/sec2_3.mat"],
        ["1 file(s) missing from", "floor2.jpg"],
        None,
    ),
    (
        "every missing file at once, with a case hint",
        lambda folder, cfg: (
            (folder / "floor1.jpg").rename(folder / "floor1.JPG"),
            (folder / "correspondences" / "floor6_world.csv").unlink(),
        ),
        [f"{D}/sec2_3.mat"],  # reads neither: the scene's files are listed once, all of them
        ["2 file(s) missing from", "floor1.jpg (there is floor1.JPG: file names are case-sensitive)", "correspondences/floor6_world.csv"],
        None,
    ),
    (
        "a photograph saved as PNG, with the name to give it",
        lambda folder, cfg: io.write_image(folder / "floor6.png", io.read_image(folder / "floor6.jpg"))
        or (folder / "floor6.jpg").unlink(),
        [f"{D}/sec2_3.mat"],
        ["1 file(s) missing from", "floor6.jpg (there is floor6.png: rename it floor6.jpg; an image is read by what it holds"],
        None,
    ),
    (
        "clicks missing, with the setting that replaces them",
        _file("correspondences/floor2_floor3.csv", Path.unlink),
        [f"{D}/sec2_3.mat"],
        ["correspondences/floor2_floor3.csv (or set correspondences.floor2_floor3: auto)"],
        None,
    ),
    (
        "automatic floor pairs on a featureless pair",
        lambda folder, cfg: (
            _blank(folder / "floor2.jpg"),
            _blank(folder / "floor3.jpg"),
            cfg.setdefault("correspondences", {}).update(floor2_floor3="auto"),
        ),
        [f"{D}/sec2_3.mat"],
        ["0 ASIFT matches passed the ratio test", "correspondences.auto.min_matches = 30"],
        "correspondences",
    ),
    (
        "image above max_input_pixels, refused from its header",
        _file("floor1.jpg", lambda p: png_header_only(p, 32000, 32000)),
        [f"{D}/floor1_h1.jpg"],
        ["scenes.bad.max_input_pixels = 50000000", "floor1.jpg: 32000 x 32000 = 1024.0 MP"],
        None,
    ),
    (
        "image damaged in the middle",
        _file("floor3.jpg", _zero_run),
        [f"{D}/sec2_3.mat"],
        ["floor3.jpg", "damaged JPEG data (Corrupt JPEG data"],
        "correspondences",
    ),
    (
        "config boolean given for an integer",
        _cfg({"homography": {"grid_step_px": True}}),
        [f"{D}/sec2_3.mat"],
        ["homography.grid_step_px", "expected a number, got the boolean true"],
        None,
    ),
    (
        "config key given twice",
        lambda folder, cfg: cfg.update(homography={"refine": True}, _append="homography:\n  refine: false\n"),
        [f"{D}/sec2_3.mat"],
        ["c.yaml, line", "key 'homography' is given twice"],
        None,
    ),
    (
        "image zero bytes",
        _file("floor2.jpg", lambda p: p.write_bytes(b"")),
        [f"{D}/sec2_3.mat"],
        ["floor2.jpg", "empty (0 bytes)"],
        "correspondences",
    ),
    (
        "image truncated",
        _file("floor3.jpg", _truncate),
        [f"{D}/sec2_3.mat"],
        ["floor3.jpg", "truncated JPEG"],
        "correspondences",
    ),
    (
        "not an image",
        _file("floor1.jpg", lambda p: p.write_text("hello")),
        [f"{D}/floor1_h1.jpg"],
        ["floor1.jpg", "not an image"],
        "warps",
    ),
    (
        "views of different sizes",
        _file("floor7.jpg", _shrink),
        [f"{D}/sec3_3.mat"],
        ["floor7.jpg", "differs"],
        "objects",
    ),
    (
        "csv columns swapped",
        _edit_csv(lambda lines: [lines[0]] + [",".join(r.split(",")[2:] + r.split(",")[:2]) for r in lines[1:] if r.strip()]),
        [f"{D}/sec2_3.mat"],
        ["floor2_floor3.csv", "the columns look swapped", "x1,y1 must be the points in the first image"],
        "correspondences",
    ),
    (
        "floor pairs with x and y exchanged",
        _pairs_read_otherwise("floor2_floor3.csv", "yx"),
        [f"{D}/sec2_3.mat"],
        ["floor2_floor3.csv: x and y look swapped in both images", "with each point's x and y exchanged",
         "each x the column (from the left) and y the row (from the top)"],
        "correspondences",
    ),
    (
        "floor pairs clicked on a half-size copy",
        _pairs_read_otherwise("floor6_floor7.csv", "half"),
        [f"{D}/sec3_3.mat"],
        ["floor6_floor7.csv: the points look clicked on a copy half the photographs' size", "with every coordinate doubled"],
        "objects",
    ),
    (
        "panorama pairs with x and y exchanged",
        _pairs_read_otherwise("left_right.csv", "yx"),
        [f"{D}/pittsburgh_panorama.jpg"],
        ["left_right.csv: x and y look swapped in both images"],
        "mosaic",
    ),
    (
        "world X and Y swapped",
        _swap_floor_columns("floor6_world.csv"),
        [f"{D}/sec3_3.mat"],
        ["floor6_world.csv", "coordinates are mirrored", "Are the X and Y columns swapped"],
        "objects",
    ),
    (
        # the objects stage: neighbouring tile corners tens of "metres" apart (before any map is drawn)
        "world X and Y in centimetres",
        _scale_floor_columns("floor6_world.csv", 100.0),
        [f"{D}/sec3_3.mat", f"{D}/worldmap.jpg"],
        ["floor6_world.csv: each point's nearest neighbour lies a median of", "more than 10 m across a photographed floor",
         "are they centimetres or millimetres?"],
        "objects",
    ),
    (
        # feet keep neighbours 3.3 tiles apart: the hummingbird stage's frames against the board
        "world X and Y in feet",
        _scale_floor_columns("floor6_world.csv", 1 / 0.3048),
        ["results/bad/metrics/hummingbird.json"],
        ["floor6_world.csv", "numbers look like feet", "calibration.frames_scale_tol = 0.1", "its X, Y are not metres",
         "or calibration.square_mm (30) is not the printed squares' size"],
        "hummingbird",
    ),
    (
        "one clicked pair 40 px off",
        _move_pair(4, 40.0),
        [f"{D}/sec2_3.mat", f"{D}/floor_2_to_3.jpg"],
        ["floor2_floor3.csv: the clicked pairs are", "homography.max_click_rms_px = 6", "without the 5th pair (x1, y1, x2, y2 = "],
        "homography",
    ),
    (
        "one tile corner given its neighbour's i",
        _tile_off_by_one(1),
        [f"{D}/floor2_to_top.jpg"],
        ["floor2_tiles.csv: ", "overhead.max_corner_rms_px = 6", "the corner at x, y = 75.5138, 129.001 (i, j = 3, 1)",
         "is a corner given the i, j of a neighbouring one?"],
        "overhead",
    ),
    (
        "floor6 a grey picture in colour channels",
        _file("floor6.jpg", _grey_in_colour),
        [f"{D}/sec3_3.mat", f"{D}/diffImage.jpg"],
        ["floor6.jpg: a grey picture in colour channels", "the objects are found by their colour"],
        "objects",
    ),
    (
        "a calibration view copied beside itself",
        lambda folder, cfg: shutil.copyfile(folder / "check2.jpg", folder / "check2 (copy).jpg"),
        [f"{D}/sec4_1.mat"],
        ["check2", "the board lies where it does in check2", "the same photograph twice", "calibration.images_glob"],
        "calibration",
    ),
    (
        "four clicked pairs that send floor2 beyond the horizon",
        # the first four pairs, the last two second points swapped: a homography that folds floor2
        _edit_csv(lambda lines: lines[:3] + [",".join(lines[3].split(",")[:2] + lines[4].split(",")[2:]),
                                             ",".join(lines[4].split(",")[:2] + lines[3].split(",")[2:])]),  # fmt: skip
        [f"{D}/sec2_3.mat"],
        ["floor2_floor3.csv: the homography of its 4 pairs: H sends", "nothing tells a mis-click", "click 8 or more"],
        "homography",
    ),
    (
        "unmarked board order on a board that looks the same turned half around",
        _cfg({"calibration": {"corner_order": "opencv"}}),
        ["results/bad/metrics/hummingbird.json"],
        ["floor6_world.csv", "frames_disagreement_tol = 0.25: one of the two frames is mirrored", "corner_order: opencv"],
        "hummingbird",
    ),
    (
        "board squares_x and squares_y swapped",
        _cfg({"calibration": {"squares_x": 7, "squares_y": 5}}),
        [f"{D}/sec4_2.mat", f"{D}/sec4_1.mat"],
        ["check_ext.jpg: the board's frame puts the camera", "mm behind the board", "the frame is mirrored",
         "try squares_x: 5, squares_y: 7"],
        "calibration",
    ),
    (
        "tile i and j swapped",
        _swap_floor_columns("floor2_tiles.csv"),
        [f"{D}/floor2_to_top.jpg"],
        ["floor2_tiles.csv", "coordinates are mirrored", "Are the i and j columns swapped"],
        "overhead",
    ),
    (
        "second view the same photograph",
        _file("floor7.jpg", lambda path: shutil.copyfile(path.with_name("floor6.jpg"), path)),
        [f"{D}/sec3_3.mat"],
        ["floor7.jpg is the same photograph as", "floor6.jpg"],
        "objects",
    ),
    (
        "panorama of one photograph",
        _file("right.jpg", lambda path: shutil.copyfile(path.with_name("left.jpg"), path)),
        [f"{D}/pittsburgh_panorama.jpg"],
        ["right.jpg is the same photograph as", "left.jpg", "a mosaic joins two shots of a scene turned between them"],
        "mosaic",
    ),
    (
        "four panorama pairs that send the right view beyond the horizon",
        lambda folder, cfg: _fold_pairs(folder / "correspondences" / "left_right.csv"),
        [f"{D}/pittsburgh_panorama.jpg"],
        ["left_right.csv: H sends img2 corner", "to or beyond the line at infinity"],
        "mosaic",
    ),
    (
        "second view from the same position",
        _same_view,
        [f"{D}/sec3_3.mat"],
        ["show the floor from one position", "objects.min_view_shift_px"],
        "objects",
    ),
    (
        "floor pairs clicked loosely",
        _loose_pairs,
        [f"{D}/sec3_3.mat"],
        ["floor6_floor7.csv", "too loose for the difference", "objects.max_click_rms_px = 2.5", "too small to refine"],
        "objects",
    ),
    (
        "second view over-exposed",
        _file("floor7.jpg", _darker(1.6)),
        [f"{D}/sec3_3.mat"],
        ["clipped (black or white) in one of them", "objects.max_clipped_fraction"],
        "objects",
    ),
    (
        "second view another exposure",
        _file("floor7.jpg", _darker(0.4)),
        [f"{D}/sec3_3.mat"],
        ["floor6.jpg is", "times as bright as floor7.jpg", "objects.max_exposure_ratio"],
        "objects",
    ),
    (
        "second view out of focus",
        _file("floor7.jpg", _blurred(3.0)),
        [f"{D}/sec3_3.mat"],
        ["floor7.jpg is blurred", "floor6.jpg must be blurred by a Gaussian of", "objects.max_blur_px 4", "in focus"],
        "objects",
    ),
    (
        "single-channel image",
        _file("floor6.jpg", _grey),
        [f"{D}/sec3_3.mat"],
        ["floor6.jpg", "single-channel"],
        "objects",
    ),
    (
        "csv missing column",
        _csv("x1,y1,x2\n1,2,3\n"),
        [f"{D}/sec2_3.mat"],
        ["floor2_floor3.csv", "missing column(s) y2"],
        "correspondences",
    ),
    (
        "csv fewer than 4 rows",
        _edit_csv(lambda lines: lines[:4]),
        [f"{D}/sec2_3.mat"],
        ["floor2_floor3.csv", "at least 4"],
        "correspondences",
    ),
    (
        "csv NaN",
        _edit_csv(lambda lines: lines[:2] + ["nan,1,2,3"] + lines[3:]),
        [f"{D}/sec2_3.mat"],
        ["floor2_floor3.csv", "line 3", "not a finite number"],
        "correspondences",
    ),
    (
        "csv duplicated rows",
        _edit_csv(lambda lines: lines + [lines[1]]),
        [f"{D}/sec2_3.mat"],
        ["floor2_floor3.csv", "appears more than once"],
        "correspondences",
    ),
    (
        "csv collinear points",
        _csv("x1,y1,x2,y2\n" + "".join(f"{10 + 20 * k},{20 + 10 * k},{15 + 18 * k},{30 + 9 * k}\n" for k in range(6))),
        [f"{D}/sec2_3.mat"],
        ["floor2_floor3.csv", "collinear"],
        "correspondences",
    ),
    (
        "csv point outside the image",
        _edit_csv(lambda lines: lines + ["900,10,20,30"]),
        [f"{D}/sec2_3.mat"],
        ["floor2_floor3.csv", "outside the 320 x 240 image"],
        "correspondences",
    ),
    (
        "homography to infinity",
        _cfg({"warps": {"h3": [[1, 0, 0], [0, 1, 0], [-0.01, 0, 1]]}}),
        [f"{D}/floor1_h1.jpg"],
        ["line at infinity"],
        "warps",
    ),
    (
        "canvas over the limit",
        _cfg({"warps": {"max_output_pixels": 100000}}),
        [f"{D}/floor1_h1.jpg"],
        ["warps.max_output_pixels", "canvas"],
        "warps",
    ),
    (
        "board never found",
        _all_checks_blank,
        [f"{D}/sec4_1.mat"],
        ["0 usable view(s) of 8", "min_views"],
        "calibration",
    ),
    ("fewer than 3 usable views", _six_checks_blank, [f"{D}/sec4_1.mat"], ["2 usable view(s) of 8"], "calibration"),
    (
        "mosaic clicks missing column",
        _file("correspondences/left_right.csv", lambda p: p.write_text("x1,y1,x2\n1,2,3\n")),
        [f"{D}/pittsburgh_panorama.jpg"],
        ["left_right.csv", "missing column(s) y2"],
        "mosaic",
    ),
    (
        "mosaic single-channel shot",
        _file("right.jpg", _grey),
        [f"{D}/pittsburgh_panorama.jpg"],
        ["right.jpg", "single-channel"],
        "mosaic",
    ),
    (
        "mosaic rotation model on shots of two sizes",
        lambda folder, cfg: (_shrink(folder / "right.jpg"), cfg.setdefault("mosaic", {}).update(model="rotation")),
        [f"{D}/pittsburgh_panorama.jpg"],
        ["right.jpg", "mosaic.model: rotation", "one K for both shots"],
        "mosaic",
    ),
    (
        "mosaic auto on a featureless pair",
        lambda folder, cfg: (
            _blank(folder / "left.jpg"),
            io.write_image(folder / "right.jpg", np.full((240, 320, 3), 110, np.uint8)),  # not one photograph twice
            cfg.setdefault("mosaic", {}).update(correspondences="auto"),
        ),
        [f"{D}/pittsburgh_panorama.jpg"],
        ["right.jpg onto", "left.jpg: 0 SIFT matches", "mosaic.min_matches = 20"],
        "mosaic",
    ),
    (
        "mosaic canvas over the limit",
        _cfg({"mosaic": {"max_output_pixels": 100000}}),
        [f"{D}/pittsburgh_panorama.jpg"],
        ["mosaic.max_output_pixels", "canvas"],
        "mosaic",
    ),
    (
        "worksheet image truncated",
        _file("sheet.jpg", _truncate),
        ["results/sheet/metrics/worksheet.json"],
        ["sheet.jpg", "truncated JPEG"],
        "worksheet",
    ),
    (
        "worksheet blank page",
        _file("sheet.jpg", _blank),
        ["results/sheet/metrics/worksheet.json"],
        ["sheet.jpg", "found 0 blue circles", "expected exactly 9 reference circles", "worksheet.white_balance: false"],
        "worksheet",
    ),
    (
        "arm unreachable seed target",
        _cfg({"control": {"seed_target_cm": [45.0, 0.0]}}),
        ["results/sheet/metrics/control.json"],
        ["control.seed_target_cm", "outside the reachable annulus"],
        "control",
    ),
    (
        "arm unstable gains",
        _cfg({"control": {"untuned": {"Kp": [-80.0, 80.0], "Kd": [5.0, 5.0]}}}),
        ["results/sheet/metrics/control.json"],
        ["control.untuned.Kp", "Kp must be > 0"],
        None,
    ),
]


@pytest.fixture(scope="module")
def good_scene(small_run):
    return small_run / "results" / "mini" / "scene", small_run / "results" / "sheet"


@pytest.mark.parametrize("name, mutate, targets, fragments, rule_log", CASES, ids=[c[0] for c in CASES])
def test_bad_input_fails_cleanly(good_scene, tmp_path, name, mutate, targets, fragments, rule_log):
    scene, sheet = good_scene
    folder = tmp_path / "scene"
    cfg = {"scenes": {"bad": {"source": "folder", "path": str(folder)}}, "render": dict(SMALL_CONFIG["render"])}
    if targets[0].startswith("results/sheet"):  # a copy of the worksheet scene, without its truth
        shutil.copytree(sheet / "scene", folder, ignore=shutil.ignore_patterns("truth"))
        cfg["scenes"] = {"sheet": {"source": "folder", "kind": "worksheet", "path": str(folder)}}
    else:
        shutil.copytree(scene, folder, ignore=shutil.ignore_patterns("truth"))
    if name == "scene path is a file":
        (tmp_path / "a_file").write_text("x")
        cfg["scenes"]["bad"]["path"] = str(tmp_path / "a_file")
    elif mutate is not None:
        mutate(folder, cfg)
    append = cfg.pop("_append", "")
    config_file = write_config(tmp_path / "c.yaml", cfg)
    config_file.write_text(config_file.read_text() + append)
    proc = snakemake(tmp_path, *targets, configfile=config_file, check=False)
    assert proc.returncode != 0, name
    if rule_log is None:
        text = proc.stdout + proc.stderr
    else:
        scene_name = "sheet" if targets[0].startswith("results/sheet") else "bad"
        lines = (tmp_path / "logs" / scene_name / f"{rule_log}.log").read_text().strip().splitlines()
        text = lines[-1]
        assert text.startswith(f"ERROR {rule_log}:"), text
        assert text in proc.stderr, proc.stderr[-600:]  # shown where Snakemake reports the failure too
    for fragment in fragments:
        assert fragment in text, (fragment, text[-600:])
    for t in targets:
        assert not (tmp_path / t).exists()


def _folder_scene(good_scene, tmp_path) -> Path:
    folder = tmp_path / "scene"
    shutil.copytree(good_scene[0], folder, ignore=shutil.ignore_patterns("truth"))
    return folder


def test_a_replaced_photograph_is_rebuilt_whatever_its_mtime(good_scene, tmp_path):
    folder = _folder_scene(good_scene, tmp_path)
    cfg = write_config(tmp_path / "c.yaml", {"scenes": {"bad": {"source": "folder", "path": str(folder)}}})
    target = f"{D}/floor1_h1.jpg"
    snakemake(tmp_path, target, configfile=cfg)
    photo = folder / "floor1.jpg"
    old = photo.stat()
    io.write_image(photo, io.read_image(photo)[:, ::-1])  # another photograph ...
    os.utime(photo, ns=(old.st_atime_ns, old.st_mtime_ns - 3600 * 10**9))  # ... an hour older (cp -p)
    proc = snakemake(tmp_path, target, "-n", configfile=cfg)
    assert "warps" in proc.stdout + proc.stderr and "Nothing to be done" not in proc.stdout + proc.stderr
    snakemake(tmp_path, target, configfile=cfg)
    proc = snakemake(tmp_path, target, "-n", configfile=cfg)  # and then it is up to date
    assert "Nothing to be done" in proc.stdout + proc.stderr


def test_a_second_run_in_a_busy_folder_is_refused(good_scene, tmp_path):
    folder = _folder_scene(good_scene, tmp_path)
    cfg = write_config(tmp_path / "c.yaml", {"scenes": {"bad": {"source": "folder", "path": str(folder)}}})
    with folder_held_by_another_process(tmp_path) as pid:
        proc = snakemake(tmp_path, f"{D}/floor1_h1.jpg", configfile=cfg, check=False)
    assert proc.returncode != 0
    assert f"another run (process {pid}) is building in this folder" in proc.stdout + proc.stderr
    assert not (tmp_path / D / "floor1_h1.jpg").exists()


def test_a_phone_photograph_turned_by_exif_builds_as_shown(good_scene, tmp_path):
    """floor2.jpg stored sideways with the EXIF tag that turns it back: the clicks, made on the
    image as viewers show it, give the same homography as the upright file."""
    folder = _folder_scene(good_scene, tmp_path)
    photo = folder / "floor2.jpg"
    upright = io.read_image(photo)
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(np.rot90(upright, 1)[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 100])
    photo.write_bytes(jpeg_with_orientation(buf.tobytes(), 6))
    cfg = write_config(tmp_path / "c.yaml", {"scenes": {"bad": {"source": "folder", "path": str(folder)}}})
    snakemake(tmp_path, f"{D}/sec2_3.mat", configfile=cfg)
    log = (tmp_path / "logs" / "bad" / "correspondences.log").read_text()
    assert "EXIF orientation 6" in log
    H = io.read_json(tmp_path / "results" / "bad" / "metrics" / "homography.json")["H"]
    H_ref = io.read_json(good_scene[0].parent / "metrics" / "homography.json")["H"]
    np.testing.assert_allclose(H, H_ref, rtol=1e-6, atol=1e-9)  # the same clicks on the same view


def test_floor_pairs_without_clicks_build_with_automatic_matches(good_scene, tmp_path):
    """floor2_floor3.csv removed and ``correspondences.floor2_floor3: auto``: the homography is
    fitted to automatic matches, scored against the rendered truth afterwards. (floor6 ->
    floor7 at this small size is a known failure, see README "Automatic floor pairs"; its
    accuracy is measured at the default size by benchmarks/matching_accuracy.py.)"""
    from pipeline.vision.detection import score_floor_homography

    folder = _folder_scene(good_scene, tmp_path)
    (folder / "correspondences" / "floor2_floor3.csv").unlink()
    cfg = write_config(
        tmp_path / "c.yaml",
        {"scenes": {"bad": {"source": "folder", "path": str(folder)}}, "correspondences": {"floor2_floor3": "auto"}},
    )
    snakemake(tmp_path, f"{D}/sec2_3.mat", configfile=cfg)
    truth = io.read_json(good_scene[0] / "truth" / "floore.json")
    shape = io.read_image(folder / "floor2.jpg").shape
    res = tmp_path / "results" / "bad" / "metrics"
    m = io.read_json(res / "correspondences.json")["floor2_floor3"]
    assert m["source"] == "auto" and m["n_inliers"] >= 20
    H_true = np.asarray(truth["homographies"]["floor3_from_floor2"])
    auto = score_floor_homography(np.asarray(io.read_json(res / "homography.json")["H"]), H_true, shape)
    clicked = score_floor_homography(np.asarray(io.read_json(good_scene[0].parent / "metrics" / "homography.json")["H"]), H_true, shape)
    assert auto < 2 * clicked  # as good as a dozen clicks, within a factor of 2 (measured: 1.4 px)
