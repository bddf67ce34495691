"""Stage: the two-image mosaic of seed 000 §2.4 (``pittsburgh_panorama.jpg``).

``H_right_to_left`` comes from the clicked correspondences (``mosaic.correspondences: manual``,
``correspondences/left_right.csv`` with ``x1,y1`` in the left image and ``x2,y2`` in the right)
or from SIFT matches (``auto``, what the seed points at with AutoStitch); the right image is
mapped into the left one's frame, exposure-compensated and blended.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline import io, record
from pipeline.config import CorrespondencesConfig, MosaicConfig, parse_slice
from pipeline.errors import DegenerateGeometryError
from pipeline.geometry import apply_homography, rms
from pipeline.metrics import psnr
from pipeline.mosaic import (
    BLENDINGS,
    auto_homography,
    blend,
    create_mosaic,
    feather_weights,
    fit_model,
    seam_band,
    seam_visibility,
)
from pipeline.stages._cli import log, optional_path, parser, run
from pipeline.stages._inputs import load_pairs
from pipeline.warp import image_corners

STAGE = "mosaic"
CLICKS = "correspondences/left_right.csv"


def homography(cfg: MosaicConfig, scene: Path, left, right) -> tuple[np.ndarray, dict, tuple]:
    if cfg.correspondences == "manual":
        src = scene / CLICKS
        pl, pr = load_pairs(src, left.shape, right.shape, CorrespondencesConfig())
        try:
            H, res = fit_model(pr, pl, right.shape, left.shape, model=cfg.model, refine=cfg.refine)
        except DegenerateGeometryError as err:
            raise DegenerateGeometryError(f"{src}: {err}") from None
        stats = {"n_matches": len(pl), "n_inliers": len(pl), "inlier_rms_px": rms(res)}
        return H, stats, (pr, pl, np.ones(len(pl), bool))
    m = auto_homography(
        right,
        left,
        ratio=cfg.ratio,
        threshold_px=cfg.ransac_threshold_px,
        method=cfg.robust_method,
        min_matches=cfg.min_matches,
        min_inliers=cfg.min_inliers,
        refine=cfg.refine,
        model=cfg.model,
    )
    stats = {"n_matches": int(len(m.pts_src)), "n_inliers": int(m.inliers.sum()), "inlier_rms_px": m.inlier_rms_px}
    return m.H, stats, (m.pts_src, m.pts_dst, m.inliers)


def aligned(mosaic_img, ox, oy, ideal, oxt, oyt):
    """Crop a mosaic and the ideal panorama to their common part of the left image's frame."""
    x0, y0 = max(ox, oxt), max(oy, oyt)
    x1 = min(ox + mosaic_img.shape[1], oxt + ideal.shape[1])
    y1 = min(oy + mosaic_img.shape[0], oyt + ideal.shape[0])
    a = (slice(y0 - oy, y1 - oy), slice(x0 - ox, x1 - ox))
    b = (slice(y0 - oyt, y1 - oyt), slice(x0 - oxt, x1 - oxt))
    return a, b


