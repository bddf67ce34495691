"""Stage: the seed's three demonstration warps of ``floor1.jpg`` (seed 000 §2.2).

``floor1_h1.jpg``, ``floor1_h2.jpg`` and ``floor1_h3.jpg`` are ``floor1.jpg`` warped by the
config's ``warps.h1`` (vertical stretch by 2), ``warps.h2`` (a shift) and ``warps.h3`` (an odd
projective warp with a shift), each by inverse mapping onto a canvas covering the warped image.
"""

from __future__ import annotations

import logging
from typing import Literal

from pydantic import field_validator

from pipeline import layout
from pipeline.config import (
    JpegQuality,
    Matrix3,
    MaxOutputPixels,
    Section,
    check_homography,
    check_matrix_shape,
)
from pipeline.workflow.declare import (
    Memory,
    Stage,
    Work,
    deliverable,
    metrics,
    recording,
    scene_file,
)

log = logging.getLogger("pipeline")
NAMES = ("h1", "h2", "h3")

class WarpsConfig(Section):
    """The three demonstration warps of ``floor1.jpg`` (seed §2.2). The seed's matrices were
    lost in extraction; the defaults do what its text says of them."""

    #: stretches the image vertically by a factor of 2
    h1: Matrix3 = ((1.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, 1.0))
    #: shifts the image 120 px right and 60 px down
    h2: Matrix3 = ((1.0, 0.0, 120.0), (0.0, 1.0, 60.0), (0.0, 0.0, 1.0))
    #: an odd projective warp with a shift
    h3: Matrix3 = ((0.9, 0.25, 40.0), (-0.1, 1.1, 30.0), (0.0006, 0.0004, 1.0))
    #: output canvases larger than this are refused instead of exhausting memory
    max_output_pixels: MaxOutputPixels = 40_000_000
    #: also cover the input frame, so that a shift shows as a shift
    keep_frame: bool = True
    interpolation: Literal["nearest", "linear", "cubic"] = "linear"
    jpeg_quality: JpegQuality = 95

    @field_validator("h1", "h2", "h3", mode="before")
    @classmethod
    def _three_by_three(cls, value):
        return check_matrix_shape(value)

    @field_validator("h1", "h2", "h3")
    @classmethod
    def _invertible(cls, H: Matrix3) -> Matrix3:
        return check_homography(H)



def _warp(name: str):
    return deliverable(f"floor1_{name}.jpg", caption="warps.rst", section="000 §2.2 warps")


STAGE = Stage(
    name="warps",
    run="pipeline.stages.warps:run",
    config={"warps": WarpsConfig},
    inputs={"floor1": scene_file(layout.FLOOR1)},
    outputs={**{n: _warp(n) for n in NAMES}, "metrics": metrics(), "rrd": recording()},
    memory=Memory(350, 150),
    work=Work(0.05, 0.07),  # 0.1 s at 0.3 MP, 0.8-0.9 s at 11 MP (benchmarks/README.md)
)


def run(job) -> None:
    import numpy as np

    from pipeline import io
    from pipeline.vision.warp import (
        image_corners,
        warp_points_checked,
        warp_to_canvas,
        warped_canvas,
    )

    cfg: WarpsConfig = job.config["warps"]
    img = io.read_image(job.inputs.floor1)
    frame = img.shape if cfg.keep_frame else None
    # plan every canvas first, so that a refused warp leaves no deliverable behind
    canvases = {
        n: warped_canvas(img.shape, np.asarray(getattr(cfg, n)), max_pixels=cfg.max_output_pixels, include_frame=frame)
        for n in NAMES
    }
    results, metrics = {}, {}
    for name in NAMES:
        H, c = np.asarray(getattr(cfg, name)), canvases[name]
        warped, _ = warp_to_canvas(img, H, c, interpolation=cfg.interpolation)
        corners = warp_points_checked(H, image_corners(img.shape)) - [c.ox, c.oy]
        results[name] = (warped, corners)
        log.info("%s: canvas %d x %d at offset (%d, %d)", name, c.width, c.height, c.ox, c.oy)
    for name in NAMES:
        warped, corners = results[name]
        io.write_image(getattr(job.outputs, name), warped, jpeg_quality=cfg.jpeg_quality)
        c = canvases[name]
        metrics[name] = {
            "H": getattr(cfg, name),
            "canvas": {"width": c.width, "height": c.height, "offset": [c.ox, c.oy]},
            "warped_corners_canvas_px": corners,
        }
    io.write_json(job.outputs.metrics, metrics)
    _record(job, img, results)


def _record(job, img, results) -> None:
    import numpy as np

    from pipeline import record

    stage = job.stage
    views = ["floor1", *[f"floor1_{n}" for n in NAMES]]
    with record.recording(job.outputs.rrd, scene=job.scene, stage=stage, blueprint=record.image_views(stage, views)) as rec:
        record.log_image(rec, f"/{stage}/floor1/image", img)
        for name in NAMES:
            warped, corners = results[name]
            record.log_image(rec, f"/{stage}/floor1_{name}/image", warped)
            record.log_outline(
                rec, f"/{stage}/floor1_{name}/image/warped_frame", np.vstack([corners, corners[:1]]), label=f"floor1 by {name}"
            )
