"""Stage: the overhead view of ``floor2.jpg`` from its square tiles (seed 000 §2.3.1).

Reads floor2's tile corners, ``correspondences/floor2_tiles.csv`` (``x,y,i,j``) or, with
``correspondences.floor2_tiles: auto``, the tile lattice found in its grout lines
(:mod:`pipeline.vision.lattice`), and checks them. Deliverable: ``floor2_to_top.jpg``, the floor
around the tile corners seen from above at ``overhead.px_per_m``, world ``X`` right and ``Y`` up.
"""

from __future__ import annotations

import logging

from pydantic import Field

from pipeline import layout
from pipeline.config import JpegQuality, MaxOutputPixels, Section
from pipeline.workflow.declare import (
    Memory,
    Stage,
    Work,
    deliverable,
    metrics,
    recording,
    scene_file,
    truth,
)
from pipeline.stages.correspondences import CorrespondencesConfig, clicked_file

log = logging.getLogger("pipeline")

class OverheadConfig(Section):
    """Top-down view of ``floor2.jpg`` from its square tiles (seed §2.3.1)."""

    #: resolution of the top view
    px_per_m: float = Field(400.0, gt=1.0, le=10000.0)
    #: floor margin shown around the clicked tile corners
    margin_m: float = Field(0.31, ge=0.0, le=20.0)
    refine: bool = True
    max_output_pixels: MaxOutputPixels = 40_000_000
    jpeg_quality: JpegQuality = 95
    #: clicked tile corners further off than this (px at 640 wide) from the image of a floor of
    #: square tiles are refused: the RMS the best homography of the tiles' corners into floor2
    #: leaves on them (for its 8 parameters), or one corner more than 4 times this off it
    #: (:func:`pipeline.stages._inputs.refuse_loose_clicks`), naming the corner
    #: without which the others agree (a corner given its neighbour's i or j). The default
    #: world's 12 corners (0.5 px of noise): 0.89 px; with one a tile off: 3.9 px at least, 18 px
    #: at the median (38 of 40 such sets refused). A lens that bends straight lines adds its
    #: own: 1 px clicks through k1 = -0.1 at 640 wide, 3.9-4.4 px; -0.2, 8-15 px
    max_corner_rms_px: float = Field(6.0, gt=0.0, le=100.0)



STAGE = Stage(
    name="overhead",
    run="pipeline.stages.overhead:run",
    config={"overhead": OverheadConfig, "correspondences": CorrespondencesConfig},
    scene_fields=("tile_size_m",),
    inputs={
        "floor2": scene_file(layout.FLOOR2),
        "tiles": clicked_file("floor2_tiles", layout.FLOOR2_TILES),
        "truth": truth(layout.TRUTH_FLOORE),
    },
    outputs={
        "top": deliverable("floor2_to_top.jpg", caption="overhead.rst", section="000 §2.3.1 overhead"),
        "metrics": metrics(),
        "rrd": recording(),
    },
    memory=Memory(400, 110),
    work=Work(0.1, 0.015),  # 0.1 s at 0.3 MP, 0.3 s at 11 MP (benchmarks/README.md)
)


def run(job) -> None:
    from pipeline import io
    from pipeline.common.projective import rms
    from pipeline.stages._inputs import load_tile_corners
    from pipeline.vision.geometry import collinearity
    from pipeline.vision.overhead import fit_top_view, score_top_view
    from pipeline.vision.warp import warp_to_canvas

    cfg: OverheadConfig = job.config["overhead"]
    corr = job.config["correspondences"]
    tile = float(job.scene_fields["tile_size_m"])
    img = io.read_image(job.inputs.floor2)
    if job.inputs.tiles is None:
        xy, ij, tiles_stats = tile_lattice(job.inputs.floor2, img, corr)
        clicks = {"source": f"the tile lattice of {job.inputs.floor2.name}", "method": "auto"}
    else:
        xy, ij = load_tile_corners(job.inputs.tiles, img.shape, corr)
        tiles_stats, clicks = {"source": "manual"}, {"source": str(job.inputs.tiles), "method": "manual"}
        log.info("%s: %d valid tile corners", job.inputs.tiles.name, len(xy))
        # first: a degenerate set is named with its file
        check_corners(xy, ij, tile, img.shape[1], cfg.max_corner_rms_px, clicks["source"])
    view = fit_top_view(
        xy, ij, tile_size_m=tile, px_per_m=cfg.px_per_m, margin_m=cfg.margin_m, max_pixels=cfg.max_output_pixels, refine=cfg.refine
    )
    H = view.H_top_from_img
    top, valid = warp_to_canvas(img, H, view.canvas, reference_point=xy.mean(axis=0))
    log.info("top view %d x %d px at %.0f px/m from %d tile corners", view.canvas.width, view.canvas.height, cfg.px_per_m, len(xy))

    metrics = {
        "tiles": {**tiles_stats, "n_points": len(xy), "spread_ratio": collinearity(xy)},
        "n_points": len(xy),
        "corner_residual_rms_m": rms(view.fit.residuals_px),
        "H_world_from_img": view.H_world_from_img,
        "H_top_from_img": H,
        "px_per_m": cfg.px_per_m,
        "canvas": {"width": view.canvas.width, "height": view.canvas.height},
        "covered_pct": 100.0 * float(valid.mean()),
    }
    truth = io.read_json(job.inputs.truth) if job.inputs.truth else None
    metrics["tiles_method"] = clicks["method"]
    if truth is not None or metrics["tiles_method"] == "manual":
        metrics.update(score_top_view(view, xy, ij, tile, cfg.px_per_m, truth, "floor2"))
        if metrics["tile_squareness_tiles"]:
            log.info(
                "tile squareness error %.4f over %d tiles (%s corners)",
                metrics["tile_squareness_error"],
                metrics["tile_squareness_tiles"],
                metrics["tile_squareness_source"],
            )
        else:
            log.info("tile squareness not measured: no tile has all four of its corners among the %s ones", metrics["tile_squareness_source"])
    else:  # the lattice's own corners are squares of its homography by construction: no check
        log.info("tile squareness not measured: the corners are the tile lattice's own (no truth to score them against)")
    io.write_image(job.outputs.top, top, jpeg_quality=cfg.jpeg_quality)
    io.write_json(job.outputs.metrics, metrics)
    _record(job, img, top, xy, ij, view, tile)


