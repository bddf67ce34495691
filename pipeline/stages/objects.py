"""Stage: objects that stick out of the floor, and the robot's world map (seed 000 §3).

Deliverables: ``floor6_to_7.jpg`` and ``floor7_to_6.jpg`` (each view warped into the other by
the floor homography), ``diffImage.jpg`` (§3.1, in floor6's frame), ``binaryDiffImage.jpg``
(§3.2), ``worldmap.jpg`` (§3.3: floor6 with each object's centroid and ground-contact point and
their world positions) and ``sec3_3.mat`` (``imgpts``, ``worldpts``, ``H``, ``stats``).
"""

from __future__ import annotations

import logging
from typing import Literal

from pydantic import Field, field_validator

from pipeline import layout
from pipeline.config import JpegQuality, MaxOutputPixels, Section
from pipeline.stages.correspondences import CorrespondencesConfig
from pipeline.workflow.declare import (
    Memory,
    Stage,
    deliverable,
    metrics,
    recording,
    scene_file,
    truth,
    work,
)

log = logging.getLogger("pipeline")

class ObjectsConfig(Section):
    """Non-planar object detection and the world map (seed 000 §3)."""

    refine: bool = True
    #: misalignment (px) the difference forgives before clean-up (0 = the plain difference);
    #: a homography from a dozen clicks is off by a pixel or two
    align_tolerance_px: int = Field(1, ge=0, le=10)
    #: difference (8-bit, largest channel) above which a pixel is "not floor"
    threshold: float = Field(30.0, gt=0.0, lt=255.0)
    #: median filter aperture (odd; 1 = off) against sensor and JPEG noise
    median_ksize: int = Field(3, ge=1, le=31)

    @field_validator("median_ksize")
    @classmethod
    def _odd(cls, k: int) -> int:
        if k % 2 == 0:
            raise ValueError(f"must be odd (a median filter needs a centre pixel), got {k}")
        return k

    #: opening radius: removes residue thinner than about 2 r + 1 px
    open_radius: int = Field(1, ge=0, le=50)
    #: closing radius: joins the pieces of one object
    close_radius: int = Field(9, ge=0, le=100)
    #: regions smaller than this are noise
    min_area_px: int = Field(150, ge=1, le=10**7)
    #: cleared band along the edge of the overlap, where interpolation mixes in the outside
    border_px: int = Field(4, ge=0, le=100)
    #: rows above the bottom of a blob averaged for its ground-contact point
    contact_band_px: int = Field(2, ge=0, le=50)
    #: ``colour``: the contact point is the lowest point of the blob grown by the pixels of
    #: floor6 whose colour is not the floor's (where an object meets the floor both views see
    #: the object, so the difference, and the blob, stops short of the base);
    #: ``blob_bottom``: the lowest point of the blob itself
    contact_method: Literal["colour", "blob_bottom"] = "colour"
    #: chroma distance (CIELAB a*b*) from the floor's median chroma that counts as object
    #: colour; at least four robust spreads of the floor's own chroma are always required
    contact_colour_tol: float = Field(6.0, gt=0.0, le=100.0)
    #: how far (px) below a blob's bottom the grown region may reach
    contact_max_extend_px: int = Field(40, ge=0, le=1000)
    #: the two views must overlap on at least this fraction of floor6 under the homography
    min_overlap_fraction: float = Field(0.05, gt=0.0, le=1.0)
    max_output_pixels: MaxOutputPixels = 40_000_000
    jpeg_quality: JpegQuality = 95



def _shown(name: str):
    return deliverable(name, caption="objects.rst", section="000 §3 objects")


STAGE = Stage(
    name="objects",
    run="pipeline.stages.objects:run",
    config={"objects": ObjectsConfig, "correspondences": CorrespondencesConfig},
    inputs={
        "floor6": scene_file(layout.FLOOR6),
        "floor7": scene_file(layout.FLOOR7),
        "pairs": scene_file(layout.FLOOR6_FLOOR7),
        "world": scene_file(layout.FLOOR6_WORLD_CSV),
        "truth": truth(layout.TRUTH_FLOORE),
        "masks": truth(layout.TRUTH_MASKS),
    },
    outputs={
        "warp_6_to_7": _shown("floor6_to_7.jpg"),
        "warp_7_to_6": _shown("floor7_to_6.jpg"),
        "diff": _shown("diffImage.jpg"),
        "binary": _shown("binaryDiffImage.jpg"),
        "worldmap": _shown("worldmap.jpg"),
        "mat": deliverable("sec3_3.mat"),
        "labels": work("floor6_blobs.png"),
        "metrics": metrics(),
        "rrd": recording(),
    },
    memory=Memory(400, 110),
)


def load_views(i, corr: CorrespondencesConfig):
    """floor6 and floor7 (one camera, one size), the floor pairs and the world points."""
    from pipeline import io
    from pipeline.errors import InputFileError
    from pipeline.stages._inputs import load_image_to_plane, load_pairs
    from pipeline.vision.correspondences import WORLD_COLUMNS

    img6, img7 = io.read_image(i.floor6), io.read_image(i.floor7)
    if img6.shape != img7.shape:
        raise InputFileError(
            f"{i.floor7}: size {img7.shape[1]} x {img7.shape[0]} differs from "
            f"{i.floor6.name}'s {img6.shape[1]} x {img6.shape[0]}; the two views must come from one camera"
        )
    p6, p7 = load_pairs(i.pairs, img6.shape, img7.shape, corr)
    imgpts, worldpts = load_image_to_plane(i.world, WORLD_COLUMNS, img6.shape, corr, "world")
    return img6, img7, (p6, p7), (imgpts, worldpts)


