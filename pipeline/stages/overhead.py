"""Stage: the overhead view of ``floor2.jpg`` from its square tiles (seed 000 §2.3.1).

Deliverable: ``floor2_to_top.jpg``, the floor around the clicked tile corners seen from above
at ``overhead.px_per_m``, world ``X`` right and ``Y`` up.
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
    upstream,
)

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
    #: clicked tile corners whose fit to the floor's tiles leaves more than this RMS (in tiles:
    #: the residual on the floor over tile_size_m) are refused, naming the corner without
    #: which the others agree best (a corner given the i or j of its neighbour). The default
    #: world's 12 corners: 0.013 tiles; with one of them a tile off: 0.16-0.27 tiles
    max_corner_rms_tiles: float = Field(0.1, gt=0.0, le=10.0)



STAGE = Stage(
    name="overhead",
    run="pipeline.stages.overhead:run",
    config={"overhead": OverheadConfig},
    scene_fields=("tile_size_m",),
    inputs={
        "floor2": scene_file(layout.FLOOR2),
        "points": upstream("correspondences", "points"),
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
    import numpy as np

    from pipeline import io
    from pipeline.common.projective import rms
    from pipeline.vision.overhead import fit_top_view, score_top_view
    from pipeline.vision.warp import warp_to_canvas

    cfg: OverheadConfig = job.config["overhead"]
    tile = float(job.scene_fields["tile_size_m"])
    img = io.read_image(job.inputs.floor2)
    clicks = io.read_json(job.inputs.points)["floor2_tiles"]
    xy, ij = np.asarray(clicks["xy"], float), np.asarray(clicks["ij"], int)
    view = fit_top_view(
        xy, ij, tile_size_m=tile, px_per_m=cfg.px_per_m, margin_m=cfg.margin_m, max_pixels=cfg.max_output_pixels, refine=cfg.refine
    )
    if clicks.get("method", "manual") == "manual":
        check_corners(rms(view.fit.residuals_px), xy, ij, tile, cfg.max_corner_rms_tiles, clicks.get("source", "floor2_tiles.csv"))
    H = view.H_top_from_img
    top, valid = warp_to_canvas(img, H, view.canvas, reference_point=xy.mean(axis=0))
    log.info("top view %d x %d px at %.0f px/m from %d tile corners", view.canvas.width, view.canvas.height, cfg.px_per_m, len(xy))

    metrics = {
        "n_points": len(xy),
        "corner_residual_rms_m": rms(view.fit.residuals_px),
        "H_world_from_img": view.H_world_from_img,
        "H_top_from_img": H,
        "px_per_m": cfg.px_per_m,
        "canvas": {"width": view.canvas.width, "height": view.canvas.height},
        "covered_pct": 100.0 * float(valid.mean()),
    }
    truth = io.read_json(job.inputs.truth) if job.inputs.truth else None
    metrics["tiles_method"] = clicks.get("method", "manual")
    if truth is not None or metrics["tiles_method"] == "manual":
        metrics.update(score_top_view(view, xy, ij, tile, cfg.px_per_m, truth, "floor2"))
        log.info(
            "tile squareness error %.4f over %d tiles (%s corners)",
            metrics["tile_squareness_error"],
            metrics["tile_squareness_tiles"],
            metrics["tile_squareness_source"],
        )
    else:  # the lattice's own corners are squares of its homography by construction: no check
        log.info("tile squareness not measured: the corners are the tile lattice's own (no truth to score them against)")
    io.write_image(job.outputs.top, top, jpeg_quality=cfg.jpeg_quality)
    io.write_json(job.outputs.metrics, metrics)
    _record(job, img, top, xy, ij, view, tile)


def check_corners(rms_m: float, xy, ij, tile: float, max_rms_tiles: float, source: str) -> None:
    """Refuse clicked tile corners (``xy`` px, tile indices ``ij``) whose fit to the tiles of
    ``tile`` m leaves ``rms_m`` more than ``max_rms_tiles`` tiles, naming the corner without
    which the others agree best (:func:`~pipeline.vision.geometry.most_discordant`)."""
    from pipeline.errors import InputFileError
    from pipeline.vision.geometry import most_discordant

    if rms_m / tile <= max_rms_tiles:  # NaN refused
        return
    which = ""
    worst = most_discordant(xy, ij * tile)
    if worst is not None:
        k, others = worst
        (x, y), (i, j) = xy[k], ij[k]
        which = (f"; without the corner at x, y = {x:g}, {y:g} (i, j = {i}, {j}) the other {len(xy) - 1} agree to "
                 f"{others / tile:.3g} tiles RMS: are its i, j those of a neighbouring corner?")  # fmt: skip
    raise InputFileError(
        f"{source}: the clicked tile corners fit a floor of square tiles to {rms_m / tile:.3g} tiles RMS "
        f"({rms_m:.3g} m with tile_size_m = {tile:g}), more than overhead.max_corner_rms_tiles = {max_rms_tiles:g}{which} "
        "(each row's i, j are the tile indices of the corner clicked at x, y)"
    )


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
