"""Stage: checkerboard calibration (§4.1), extrinsics from ``check_ext.jpg`` (§4.2) and the
hummingbird's projection (§4.3) of seed 000.

Deliverables: ``sec4_1.mat`` (``k``), ``calibration_uncertainty.png`` (the projection
uncertainty across the image and the cross-validation of two halves of the views) and
``calibration_residuals.png`` (each view's RMS, the residual vectors, the corners' coverage);
for Floor-E scenes also ``sec4_2.mat`` (``R``, ``t``, ``M = K [R | t]``, board frame in mm)
and ``sec4_3.mat`` (``pt``, the hummingbird's pixel).
§4.3's question, which object the hummingbird hides, needs the objects detected in
``floor6.jpg``: the hummingbird stage answers it (:mod:`pipeline.stages.hummingbird`), so that
this stage runs beside the objects stage.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Literal, NamedTuple

from pydantic import Field, field_validator, model_validator

from pipeline import layout
from pipeline.config import Section
from pipeline.workflow.declare import (
    Memory,
    Stage,
    Work,
    deliverable,
    inputs_from,
    metrics,
    recording,
    scene_files,
    truth,
    work,
)

log = logging.getLogger("pipeline")

#: OpenCV's chessboard detectors need at least 3 inner corners (4 squares) on each side
MIN_SQUARES = 4
class CalibrationConfig(Section):
    """Checkerboard calibration, extrinsics and projection (seed 000 §4)."""

    #: the calibration photographs in the scene folder (the seed's check1..check8); letters
    #: match either case, so that a camera's .JPG is one too
    images_glob: str = "check[0-9]*.jpg"
    #: squares of the printed board (the seed's 5 x 7 squares of 30 mm); OpenCV's detectors need
    #: at least 3 inner corners, 4 squares, on each side
    squares_x: int = Field(5, ge=MIN_SQUARES, le=100)
    squares_y: int = Field(7, ge=MIN_SQUARES, le=100)
    square_mm: float = Field(30.0, gt=0.0, le=10000.0)
    #: the toolbox's sub-pixel window half-size (seed: winx = winy = 5), for a 640-px-wide
    #: image; it grows with wider ones
    winx: int = Field(5, ge=1, le=50)
    winy: int = Field(5, ge=1, le=50)
    #: ``sb``: OpenCV's sector-based detector (sub-pixel from the start); ``classic``: the
    #: quad-based one, several pixels off on small or strongly tilted boards
    detector: Literal["sb", "classic"] = "sb"
    #: boards are looked for in a copy of each view shrunk to this width (the detectors' time
    #: grows with the pixels); the corners are then refined in the full view
    max_width_px: int = Field(1280, ge=64, le=20000)
    distortion_model: Literal["none", "k1k2", "k1k2p1p2", "k1k2p1p2k3"] = "k1k2p1p2k3"
    #: corner order of the extrinsics view: ``marker``: corner 1 is the grid corner beside the
    #: board's red dot (needed when the pattern is symmetric under a half turn); ``opencv``:
    #: OpenCV's order as it comes
    corner_order: Literal["marker", "opencv"] = "marker"
    min_views: int = Field(3, ge=3, le=1000)
    #: refuse views whose boards all face the camera within this angle (deg, between the board's
    #: normal and the optical axis): a board parallel to the image plane leaves the focal length
    #: and the board's distance interchangeable (Sturm and Maybank 1999; Zhang 2000, section
    #: 3.3), so the fit is off while its standard deviations say it is precise (12 boards within
    #: 1.6 degrees of square-on, a 1280-px camera of f = 1100 px: fx 8.5 % off, sigma 0.04 px;
    #: within 4.8 degrees: 0.7 % off, with an honest sigma of 9 px). Tilt some views 20-45 degrees
    min_board_tilt_deg: float = Field(3.0, ge=0.0, lt=90.0)
    #: refuse a fit whose fx or fy has a standard deviation above this share of itself (%):
    #: boards held at one angle (parallel planes) or all turned about one axis leave the focal
    #: length weakly determined and biased (measured: parallel boards, sigma 5 %, fx 9 % off;
    #: one axis, 2.7 %, 7.6 % off), where good views give 0.1-0.3 % (the default world and ten
    #: generated rooms) and OpenCV's samples 0.09 %
    max_focal_std_pct: float = Field(2.0, gt=0.0, le=100.0)
    #: the hummingbird (board frame, mm): hovering 0.36 m above the floor in front of the blue can
    hummingbird_mm: tuple[float, float, float] = (288.5, 341.5, 355.0)
    #: M must map the board origin onto the detected corner 1 within this distance (this and
    #: the RMS limits below are for a 640-px-wide image, scaled with the width of larger ones)
    origin_check_tol_px: float = Field(1.0, gt=0.0, le=100.0)
    #: a fit with a larger RMS reprojection error is refused: corners of a sharp, flat board are
    #: found to 0.1-0.5 px (OpenCV's sample photographs: 0.42 px; the rendered world: 0.15 px at
    #: 640 x 480, 0.3 px at 320 x 240), while a board given with the wrong size or a mis-detected
    #: view gives several (the samples with 9 x 6 squares given for 10 x 7: 7 px). Errors in
    #: pixels grow with the resolution: raise it for large, soft photographs
    max_rms_px: float = Field(2.0, gt=0.0, le=1000.0)
    #: the same for any one view used: a single view is noisier than the whole (the samples'
    #: worst view with the quad detector: 1.2 px, three times their overall RMS)
    max_view_rms_px: float = Field(3.0, gt=0.0, le=1000.0)
    #: fx and fy must lie in this range, as multiples of the image width (f / w = 1 / (2 tan(hfov
    #: / 2))): from 0.2, below a fisheye's pinhole fit (about w / pi for 180 degrees), to 25, a
    #: 2.3-degree field of view (a 900 mm lens on a 36 mm wide sensor)
    focal_range_widths: tuple[float, float] = (0.2, 25.0)
    #: re-fit once without the views whose RMS exceeds ``outlier_rms_factor`` times the median
    #: view RMS and 0.5 px at 640 wide (named in the log and the metrics); off by default, since
    #: the seed calibrates from every view: then such a view is refused, named
    drop_outlier_views: bool = False
    #: three times the median: views whose corners are found well stay within 1.5 times (OpenCV's
    #: samples with the sector detector: 1.3 times at most), while the quad detector's misplaced
    #: corners in the samples' left02.jpg give 6 times
    outlier_rms_factor: float = Field(3.0, gt=1.0, le=100.0)
    #: the distance (from the camera, m) at which the projection uncertainty is mapped besides
    #: infinity: Floor-E's floor in front of it, the floor6 objects and the hummingbird, lies
    #: about 1 m away (the boards of check1..8 at 0.3 m); metres are converted to the board's
    #: units by ``square_mm``
    uncertainty_distance_m: float = Field(1.0, gt=0.0, le=1e6)
    #: grid points (columns, rows) of the uncertainty and cross-validation maps: the maps vary
    #: over tens of pixels, which 40 x 30 resolves at any image size, in milliseconds
    uncertainty_grid: tuple[int, int] = (40, 30)
    #: the cross-validation agrees when the halves' RMS difference is at most this many times
    #: what their uncertainties predict: with Gaussian corner noise alone (the rendered world's
    #: 8 board poses in each half, 300 draws) the ratio has an RMS of 1.0, a median of 0.6, and
    #: stays below 3.5 in 99 % of draws (a difference of two draws has few degrees of freedom)
    cross_validation_tolerance: float = Field(3.5, gt=1.0, le=100.0)
    #: the hummingbird stage refuses a §3.3 floor frame (floor6_world.csv's X, Y) whose scale
    #: differs from the calibrated board's by more than this fraction: coordinates in
    #: centimetres, millimetres or feet, or a wrong square_mm (the default world's clicked frame:
    #: 0.7 % off; generated worlds in benchmarks/README.md)
    frames_scale_tol: float = Field(0.1, gt=0.0, le=10.0)
    #: the same two frames on floor6's floor, once the similarity between them is fitted (the
    #: scale is frames_scale_tol's): their RMS disagreement at most this share of the points'
    #: spread, else a frame is refused as mirrored or bent (X and Y swapped, clicks on the wrong
    #: tile corners, an unmarked board's corner 1 taken at another corner: a mirror gives about
    #: 1). The default world's: 0.67 %; generated worlds in benchmarks/README.md
    frames_disagreement_tol: float = Field(0.25, gt=0.0, le=1.0)


    @field_validator("images_glob")
    @classmethod
    def _glob_inside_the_scene(cls, pattern: str) -> str:
        parts = Path(pattern).parts
        if not pattern.strip() or Path(pattern).is_absolute() or pattern.startswith("~") or ".." in parts:
            raise ValueError(
                "expected a pattern inside the scene folder, such as 'check[0-9]*.jpg' or 'views/*.jpg' "
                "(point the scene's path at the folder instead)"
            )
        return pattern

    @field_validator("uncertainty_grid")
    @classmethod
    def _grid_size(cls, grid: tuple[int, int]) -> tuple[int, int]:
        if not all(2 <= n <= 400 for n in grid):
            raise ValueError(f"expected 2 to 400 points on each side, got {list(grid)}")
        return grid

    @model_validator(mode="after")
    def _focal_range(self):
        lo, hi = self.focal_range_widths
        if not 0.0 < lo < hi:
            raise ValueError(f"focal_range_widths: expected 0 < low < high, got [{lo:g}, {hi:g}]")
        return self



def _views(ctx) -> list[str]:
    """The checkerboard photographs: the rendered check1..8, or the folder's glob matches (the
    pattern itself where nothing matches, so that the missing-input message shows it)."""
    if ctx.synthetic:
        return list(layout.CHECKS)
    pattern = ctx.section("calibration").images_glob
    base = Path(ctx.scene_dir)
    found = sorted(str(p.relative_to(base)) for p in base.glob(any_case(pattern)) if p.is_file())
    return found or [pattern]


def _other_case(c: str) -> str:
    """``c`` in the other case, or ``""`` where it has none of one character."""
    o = c.lower() if c.isupper() else c.upper()
    return o if len(o) == 1 and o != c else ""


def _any_case_set(body: str) -> str:
    """The characters of a ``[...]`` set (without its brackets and ``!``) with each letter and
    each range of letters in the other case too (``a-z`` -> ``a-zA-Z``)."""
    out, k = [], 0
    while k < len(body):
        if k + 2 < len(body) and body[k + 1] == "-":
            a, b = body[k], body[k + 2]
            out.append(f"{a}-{b}")
            if _other_case(a) and _other_case(b) and a.isupper() == b.isupper():
                out.append(f"{_other_case(a)}-{_other_case(b)}")
            k += 3
        else:
            out.append(body[k] + _other_case(body[k]))
            k += 1
    return "".join(out)


def any_case(pattern: str) -> str:
    """``pattern`` with each letter matching either case (``*.jpg`` -> ``*.[jJ][pP][gG]``,
    ``[!c]`` -> ``[!cC]``), so that a camera's ``IMG_0001.JPG`` is not left out of ``*.jpg``
    (Python 3.11's ``Path.glob`` has no ``case_sensitive``)."""
    out, k = [], 0
    while k < len(pattern):
        c = pattern[k]
        if c == "[":
            end = k + 1 + (pattern[k + 1 : k + 2] == "!")
            end = pattern.find("]", end + 1)  # a ']' first in the set is one of its characters
            if end < 0:
                out.append("[[]")  # a '[' that opens no set is itself
                k += 1
                continue
            neg = pattern[k + 1 : k + 2] == "!"
            out.append("[" + "!" * neg + _any_case_set(pattern[k + 1 + neg : end]) + "]")
            k = end + 1
            continue
        if _other_case(c):
            out.append(f"[{c}{_other_case(c)}]")
        else:
            out.append(c)
        k += 1
    return "".join(out)


def _floore(ctx) -> bool:
    return ctx.kind == "floore"


def _floore_only(name: str):
    return deliverable(lambda ctx: [name] if _floore(ctx) else [], single=True)


def _floore_file(name: str):
    def resolve(ctx):
        return [ctx.scene_path(name)] if _floore(ctx) else []

    return resolve


STAGE = Stage(
    name="calibration",
    run="pipeline.stages.calibration:run",
    config={"calibration": CalibrationConfig},
    kinds=("floore", "calibration"),
    inputs={
        "views": scene_files(_views),
        "ext": inputs_from(_floore_file(layout.CHECK_EXT), many=False, scene=True),
        "truth": truth(layout.TRUTH_CALIBRATION),
    },
    outputs={
        "k": deliverable("sec4_1.mat"),
        "uncertainty": deliverable(
            "calibration_uncertainty.png", caption="calibration_uncertainty.rst", section="000 §4.1 calibration"
        ),
        "residuals": deliverable(
            "calibration_residuals.png", caption="calibration_residuals.rst", section="000 §4.1 calibration"
        ),
        "ext": _floore_only("sec4_2.mat"),
        "pt": _floore_only("sec4_3.mat"),
        # the calibrated camera, and where floor6's camera stands on the floor (Floor-E scenes)
        "camera": work("camera.json"),
        "metrics": metrics(),
        "rrd": recording(),
    },
    memory=Memory(400, 60),
    work=Work(2.0, 0.55),  # 1.8 s at 0.3 MP, 6.5-8.8 s at 11 MP (benchmarks/README.md)
)


def detect(path: Path, cfg: CalibrationConfig, *, fix_corner_1: bool = False, size: tuple[int, int] | None = None):
    """The image and its board corners (``None`` when no board is found). The corner order
    only matters where the board defines a frame (``check_ext``): a half-turned order of a
    symmetric board is just another valid pose for the intrinsics. With ``size``, an image of
    another ``(width, height)`` is refused before its board is looked for."""
    from pipeline import io
    from pipeline.vision.calibration import board_corners, check_image_size

    gray = io.read_image(path, color=False)
    if size is not None:
        check_image_size((gray.shape[1], gray.shape[0]), size, str(path))
    inner = (cfg.squares_x - 1, cfg.squares_y - 1)
    if not (fix_corner_1 and cfg.corner_order == "marker"):
        return gray, board_corners(gray, inner, (cfg.winx, cfg.winy), cfg.detector, max_width_px=cfg.max_width_px)
    img = io.read_image(path)  # the red marker needs colour
    return img, board_corners(
        img, inner, (cfg.winx, cfg.winy), cfg.detector, marker_order=True, source=str(path), max_width_px=cfg.max_width_px
    )


class Fit(NamedTuple):
    """The intrinsics and what they were fitted from: board points, the views used ``(file,
    image, corners)``, the names of the views without a board and of those dropped as outliers
    (with their RMS in the first fit), the image size and the calibration."""

    obj: Any
    views: list
    skipped: list[str]
    dropped: dict[str, float]
    size: tuple[int, int]
    cal: Any


def intrinsics(files: list[Path], cfg: CalibrationConfig, source: str = "the scene folder") -> Fit:
    """Detect the board in every view, calibrate, optionally drop outlier views and re-fit
    once, and refuse an implausible fit (with a hint when the views show a board of another
    size), views whose boards all face the camera square-on, or a fit whose focal length they
    leave uncertain."""
    from pipeline.common.board import board_points
    from pipeline.common.camera import px_scale
    import numpy as np

    from pipeline.vision.calibration import (
        CalibrationError,
        FitLimits,
        board_tilts_deg,
        calibrate,
        fit_problems,
    )

    files = [f for f in files if f.is_file()]
    if not files:
        raise CalibrationError(f"{source}: no file matches calibration.images_glob = {cfg.images_glob!r}")
    obj = board_points((cfg.squares_x - 1, cfg.squares_y - 1), cfg.square_mm)
    views, skipped, size = [], [], None
    for f in files:
        img, corners = detect(f, cfg, size=size)  # a view of another size than the first is refused (check_image_size)
        if size is None:
            size = (img.shape[1], img.shape[0])
        if corners is None:
            log.warning("%s: board not found; view skipped", f.name)
            skipped.append(f.name)
            continue
        views.append((f, img, corners))
    scale = px_scale(size[0])
    _refuse_repeated_views(views, scale)
    if len(views) < cfg.min_views:
        raise CalibrationError(
            f"{len(views)} usable view(s) of {len(files)} ({', '.join(skipped) or 'none'} without a board); "
            f"calibration.min_views = {cfg.min_views} are needed" + _board_hint(files, cfg, len(views))
        )
    cal = calibrate([obj] * len(views), [v[2] for v in views], size, cfg.distortion_model)
    n_found, dropped = len(views), {}
    if cfg.drop_outlier_views:
        views, cal, dropped = _drop_outliers(obj, views, size, cal, cfg, scale)
    else:
        _refuse_outliers(views, cal, cfg, scale)
    limits = FitLimits(cfg.max_rms_px, cfg.max_view_rms_px, cfg.focal_range_widths, px_scale=scale)
    problems = fit_problems(cal, size, limits, [v[0].name for v in views])
    if problems:
        hint = _board_hint(files, cfg, n_found) or (
            "; likely cause: the board in the images is not the one in the config (calibration.squares_x, "
            "squares_y), a view is mis-detected, or the views differ in zoom or focus"
        )
        raise CalibrationError(
            f"implausible calibration from {len(views)} of {len(files)} views: {'; '.join(problems)}{hint}"
        )
    tilts = board_tilts_deg(cal.rvecs)
    if tilts.max() < cfg.min_board_tilt_deg:
        steepest = views[int(np.argmax(tilts))][0].name
        raise CalibrationError(
            f"every view's board faces the camera within {tilts.max():.1f} degrees of square-on (the steepest: "
            f"{steepest}), under calibration.min_board_tilt_deg = {cfg.min_board_tilt_deg:g}: a board parallel to the "
            "image leaves the focal length and its distance interchangeable, so the fit would be off however small its "
            "error; take some views with the board tilted 20-45 degrees (about either edge)"
        )
    rel = 100.0 * np.asarray(cal.std_K[:2]) / np.array([cal.K[0, 0], cal.K[1, 1]])
    if not rel.max() <= cfg.max_focal_std_pct:  # NaN too: OpenCV could not tell the uncertainty
        raise CalibrationError(
            f"the views leave the focal length uncertain: fx {cal.K[0, 0]:.1f} +- {rel[0]:.1f} %, fy {cal.K[1, 1]:.1f} +- "
            f"{rel[1]:.1f} % (1 sigma), more than calibration.max_focal_std_pct = {cfg.max_focal_std_pct:g}: boards held at one "
            "angle (parallel planes) or all turned about one axis do not fix it (Sturm and Maybank 1999), and such a fit is "
            "biased as well; take views with the board tilted 20-45 degrees about either edge, in different directions"
        )
    log.info(
        "calibrated from %d views: RMS %.3f px, fx %.2f, fy %.2f; boards tilted %.0f-%.0f degrees from square-on",
        len(views), cal.rms_px, cal.K[0, 0], cal.K[1, 1], tilts.min(), tilts.max(),
    )  # fmt: skip
    return Fit(obj, views, skipped, dropped, size, cal)


#: two views whose board corners lie within this RMS distance of each other (px at 640 wide)
#: show one pose: a copy of a photograph, or two shots of a board that did not move (the
#: detector's own noise between two such shots is a few hundredths of a pixel)
REPEATED_VIEW_PX = 0.25


def _refuse_repeated_views(views: list, scale: float) -> None:
    """Refuse two views of one board pose: a calibration counts each view as new evidence, so
    a copy (``check2 (copy).jpg``, picked up by ``images_glob``) makes its uncertainty look
    smaller than it is and adds nothing to the fit. Corners are compared in both orders (an
    unmarked board's may run from the other end)."""
    import numpy as np

    from pipeline.vision.calibration import CalibrationError

    for b in range(1, len(views)):
        for a in range(b):
            ca, cb = views[a][2].reshape(-1, 2), views[b][2].reshape(-1, 2)
            d = min(float(np.sqrt(np.mean(np.sum((ca - c) ** 2, axis=1)))) for c in (cb, cb[::-1]))
            if d <= REPEATED_VIEW_PX * scale:
                raise CalibrationError(
                    f"{views[b][0]}: the board lies where it does in {views[a][0].name} (its corners within {d:.3f} px "
                    "RMS): the same photograph twice, or two shots of a board that did not move. A view adds to the "
                    "calibration only from another pose: remove one, or narrow calibration.images_glob"
                )


def _board_hint(files: list[Path], cfg: CalibrationConfig, n_found: int) -> str:
    """``"; <hint>"`` when the views show a board of another size than the configured one in
    many of them (read again, one at a time), else ``""``."""
    from pipeline import io
    from pipeline.vision.calibration import board_size_hint, seen_board_sizes

    given = (cfg.squares_x, cfg.squares_y)
    seen = seen_board_sizes((io.read_image(f, color=False) for f in files), max_width_px=cfg.max_width_px)
    # in the given size's orientation (the detectors find a board either way round)
    counts = {(s if given[0] >= given[1] else s[::-1]): n for s, n in seen.items()}
    counts = {s: n for s, n in counts.items() if s != given and min(s) >= MIN_SQUARES}
    hint = board_size_hint(given, n_found, counts, len(files))
    return f"; {hint}" if hint else ""


#: a view is an outlier only above this RMS too (px at 640 wide): the top of what the corners
#: of a sharp, flat board give (``max_rms_px``'s note), so that views all found to a few
#: hundredths of a pixel are not refused for differing by a few times
OUTLIER_FLOOR_PX = 0.5


def _refuse_outliers(views: list, cal, cfg: CalibrationConfig, scale: float) -> None:
    """Refuse a fit in which a view's RMS exceeds ``outlier_rms_factor`` times the median view's
    (and :data:`OUTLIER_FLOOR_PX`): one blurred, shaken or mis-detected view pulls every
    parameter, while the absolute limits still pass it (``calibration.drop_outlier_views``
    re-fits without such views instead)."""
    import numpy as np

    from pipeline.vision.calibration import CalibrationError

    rms = cal.per_view_rms_px
    median = float(np.median(rms))
    out = _outliers(rms, cfg, scale)
    if out:
        listed = ", ".join(f"{views[k][0]} ({rms[k]:.2f} px, {rms[k] / median:.1f} times)" for k in out)
        detector = (
            " (or try calibration.detector: sb: the classic quad detector misplaces corners more often)"
            if cfg.detector == "classic"
            else ""
        )
        raise CalibrationError(
            f"{listed}: the RMS reprojection error is more than calibration.outlier_rms_factor = "
            f"{cfg.outlier_rms_factor:g} times the median view's {median:.3f} px (and above {OUTLIER_FLOOR_PX * scale:.2f} px, "
            "what a sharp, flat board reaches): a blurred or shaken photograph, a bent board or misplaced corners, which "
            "pull the whole calibration. Take the view again or leave it out, or set calibration.drop_outlier_views: true "
            f"to calibrate without such views{detector}"
        )


def _outliers(rms, cfg: CalibrationConfig, scale: float) -> list[int]:
    """The views whose RMS exceeds ``outlier_rms_factor`` times the median and
    :data:`OUTLIER_FLOOR_PX` (times ``scale``, the image width over 640): the views refused,
    or with ``drop_outlier_views`` dropped."""
    from pipeline.vision.calibration import outlier_views

    return [k for k in outlier_views(rms, cfg.outlier_rms_factor) if rms[k] > OUTLIER_FLOOR_PX * scale]


def _drop_outliers(obj, views: list, size, cal, cfg: CalibrationConfig, scale: float):
    """The views, calibration and dropped views ``{name: RMS}`` after one re-fit without the
    views whose RMS exceeds ``outlier_rms_factor`` times the median (:func:`_outliers`;
    ``scale``: the image width over 640)."""
    import numpy as np

    from pipeline.vision.calibration import CalibrationError, calibrate

    out = _outliers(cal.per_view_rms_px, cfg, scale)
    if not out:
        return views, cal, {}
    dropped = {views[k][0].name: cal.per_view_rms_px[k] for k in out}
    median = float(np.median(cal.per_view_rms_px))
    listed = ", ".join(f"{n} ({e:.2f} px)" for n, e in dropped.items())
    log.info(
        "dropped %d outlier view(s), RMS above %g x the median %.3f px: %s",
        len(out),
        cfg.outlier_rms_factor,
        median,
        listed,
    )
    kept = [v for k, v in enumerate(views) if k not in out]
    if len(kept) < cfg.min_views:
        raise CalibrationError(
            f"dropping the outlier views {listed} (calibration.drop_outlier_views) leaves {len(kept)}; "
            f"calibration.min_views = {cfg.min_views} are needed"
        )
    return kept, calibrate([obj] * len(kept), [v[2] for v in kept], size, cfg.distortion_model), dropped


def run(job) -> None:
    from pipeline import io
    from pipeline.vision.calibration import board_tilts_deg, score_intrinsics, uncertainty

    cfg: CalibrationConfig = job.config["calibration"]
    i, o = job.inputs, job.outputs
    fit = intrinsics(i.views, cfg, str(i.views[0].parent) if i.views else "the scene folder")
    cal = fit.cal
    metrics = {
        "n_views": len(fit.views),
        "skipped_views": fit.skipped,
        "dropped_views": fit.dropped,
        "rms_reprojection_px": cal.rms_px,
        "per_image_rms_px": {f.name: e for (f, _, _), e in zip(fit.views, cal.per_view_rms_px)},
        "board_tilt_deg": {f.name: t for (f, _, _), t in zip(fit.views, board_tilts_deg(cal.rvecs))},
        "k": cal.K,
        "distortion": cal.dist,
        "distortion_model": cfg.distortion_model,
        **uncertainty(cal),
        "image_size": list(fit.size),
    }
    truth = io.read_json(i.truth) if i.truth else None
    if truth:
        metrics.update(score_intrinsics(cal.K, truth))
    quality, figures = assess_quality(cfg, fit, metrics, truth)
    ext = extrinsics_and_projection(job, cfg, fit, metrics, truth) if i.ext else None
    io.write_mat(o.k, {"k": cal.K})
    for name, image in figures.items():
        if getattr(o, name):
            io.write_image(getattr(o, name), image)
    if ext is not None:
        io.write_mat(o.ext, ext["mat_ext"])
        io.write_mat(o.pt, ext["mat_pt"])
    io.write_json(o.camera, camera_file(cal, fit.size, ext))
    io.write_json(o.metrics, metrics)
    _record(job, cfg, fit.obj, fit.views, fit.size, cal, ext, quality, figures)


def camera_file(cal, size, ext: dict | None) -> dict:
    """The calibrated camera for later stages: ``K``, OpenCV's distortion coefficients, the
    image size, and (with check_ext) ``floor6_pose``: ``R``, ``t_m`` of floor6's camera from the
    frame of the board lying on the floor (metres; the board plane is the floor)."""
    out = {"K": cal.K, "dist": cal.dist, "image_size": list(size), "floor6_pose": None}
    if ext is not None:
        out["floor6_pose"] = {"R": ext["mat_ext"]["R"], "t_m": ext["mat_ext"]["t"].ravel() / 1000.0, "frame": "check_ext board"}
    return out


def assess_quality(cfg: CalibrationConfig, fit: Fit, metrics: dict, truth_cal: dict | None):
    """The projection uncertainty, coverage and cross-validation of the fit, and its error
    against the true camera where there is one (into ``metrics``), and their figures
    ``{"uncertainty": ..., "residuals": ...}`` (RGB arrays)."""
    import numpy as np

    from pipeline.vision.calibration_figures import residuals_figure, uncertainty_figure
    from pipeline.vision.calibration_uncertainty import assess, reprojection_residuals

    cal, corners, names = fit.cal, [v[2] for v in fit.views], [v[0].name for v in fit.views]
    quality = assess(
        fit.obj, corners, fit.size, cal, cfg.distortion_model,
        distance_m=cfg.uncertainty_distance_m, board_units_per_m=1000.0, grid=cfg.uncertainty_grid,
        min_views=cfg.min_views, tolerance=cfg.cross_validation_tolerance,
        truth=(truth_cal["camera"]["K"], truth_cal["camera"]["dist"]) if truth_cal else None,
    )  # fmt: skip
    metrics.update(quality.metrics(names))
    u = metrics["projection_uncertainty_px"]
    log.info(
        "projection uncertainty (worst direction): centre %.3f px, worst %.3f px at infinity; %.3f, %.3f px at %g m",
        u["at_infinity"]["centre"], u["at_infinity"]["worst"], u["at_distance"]["centre"],
        u["at_distance"]["worst"], cfg.uncertainty_distance_m,
    )  # fmt: skip
    if metrics["regions_without_corners"]:
        log.info("no corners in the image's %s: the calibration there is extrapolated", ", ".join(metrics["regions_without_corners"]))
    cross = metrics["cross_validation"]
    if quality.cross:
        log.info(
            "cross-validation of the halves: RMS difference %.3f px, %.2f x the predicted at infinity, %.2f x at %g m (%s: at most %g)",
            cross["diff_rms_px"], cross["ratio"]["at_infinity"], cross["ratio"]["at_distance"], cfg.uncertainty_distance_m,
            "agrees" if cross["agrees"] else "does not agree", cfg.cross_validation_tolerance,
        )  # fmt: skip
    else:
        log.info("cross-validation skipped: %s", cross["skipped"])
    residuals = reprojection_residuals(fit.obj, corners, cal)
    figures = {
        "uncertainty": uncertainty_figure(quality.maps, quality.cross, fit.size, np.vstack(corners)),
        "residuals": residuals_figure(
            names, cal.per_view_rms_px, corners, residuals, fit.size, quality.counts, fit.dropped,
            cfg.outlier_rms_factor if cfg.drop_outlier_views else None,
        ),
    }  # fmt: skip
    return quality, figures


def extrinsics_and_projection(job, cfg: CalibrationConfig, fit: Fit, metrics: dict, truth: dict | None) -> dict:
    """§4.2-4.3: the board pose in check_ext, ``M`` and the hummingbird's pixel (scored against
    the calibration's truth where there is one); refused when check_ext's size is not the
    calibration views' or the origin check fails."""
    import numpy as np

    from pipeline.common.camera import px_scale
    from pipeline.common.projective import rms
    from pipeline.vision.calibration import (
        CalibrationError,
        board_pose,
        check_origin,
        check_printed_side,
        project,
        score_extrinsics,
    )

    obj, K, dist = fit.obj, fit.cal.K, fit.cal.dist
    img, corners = detect(job.inputs.ext, cfg, fix_corner_1=True, size=fit.size)
    if corners is None:
        raise CalibrationError(f"{job.inputs.ext}: board not found; the extrinsics need it")
    R, t = board_pose(obj, corners, K, dist)
    if cfg.corner_order == "marker":  # OpenCV's own order has Z into the board
        check_printed_side(R, t, (cfg.squares_x, cfg.squares_y), str(job.inputs.ext))
    M = K @ np.hstack([R, t[:, None]])
    origin_px = project(np.zeros((1, 3)), R, t, K, dist)[0]
    origin_err = float(np.linalg.norm(origin_px - corners[0]))
    pose_rms = rms(np.linalg.norm(project(obj, R, t, K, dist) - corners, axis=1))
    check_origin(origin_err, cfg.origin_check_tol_px, pose_rms, str(job.inputs.ext), px_scale(img.shape[1]))
    metrics.update(
        R=R, t_mm=t, M=M, origin_to_corner1_px=origin_err, origin_check_tol_px=cfg.origin_check_tol_px,
        origin_check_passed=True, ext_pose_rms_px=pose_rms,
    )  # fmt: skip
    if truth:
        metrics.update(score_extrinsics(R, t, truth))
    hb = np.asarray(cfg.hummingbird_mm, dtype=np.float64)
    pt = project(hb[None], R, t, K, dist)
    metrics["hummingbird_mm"] = hb
    metrics["hummingbird_px"] = pt[0]
    log.info("the hummingbird projects to (%.1f, %.1f) px", pt[0][0], pt[0][1])
    return {
        "img": img, "corners": corners, "pt": pt, "hb_cam": R @ hb + t,
        "mat_ext": {"R": R, "t": t.reshape(3, 1), "M": M}, "mat_pt": {"pt": pt[0]},
    }  # fmt: skip


def _record(job, cfg, obj, views, size, cal, ext, quality, figures) -> None:
    import cv2
    import numpy as np

    from pipeline import record
    from pipeline.common.camera import PinholeCamera
    from pipeline.vision.calibration import project

    stage, K, dist = job.stage, cal.K, cal.dist
    maps = {"uncertainty_infinity": quality.maps[0], "uncertainty_distance": quality.maps[1]}
    panels = [v[0].stem for v in views] + list(maps) + [f"figure_{name}" for name in figures]
    blueprint = record.image_views(stage, panels, with_world=True)
    with record.recording(job.outputs.rrd, scene=job.scene, stage=stage, blueprint=blueprint) as rec:
        all_corners = np.vstack([v[2] for v in views])
        for key, m in maps.items():
            where = "at infinity" if m.distance is None else f"at {cfg.uncertainty_distance_m:g} m"
            what = f"projection uncertainty {where}, worst-direction standard deviation"
            record.log_value_map(rec, f"/{stage}/{key}/image", m.std_px, size, unit="px", what=what)
            record.log_points(rec, f"/{stage}/{key}/image/corners", all_corners, color=record.COLORS["error"], radius=1.0)
        for name, image in figures.items():
            record.log_image(rec, f"/{stage}/figure_{name}/image", image)
        record.log_camera(rec, "/world/camera/calibrated", PinholeCamera(K=K, R=np.eye(3), t=np.zeros(3), width=size[0], height=size[1]))
        boards = []
        for (f, img, corners), rv, tv in zip(views, cal.rvecs, cal.tvecs):
            R, _ = cv2.Rodrigues(rv)
            reproj = project(obj, R, tv.ravel(), K, dist)
            record.log_image(rec, f"/{stage}/{f.stem}/image", img)
            record.log_points(rec, f"/{stage}/{f.stem}/image/detected", corners, radius=2.0)
            record.log_points(rec, f"/{stage}/{f.stem}/image/reprojected", reproj, color=record.COLORS["predicted"], radius=1.5)
            boards.append((obj @ R.T + tv.ravel()) / 1000.0)  # camera frame, metres
        record.log_board_poses(rec, "/world/camera/calibrated/boards", boards, (cfg.squares_x - 1, cfg.squares_y - 1))
        if ext is not None:
            corners_ext = ext["corners"]
            record.log_image(rec, f"/{stage}/check_ext/image", ext["img"])
            labels = ["1"] + [""] * (len(corners_ext) - 1)
            record.log_points(rec, f"/{stage}/check_ext/image/corners", corners_ext, radius=2.0, labels=labels)
            record.log_points(rec, f"/{stage}/check_ext/image/hummingbird", ext["pt"], color=(255, 0, 255), radius=6.0, labels=["hummingbird"])
            record.log_points3d(rec, "/world/camera/calibrated/hummingbird", ext["hb_cam"][None] / 1000.0, color=(255, 0, 255))