def tile_lattice(path, img, cfg: CorrespondencesConfig):
    """``(xy, ij, stats)``: floor2's tile corners from its tile lattice, refused with the file's
    name when none is found."""
    from pipeline.errors import DegenerateGeometryError
    from pipeline.vision.lattice import LatticeNotFoundError, find_tile_lattice

    try:
        lat = find_tile_lattice(img, cfg.lattice.settings())
    except LatticeNotFoundError as e:
        raise DegenerateGeometryError(
            f"{path}: no tile lattice found: {e} (correspondences.floor2_tiles: auto needs a floor of square tiles with "
            f"visible grout; click the corners into {layout.FLOOR2_TILES} instead)"
        ) from None
    if len(lat.xy) < 4:
        raise DegenerateGeometryError(
            f"{path}: the tile lattice shows {len(lat.xy)} tile corner(s) with both grout lines seen, at least 4 needed"
        )
    log.info(
        "%s: tile lattice of %d and %d grout lines (%s grout, %d and %d segments), %d corners; fit RMS %.2f px over %d grout points",
        path.name, *lat.n_lines, lat.grout, *lat.n_segments, len(lat.xy), lat.rms_px, lat.n_points,
    )  # fmt: skip
    stats = {"source": "auto", "n_lines": list(lat.n_lines), "n_segments": list(lat.n_segments), "grout": lat.grout,
             "lattice_rms_px": lat.rms_px, "n_grout_points": lat.n_points}  # fmt: skip
    return lat.xy, lat.ij, stats


def check_corners(xy, ij, tile: float, width: int, max_rms: float, source: str) -> None:
    """Refuse clicked tile corners (``xy`` px of a view ``width`` px wide, tile indices ``ij``,
    tiles of ``tile`` m) further off than ``max_rms`` px at 640 wide from the image of square
    tiles, or one of them more than 4 times that off their fit
    (:func:`pipeline.stages._inputs.refuse_loose_clicks`). The error is measured in the
    image, where the clicks were made: on the floor, a corner far away, where a tile is a few
    pixels tall, would count for more than its clicks can be right to."""
    import cv2
    import numpy as np

    from pipeline.errors import DegenerateGeometryError, InputFileError
    from pipeline.stages._inputs import refuse_loose_clicks
    from pipeline.vision.geometry import estimate_homography, transfer_errors

    floor = np.asarray(ij, np.float64) * tile
    # the floor points are exact and only the clicks err: the homography that minimises their
    # one-way error in floor2, which OpenCV's least squares refines (the gold standard would
    # move the floor points too, weighing their metres as pixels; the DLT's algebraic error
    # left right corners 3 px off where near and far ones mix)
    est = estimate_homography(floor, xy)
    if not est:
        raise DegenerateGeometryError(
            f"{source}: {est.reason} (from the tile corners' i, j: spread them over the floor, no three of them on "
            "one line of tiles, and click more than 4)"
        )
    H, _ = cv2.findHomography(floor, xy, 0)
    residuals = transfer_errors(H, floor, xy) if H is not None else est.residuals_px

    def describe(k: int) -> str:
        (x, y), (i, j) = xy[k], ij[k]
        return f"the corner at x, y = {x:g}, {y:g} (i, j = {i}, {j})"

    try:
        refuse_loose_clicks(floor, xy, residuals, width, max_rms, "overhead.max_corner_rms_px", source, "tile corners", describe)
    except InputFileError as err:
        raise InputFileError(
            f"{err}: is a corner given the i, j of a neighbouring one? (each row's i, j are the tile indices of the "
            "corner clicked at x, y) Or does the lens bend straight lines (a wide-angle lens: undistort floor2 first)?"
        ) from None


def _record(job, img, top, xy, ij, view, tile) -> None:
    from pipeline import record
    from pipeline.common.projective import apply_homography

    stage, H = job.stage, view.H_top_from_img
    with record.recording(
        job.outputs.rrd, scene=job.scene, stage=stage, blueprint=record.image_views(stage, ["floor2", "floor2_to_top"])
    ) as rec:
        record.log_image(rec, f"/{stage}/floor2/image", img)
        record.log_points(rec, f"/{stage}/floor2/image/tile_corners", xy, labels=[f"({i},{j})" for i, j in ij])
        record.log_image(rec, f"/{stage}/floor2_to_top/image", top)
        record.log_points(rec, f"/{stage}/floor2_to_top/image/tile_corners", apply_homography(H, xy))
        record.log_points(
            rec,
            f"/{stage}/floor2_to_top/image/ideal_corners",
            apply_homography(view.A_top_from_world, ij * tile),
            color=record.COLORS["truth"],
            radius=2.0,
        )
