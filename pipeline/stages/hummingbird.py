"""Stage: seed 000 §4.3's question, which object the hummingbird hides, and the cross-check of
the §3.3 floor frame against the calibrated camera.

Both join the two halves of the seed: the calibration's answer (the hummingbird's pixel,
``sec4_3.mat``; the board's pose in check_ext, ``sec4_2.mat``; the camera) and the objects
stage's (floor6's detected objects; the floor homography of ``sec3_3.mat``). So they are a
stage of their own, after both, and the calibration runs beside the objects stage, not after it.

Metrics: the floor6 blob under the hummingbird's pixel or nearest to it, named by the truth's
object masks where there are some (with the object really behind the hummingbird and whether
the answer is right), and how far the §3.3 floor frame and the board's frame disagree on floor
points once the rigid transform between them is fitted (with the truth, that transform's error).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

from pipeline import layout
from pipeline.stages.calibration import CalibrationConfig
from pipeline.workflow.declare import Memory, Stage, Work, metrics, recording, scene_file, truth, upstream

log = logging.getLogger("pipeline")

STAGE = Stage(
    name="hummingbird",
    run="pipeline.stages.hummingbird:run",
    config={"calibration": CalibrationConfig},
    inputs={
        "floor6": scene_file(layout.FLOOR6),
        "ext": upstream("calibration", "ext"),
        "pt": upstream("calibration", "pt"),
        "camera": upstream("calibration", "camera"),
        "labels": upstream("objects", "labels"),
        "sec3": upstream("objects", "mat"),
        "truth": truth(layout.TRUTH_CALIBRATION),
        "truth_floore": truth(layout.TRUTH_FLOORE),
        "masks": truth(layout.TRUTH_MASKS),
    },
    outputs={"metrics": metrics(), "rrd": recording()},
    memory=Memory(300, 60),
    work=Work(0.1, 0.05),  # 0.07 s at 0.3 MP, 0.5-0.7 s at 11 MP (benchmarks/README.md)
    # the frame sec3_3.mat's H maps to (objects.world), for the truth's cross-check of the frames
    # and the scene's tiles, where it gives their size, for the refusal of a frame in tile units
    params=lambda ctx: {
        "world_frame": ctx.section("objects").world,
        "tile_size_m": ctx.scene.tile_size_m if ctx.synthetic or "tile_size_m" in ctx.scene.model_fields_set else None,
    },
)


def run(job) -> None:
    import numpy as np

    from pipeline import io
    from pipeline.errors import InputFileError
    from pipeline.vision.calibration import cross_check_frames, hidden_object

    cfg: CalibrationConfig = job.config["calibration"]
    i = job.inputs
    cam = io.read_json(i.camera)
    K, dist = np.asarray(cam["K"]), np.asarray(cam["dist"], np.float64).ravel()
    ext = io.read_mat(i.ext)
    R, t = np.asarray(ext["R"]), np.asarray(ext["t"], np.float64).ravel()
    pt = np.asarray(io.read_mat(i.pt)["pt"], np.float64).ravel()
    labels = io.read_labels(i.labels)
    w, h = cam["image_size"]
    if labels.shape != (h, w):
        raise InputFileError(
            f"{i.floor6}: {labels.shape[1]} x {labels.shape[0]} px, but the camera was calibrated at {w} x {h} px; "
            "the hummingbird's object needs floor6 and check_ext from the calibrated camera"
        )
    truth = {
        "calibration": io.read_json(i.truth) if i.truth else None,
        "floore": io.read_json(i.truth_floore) if i.truth_floore else None,
        "masks": io.read_masks(i.masks) if i.masks else None,
    }
    hb = np.asarray(cfg.hummingbird_mm, dtype=np.float64)
    out = {"hummingbird_mm": hb, "hummingbird_px": pt}
    out.update(hidden_object(pt, hb, labels, truth["floore"], truth["calibration"], truth["masks"]))
    log.info("the hummingbird projects to (%.1f, %.1f) px, over %s", pt[0], pt[1], out["hummingbird_object"] or "no detected object")
    H_world = np.asarray(io.read_mat(i.sec3)["H"])
    frame = job.params.get("world_frame", "clicks")
    out.update(cross_check_frames(H_world, K, dist, R, t, (h, w), truth["floore"], truth["calibration"], frame))
    clicks_path = Path(i.floor6).parent / layout.FLOOR6_WORLD_CSV
    if out["frames_scale"] is None:
        log.info("the §3.3 floor frame and the board's are not compared: only %d points of the grid over floor6's lower "
                 "half are on the floor near the camera", out["frames_compared_points"])  # fmt: skip
    else:
        check_frames_scale(out["frames_scale"], cfg, frame, clicks_path, job.scene, job.params.get("tile_size_m"))
        check_frames_agree(out["floor_frames_disagreement_rel"], out["floor_frames_disagreement_rms_m"], cfg, frame, clicks_path, job.scene)
        log.info("the §3.3 floor frame and the board's disagree by %.4f m RMS on floor points (scales %.4f to 1)",
                 out["floor_frames_disagreement_rms_m"], out["frames_scale"])  # fmt: skip
    if not out["hummingbird_in_view"]:
        log.info("the hummingbird's pixel is outside floor6's %d x %d image: it hides no object there", w, h)
    io.write_json(job.outputs.metrics, out)
    _record(job, io.read_image(i.floor6), labels, pt, out)


#: units a floor frame is often given in by mistake, and their metres
_UNITS = {"centimetres": 0.01, "millimetres": 0.001, "feet": 0.3048, "inches": 0.0254, "decimetres": 0.1}


def check_frames_scale(
    scale: float, cfg: CalibrationConfig, frame: str, clicks_path, scene: str, tile_size_m: float | None = None
) -> None:
    """Refuse a §3.3 floor frame whose scale is not the calibrated board's: ``scale`` is board
    metres per §3.3 unit (:func:`pipeline.vision.calibration.cross_check_frames`), which must
    be 1 within ``calibration.frames_scale_tol``. The message names the file of the frame
    (``clicks_path``, or the board of scene ``scene``) and the units its numbers seem to be in
    (the scene's tiles of ``tile_size_m`` among them: feet and 0.31 m tiles are hard to tell)."""
    from pipeline.errors import InputFileError

    tol = cfg.frames_scale_tol
    if abs(scale - 1.0) <= tol:
        return
    seems = ""
    units = dict(_UNITS)
    if tile_size_m:
        units[f"tiles ({tile_size_m:g} m, the scene's tile_size_m)"] = tile_size_m
    if scale > 0 and math.isfinite(scale):
        near = sorted((abs(math.log(scale / m)), u) for u, m in units.items() if abs(math.log(scale / m)) < math.log(1.0 + tol))
        if near:
            seems = "; its numbers look like " + " or ".join(
                u if u.startswith("tiles") else f"{u} ({units[u]:g} m each)" for _, u in near
            )
    source = _frame_source(frame, clicks_path, scene)
    if frame == "board":
        fix = (
            "both frames measure check_ext's board, so the likely cause is the lattice the objects stage fitted to "
            "floor6's tiles (objects.board_lattice: false does without it) or check_ext taken from another position. "
            "Until it is mended, the world map and sec3_3.mat the objects stage wrote in this frame may be wrong as well "
            "(mending it rebuilds them)."
        )
    else:
        fix = (
            "either its X, Y are not metres (README: Conventions), and the world map and sec3_3.mat the objects stage "
            f"wrote in this frame are wrong as well; or calibration.square_mm ({cfg.square_mm:g}) is not the printed "
            "squares' size (measure them), and check_ext's extrinsics (sec4_2.mat, sec4_3.mat) and the heights stage's "
            "heights are wrong as well. Mending either rebuilds what depends on it."
        )
    raise InputFileError(
        f"{source}: one unit of its floor frame is {scale:.4g} m as the calibrated camera measures the floor "
        f"(check_ext's board of {cfg.square_mm:g} mm squares), not 1 m within calibration.frames_scale_tol = {tol:g}{seems}: "
        f"{fix}"
    )


def _frame_source(frame: str, clicks_path, scene: str) -> str:
    if frame == "board":
        return f"the board frame the objects stage found in check_ext.jpg (objects.world: board) of scene {scene!r}"
    return str(clicks_path)


def check_frames_agree(rel: float, rms_m: float, cfg: CalibrationConfig, frame: str, clicks_path, scene: str) -> None:
    """Refuse a §3.3 floor frame that no similarity takes onto the calibrated board's: their
    RMS disagreement on floor6's floor, scale taken out, ``rel`` of the points' spread (``rms_m``
    metres once the rigid motion alone is fitted; see
    :func:`pipeline.vision.calibration.cross_check_frames`), must be at most
    ``calibration.frames_disagreement_tol``. A mirrored frame gives about 1."""
    from pipeline.errors import InputFileError

    tol = cfg.frames_disagreement_tol
    if rel <= tol:  # NaN refused
        return
    causes = []
    if frame == "board":
        causes.append("the lattice the objects stage fitted to floor6's tiles (objects.board_lattice: false does without it)")
    else:
        causes.append("X and Y swapped or one of them negated in some rows, or clicks on other tile corners than their X, Y")
    if cfg.corner_order == "opencv":
        causes.insert(
            0,
            "check_ext's board frame: with calibration.corner_order: opencv, OpenCV may start the corners at another "
            "corner of the board than the one its frame was measured from (a board that looks the same turned "
            "half around cannot tell them apart; a red dot beside corner 1 and corner_order: marker can)",
        )
    else:
        causes.append("check_ext.jpg taken from another camera position than floor6.jpg")
    raise InputFileError(
        f"{_frame_source(frame, clicks_path, scene)}: its floor frame and the calibrated camera's (check_ext's board) "
        f"disagree on floor6's floor by {rms_m:.3g} m RMS once the rigid motion between them is fitted, and by "
        f"{rel:.2g} of the points' spread with the scale taken out as well, more than "
        f"calibration.frames_disagreement_tol = {tol:g}: one of the two "
        f"frames is mirrored or bent. Likely: {'; or '.join(causes)}. Until it is mended, the world map and "
        "sec3_3.mat the objects stage wrote in the §3.3 frame may be wrong as well (mending its file rebuilds them)."
    )


def _record(job, floor6, labels, pt, out) -> None:
    from pipeline import record

    stage = job.stage
    blueprint = record.image_views(stage, ["floor6"])
    with record.recording(job.outputs.rrd, scene=job.scene, stage=stage, blueprint=blueprint) as rec:
        record.log_image(rec, f"/{stage}/floor6/image", floor6)
        record.log_segmentation(rec, f"/{stage}/floor6/image/objects", labels)
        name = out["hummingbird_object"] or "no detected object"
        record.log_points(rec, f"/{stage}/floor6/image/hummingbird", pt[None], color=(255, 0, 255), radius=6.0, labels=[f"hummingbird: {name}"])
