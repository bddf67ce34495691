"""Stage: the overhead view of ``floor2.jpg`` from its square tiles (seed 000 §2.3.1).

Deliverable: ``floor2_to_top.jpg``, the floor around the clicked tile corners seen from above
at ``overhead.px_per_m``, world ``X`` right and ``Y`` up.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline import io, layout, record
from pipeline.camera import PinholeCamera
from pipeline.config import OverheadConfig, parse_slice
from pipeline.geometry import apply_homography, rms
from pipeline.metrics import tile_squareness
from pipeline.overhead import fit_top_view, visible_tile_corners
from pipeline.stages._cli import log, optional_path, parser, run
from pipeline.warp import warp_to_canvas

STAGE = "overhead"


def truth_corners(truth: dict, view: str, tile_size_m: float, span: int = 15):
    """True tile corners visible in ``view``: indices ``(M, 2)``, pixels ``(M, 2)``."""
    ij, (xy,) = visible_tile_corners([PinholeCamera.from_dict(truth["views"][view])], tile_size_m, 0.0, span)
    return ij, xy


def main(args) -> None:
    cfg: OverheadConfig = parse_slice(OverheadConfig, args.params, STAGE)
    tile = float(args.tile_size_m)
    img = io.read_image(Path(args.scene_dir) / layout.FLOOR2)
    clicks = io.read_json(args.points)["floor2_tiles"]
    xy, ij = np.asarray(clicks["xy"], float), np.asarray(clicks["ij"], int)
    view = fit_top_view(
        xy,
        ij,
        tile_size_m=tile,
        px_per_m=cfg.px_per_m,
        margin_m=cfg.margin_m,
        max_pixels=cfg.max_output_pixels,
        refine=cfg.refine,
    )
    H = view.H_top_from_img
    top, valid = warp_to_canvas(img, H, view.canvas, reference_point=xy.mean(axis=0))
    log.info(
        "top view %d x %d px at %.0f px/m from %d tile corners",
        view.canvas.width,
        view.canvas.height,
        cfg.px_per_m,
        len(xy),
    )

    metrics = {
        "n_points": len(xy),
        "corner_residual_rms_m": rms(view.fit.residuals_px),
        "H_world_from_img": view.H_world_from_img,
        "H_top_from_img": H,
        "px_per_m": cfg.px_per_m,
        "canvas": {"width": view.canvas.width, "height": view.canvas.height},
        "covered_pct": 100.0 * float(valid.mean()),
    }
    if args.truth:
        truth = io.read_json(args.truth)
        t_ij, t_xy = truth_corners(truth, "floor2", tile)
        src = "truth"
    else:
        t_ij, t_xy = ij, xy
        src = "clicked"
    rect = apply_homography(H, t_xy)
    sq, n_tiles = tile_squareness({(int(i), int(j)): p for (i, j), p in zip(t_ij, rect)})
    metrics.update({"tile_squareness_error": sq, "tile_squareness_tiles": n_tiles, "tile_squareness_source": src})
    if args.truth:
        ideal = apply_homography(view.A_top_from_world, t_ij * tile)
        metrics["top_view_corner_error_m"] = rms(np.linalg.norm(rect - ideal, axis=1)) / cfg.px_per_m
    log.info("tile squareness error %.4f over %d tiles (%s corners)", sq, n_tiles, src)

    io.write_image(args.out_top, top, jpeg_quality=cfg.jpeg_quality)
    io.write_json(args.out_metrics, metrics)
    with record.recording(
        args.recording, scene=args.scene, stage=STAGE, blueprint=record.image_views(STAGE, ["floor2", "floor2_to_top"])
    ) as rec:
        record.log_image(rec, f"/{STAGE}/floor2/image", img)
        record.log_points(rec, f"/{STAGE}/floor2/image/tile_corners", xy, labels=[f"({i},{j})" for i, j in ij])
        record.log_image(rec, f"/{STAGE}/floor2_to_top/image", top)
        record.log_points(rec, f"/{STAGE}/floor2_to_top/image/tile_corners", apply_homography(H, xy))
        record.log_points(
            rec,
            f"/{STAGE}/floor2_to_top/image/ideal_corners",
            apply_homography(view.A_top_from_world, ij * tile),
            color=record.COLORS["truth"],
            radius=2.0,
        )


def cli(argv=None) -> None:
    p = parser(STAGE, __doc__.splitlines()[0])
    p.add_argument("--scene-dir", required=True)
    p.add_argument("--points", required=True)
    p.add_argument("--tile-size-m", required=True, type=float)
    p.add_argument("--truth", type=optional_path, default=None)
    p.add_argument("--out-top", required=True)
    p.add_argument("--out-metrics", required=True)
    p.add_argument("--recording", required=True)
    args = p.parse_args(argv)
    run(STAGE, main, args, [Path(args.out_top), Path(args.out_metrics), Path(args.recording)])


if __name__ == "__main__":
    cli()
