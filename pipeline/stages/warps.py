"""Stage: the seed's three demonstration warps of ``floor1.jpg`` (seed 000 §2.2).

``floor1_h1.jpg``, ``floor1_h2.jpg`` and ``floor1_h3.jpg`` are ``floor1.jpg`` warped by the
config's ``warps.h1`` (vertical stretch by 2), ``warps.h2`` (a shift) and ``warps.h3`` (an odd
projective warp with a shift), each by inverse mapping onto a canvas covering the warped image.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline import io, layout, record
from pipeline.config import WarpsConfig, parse_slice
from pipeline.stages._cli import log, parser, run
from pipeline.warp import (
    image_corners,
    warp_points_checked,
    warp_to_canvas,
    warped_canvas,
)

STAGE = "warps"
NAMES = ("h1", "h2", "h3")


def main(args) -> None:
    cfg: WarpsConfig = parse_slice(WarpsConfig, args.params, STAGE)
    img = io.read_image(Path(args.scene_dir) / layout.FLOOR1)
    frame = img.shape if cfg.keep_frame else None
    results = {}
    # plan every canvas first, so that a refused warp leaves no deliverable behind
    canvases = {
        n: warped_canvas(img.shape, np.asarray(getattr(cfg, n)), max_pixels=cfg.max_output_pixels, include_frame=frame)
        for n in NAMES
    }
    for name in NAMES:
        H = np.asarray(getattr(cfg, name))
        canvas = canvases[name]
        warped, valid = warp_to_canvas(img, H, canvas, interpolation=cfg.interpolation)
        corners = warp_points_checked(H, image_corners(img.shape)) - [canvas.ox, canvas.oy]
        results[name] = (warped, corners)
        log.info("%s: canvas %d x %d at offset (%d, %d)", name, canvas.width, canvas.height, canvas.ox, canvas.oy)
    metrics = {}
    for name, out in zip(NAMES, (args.out_h1, args.out_h2, args.out_h3)):
        warped, corners = results[name]
        io.write_image(out, warped, jpeg_quality=cfg.jpeg_quality)
        c = canvases[name]
        metrics[name] = {
            "H": getattr(cfg, name),
            "canvas": {"width": c.width, "height": c.height, "offset": [c.ox, c.oy]},
            "warped_corners_canvas_px": corners,
        }
    io.write_json(args.out_metrics, metrics)
    with record.recording(
        args.recording,
        scene=args.scene,
        stage=STAGE,
        blueprint=record.image_views(STAGE, ["floor1", *[f"floor1_{n}" for n in NAMES]]),
    ) as rec:
        record.log_image(rec, f"/{STAGE}/floor1/image", img)
        for name in NAMES:
            warped, corners = results[name]
            record.log_image(rec, f"/{STAGE}/floor1_{name}/image", warped)
            record.log_outline(
                rec,
                f"/{STAGE}/floor1_{name}/image/warped_frame",
                np.vstack([corners, corners[:1]]),
                label=f"floor1 by {name}",
            )


def cli(argv=None) -> None:
    p = parser(STAGE, __doc__.splitlines()[0])
    p.add_argument("--scene-dir", required=True)
    for n in NAMES:
        p.add_argument(f"--out-{n}", required=True)
    p.add_argument("--out-metrics", required=True)
    p.add_argument("--recording", required=True)
    args = p.parse_args(argv)
    run(STAGE, main, args, [Path(a) for a in (args.out_h1, args.out_h2, args.out_h3, args.out_metrics, args.recording)])


if __name__ == "__main__":
    cli()
