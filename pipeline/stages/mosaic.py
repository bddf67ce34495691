"""Stage: the two-image mosaic of seed 000 §2.4 (``pittsburgh_panorama.jpg``).

``H_right_to_left`` comes from the clicked correspondences (``mosaic.correspondences: manual``,
``correspondences/left_right.csv`` with ``x1,y1`` in the left image and ``x2,y2`` in the right)
or from SIFT matches (``auto``, what the seed points at with AutoStitch); the right image is
mapped into the left one's frame, exposure-compensated and blended.
"""

from __future__ import annotations

import logging
from typing import Literal

from pydantic import Field

from pipeline import layout
from pipeline.config import JpegQuality, MaxOutputPixels, Section
from pipeline.stages.correspondences import CorrespondencesConfig
from pipeline.workflow.declare import (
    Memory,
    Stage,
    Work,
    deliverable,
    inputs_from,
    metrics,
    recording,
    scene_file,
    truth,
)

log = logging.getLogger("pipeline")

class MosaicConfig(Section):
    """The two-image mosaic (seed 000 §2.4)."""

    #: the pair in the scene folder (the seed's left.jpg and right.jpg)
    left: str = "left.jpg"
    right: str = "right.jpg"
    #: ``manual``: correspondences/left_right.csv; ``auto``: feature matches (AutoStitch's way)
    correspondences: Literal["manual", "auto"] = "manual"
    blending: Literal["none", "feather", "multiband"] = "feather"
    #: ``homography``: a general plane-to-plane map (the seed's computeHomography);
    #: ``rotation``: a camera turned about its centre, H = K R K^-1 (4 parameters), for a
    #: panorama shot on the spot; not for a plane seen from two places
    model: Literal["homography", "rotation"] = "homography"
    #: match the right shot's exposure to the left's over the overlap (a gain in linear RGB)
    gain_compensation: bool = True
    #: features for ``auto``: ``sift``, or ``asift`` (SIFT on simulated affine views: slower,
    #: for pairs with a large change of viewpoint)
    detector: Literal["sift", "asift"] = "sift"
    #: Lowe's ratio test
    ratio: float = Field(0.8, gt=0.0, le=1.0)
    robust_method: Literal["usac_magsac", "ransac"] = "usac_magsac"
    ransac_threshold_px: float = Field(3.0, gt=0.0, le=100.0)
    min_matches: int = Field(20, ge=4, le=100000)
    min_inliers: int = Field(12, ge=4, le=100000)
    refine: bool = True
    multiband_bands: int = Field(5, ge=1, le=10)
    #: the largest canvas made (a homography that sends an image towards the horizon asks for
    #: an absurd one); two 12-megapixel photographs need 30 to 60 MP (the default world's pair
    #: enlarged to 3840 x 2880: 43.5 MP, 2.6 GB at the peak)
    max_output_pixels: MaxOutputPixels = 100_000_000
    jpeg_quality: JpegQuality = 95



def _clicks(ctx) -> list[str]:
    manual = ctx.section("mosaic").correspondences == "manual"
    return [ctx.scene_path(layout.LEFT_RIGHT)] if manual else []


STAGE = Stage(
    name="mosaic",
    run="pipeline.stages.mosaic:run",
    config={"mosaic": MosaicConfig, "correspondences": CorrespondencesConfig},
    kinds=("floore", "panorama"),
    inputs={
        "left": scene_file(lambda ctx: ctx.section("mosaic").left, image=True),
        "right": scene_file(lambda ctx: ctx.section("mosaic").right, image=True),
        "clicks": inputs_from(_clicks, many=False, scene=True, instead="mosaic.correspondences: auto"),
        "truth": truth(layout.TRUTH_PANORAMA),
        "ideal": truth(layout.TRUTH_PANORAMA_IDEAL),
    },
    outputs={
        "panorama": deliverable("pittsburgh_panorama.jpg", caption="mosaic.rst", section="000 §2.4 mosaic"),
        "metrics": metrics(),
        "rrd": recording(),
    },
    memory=Memory(500, 560),  # 5.9 GB measured for a 12 MP pair (benchmarks/rule_memory.py)
    work=Work(0.5, 0.45),  # 0.3-0.9 s at 0.3 MP, 5.3-5.8 s at 11 MP (benchmarks/README.md)
)


def pair_homography(cfg: MosaicConfig, corr: CorrespondencesConfig, clicks, left, right, names: tuple[str, str] | None = None):
    """``H`` (right -> left), its fit statistics and the matched points ``(src, dst, inliers)``,
    from the clicks file (``manual``) or from feature matches (``auto``; a refusal names the
    two photographs, ``names``: left's and right's)."""
    import numpy as np

    from pipeline.common.projective import rms
    from pipeline.errors import DegenerateGeometryError
    from pipeline.stages._inputs import load_pairs
    from pipeline.vision.matching import MatchingError
    from pipeline.vision.mosaic import auto_homography, fit_model

    if cfg.correspondences == "manual":
        pl, pr = load_pairs(clicks, left, right, corr)
        try:
            H, res = fit_model(pr, pl, right.shape, left.shape, model=cfg.model, refine=cfg.refine)
        except DegenerateGeometryError as err:
            raise DegenerateGeometryError(f"{clicks}: {err}") from None
        stats = {"n_matches": len(pl), "n_inliers": len(pl), "inlier_rms_px": rms(res)}
        return H, stats, (pr, pl, np.ones(len(pl), bool))
    try:
        m = auto_homography(
            right, left, ratio=cfg.ratio, threshold_px=cfg.ransac_threshold_px, method=cfg.robust_method,
            min_matches=cfg.min_matches, min_inliers=cfg.min_inliers, refine=cfg.refine, model=cfg.model,
            detector=cfg.detector,
        )  # fmt: skip
    except (MatchingError, DegenerateGeometryError) as err:
        if names is None:
            raise
        raise type(err)(f"{names[1]} onto {names[0]}: {err}") from None
    stats = {"n_matches": int(len(m.pts_src)), "n_inliers": int(m.inliers.sum()), "inlier_rms_px": m.inlier_rms_px}
    return m.H, stats, (m.pts_src, m.pts_dst, m.inliers)


