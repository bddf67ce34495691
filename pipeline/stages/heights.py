"""Stage: each detected object's height above the floor from floor6 and floor7 (beyond seed 000
§3: the residual parallax of §2.1.1 measured).

The calibrated camera (§4.1), floor6's pose from the board lying on the floor in check_ext
(§4.2, the same camera position) and the floor points of the floor homography (§3) place both
views on the floor; a plane sweep then finds the height of each object's top
(:mod:`pipeline.vision.heights`).

Deliverables: ``object_heights.csv`` (one row per object of ``sec3_3.mat``, in its order: the
height in metres, or empty with the reason it cannot be estimated) and ``object_heights.png``
(floor6 with each object's pixels coloured by the height they matched at, and its label).
"""

from __future__ import annotations

import logging

from pydantic import Field

from pipeline import layout
from pipeline.config import Section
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


class HeightsConfig(Section):
    """Object heights from the two views of §3 (beyond the seed). Pixel sizes are stated for a
    640-pixel-wide image and scale with the working width."""

    #: spacing of the swept planes (m): a few millimetres, below what the views resolve (about
    #: 2 to 6 px per cm at the default world's objects)
    step_m: float = Field(0.002, gt=0.0, le=0.1)
    #: the sweep works on images at most this wide (larger ones are reduced when undistorted):
    #: the 640-px default world gives heights to about 5 mm; more pixels cost time, not accuracy
    max_width_px: int = Field(1280, ge=64, le=20000)
    #: side of the square window of the normalised cross-correlation (odd, px at 640 wide)
    window_px: int = Field(7, ge=3, le=51)
    #: a pixel's height counts when its best correlation reaches this ...
    min_score: float = Field(0.9, gt=0.0, le=1.0)
    #: ... and floor6 has this much texture in its window (grey-level variance; 20 is a standard
    #: deviation of 4.5 levels, above the sensor noise of the rendered world and of JPEG)
    min_texture: float = Field(20.0, ge=0.0, le=10000.0)
    #: histogram bin (m) of the pixels' heights
    bin_m: float = Field(0.01, gt=0.0, le=0.2)
    #: the object's height is the highest mode of the histogram holding at least this fraction
    #: of the fullest mode's pixels (the generated rooms: a side's edge lower down can be fuller
    #: than the top; stray matches higher up hold under an eighth of it)
    mode_fraction: float = Field(0.3, gt=0.0, le=1.0)
    #: ... and whose pixels, seen at that height, lie no nearer the camera than the object's
    #: base less this: a top cannot overhang its base (a stray match too high lands in front
    #: of it; the generated rooms: a can's 33-cm top taken at 45 cm)
    overhang_m: float = Field(0.03, ge=0.0, le=1.0)
    #: heights below this are the floor (shadows, the object's base, floor in its region)
    min_height_m: float = Field(0.02, ge=0.0, le=1.0)
    #: pixels the height must be supported by (at 640 wide; scaled with the working area)
    min_support_px: int = Field(30, ge=1, le=10**6)
    #: the crop swept around each object's pixels (the windows at its edge see their
    #: neighbourhood); only the object's own pixels vote
    margin_px: int = Field(20, ge=0, le=500)
    #: below this parallax (px of floor7 per cm of height at the object; at 640 wide) the views
    #: cannot tell heights apart and none is reported; where even the floor point that moves
    #: most does not reach it, the stage stops: floor7 was taken from floor6's position
    #: (the camera turned on the spot) or too near it
    min_parallax_px_per_cm: float = Field(0.5, gt=0.0, le=100.0)
    #: floor7's pose from the floor points must reproject them within this RMS (px at 640 wide):
    #: the default world's 12 clicks give 0.84 px
    max_pose_rms_px: float = Field(3.0, gt=0.0, le=100.0)
    #: check_ext must be taken from floor6's camera position (its board places floor6's camera):
    #: the homography between the two views (SIFT matches of the floor) must stay within this
    #: RMS of the identity over the image (px at 640 wide). The rendered worlds: 0.03-0.3 px;
    #: the camera moved by 2 % of the view and 6 px: 4.6 px. A wrong position scales every
    #: height without any other sign
    max_position_shift_px: float = Field(1.5, gt=0.0, le=100.0)
    #: blur the sharper of floor6 and floor7 to the other's sharpness before the sweep (the
    #: round Gaussian of the objects stage's match, fitted again here on the floor the pairs'
    #: homography lays onto floor6): a blurred view lowers every correlation, and floor7
    #: blurred by 3 px left the can without a height
    match_sharpness: bool = True
    #: stop where that blur is wider than this (px at 640 wide): with floor7 blurred by 4 px
    #: (3.75 px found) the 8-cm tin came out 3.4 cm high, matched or not
    max_blur_px: float = Field(3.0, ge=0.5, le=50.0)

    def settings(self):
        from pipeline.vision.heights import SweepSettings

        return SweepSettings(**self.model_dump(exclude={"max_width_px", "max_pose_rms_px", "max_position_shift_px",
                                                        "match_sharpness", "max_blur_px"}))  # fmt: skip


