"""Stage: the homography floor2 -> floor3 from clicked floor points, and the warp of floor2.jpg
into floor3.jpg's view (seed 000 §2.3).

Deliverables: ``sec2_3.mat`` (``pts1``, ``pts2``, ``H`` with ``pts2 ~ H pts1``) and
``floor_2_to_3.jpg`` (floor2 warped by ``H`` on a canvas that also covers floor3's frame).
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

class HomographyConfig(Section):
    """Fit of ``floor2 -> floor3`` (seed §2.3)."""

    #: maximum-likelihood (gold standard) refinement after the normalised DLT
    refine: bool = True
    #: spacing of the floor2 pixel grid on which the fit is scored against the truth
    grid_step_px: int = Field(8, ge=1, le=256)
    collinearity_tol: float = Field(1e-3, gt=0.0, lt=1.0)
    jpeg_quality: JpegQuality = 95
    max_output_pixels: MaxOutputPixels = 40_000_000
    #: clicked pairs are refused where they are further off than this (px at 640 wide; in a
    #: wider floor3, that many times its width / 640): the RMS the true homography would leave
    #: on them, from their fit's (:func:`pipeline.vision.geometry.click_error_px`); or where
    #: one pair is more than 4 times this off their fit, however many right ones dilute it. The
    #: pair without which the others agree best is named. The default world's 12 clicks (0.5 px
    #: of noise): 0.76 px; with one pair's x2 10, 20 or 40 px off: 2.2-3.2, 4.3-6.1 or 8.4-12.0
    #: px (the first, fifth or last pair). Honest clicks of 1 px in both views, where floor3
    #: sees the floor larger than floor2, measured up to 5.1 px (the 95th percentile of a
    #: simulation), as the error is measured in floor3. Automatic matches are not checked here
    max_click_rms_px: float = Field(6.0, gt=0.0, le=100.0)



STAGE = Stage(
    name="homography",
    run="pipeline.stages.homography:run",
    config={"homography": HomographyConfig},
    inputs={
        "floor2": scene_file(layout.FLOOR2),
        "floor3": scene_file(layout.FLOOR3),
        "points": upstream("correspondences", "points"),
        "truth": truth(layout.TRUTH_FLOORE),
    },
    outputs={
        "mat": deliverable("sec2_3.mat"),
        "warp": deliverable("floor_2_to_3.jpg", caption="homography.rst", section="000 §2.3 homography"),
        "metrics": metrics(),
        "rrd": recording(),
    },
    memory=Memory(400, 110),
    work=Work(0.1, 0.27),  # 0.2 s at 0.3 MP, 1.2-3.2 s at 11 MP (benchmarks/README.md)
)


def run(job) -> None:
    import cv2
    import numpy as np

    from pipeline import io
    from pipeline.common.projective import rms
    from pipeline.errors import DegenerateGeometryError
    from pipeline.stages.correspondences import with_aligned_homography
    from pipeline.vision.geometry import estimate_homography, transfer_errors
    from pipeline.vision.scoring import psnr, score_plane_homography
    from pipeline.vision.warp import warp_to_canvas, warped_canvas

    cfg: HomographyConfig = job.config["homography"]
    i, o = job.inputs, job.outputs
    pts = io.read_json(i.points)["floor2_floor3"]
    pts1, pts2 = np.asarray(pts["pts1"], float), np.asarray(pts["pts2"], float)
    img2, img3 = io.read_image(i.floor2), io.read_image(i.floor3)

    est = estimate_homography(pts1, pts2, refine=cfg.refine, collinearity_tol=cfg.collinearity_tol)
    if not est:
        raise DegenerateGeometryError(f"{pts['source']}: {est.reason}")
    if "H" in pts:  # automatic matches refined by direct alignment of the images
        est = with_aligned_homography(est, np.asarray(pts["H"], float), pts1, pts2)
    H = est.H
    log.info("fitted H (%s) on %d points, transfer RMS %.3f px", est.method, est.n_points, rms(est.residuals_px))
    if pts.get("method") == "manual":
        check_clicks(est, pts1, pts2, img3.shape[1], cfg.max_click_rms_px, pts["source"])
    H_cv, _ = cv2.findHomography(pts1, pts2, 0)
    try:
        canvas = warped_canvas(img2.shape, H, max_pixels=cfg.max_output_pixels, include_frame=img3.shape)
    except DegenerateGeometryError as err:
        few = (f"; {len(pts1)} pairs fit any homography exactly, so nothing tells a mis-click from a right one: click 8 "
               "or more, spread over the floor both views show") if len(pts1) == 4 else ""  # fmt: skip
        raise DegenerateGeometryError(f"{pts['source']}: the homography of its {len(pts1)} pairs: {err}{few}") from None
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
    truth = io.read_json(i.truth) if i.truth else None
    if truth is not None:
        H_true = np.asarray(truth["homographies"]["floor3_from_floor2"])
        metrics.update(score_plane_homography({"h": H, "cv2_h": H_cv}, H_true, img2.shape, img3.shape, cfg.grid_step_px))
        metrics["H_true"] = H_true
        log.info(
            "against the truth: H transfer RMS %.3f px (OpenCV %.3f px)",
            metrics["h_transfer_rms_px"],
            metrics["cv2_h_transfer_rms_px"],
        )

    io.write_mat(o.mat, {"pts1": pts1, "pts2": pts2, "H": H})
    io.write_image(o.warp, warped, jpeg_quality=cfg.jpeg_quality)
    io.write_json(o.metrics, metrics)
    _record(job, img2, img3, pts1, pts2, est.method, H, warped, canvas, truth)


def check_clicks(est, pts1, pts2, width: int, max_rms: float, source: str) -> None:
    """Refuse clicked pairs further off than ``max_rms`` px at 640 wide (the second view
    ``width`` px wide), or one of them more than 4 times that off their fit
    (:func:`pipeline.stages._inputs.refuse_loose_clicks`)."""
    from pipeline.errors import InputFileError
    from pipeline.stages._inputs import refuse_loose_clicks

    def describe(k: int) -> str:
        (x1, y1), (x2, y2) = pts1[k], pts2[k]
        return f"the {_ordinal(k + 1)} pair (x1, y1, x2, y2 = {x1:g}, {y1:g}, {x2:g}, {y2:g})"

    try:
        refuse_loose_clicks(pts1, pts2, est.residuals_px, width, max_rms, "homography.max_click_rms_px", source, "pairs", describe)
    except InputFileError as err:
        raise InputFileError(f"{err}. Click again the pairs that are off, or remove them (each pair must show one floor point in both views)") from None


def _ordinal(n: int) -> str:
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def _record(job, img2, img3, pts1, pts2, method, H, warped, canvas, truth) -> None:
    import numpy as np

    from pipeline import record
    from pipeline.common.camera import PinholeCamera
    from pipeline.common.projective import apply_homography

    stage = job.stage
    views = ["floor2", "floor3", "floor_2_to_3"]
    with record.recording(
        job.outputs.rrd, scene=job.scene, stage=stage, blueprint=record.image_views(stage, views, with_world=truth is not None)
    ) as rec:
        labels = [str(k + 1) for k in range(len(pts1))]
        record.log_image(rec, f"/{stage}/floor2/image", img2)
        record.log_points(rec, f"/{stage}/floor2/image/pts1", pts1, labels=labels)
        record.log_image(rec, f"/{stage}/floor3/image", img3)
        record.log_points(rec, f"/{stage}/floor3/image/pts2", pts2, labels=labels)
        pred = apply_homography(H, pts1)
        record.log_points(rec, f"/{stage}/floor3/image/H_pts1", pred, color=record.COLORS["predicted"], radius=2.0)
        record.log_segments(rec, f"/{stage}/floor3/image/residuals", pts2, pred)
        record.log_image(rec, f"/{stage}/floor_2_to_3/image", warped)
        h3, w3 = img3.shape[:2]
        frame = np.array([[0, 0], [w3, 0], [w3, h3], [0, h3], [0, 0]], float) - 0.5 + [-canvas.ox, -canvas.oy]
        record.log_outline(rec, f"/{stage}/floor_2_to_3/image/floor3_frame", frame, label="floor3 frame")
        record.log_text(
            rec, f"/{stage}/summary", f"H (floor2 -> floor3), {method}:\n\n```\n{np.array2string(H, precision=6)}\n```"
        )
        if truth is not None:
            for name, img in (("floor2", img2), ("floor3", img3)):
                record.log_camera(rec, f"/world/camera/{name}", PinholeCamera.from_dict(truth["views"][name]), img)
