"""Stage: the correspondences of a Floor-E scene (seed 000 §2.3).

Reads ``correspondences/floor2_floor3.csv`` (``x1,y1,x2,y2``) or, with
``floor2_floor3: auto``, matches floor2 and floor3 itself (:mod:`pipeline.vision.matching`);
checks the points against the images, and writes them as JSON for the homography stage. Its
config section also holds the settings of floor2's tile corners, which the overhead stage reads
(``correspondences/floor2_tiles.csv``, or with ``floor2_tiles: auto`` the tile lattice).
"""

from __future__ import annotations

import logging

from typing import Literal

from pydantic import Field

from pipeline import layout
from pipeline.config import Section
from pipeline.workflow.declare import (
    Memory,
    Stage,
    Work,
    inputs_from,
    metrics,
    recording,
    scene_file,
    work,
)

log = logging.getLogger("pipeline")

class AutoMatchConfig(Section):
    """Automatic floor correspondences: features, the ratio test, a robust fit of the floor's
    homography and a refit on its inliers (``correspondences.floor2_floor3: auto``,
    ``floor6_floor7: auto``). Defaults chosen by ``benchmarks/matching_accuracy.py``."""

    #: ``asift`` (SIFT on simulated affine views) matches a floor seen from two positions where
    #: plain ``sift`` finds too few correct matches (the rendered floor pairs: under a dozen)
    detector: Literal["sift", "asift"] = "asift"
    #: SIFT's contrast threshold: a plain floor's faint texture needs less than Lowe's 0.04
    contrast_threshold: float = Field(0.01, gt=0.0, le=1.0)
    #: Lowe's ratio test
    ratio: float = Field(0.8, gt=0.0, le=1.0)
    robust_method: Literal["usac_magsac", "ransac"] = "usac_magsac"
    #: inlier threshold of the robust fit and the refit (px in the second view): small, so
    #: that features on objects standing on the floor, which move by their parallax, are outliers
    threshold_px: float = Field(1.5, gt=0.0, le=100.0)
    #: views larger than this are matched shrunk to it: ASIFT's time grows with the pixels and
    #: the texture (two 640 x 480 views of the rendered floor: 4 s; the 400 x 320 graffiti
    #: pair, textured all over: 18 s)
    max_match_pixels: int = Field(1_000_000, ge=10_000, le=1_000_000_000)
    #: refine by direct alignment of the images after the feature fit (kept only where the
    #: feature inliers still fit it); helps where keypoints crowd into part of a view
    photometric_refine: bool = False
    #: planes fitted in turn to the matches; the one whose homography lines up the views' edges
    #: best is the floor (a textured object's face can hold more matches than a plain floor:
    #: the default world rendered with one sample per pixel, floor6 -> floor7 87 px off with 1
    #: plane, 3.5 px with 3; still too far for the objects stage, so look at the inliers)
    planes: int = Field(3, ge=1, le=10)
    #: then match the keypoints again near where the chosen homography puts them, within this
    #: many pixels (at 640 wide; 0: off), and refit (kept where the views' edges line up at
    #: least as well): a floor of repeated tiles fails the global ratio test, not this one. The
    #: default world: floor6 -> floor7 0.50 -> 0.46 px; with one sample per pixel 3.5 -> 1.3 px
    guided_radius_px: float = Field(3.0, ge=0.0, le=100.0)
    #: fewer matches or inliers stop the stage (a few dozen floor points fit a homography well)
    min_matches: int = Field(30, ge=4, le=100000)
    min_inliers: int = Field(20, ge=4, le=100000)


class TileLatticeConfig(Section):
    """The tile lattice found in floor2 (``correspondences.floor2_tiles: auto``): its grout
    lines, their two vanishing points and the square grid fitted to them."""

    #: segments shorter than this fraction of the image diagonal are texture, not grout
    min_segment_frac: float = Field(0.02, gt=0.0, le=0.5)
    #: a segment belongs to a family of grout lines when it points at its vanishing point
    #: within this angle, or its endpoints lie within ``vp_tol_px`` (px at 640 wide) of the
    #: line from its midpoint to the point (short segments' angles are noisy)
    vp_tol_deg: float = Field(1.0, gt=0.0, le=10.0)
    vp_tol_px: float = Field(1.0, gt=0.0, le=20.0)
    #: lines each family needs (3 lines: 2 tiles across)
    min_lines: int = Field(3, ge=2, le=100)
    #: the grout's centre must differ from the tiles beside it by this many grey levels
    min_grout_contrast: float = Field(5.0, gt=0.0, le=255.0)
    #: the fitted grid must pass within this RMS of the grout's centres (px at 640 wide; the
    #: rendered rooms: 0.45-0.8 px, the lens's distortion that a homography cannot follow)
    max_rms_px: float = Field(2.0, gt=0.0, le=100.0)
    #: the tiles must be square within this (the larger of the sides' relative difference and
    #: the cosine of their angle) at the focal length that makes them most square, with square
    #: pixels and the principal point at the image centre: the rendered rooms give under 0.01
    #: (lens distortion), tiles of 2 x 3 0.2
    max_shape_error: float = Field(0.05, gt=0.0, le=1.0)

    def settings(self):
        from pipeline.vision.lattice import LatticeSettings

        return LatticeSettings(**self.model_dump())