STAGE = Stage(
    name="heights",
    run="pipeline.stages.heights:run",
    config={"heights": HeightsConfig},
    inputs={
        "floor6": scene_file(layout.FLOOR6),
        "floor7": scene_file(layout.FLOOR7),
        "ext": scene_file(layout.CHECK_EXT),
        "labels": upstream("objects", "labels"),
        "pairs": upstream("objects", "floor_pairs"),
        "camera": upstream("calibration", "camera"),
        "truth": truth(layout.TRUTH_FLOORE),
        "masks": truth(layout.TRUTH_MASKS),
    },
    outputs={
        "csv": deliverable("object_heights.csv"),
        "figure": deliverable("object_heights.png", caption="heights.rst", section="000 §3 objects"),
        "metrics": metrics(),
        "rrd": recording(),
    },
    memory=Memory(300, 60),
    work=Work(1.0, 0.28),  # 1.0 s at 0.3 MP, 3.9-4.3 s at 11 MP (benchmarks/README.md)
)

COLUMNS = ("object", "centroid_x_px", "centroid_y_px", "height_m", "support_px", "spread_m", "parallax_px_per_cm", "note")


def run(job) -> None:
    import numpy as np

    from pipeline import io
    from pipeline.common.camera import px_scale
    from pipeline.errors import DegenerateGeometryError, InputFileError
    from pipeline.stages._inputs import same_position
    from pipeline.vision.detection import label_pixels
    from pipeline.vision.heights import camera_height, estimate_heights, floor_parallax, second_view_pose
    from pipeline.vision.object_figures import heights_figure

    cfg: HeightsConfig = job.config["heights"]
    i, o = job.inputs, job.outputs
    img6, img7 = io.read_image(i.floor6), io.read_image(i.floor7)
    labels = io.read_labels(i.labels)
    cam = io.read_json(i.camera)
    if cam.get("floor6_pose") is None:
        raise InputFileError(f"{i.camera}: no pose of floor6's camera (check_ext's board); the heights need it")
    K, dist = np.asarray(cam["K"]), np.asarray(cam["dist"], np.float64).ravel()
    if tuple(cam["image_size"]) != (img6.shape[1], img6.shape[0]):
        raise InputFileError(
            f"{i.floor6}: {img6.shape[1]} x {img6.shape[0]} px, but the camera was calibrated at "
            f"{cam['image_size'][0]} x {cam['image_size'][1]} px; the heights need floor6 and floor7 from the calibrated camera"
        )
    R6, t6 = np.asarray(cam["floor6_pose"]["R"]), np.asarray(cam["floor6_pose"]["t_m"])
    scale = px_scale(img6.shape[1])
    shift = same_position(i.floor6, img6, i.ext, cfg.max_position_shift_px, "heights.max_position_shift_px")
    pairs = io.read_csv_table(i.pairs, ("x1", "y1", "x2", "y2"))
    try:
        R7, t7, pose_rms = second_view_pose(pairs[:, :2], pairs[:, 2:], K, dist, R6, t6)
    except DegenerateGeometryError as e:
        raise DegenerateGeometryError(f"{i.pairs}: floor7's pose from the floor points and {i.camera}: {e}") from None
    if pose_rms > cfg.max_pose_rms_px * scale:
        raise DegenerateGeometryError(
            f"{i.pairs}: floor7's pose from {len(pairs)} floor points reprojects them with an RMS of {pose_rms:.2f} px, "
            f"more than heights.max_pose_rms_px = {cfg.max_pose_rms_px:g} (x {scale:.2f} for the image width); the floor "
            "points and the calibrated camera disagree (a wrong calibration, or automatic floor matches that locked onto a "
            "wrong homography: see the objects stage's recording)"
        )
    h6, h7 = camera_height(R6, t6), camera_height(R7, t7)
    if h6 * h7 <= 0:
        raise DegenerateGeometryError(
            f"{i.pairs}: floor7's pose from the floor points puts its camera {h7:+.3f} m from the floor, on the other side "
            f"of it from floor6's ({h6:+.3f} m): the points are not one floor seen by floor6 and floor7 (mirrored or swapped columns?)"
        )
    log.info("floor7's pose from %d floor points: reprojection RMS %.3f px; cameras %.3f and %.3f m above the floor",
             len(pairs), pose_rms, abs(h6), abs(h7))  # fmt: skip
    most, baseline = floor_parallax(K, dist, R6, t6, R7, t7, pairs[:, :2])
    if most < cfg.min_parallax_px_per_cm * scale:
        # the parallax grows about in proportion to a short step; a step of a few mm has no direction to trust
        needed = baseline * cfg.min_parallax_px_per_cm * scale / max(most, 1e-12)
        hint = (f": a step about {1000 * needed:.0f} mm long in the same direction would reach the limit (a step aside, "
                "across the view, is surer)" if baseline >= 0.005 else " (a step aside)")  # fmt: skip
        raise DegenerateGeometryError(
            f"{i.floor6} and {i.floor7} show too little parallax: floor7's pose puts its camera {1000 * baseline:.0f} mm "
            f"from floor6's, and a point 1 cm above the floor moves by at most {most:.3f} px between the views (at the floor "
            f"points of {i.pairs}), under heights.min_parallax_px_per_cm = {cfg.min_parallax_px_per_cm:g} (x {scale:.2f} "
            "for the image width). A camera turned on the spot, or moved by too little, sees every point, on the floor or "
            "not, where (nearly) one homography puts it: neither the objects' difference nor the heights can see an "
            f"object. Take floor7 from another place{hint}"
        )
    log.info("floor7's camera %.0f mm from floor6's: up to %.2f px per cm of height at the floor points", 1000 * baseline, most)
    sharpness = None
    if cfg.match_sharpness:
        img6, img7, sharpness = _match_sharpness(img6, img7, pairs, cfg.max_blur_px, i)
    try:
        res = estimate_heights(img6, img7, labels, K, dist, (R6, t6), (R7, t7), cfg.settings(), max_width=cfg.max_width_px)
    except DegenerateGeometryError as e:
        raise DegenerateGeometryError(f"{i.camera} and {i.pairs}: {e}") from None
    rows = []
    pixels = label_pixels(labels, len(res.objects))
    for k, (est, sens, (ys, xs)) in enumerate(zip(res.objects, res.parallax_px_per_cm, pixels)):
        centroid = (float(xs.mean()), float(ys.mean())) if len(xs) else (float("nan"), float("nan"))
        rows.append({"object": k + 1, "centroid_px": centroid, "height_m": est.height_m, "support_px": est.support_px,
                     "spread_m": est.spread_m, "parallax_px_per_cm": sens, "note": est.reason})  # fmt: skip
        if est.height_m is None:
            log.info("object %d: no height (%s)", k + 1, est.reason)
        else:
            log.info("object %d: %.3f m (%d pixels, spread %.3f m; %.1f px per cm)", k + 1, est.height_m, est.support_px, est.spread_m, sens)
    metrics = {
        "check_ext_shift_px": shift,
        "sharpness": sharpness,
        "floor7_pose_rms_px": pose_rms,
        "n_floor_points": len(pairs),
        "camera_heights_m": [abs(h6), abs(h7)],
        "working_scale": res.scale,
        "swept_to_m": res.max_height_m,
        "objects": rows,
        "n_estimated": sum(r["height_m"] is not None for r in rows),
    }
    truth = io.read_json(i.truth) if i.truth else None
    if truth is not None:
        metrics.update(score_heights(rows, labels, truth, io.read_masks(i.masks)))
        log.info("height errors against the truth: max %.2f cm", metrics["height_error_max_cm"])
    io.write_text(o.csv, _csv(rows))
    truth_m = {int(k): e["true_height_m"] for k, e in metrics.get("height_truth", {}).items() if e.get("true_object")}
    io.write_image(o.figure, heights_figure(res, rows, truth_m))
    io.write_json(o.metrics, metrics)
    _record(job, res, rows)