def run(job) -> None:
    from pipeline import io
    from pipeline.errors import DegenerateGeometryError
    from pipeline.stages._inputs import check_two_photographs
    from pipeline.vision.mosaic import create_mosaic, score_mosaic

    cfg: MosaicConfig = job.config["mosaic"]
    i = job.inputs
    left, right = io.read_image(i.left), io.read_image(i.right)
    if cfg.model == "rotation" and left.shape[:2] != right.shape[:2]:
        from pipeline.errors import InputFileError

        raise InputFileError(
            f"{i.right}: {right.shape[1]} x {right.shape[0]} px, but {i.left.name} is {left.shape[1]} x {left.shape[0]} px; "
            "mosaic.model: rotation is one camera turned on the spot (one K for both shots): take both at one size, "
            "or use mosaic.model: homography"
        )
    check_two_photographs(left, right, i.left, i.right, "a mosaic joins two shots of a scene turned between them")
    H, stats, matches = pair_homography(cfg, job.config["correspondences"], i.clicks, left, right, (str(i.left), str(i.right)))
    log.info(
        "H right -> left from %s: %d matches, %d inliers, RMS %.3f px",
        cfg.correspondences, stats["n_matches"], stats["n_inliers"], stats["inlier_rms_px"],
    )  # fmt: skip
    try:
        mos = create_mosaic(
            left, right, H, blending=cfg.blending, gain_compensation=cfg.gain_compensation,
            max_pixels=cfg.max_output_pixels, bands=cfg.multiband_bands,
        )  # fmt: skip
    except DegenerateGeometryError as err:  # the H the clicks or the matches gave: name them
        source = i.clicks if cfg.correspondences == "manual" else f"{i.right.name} onto {i.left.name} (automatic matches)"
        raise DegenerateGeometryError(f"{source}: {err}") from None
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
    if i.truth:
        scores = score_mosaic(mos, H, right.shape, io.read_json(i.truth), io.read_image(i.ideal), cfg.blending, cfg.multiband_bands)
        metrics.update(scores)
        log.info(
            "corner error %.3f px; PSNR %.2f dB over the overlap", scores["h_corner_error_px"], scores["psnr_vs_truth_db"]["overlap"]
        )
    io.write_image(job.outputs.panorama, mos.image, jpeg_quality=cfg.jpeg_quality)
    io.write_json(job.outputs.metrics, metrics)
    _record(job, left, right, H, mos, matches)


def _record(job, left, right, H, mos, matches) -> None:
    import numpy as np

    from pipeline import record
    from pipeline.common.projective import apply_homography
    from pipeline.vision.mosaic import feather_weights
    from pipeline.vision.warp import image_corners, shrink_to_width

    stage, (src, dst, inl), c = job.stage, matches, mos.canvas
    views = ["left", "right", "mosaic"]
    with record.recording(job.outputs.rrd, scene=job.scene, stage=stage, blueprint=record.image_views(stage, views)) as rec:
        record.log_image(rec, f"/{stage}/left/image", left)
        record.log_image(rec, f"/{stage}/right/image", right)
        record.log_points(rec, f"/{stage}/right/image/inliers", src[inl], radius=2.0)
        record.log_points(rec, f"/{stage}/right/image/outliers", src[~inl], color=record.COLORS["error"], radius=2.0)
        record.log_points(rec, f"/{stage}/left/image/inliers", dst[inl], radius=2.0)
        record.log_points(rec, f"/{stage}/left/image/outliers", dst[~inl], color=record.COLORS["error"], radius=2.0)
        record.log_image(rec, f"/{stage}/mosaic/image", mos.image)
        off = np.array([-c.ox, -c.oy], float)
        for name, shape, Hm in (("left", left.shape, np.eye(3)), ("right", right.shape, H)):
            poly = apply_homography(Hm, image_corners(shape)) + off
            record.log_outline(rec, f"/{stage}/mosaic/image/{name}_footprint", np.vstack([poly, poly[:1]]), label=name)
        # the weights' share does not change with scale: shown from masks of at most
        # record.ENCODE_ABOVE_PX pixels (a 12 MP pair's canvas is 25-45 MP)
        width = max(1, int(c.width * min(1.0, (record.ENCODE_ABOVE_PX / (c.width * c.height)) ** 0.5)))
        f1, f2 = (feather_weights(shrink_to_width(m.astype(np.uint8), width, nearest=True)) for m in (mos.mask1, mos.mask2))
        record.log_heatmap(rec, f"/{stage}/blend_weight_left/image", f1 / np.maximum(f1 + f2, 1e-9))