class CorrespondencesConfig(Section):
    """The floor correspondences: clicked CSV files or automatic matches, and their checks."""

    #: point sets whose smaller/larger principal spread is below this are refused as collinear
    collinearity_tol: float = Field(1e-3, gt=0.0, lt=1.0)
    #: refuse clicked points more than this many pixels outside their image
    outside_tolerance_px: float = Field(0.5, ge=0.0, le=1000.0)
    #: floor2 -> floor3 (§2.3): ``manual``, correspondences/floor2_floor3.csv; ``auto``, matched
    floor2_floor3: Literal["manual", "auto"] = "manual"
    #: floor6 -> floor7 (§3, the objects stage): ``manual``, correspondences/floor6_floor7.csv;
    #: ``auto``, matched (features on the objects are outliers of the floor's homography)
    floor6_floor7: Literal["manual", "auto"] = "manual"
    #: floor2's tile corners (§2.3.1, the overhead view): ``manual``,
    #: correspondences/floor2_tiles.csv; ``auto``, the tile lattice found in floor2's grout lines
    floor2_tiles: Literal["manual", "auto"] = "manual"
    auto: AutoMatchConfig = AutoMatchConfig()
    lattice: TileLatticeConfig = TileLatticeConfig()


def clicked_file(setting: str, name: str):
    """The clicked file ``name`` (pairs, or tile corners) where ``correspondences.<setting>``
    is ``manual``; with ``auto`` the stage finds the points itself."""

    def resolve(ctx) -> list[str]:
        return [ctx.scene_path(name)] if getattr(ctx.section("correspondences"), setting) == "manual" else []

    return inputs_from(resolve, many=False, scene=True, instead=f"correspondences.{setting}: auto")


def matched_pairs(img_src, img_dst, cfg: CorrespondencesConfig, what: str):
    """``(H, src, dst, stats)``: the floor homography of a pair from automatic matches, and
    its inlier matches."""
    from pipeline.common.camera import px_scale
    from pipeline.vision.matching import match_plane, photometric_refine

    a = cfg.auto
    H, fit = match_plane(
        img_src, img_dst, detector=a.detector, ratio=a.ratio, contrast_threshold=a.contrast_threshold,
        max_pixels=a.max_match_pixels, method=a.robust_method, threshold_px=a.threshold_px,
        min_matches=a.min_matches, min_inliers=a.min_inliers, section="correspondences.auto", planes=a.planes,
        guided_radius_px=a.guided_radius_px * px_scale(img_src.shape[1]),
    )  # fmt: skip
    refined = False
    if a.photometric_refine:
        H, refined = photometric_refine(img_src, img_dst, H, fit, threshold_px=a.threshold_px)
    log.info(
        "%s: %d %s matches, %d floor inliers (%s, %.2g px)%s", what, len(fit.src), a.detector.upper(), fit.n_inliers,
        a.robust_method, a.threshold_px, ", refined by direct alignment" if refined else "",
    )  # fmt: skip
    stats = {"source": "auto", "detector": a.detector, "n_matches": len(fit.src), "n_inliers": fit.n_inliers, "photometric_refined": refined}
    return H, fit.src[fit.inliers], fit.dst[fit.inliers], stats


def with_aligned_homography(est, H, src, dst):
    """``est`` (the refit of the matches ``src -> dst``) carrying instead the homography ``H``
    that direct alignment refined, with its transfer errors on those matches."""
    from dataclasses import replace

    from pipeline.vision.geometry import transfer_errors

    return replace(est, H=H, residuals_px=transfer_errors(H, src, dst), method="auto+direct_alignment")


STAGE = Stage(
    name="correspondences",
    run="pipeline.stages.correspondences:run",
    config={"correspondences": CorrespondencesConfig},
    inputs={
        "floor2": scene_file(layout.FLOOR2),
        "floor3": scene_file(layout.FLOOR3),
        "pairs": clicked_file("floor2_floor3", layout.FLOOR2_FLOOR3),
    },
    outputs={"points": work("correspondences.json"), "metrics": metrics(), "rrd": recording()},
    memory=Memory(350, 30),
    work=Work(0.05, 0.02),  # 0.06-0.08 s at 0.3 MP, 0.3 s at 11 MP (benchmarks/README.md)
)


def run(job) -> None:
    from pipeline import io
    from pipeline.stages._inputs import load_pairs
    from pipeline.vision.geometry import collinearity

    cfg: CorrespondencesConfig = job.config["correspondences"]
    i, o = job.inputs, job.outputs
    img2, img3 = io.read_image(i.floor2), io.read_image(i.floor3)
    if i.pairs is None:
        H_auto, pts2, pts3, stats = matched_pairs(img2, img3, cfg, "floor2 -> floor3")
        source = f"automatic matches of {i.floor2.name} and {i.floor3.name}"
    else:
        pts2, pts3 = load_pairs(i.pairs, img2, img3, cfg)
        stats, source = {"source": "manual"}, str(i.pairs)
        log.info("%s: %d valid correspondences", i.pairs.name, len(pts2))
    points = {
        "floor2_floor3": {
            "pts1": pts2, "pts2": pts3, "source": source, "method": stats["source"],
            # a homography refined by direct alignment is not a fit of these points alone
            **({"H": H_auto} if stats.get("photometric_refined") else {}),
        },  # fmt: skip
    }
    metrics = {
        "floor2_floor3": {**stats, "n_points": len(pts2), "spread_ratio_1": collinearity(pts2), "spread_ratio_2": collinearity(pts3)},
    }
    io.write_json(o.points, points)
    io.write_json(o.metrics, metrics)
    _record(job, img2, img3, pts2, pts3)


def _record(job, img2, img3, pts2, pts3) -> None:
    from pipeline import record

    stage = job.stage
    with record.recording(
        job.outputs.rrd, scene=job.scene, stage=stage, blueprint=record.image_views(stage, ["floor2", "floor3"])
    ) as rec:
        labels = [str(k + 1) for k in range(len(pts2))]
        for view, img, pts in (("floor2", img2, pts2), ("floor3", img3, pts3)):
            record.log_image(rec, f"/{stage}/{view}/image", img)
            record.log_points(rec, f"/{stage}/{view}/image/pairs", pts, labels=labels)