def _match_sharpness(img6, img7, pairs, max_blur_px: float, i):
    """floor6 and floor7 with the sharper blurred by the round Gaussian that matches it to the
    other on their common floor (:func:`~pipeline.vision.alignment.fit_sharpness`, on floor7
    warped by the pairs' homography; the blur is applied to the view itself, unwarped), and
    the match for the metrics (``None`` where neither is blurred); refused beyond
    ``max_blur_px`` (px at 640 wide)."""
    import cv2
    import numpy as np

    from pipeline.common.camera import REFERENCE_WIDTH_PX, px_scale
    from pipeline.common.projective import local_scale
    from pipeline.vision.alignment import MIN_SHARPNESS_GAIN, fit_sharpness, matched_on_reference, refuse_blur
    from pipeline.vision.geometry import estimate_homography

    scale = px_scale(img6.shape[1])
    H = estimate_homography(pairs[:, :2], pairs[:, 2:], refine=False).H
    # fitted on copies at most 640 wide (as fit_sharpness would search them), so that a 12 MP
    # pair costs no full-size warp; the blur is then applied at full size
    S6, small6, warped, overlap = matched_on_reference(img6, img7, np.linalg.inv(H), max_width=REFERENCE_WIDTH_PX)
    grow = img6.shape[1] / small6.shape[1]
    m = fit_sharpness(small6, warped, overlap, max_sigma_px=1.5 * max_blur_px * scale / grow, cap=30.0).scaled(grow)
    # the round blur alone is what is applied here: it must gain the share by itself
    if m.blurred is None or (not m.at_search_end and m.after_round > m.before * (1.0 - MIN_SHARPNESS_GAIN)):
        log.info("sharpness: neither view blurred before the sweep")
        return img6, img7, None
    refuse_blur(m, max_blur_px * scale, scale, names=(str(i.floor6), str(i.floor7)), key="heights.max_blur_px",
                why="the correlation of blurred views cannot resolve a small object's top (floor7 blurred by 4 px put the "
                    "8-cm tin at 3.4 cm)")  # fmt: skip
    sharp = i.floor6 if m.blurred == "reference" else i.floor7
    sigma = m.sigma_px / scale
    if m.blurred == "reference":
        img6 = cv2.GaussianBlur(img6, (0, 0), m.sigma_px)
        applied = m.sigma_px
    else:
        # fitted in floor6's frame: in floor7's own, times the warp's local scale where their floors overlap
        ys, xs = np.nonzero(overlap)
        centre = np.linalg.inv(S6) @ np.array([xs.mean(), ys.mean(), 1.0])
        applied = m.sigma_px * local_scale(H, centre[:2] / centre[2])
        img7 = cv2.GaussianBlur(img7, (0, 0), applied)
    log.info("sharpness matched before the sweep: %s blurred by a Gaussian of %.2f px (at 640 wide; %.2f px in its own pixels)",
             sharp.name, sigma, applied)  # fmt: skip
    return img6, img7, {"sharper_view_blurred": sharp.name, "sigma_px": sigma}