def _fit(p1, p2, source, refine: bool):
    from pipeline.errors import DegenerateGeometryError
    from pipeline.vision.geometry import estimate_homography

    est = estimate_homography(p1, p2, refine=refine)
    if not est:
        raise DegenerateGeometryError(f"{source}: {est.reason}")
    return est


def run(job) -> None:
    import numpy as np

    from pipeline import io
    from pipeline.common.projective import rms
    from pipeline.vision.detection import (
        detect_objects,
        score_floor_homography,
        score_objects,
    )

    cfg: ObjectsConfig = job.config["objects"]
    i, o = job.inputs, job.outputs
    img6, img7, (p6, p7), (imgpts, worldpts) = load_views(i, job.config["correspondences"])
    est = _fit(p6, p7, str(i.pairs), cfg.refine)
    log.info("floor homography floor6 -> floor7 from %d floor points, transfer RMS %.3f px", est.n_points, rms(est.residuals_px))
    wfit = _fit(imgpts, worldpts, str(i.world), cfg.refine)
    det = detect_objects(img6, img7, est.H, wfit.H, **cfg.model_dump(exclude={"refine", "max_output_pixels", "jpeg_quality"}))
    log.info("%d blobs after clean-up", len(det.blobs))

    metrics = {
        "n_points": est.n_points,
        "residual_rms_px": rms(est.residuals_px),
        "H_7_from_6": est.H,
        "overlap_pct": 100.0 * float(det.overlap.mean()),
        "world_fit_residual_rms_m": rms(wfit.residuals_px),
        "n_blobs": len(det.blobs),
        "contact_method": cfg.contact_method,
        "blobs": [
            {
                "centroid_px": b.centroid,
                "contact_px": b.contact,
                "area_px": b.area_px,
                "centroid_world_m": det.stats[2:, k].tolist(),
                "contact_world_m": det.contacts_world[k].tolist(),
            }
            for k, b in enumerate(det.blobs)
        ],
    }
    truth = io.read_json(i.truth) if i.truth else None
    if truth is not None:
        metrics.update(score_objects(det.blobs, det.labels, wfit.H, truth, io.read_masks(i.masks)))
        metrics["h_transfer_rms_px"] = score_floor_homography(est.H, np.asarray(truth["homographies"]["floor7_from_floor6"]), img6.shape)
    worldmap = _world_map_image(img6, det)

    q = cfg.jpeg_quality
    io.write_image(o.warp_6_to_7, det.warp_6_to_7, jpeg_quality=q)
    io.write_image(o.warp_7_to_6, det.warp_7_to_6, jpeg_quality=q)
    io.write_image(o.diff, det.diff, jpeg_quality=q)
    io.write_image(o.binary, (det.binary * 255).astype(np.uint8), jpeg_quality=q)
    io.write_image(o.worldmap, worldmap, jpeg_quality=q)
    io.write_mat(o.mat, {"imgpts": imgpts, "worldpts": worldpts, "H": wfit.H, "stats": det.stats})
    io.write_labels(o.labels, det.labels)
    io.write_json(o.metrics, metrics)
    _record(job, img6, img7, p6, p7, det, worldmap, truth)


def _world_map_image(img6, det):
    """floor6 with each object's centroid ``c`` (yellow) and ground contact ``g`` (cyan) and
    their world positions."""
    from pipeline.common import draw

    stats, contacts = det.stats, det.contacts
    out = draw.draw_labelled_points(img6, stats[:2].T, [f"c ({x:.2f}, {y:.2f}) m" for x, y in stats[2:].T], color=(255, 255, 0))
    out = draw.draw_labelled_points(out, contacts, [f"g ({x:.2f}, {y:.2f}) m" for x, y in det.contacts_world], color=(0, 255, 255))
    return out if det.blobs else draw.caption(out, "no objects detected")


def _record(job, img6, img7, p6, p7, det, worldmap, truth) -> None:
    from pipeline import record

    stage = job.stage
    views = ["floor6", "floor7", "floor7_to_6", "diff", "binary", "worldmap"]
    with record.recording(job.outputs.rrd, scene=job.scene, stage=stage, blueprint=record.image_views(stage, views)) as rec:
        record.log_image(rec, f"/{stage}/floor6/image", img6)
        record.log_points(rec, f"/{stage}/floor6/image/floor_points", p6)
        record.log_image(rec, f"/{stage}/floor7/image", img7)
        record.log_points(rec, f"/{stage}/floor7/image/floor_points", p7)
        record.log_image(rec, f"/{stage}/floor7_to_6/image", det.warp_7_to_6)
        record.log_heatmap(rec, f"/{stage}/diff/image", det.diff.max(axis=2))
        record.log_segmentation(rec, f"/{stage}/binary/image", det.labels)
        labels = [f"{k + 1}" for k in range(len(det.blobs))]
        record.log_points(rec, f"/{stage}/binary/image/centroids", det.stats[:2].T, labels=labels)
        record.log_points(rec, f"/{stage}/binary/image/contacts", det.contacts, color=record.COLORS["predicted"])
        record.log_image(rec, f"/{stage}/worldmap/image", worldmap)
        record.log_world_map(rec, "/world/map", det.contacts_world, det.stats[2:].T, truth=truth)