def main(args) -> None:
    cfg: MosaicConfig = parse_slice(MosaicConfig, args.params, STAGE)
    scene = Path(args.scene_dir)
    left = io.read_image(scene / cfg.left)
    right = io.read_image(scene / cfg.right)
    H, stats, (src, dst, inl) = homography(cfg, scene, left, right)
    log.info(
        "H right -> left from %s: %d matches, %d inliers, RMS %.3f px",
        cfg.correspondences,
        stats["n_matches"],
        stats["n_inliers"],
        stats["inlier_rms_px"],
    )
    mos = create_mosaic(
        left,
        right,
        H,
        blending=cfg.blending,
        gain_compensation=cfg.gain_compensation,
        max_pixels=cfg.max_output_pixels,
        bands=cfg.multiband_bands,
    )
    c = mos.canvas
    metrics = {
        **stats,
        "correspondences": cfg.correspondences,
        "model": cfg.model,
        "H_right_to_left": H,
        "blending": cfg.blending,
        "gain": mos.gain,
        "canvas": {"width": c.width, "height": c.height, "offset": [c.ox, c.oy]},
    }
    if args.truth:
        truth = io.read_json(args.truth)
        H_true = np.asarray(truth["H_left_from_right"])
        corners = image_corners(right.shape)
        metrics["h_corner_error_px"] = float(
            np.mean(np.linalg.norm(apply_homography(H, corners) - apply_homography(H_true, corners), axis=1))
        )
        ideal = io.read_image(args.ideal)
        oxt, oyt = truth["ideal_canvas_offset"]
        a, b = aligned(mos.image, c.ox, c.oy, ideal, oxt, oyt)
        both, either = (mos.mask1 & mos.mask2)[a], (mos.mask1 | mos.mask2)[a]
        metrics["psnr_vs_truth_db"] = {
            "overlap": psnr(mos.image[a], ideal[b], both),
            "canvas": psnr(mos.image[a], ideal[b], either),
        }
        metrics["seam_visibility"] = {}
        for mode in BLENDINGS:
            img = (
                mos.image
                if mode == cfg.blending
                else blend(mos.warped1, mos.mask1, mos.warped2, mos.mask2, mode, cfg.multiband_bands)
            )
            metrics["seam_visibility"][mode] = seam_visibility(
                img[a], ideal[b], seam_band(mos.mask1, mos.mask2, mode)[a]
            )
        log.info(
            "corner error %.3f px; PSNR %.2f dB over the overlap",
            metrics["h_corner_error_px"],
            metrics["psnr_vs_truth_db"]["overlap"],
        )

    io.write_image(args.out_panorama, mos.image, jpeg_quality=cfg.jpeg_quality)
    io.write_json(args.out_metrics, metrics)
    views = ["left", "right", "mosaic"]
    with record.recording(
        args.recording, scene=args.scene, stage=STAGE, blueprint=record.image_views(STAGE, views)
    ) as rec:
        record.log_image(rec, f"/{STAGE}/left/image", left)
        record.log_image(rec, f"/{STAGE}/right/image", right)
        record.log_points(rec, f"/{STAGE}/right/image/inliers", src[inl], radius=2.0)
        record.log_points(rec, f"/{STAGE}/right/image/outliers", src[~inl], color=record.COLORS["error"], radius=2.0)
        record.log_points(rec, f"/{STAGE}/left/image/inliers", dst[inl], radius=2.0)
        record.log_points(rec, f"/{STAGE}/left/image/outliers", dst[~inl], color=record.COLORS["error"], radius=2.0)
        record.log_image(rec, f"/{STAGE}/mosaic/image", mos.image)
        off = np.array([-c.ox, -c.oy], float)
        for name, shape, Hm in (("left", left.shape, np.eye(3)), ("right", right.shape, H)):
            poly = apply_homography(Hm, image_corners(shape)) + off
            record.log_outline(rec, f"/{STAGE}/mosaic/image/{name}_footprint", np.vstack([poly, poly[:1]]), label=name)
        f1, f2 = feather_weights(mos.mask1), feather_weights(mos.mask2)
        record.log_heatmap(rec, f"/{STAGE}/blend_weight_left/image", f1 / np.maximum(f1 + f2, 1e-9))


def cli(argv=None) -> None:
    p = parser(STAGE, __doc__.splitlines()[0])
    p.add_argument("--scene-dir", required=True)
    p.add_argument("--truth", type=optional_path, default=None)
    p.add_argument("--ideal", type=optional_path, default=None)
    p.add_argument("--out-panorama", required=True)
    p.add_argument("--out-metrics", required=True)
    p.add_argument("--recording", required=True)
    args = p.parse_args(argv)
    run(STAGE, main, args, [Path(args.out_panorama), Path(args.out_metrics), Path(args.recording)])


if __name__ == "__main__":
    cli()
