"""Stage: load and validate the clicked correspondences of a Floor-E scene (seed 000 §2.3).

Reads ``correspondences/floor2_floor3.csv`` (``x1,y1,x2,y2``) and
``correspondences/floor2_tiles.csv`` (``x,y,i,j``), checks them against the images they were
clicked in, and writes the validated points as JSON for the homography stages.
"""

from __future__ import annotations

import logging

from pydantic import Field

from pipeline import layout
from pipeline.config import Section
from pipeline.workflow.declare import (
    Memory,
    Stage,
    metrics,
    recording,
    scene_file,
    work,
)

log = logging.getLogger("pipeline")

class CorrespondencesConfig(Section):
    """Loading and validating the correspondence CSV files."""

    #: point sets whose smaller/larger principal spread is below this are refused as collinear
    collinearity_tol: float = Field(1e-3, gt=0.0, lt=1.0)
    #: refuse clicked points more than this many pixels outside their image
    outside_tolerance_px: float = Field(0.5, ge=0.0, le=1000.0)



STAGE = Stage(
    name="correspondences",
    run="pipeline.stages.correspondences:run",
    config={"correspondences": CorrespondencesConfig},
    inputs={
        "floor2": scene_file(layout.FLOOR2),
        "floor3": scene_file(layout.FLOOR3),
        "pairs": scene_file(layout.FLOOR2_FLOOR3),
        "tiles": scene_file(layout.FLOOR2_TILES),
    },
    outputs={"points": work("correspondences.json"), "metrics": metrics(), "rrd": recording()},
    memory=Memory(350, 30),
)


def run(job) -> None:
    from pipeline import io
    from pipeline.stages._inputs import load_pairs, load_tile_corners
    from pipeline.vision.geometry import collinearity

    cfg: CorrespondencesConfig = job.config["correspondences"]
    i, o = job.inputs, job.outputs
    img2, img3 = io.read_image(i.floor2), io.read_image(i.floor3)
    pts2, pts3 = load_pairs(i.pairs, img2.shape, img3.shape, cfg)
    log.info("%s: %d valid correspondences", i.pairs.name, len(pts2))
    xy, ij = load_tile_corners(i.tiles, img2.shape, cfg)
    log.info("%s: %d valid tile corners", i.tiles.name, len(xy))

    io.write_json(
        o.points,
        {
            "floor2_floor3": {"pts1": pts2, "pts2": pts3, "source": str(i.pairs)},
            "floor2_tiles": {"xy": xy, "ij": ij, "source": str(i.tiles)},
        },
    )
    io.write_json(
        o.metrics,
        {
            "floor2_floor3": {
                "n_points": len(pts2),
                "spread_ratio_1": collinearity(pts2),
                "spread_ratio_2": collinearity(pts3),
            },
            "floor2_tiles": {"n_points": len(xy), "spread_ratio": collinearity(xy)},
        },
    )
    _record(job, img2, img3, pts2, pts3, xy, ij)


def _record(job, img2, img3, pts2, pts3, xy, ij) -> None:
    from pipeline import record

    stage = job.stage
    with record.recording(
        job.outputs.rrd, scene=job.scene, stage=stage, blueprint=record.image_views(stage, ["floor2", "floor3"])
    ) as rec:
        labels = [str(k + 1) for k in range(len(pts2))]
        for view, img, pts in (("floor2", img2, pts2), ("floor3", img3, pts3)):
            record.log_image(rec, f"/{stage}/{view}/image", img)
            record.log_points(rec, f"/{stage}/{view}/image/pairs", pts, labels=labels)
        record.log_points(
            rec,
            f"/{stage}/floor2/image/tile_corners",
            xy,
            color=record.COLORS["predicted"],
            labels=[f"({int(i)},{int(j)})" for i, j in ij],
        )