def score_heights(rows: list[dict], labels, truth: dict, masks: dict) -> dict:
    """Each object's height against the true object it covers most of in floor6 (the truth's
    masks), in cm; a flat object's true height is its own (a sheet: under a millimetre)."""
    import numpy as np

    per, errors = {}, []
    for r in rows:
        region = labels == r["object"]
        overlap = {o["name"]: int(np.count_nonzero(region & masks[f"floor6/{o['name']}"])) for o in truth["objects"]}
        name = max(overlap, key=overlap.get) if overlap and max(overlap.values()) > 0 else None
        if name is None:
            per[str(r["object"])] = {"true_object": None}
            continue
        true_h = next(o["height_m"] for o in truth["objects"] if o["name"] == name)
        entry = {"true_object": name, "true_height_m": true_h, "height_m": r["height_m"]}
        if r["height_m"] is not None:
            entry["error_cm"] = 100.0 * (r["height_m"] - true_h)
            errors.append(abs(entry["error_cm"]))
        per[str(r["object"])] = entry
    return {
        "height_truth": per,
        "height_error_max_cm": float(max(errors)) if errors else float("nan"),
        "height_error_median_cm": float(np.median(errors)) if errors else float("nan"),
    }


def _csv(rows: list[dict]) -> str:
    def num(v, fmt):
        return "" if v is None or v != v else fmt % v

    lines = [",".join(COLUMNS)]
    for r in rows:
        note = r["note"].replace('"', "'")
        lines.append(",".join([
            str(r["object"]), num(r["centroid_px"][0], "%.1f"), num(r["centroid_px"][1], "%.1f"), num(r["height_m"], "%.3f"),
            str(r["support_px"]), num(r["spread_m"], "%.3f"), num(r["parallax_px_per_cm"], "%.2f"), f'"{note}"' if note else "",
        ]))  # fmt: skip
    return "\n".join(lines) + "\n"


def _record(job, res, rows) -> None:
    """The undistorted working floor6 with each object's height at its centroid, and the
    height each confident pixel matched at."""
    import numpy as np

    from pipeline import record

    stage = job.stage
    size = (res.image.shape[1], res.image.shape[0])
    with record.recording(job.outputs.rrd, scene=job.scene, stage=stage, blueprint=record.image_views(stage, ["floor6", "heights"])) as rec:
        record.log_image(rec, f"/{stage}/floor6/image", res.image)
        # each object's centroid in the undistorted working image the recording shows
        centroids, text = [], []
        for r in rows:
            ys, xs = np.nonzero(res.labels == r["object"])
            if len(xs):
                centroids.append((xs.mean(), ys.mean()))
                text.append(f"{r['object']}: " + (f"{r['height_m']:.3f} m" if r["height_m"] is not None else "no height"))
        record.log_points(rec, f"/{stage}/floor6/image/objects", np.array(centroids, float).reshape(-1, 2), labels=text)
        record.log_value_map(rec, f"/{stage}/heights/image", np.nan_to_num(res.height_map, nan=0.0), size, unit="m",
                             what="height each pixel matched at (undistorted floor6, 0 where none)")  # fmt: skip
