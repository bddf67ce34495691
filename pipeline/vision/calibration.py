"""Checkerboard calibration, extrinsics and 3-D to 2-D projection (seed 000 §4).

The seed uses Bouguet's Camera Calibration Toolbox; this uses OpenCV's implementation of the
same method (Zhang, "A flexible new technique for camera calibration", IEEE TPAMI 22(11), 2000,
with Brown's radial-tangential distortion): chessboard corners refined to sub-pixel accuracy
in a ``(2 winx + 1) x (2 winy + 1)`` window (the toolbox's ``winx``, ``winy``), then
``cv2.calibrateCamera`` for ``K`` and the distortion, ``cv2.solvePnP`` for a board's pose.

Convention
----------
Board frame as in :mod:`pipeline.render.board`: origin at inner corner 1, corners numbered
row-major along the board's ``X``; board coordinates in millimetres (the seed's 30 mm squares);
``X_cam = R @ X_board + t``, ``x ~ K [R | t] X`` before distortion; pixels ``(x, y)`` = (column,
row) from the centre of the top-left pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.errors import PipelineError

DISTORTION_FLAGS = {
    "none": cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3,
    "k1k2": cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3,
    "k1k2p1p2": cv2.CALIB_FIX_K3,
    "k1k2p1p2k3": 0,
}


class CalibrationError(PipelineError, ValueError):
    """Too few usable views, or a board whose corner order cannot be fixed."""




def find_corners(
    gray: np.ndarray, inner: tuple[int, int], win: tuple[int, int], detector: str = "sb"
) -> np.ndarray | None:
    """Inner corners ``(nx * ny, 2)`` refined to sub-pixel accuracy, or ``None`` if not found.

    ``detector="sb"`` uses OpenCV's sector-based detector (``findChessboardCornersSB``), whose
    estimates are already sub-pixel; ``"classic"`` the quad-based ``findChessboardCorners``,
    whose estimates can be several pixels off on small or strongly tilted boards (beyond the
    reach of the refinement window). Either way the corners are then refined with
    ``cornerSubPix`` in the toolbox's ``(2 winx + 1) x (2 winy + 1)`` window.
    """
    if detector == "sb":
        found, corners = cv2.findChessboardCornersSB(gray, inner)
    elif detector == "classic":
        found, corners = cv2.findChessboardCorners(gray, inner)
    else:
        raise ValueError(f"detector: expected 'sb' or 'classic', got {detector!r}")
    if not found:
        return None
    corners = np.asarray(corners, dtype=np.float32).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    refined = cv2.cornerSubPix(gray, corners, win, (-1, -1), criteria)
    return np.asarray(refined, dtype=np.float64).reshape(-1, 2)


def red_marker(
    image: np.ndarray, near: np.ndarray | None = None, reach_px: float = 0.0, min_area_px: int = 8
) -> np.ndarray | None:
    """Centroids ``(M, 2)`` of strongly red regions (the board's corner-1 marker), keeping only
    those within ``reach_px`` of the bounding box of ``near`` (the detected corners) when given,
    so that red things elsewhere in the scene are not taken for the marker."""
    rgb = image.astype(np.float64)
    red = (rgb[..., 0] > 120) & (rgb[..., 0] > 2.0 * rgb[..., 1]) & (rgb[..., 0] > 2.0 * rgb[..., 2])
    n, labels, stats, cents = cv2.connectedComponentsWithStats(red.astype(np.uint8))
    keep = [k for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] >= min_area_px]
    if near is not None:
        lo, hi = near.min(axis=0) - reach_px, near.max(axis=0) + reach_px
        keep = [k for k in keep if np.all(cents[k] >= lo) and np.all(cents[k] <= hi)]
    return cents[keep] if keep else None


def order_by_marker(corners: np.ndarray, inner: tuple[int, int], markers: np.ndarray | None, source: str) -> np.ndarray:
    """Re-order OpenCV's corners so that corner 1 is the grid corner beside the marker.

    A board with an odd number of squares on both sides looks the same after a half turn, so
    OpenCV may start its row-major order at any of the four grid corners; flipping the rows
    and/or the columns of the ``(ny, nx)`` grid puts the marker's corner first while keeping
    rows along the board's ``X``.
    """
    if markers is None or len(markers) == 0:
        raise CalibrationError(
            f"{source}: no corner-1 marker (red dot) found; set calibration.corner_order: opencv for an unmarked board"
        )
    nx, ny = inner
    grid = corners.reshape(ny, nx, 2)
    ends = {(0, 0): grid[0, 0], (0, 1): grid[0, -1], (1, 0): grid[-1, 0], (1, 1): grid[-1, -1]}
    spacing = float(np.median(np.linalg.norm(np.diff(grid[0], axis=0), axis=1)))
    dist, (flip_rows, flip_cols) = min(
        (float(np.linalg.norm(markers - p, axis=1).min()), key) for key, p in ends.items()
    )
    if dist > 4 * spacing:
        raise CalibrationError(
            f"{source}: the red marker is {dist:.0f} px from every board corner; cannot fix corner 1"
        )
    if flip_rows:
        grid = grid[::-1]
    if flip_cols:
        grid = grid[:, ::-1]
    return np.ascontiguousarray(grid.reshape(-1, 2))


@dataclass(frozen=True)
class Calibration:
    K: np.ndarray
    dist: np.ndarray
    rms_px: float
    per_view_rms_px: list[float]
    rvecs: list[np.ndarray]
    tvecs: list[np.ndarray]


def calibrate(
    object_points: list[np.ndarray], image_points: list[np.ndarray], image_size: tuple[int, int], model: str
) -> Calibration:
    """Intrinsics from several views of the board (Zhang 2000), OpenCV's implementation.

    Raises
    ------
    CalibrationError
        With fewer than 3 views (Zhang's method needs at least 3 views for a full ``K``).
    """
    if len(image_points) < 3:
        raise CalibrationError(f"{len(image_points)} usable board view(s); at least 3 are needed to calibrate")
    if model not in DISTORTION_FLAGS:
        raise ValueError(f"distortion model: expected one of {sorted(DISTORTION_FLAGS)}, got {model!r}")
    obj = [o.astype(np.float32) for o in object_points]
    img = [p.astype(np.float32).reshape(-1, 1, 2) for p in image_points]
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, image_size, None, None, flags=DISTORTION_FLAGS[model])
    per_view = []
    for o, p, rv, tv in zip(obj, img, rvecs, tvecs):
        proj, _ = cv2.projectPoints(o, rv, tv, K, dist)
        per_view.append(float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - p.reshape(-1, 2)) ** 2, axis=1)))))
    return Calibration(
        K=K,
        dist=np.asarray(dist).ravel()[:5],
        rms_px=float(rms),
        per_view_rms_px=per_view,
        rvecs=list(rvecs),
        tvecs=list(tvecs),
    )


def board_pose(obj: np.ndarray, img: np.ndarray, K: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(R, t)`` of the board (camera from board) by ``cv2.solvePnP`` (iterative, LM-refined)."""
    ok, rvec, tvec = cv2.solvePnP(
        obj.astype(np.float64), img.astype(np.float64).reshape(-1, 1, 2), K, dist, flags=cv2.SOLVEPNP_ITERATIVE
    )
    if not ok:
        raise CalibrationError("solvePnP found no pose for the board")
    R, _ = cv2.Rodrigues(rvec)
    return R, tvec.ravel()


def project(X: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Pixels ``(N, 2)`` of board-frame points ``(N, 3)``, distortion included (OpenCV's model)."""
    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    pts, _ = cv2.projectPoints(
        np.asarray(X, dtype=np.float64).reshape(-1, 1, 3), rvec, np.asarray(t, dtype=np.float64), K, dist
    )
    return pts.reshape(-1, 2)


def rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle of the rotation ``Ra^T Rb`` in degrees."""
    c = (np.trace(Ra.T @ Rb) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def backproject_to_plane(px: np.ndarray, K: np.ndarray, dist: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Board-frame ``(X, Y)`` where the rays of pixels ``px`` meet the board plane ``Z = 0``."""
    und = cv2.undistortPoints(np.asarray(px, dtype=np.float64).reshape(-1, 1, 2), K, dist).reshape(-1, 2)
    rays_cam = np.column_stack([und, np.ones(len(und))])
    # camera centre and ray directions in the board frame
    c = -R.T @ t
    d = rays_cam @ R  # R^T r for each row
    s = -c[2] / d[:, 2]
    pts = c + s[:, None] * d
    return pts[:, :2]


def fit_rigid_2d(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation ``R`` (2 x 2) and translation ``t`` minimising ``sum ||R a_i + t - b_i||^2``
    (Kabsch / Umeyama without scale)."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    U, _, Vt = np.linalg.svd((a - ca).T @ (b - cb))
    D = np.diag([1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, cb - R @ ca


def score_intrinsics(K: np.ndarray, truth_cal: dict) -> dict:
    """Relative focal-length errors and principal-point errors (px) against the true ``K``."""
    Kt = np.asarray(truth_cal["camera"]["K"])
    return {
        "fx_rel_error": abs(K[0, 0] - Kt[0, 0]) / Kt[0, 0],
        "fy_rel_error": abs(K[1, 1] - Kt[1, 1]) / Kt[1, 1],
        "cx_error_px": abs(K[0, 2] - Kt[0, 2]),
        "cy_error_px": abs(K[1, 2] - Kt[1, 2]),
    }


def score_extrinsics(R: np.ndarray, t_mm: np.ndarray, truth_cal: dict) -> dict:
    """Rotation (deg) and translation (mm) error of the check_ext pose against the truth."""
    pose = truth_cal["poses"]["check_ext"]
    return {
        "rotation_error_deg": rotation_angle_deg(R, np.asarray(pose["R_cam_from_board"])),
        "translation_error_mm": float(np.linalg.norm(t_mm - 1000.0 * np.asarray(pose["t_cam_from_board_m"]))),
    }


def hidden_object(pt, hummingbird_mm, labels: np.ndarray, truth: dict | None, cal_truth: dict | None, masks: dict | None) -> dict:
    """Seed 000 §4.3: the floor6 blob (``labels``) the hummingbird's pixel ``pt`` falls on, or
    the nearest, named by the truth's object masks where they exist; with the truth also the
    object really behind the hummingbird (projected with the true camera) and whether the
    answer is right."""
    from pipeline.common.camera import PinholeCamera, project_points

    n = int(labels.max())
    if n == 0:
        return {"hummingbird_object": None, "hummingbird_blob": None, "hummingbird_blob_distance_px": None}
    ys, xs = np.nonzero(labels)
    d = np.hypot(xs - pt[0], ys - pt[1])
    k = int(np.argmin(d))
    blob = int(labels[ys[k], xs[k]])
    name = f"blob_{blob}"
    out = {}
    if masks is not None and truth is not None and cal_truth is not None:
        region = labels == blob
        overlap = {o["name"]: int(np.count_nonzero(region & masks[f"floor6/{o['name']}"])) for o in truth["objects"]}
        if max(overlap.values()) > 0:
            name = max(overlap, key=overlap.get)
        cam = PinholeCamera.from_dict(truth["views"]["floor6"])
        o = np.asarray(cal_truth["ext_board_origin_floor_m"])
        hb_world = o + np.asarray(hummingbird_mm) / 1000.0
        px = np.rint(project_points(cam, hb_world[None])[0]).astype(int)
        behind = [ob["name"] for ob in truth["objects"] if masks[f"floor6/{ob['name']}"][px[1], px[0]]]
        out["hummingbird_true_object"] = behind[0] if behind else None
        out["hummingbird_correct"] = bool(behind) and behind[0] == name
    out.update(hummingbird_object=name, hummingbird_blob=blob, hummingbird_blob_distance_px=float(d[k]))
    return out


def cross_check_frames(H_world: np.ndarray, K, dist, R, t, shape, truth: dict | None, cal_truth: dict | None) -> dict:
    """Disagreement of the §3.3 floor homography (tile frame, m) and the calibrated camera
    (board frame) on floor points, after fitting the rigid transform between the two frames."""
    from pipeline.common.projective import apply_homography, rms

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
    if truth is not None and cal_truth is not None:
        # both frames have their axes along the floor's x, y: board = tile + (tile origin - board origin)
        expected = np.asarray(truth["world_frame"]["origin_floor_m"]) - np.asarray(cal_truth["ext_board_origin_floor_m"][:2])
        out["frames_translation_error_m"] = float(np.linalg.norm(tf - expected))
    return out
