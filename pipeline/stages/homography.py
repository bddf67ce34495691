"""Stage: the homography floor2 -> floor3 from clicked floor points, and the warp of floor2.jpg
into floor3.jpg's view (seed 000 §2.3).

Deliverables: ``sec2_3.mat`` (``pts1``, ``pts2``, ``H`` with ``pts2 ~ H pts1``) and
``floor_2_to_3.jpg`` (floor2 warped by ``H`` on a canvas that also covers floor3's frame).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pipeline import io, layout, record
from pipeline.camera import PinholeCamera
from pipeline.config import HomographyConfig, parse_slice
from pipeline.errors import DegenerateGeometryError
from pipeline.geometry import (
    apply_homography,
    estimate_homography,
    rms,
    transfer_errors,
)
from pipeline.metrics import grid_points, homography_transfer_rms, psnr
from pipeline.stages._cli import log, optional_path, parser, run
from pipeline.warp import warp_to_canvas, warped_canvas

STAGE = "homography"


def score_against_truth(H, H_cv, truth: dict, shape2, shape3, step: int) -> dict:
    """Transfer errors of the fitted and OpenCV's H against the true plane homography."""
    H_true = np.asarray(truth["homographies"]["floor3_from_floor2"])
    grid = grid_points(shape2[1], shape2[0], step)
    target = apply_homography(H_true, grid)
    h3, w3 = shape3[:2]
    inside = (target[:, 0] >= 0) & (target[:, 0] <= w3 - 1) & (target[:, 1] >= 0) & (target[:, 1] <= h3 - 1)
    grid = grid[inside]
    return {
        "h_transfer_rms_px": homography_transfer_rms(H, H_true, grid),
        "cv2_h_transfer_rms_px": homography_transfer_rms(H_cv, H_true, grid),
        "h_transfer_grid_points": int(len(grid)),
        "H_true": H_true,
    }


def main(args) -> None:
    cfg: HomographyConfig = parse_slice(HomographyConfig, args.params, STAGE)
    scene = Path(args.scene_dir)
    pts = io.read_json(args.points)["floor2_floor3"]
    pts1, pts2 = np.asarray(pts["pts1"], float), np.asarray(pts["pts2"], float)
    img2 = io.read_image(scene / layout.FLOOR2)
    img3 = io.read_image(scene / layout.FLOOR3)

    est = estimate_homography(pts1, pts2, refine=cfg.refine, collinearity_tol=cfg.collinearity_tol)
    if not est:
        raise DegenerateGeometryError(f"{pts['source']}: {est.reason}")
    H = est.H
    log.info("fitted H (%s) on %d points, transfer RMS %.3f px", est.method, est.n_points, rms(est.residuals_px))
    H_cv, _ = cv2.findHomography(pts1, pts2, 0)
    canvas = warped_canvas(img2.shape, H, max_pixels=cfg.max_output_pixels, include_frame=img3.shape)
    warped, valid = warp_to_canvas(img2, H, canvas)
    # floor3's frame inside the canvas
    ys, xs = slice(-canvas.oy, -canvas.oy + img3.shape[0]), slice(-canvas.ox, -canvas.ox + img3.shape[1])
    overlap = valid[ys, xs]

    metrics = {
        "n_points": est.n_points,
        "method": est.method,
        "H": H,
        "residual_rms_px": rms(est.residuals_px),
        "residual_max_px": float(np.max(est.residuals_px)),
        "cv2_residual_rms_px": rms(transfer_errors(H_cv, pts1, pts2)),
        "warp_canvas": {"width": canvas.width, "height": canvas.height, "offset": [canvas.ox, canvas.oy]},
        "warp_overlap_pct": 100.0 * float(overlap.mean()),
        "warp_psnr_vs_floor3_db": psnr(warped[ys, xs], img3, overlap),
    }
    truth = None
    if args.truth:
        truth = io.read_json(args.truth)
        metrics.update(score_against_truth(H, H_cv, truth, img2.shape, img3.shape, cfg.grid_step_px))
        log.info(
            "against the truth: H transfer RMS %.3f px (OpenCV %.3f px)",
            metrics["h_transfer_rms_px"],
            metrics["cv2_h_transfer_rms_px"],
        )

    io.write_mat(args.out_mat, {"pts1": pts1, "pts2": pts2, "H": H})
    io.write_image(args.out_warp, warped, jpeg_quality=cfg.jpeg_quality)
    io.write_json(args.out_metrics, metrics)

    views = ["floor2", "floor3", "floor_2_to_3"]
    with record.recording(
        args.recording,
        scene=args.scene,
        stage=STAGE,
        blueprint=record.image_views(STAGE, views, with_world=truth is not None),
    ) as rec:
        labels = [str(k + 1) for k in range(len(pts1))]
        record.log_image(rec, f"/{STAGE}/floor2/image", img2)
        record.log_points(rec, f"/{STAGE}/floor2/image/pts1", pts1, labels=labels)
        record.log_image(rec, f"/{STAGE}/floor3/image", img3)
        record.log_points(rec, f"/{STAGE}/floor3/image/pts2", pts2, labels=labels)
        pred = apply_homography(H, pts1)
        record.log_points(rec, f"/{STAGE}/floor3/image/H_pts1", pred, color=record.COLORS["predicted"], radius=2.0)
        record.log_segments(rec, f"/{STAGE}/floor3/image/residuals", pts2, pred)
        record.log_image(rec, f"/{STAGE}/floor_2_to_3/image", warped)
        off = np.array([-canvas.ox, -canvas.oy], float)
        frame = (
            np.array([[0, 0], [img3.shape[1], 0], [img3.shape[1], img3.shape[0]], [0, img3.shape[0]], [0, 0]], float)
            - 0.5
            + off
        )
        record.log_outline(rec, f"/{STAGE}/floor_2_to_3/image/floor3_frame", frame, label="floor3 frame")
        record.log_text(
            rec,
            f"/{STAGE}/summary",
            f"H (floor2 -> floor3), {est.method}:\n\n```\n{np.array2string(H, precision=6)}\n```",
        )
        if truth is not None:
            for name in ("floor2", "floor3"):
                cam = PinholeCamera.from_dict(truth["views"][name])
                record.log_camera(rec, f"/world/camera/{name}", cam, img2 if name == "floor2" else img3)


def cli(argv=None) -> None:
    p = parser(STAGE, __doc__.splitlines()[0])
    p.add_argument("--scene-dir", required=True)
    p.add_argument("--points", required=True)
    p.add_argument("--truth", type=optional_path, default=None)
    p.add_argument("--out-mat", required=True)
    p.add_argument("--out-warp", required=True)
    p.add_argument("--out-metrics", required=True)
    p.add_argument("--recording", required=True)
    args = p.parse_args(argv)
    run(STAGE, main, args, [Path(args.out_mat), Path(args.out_warp), Path(args.out_metrics), Path(args.recording)])


if __name__ == "__main__":
    cli()
