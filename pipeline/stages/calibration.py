"""Stage: checkerboard calibration (§4.1), extrinsics from ``check_ext.jpg`` (§4.2) and the
hummingbird's projection (§4.3) of seed 000.

Deliverables: ``sec4_1.mat`` (``k``); for Floor-E scenes also ``sec4_2.mat`` (``R``, ``t``,
``M = K [R | t]``, board frame in mm) and ``sec4_3.mat`` (``pt``, the hummingbird's pixel).
The metrics answer §4.3's question, which object the hummingbird hides, from the objects
detected in ``floor6.jpg`` (same camera, same view), and cross-check the floor homography of
§3.3 against the calibrated camera.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pipeline import io, record
from pipeline.calibration import (
    CalibrationError,
    backproject_to_plane,
    board_points,
    board_pose,
    calibrate,
    find_corners,
    fit_rigid_2d,
    order_by_marker,
    project,
    red_marker,
    rotation_angle_deg,
)
from pipeline.camera import PinholeCamera, project_points
from pipeline.config import CalibrationConfig, parse_slice
from pipeline.geometry import apply_homography, rms
from pipeline.stages._cli import log, optional_path, parser, run

STAGE = "calibration"


def detect(path: Path, cfg: CalibrationConfig, *, fix_corner_1: bool = False):
    """The image and its board corners (``None`` when no board is found). The corner order
    only matters where the board defines a frame (``check_ext``): a half-turned order of a
    symmetric board is just another valid pose for the intrinsics."""
    gray = io.read_image(path, color=False)
    img = gray
    inner = (cfg.squares_x - 1, cfg.squares_y - 1)
    corners = find_corners(gray, inner, (cfg.winx, cfg.winy), cfg.detector)
    if corners is None:
        return img, None
    if fix_corner_1 and cfg.corner_order == "marker":
        img = io.read_image(path)  # the red marker needs colour
        spacing = float(np.median(np.linalg.norm(np.diff(corners[: inner[0]], axis=0), axis=1)))
        corners = order_by_marker(corners, inner, red_marker(img, corners, 3 * spacing), str(path))
    return img, corners


def intrinsics(scene: Path, cfg: CalibrationConfig):
    files = sorted(scene.glob(cfg.images_glob))
    if not files:
        raise CalibrationError(f"{scene}: no file matches calibration.images_glob = {cfg.images_glob!r}")
    obj = board_points((cfg.squares_x - 1, cfg.squares_y - 1), cfg.square_mm)
    views, skipped, size = [], [], None
    for f in files:
        img, corners = detect(f, cfg)
        if size is None:
            size = (img.shape[1], img.shape[0])
        elif (img.shape[1], img.shape[0]) != size:
            raise CalibrationError(
                f"{f}: {img.shape[1]} x {img.shape[0]} differs from the first view's {size[0]} x {size[1]}"
            )
        if corners is None:
            log.warning("%s: board not found; view skipped", f.name)
            skipped.append(f.name)
            continue
        views.append((f, img, corners))
    if len(views) < cfg.min_views:
        raise CalibrationError(
            f"{len(views)} usable view(s) of {len(files)} ({', '.join(skipped) or 'none'} without a board); "
            f"calibration.min_views = {cfg.min_views} are needed"
        )
    cal = calibrate([obj] * len(views), [v[2] for v in views], size, cfg.distortion_model)
    log.info(
        "calibrated from %d views: RMS %.3f px, fx %.2f, fy %.2f", len(views), cal.rms_px, cal.K[0, 0], cal.K[1, 1]
    )
    return obj, views, skipped, size, cal


def main(args) -> None:
    cfg: CalibrationConfig = parse_slice(CalibrationConfig, args.params, STAGE)
    scene = Path(args.scene_dir)
    obj, views, skipped, size, cal = intrinsics(scene, cfg)
    K, dist = cal.K, cal.dist
    metrics = {
        "n_views": len(views),
        "skipped_views": skipped,
        "rms_reprojection_px": cal.rms_px,
        "per_image_rms_px": {f.name: e for (f, _, _), e in zip(views, cal.per_view_rms_px)},
        "k": K,
        "distortion": dist,
        "distortion_model": cfg.distortion_model,
        "image_size": list(size),
    }
    truth = {
        "calibration": io.read_json(args.truth_calibration) if args.truth_calibration else None,
        "floore": io.read_json(args.truth_floore) if args.truth_floore else None,
        "masks": io.read_masks(args.masks) if args.masks else None,
    }
    truth_cal = truth["calibration"]
    if truth_cal:
        Kt = np.asarray(truth_cal["camera"]["K"])
        metrics.update(
            fx_rel_error=abs(K[0, 0] - Kt[0, 0]) / Kt[0, 0],
            fy_rel_error=abs(K[1, 1] - Kt[1, 1]) / Kt[1, 1],
            cx_error_px=abs(K[0, 2] - Kt[0, 2]),
            cy_error_px=abs(K[1, 2] - Kt[1, 2]),
        )
    io.write_mat(args.out_k, {"k": K})

    ext = None
    if args.ext:
        ext = extrinsics_and_projection(args, cfg, obj, K, dist, metrics, truth)
    io.write_json(args.out_metrics, metrics)

    with record.recording(
        args.recording,
        scene=args.scene,
        stage=STAGE,
        blueprint=record.image_views(STAGE, [v[0].stem for v in views], with_world=True),
    ) as rec:
        cam_w = PinholeCamera(K=K, R=np.eye(3), t=np.zeros(3), width=size[0], height=size[1])
        record.log_camera(rec, "/world/camera/calibrated", cam_w)
        boards = []
        for (f, img, corners), rv, tv in zip(views, cal.rvecs, cal.tvecs):
            R, _ = cv2.Rodrigues(rv)
            reproj = project(obj, R, tv.ravel(), K, dist)
            record.log_image(rec, f"/{STAGE}/{f.stem}/image", img)
            record.log_points(rec, f"/{STAGE}/{f.stem}/image/detected", corners, radius=2.0)
            record.log_points(
                rec, f"/{STAGE}/{f.stem}/image/reprojected", reproj, color=record.COLORS["predicted"], radius=1.5
            )
            boards.append((obj @ R.T + tv.ravel()) / 1000.0)  # camera frame, metres
        record.log_board_poses(rec, "/world/camera/calibrated/boards", boards, (cfg.squares_x - 1, cfg.squares_y - 1))
        if ext is not None:
            img_ext, corners_ext, pt, hb_cam = ext
            record.log_image(rec, f"/{STAGE}/check_ext/image", img_ext)
            record.log_points(
                rec,
                f"/{STAGE}/check_ext/image/corners",
                corners_ext,
                radius=2.0,
                labels=["1"] + [""] * (len(corners_ext) - 1),
            )
            record.log_points(
                rec,
                f"/{STAGE}/check_ext/image/hummingbird",
                pt,
                color=(255, 0, 255),
                radius=6.0,
                labels=["hummingbird"],
            )
            record.log_points3d(rec, "/world/camera/calibrated/hummingbird", hb_cam[None] / 1000.0, color=(255, 0, 255))


def extrinsics_and_projection(args, cfg: CalibrationConfig, obj, K, dist, metrics: dict, truth: dict):
    truth_cal = truth["calibration"]
    ext_path = Path(args.ext)
    img, corners = detect(ext_path, cfg, fix_corner_1=True)
    if corners is None:
        raise CalibrationError(f"{ext_path}: board not found; the extrinsics need it")
    R, t = board_pose(obj, corners, K, dist)
    M = K @ np.hstack([R, t[:, None]])
    origin_px = project(np.zeros((1, 3)), R, t, K, dist)[0]
    origin_err = float(np.linalg.norm(origin_px - corners[0]))
    metrics.update(
        R=R,
        t_mm=t,
        M=M,
        origin_to_corner1_px=origin_err,
        origin_check_tol_px=cfg.origin_check_tol_px,
        origin_check_passed=origin_err <= cfg.origin_check_tol_px,
    )
    if truth_cal:
        pose = truth_cal["poses"]["check_ext"]
        metrics["rotation_error_deg"] = rotation_angle_deg(R, np.asarray(pose["R_cam_from_board"]))
        metrics["translation_error_mm"] = float(np.linalg.norm(t - 1000.0 * np.asarray(pose["t_cam_from_board_m"])))
    io.write_mat(args.out_ext, {"R": R, "t": t.reshape(3, 1), "M": M})

    hb = np.asarray(cfg.hummingbird_mm, dtype=np.float64)
    pt = project(hb[None], R, t, K, dist)
    io.write_mat(args.out_pt, {"pt": pt[0]})
    metrics["hummingbird_mm"] = hb
    metrics["hummingbird_px"] = pt[0]
    hidden = hidden_object(pt[0], args, metrics, truth)
    log.info("the hummingbird projects to (%.1f, %.1f) px, over %s", pt[0][0], pt[0][1], hidden)
    if args.sec3:
        metrics.update(cross_check_frames(args, K, dist, R, t, img.shape, truth))
    return img, corners, pt, R @ hb + t


def hidden_object(pt, args, metrics: dict, truth_files: dict) -> str:
    """The floor6 blob the hummingbird's pixel falls on (or the nearest), named by the truth
    where it exists."""
    labels = io.read_labels(args.objects_labels)
    n = int(labels.max())
    if n == 0:
        metrics.update(hummingbird_object=None, hummingbird_blob=None, hummingbird_blob_distance_px=None)
        return "no detected object"
    ys, xs = np.nonzero(labels)
    d = np.hypot(xs - pt[0], ys - pt[1])
    k = int(np.argmin(d))
    blob = int(labels[ys[k], xs[k]])
    name = f"blob_{blob}"
    masks, truth, cal_truth = truth_files["masks"], truth_files["floore"], truth_files["calibration"]
    if masks is not None and truth is not None and cal_truth is not None:
        region = labels == blob
        overlap = {o["name"]: int(np.count_nonzero(region & masks[f"floor6/{o['name']}"])) for o in truth["objects"]}
        if max(overlap.values()) > 0:
            name = max(overlap, key=overlap.get)
        # the truth: which object is behind the hummingbird in floor6 (projected with the true camera)
        cam = PinholeCamera.from_dict(truth["views"]["floor6"])
        o = np.asarray(cal_truth["ext_board_origin_floor_m"])
        hb_world = o + np.asarray(metrics["hummingbird_mm"]) / 1000.0
        px = np.rint(project_points(cam, hb_world[None])[0]).astype(int)
        behind = [ob["name"] for ob in truth["objects"] if masks[f"floor6/{ob['name']}"][px[1], px[0]]]
        metrics["hummingbird_true_object"] = behind[0] if behind else None
        metrics["hummingbird_correct"] = bool(behind) and behind[0] == name
    metrics.update(hummingbird_object=name, hummingbird_blob=blob, hummingbird_blob_distance_px=float(d[k]))
    return name


def cross_check_frames(args, K, dist, R, t, shape, truth_files: dict) -> dict:
    """Disagreement of the §3.3 floor homography (tile frame, m) and the calibrated camera
    (board frame) on floor points, after fitting the rigid transform between the two frames."""
    sec3 = io.read_mat(args.sec3)
    H_world = np.asarray(sec3["H"])
    h, w = shape[:2]
    grid = np.array([[x, y] for x in np.linspace(40, w - 40, 12) for y in np.linspace(h * 0.45, h - 20, 8)])
    tile = apply_homography(H_world, grid)
    board = backproject_to_plane(grid, K, dist, R, t) / 1000.0
    Rf, tf = fit_rigid_2d(tile, board)
    resid = np.linalg.norm(tile @ Rf.T + tf - board, axis=1)
    out = {
        "frames_rotation_deg": float(np.degrees(np.arctan2(Rf[1, 0], Rf[0, 0]))),
        "frames_translation_m": tf,
        "floor_frames_disagreement_rms_m": rms(resid),
        "floor_frames_disagreement_max_m": float(resid.max()),
    }
    truth, cal_truth = truth_files["floore"], truth_files["calibration"]
    if truth is not None and cal_truth is not None:
        # both frames have their axes along the floor's x, y: board = tile + (tile origin - board origin)
        expected = np.asarray(truth["world_frame"]["origin_floor_m"]) - np.asarray(
            cal_truth["ext_board_origin_floor_m"][:2]
        )
        out["frames_translation_error_m"] = float(np.linalg.norm(tf - expected))
    return out


def cli(argv=None) -> None:
    p = parser(STAGE, __doc__.splitlines()[0])
    p.add_argument("--scene-dir", required=True)
    p.add_argument("--truth-calibration", type=optional_path, default=None)
    p.add_argument("--truth-floore", type=optional_path, default=None)
    p.add_argument("--masks", type=optional_path, default=None)
    p.add_argument("--ext", type=optional_path, default=None, help="check_ext.jpg (Floor-E scenes)")
    p.add_argument("--objects-labels", type=optional_path, default=None)
    p.add_argument("--sec3", type=optional_path, default=None)
    p.add_argument("--out-k", required=True)
    p.add_argument("--out-ext", default=None)
    p.add_argument("--out-pt", default=None)
    p.add_argument("--out-metrics", required=True)
    p.add_argument("--recording", required=True)
    args = p.parse_args(argv)
    outs = [Path(a) for a in (args.out_k, args.out_ext, args.out_pt, args.out_metrics, args.recording) if a]
    run(STAGE, main, args, outs)


if __name__ == "__main__":
    cli()
