"""Object heights from two calibrated views of a floor (beyond seed 000 §3).

The floor homography maps floor6 onto floor7 exactly only on the floor: a point ``h`` above it
moves by more (the residual parallax of §2.1.1). With the camera calibrated (``K``, distortion)
and floor6's camera placed on the floor (the pose of the board lying on it, §4.2), the floor
points seen in both views give floor7's pose, and every plane parallel to the floor at height
``h`` has its own homography between the views. Sweeping ``h``, each pixel of an object keeps
the height whose homography makes its neighbourhood in floor6 look most like floor7's (zero-mean
normalised cross-correlation). The top of a solid is one such plane with many textured pixels
(its outline, its edge against the lit or shaded sides), while its sides spread over every
height below it: the object's height is the highest strong mode of its pixels' heights.

Convention
----------
Floor frame: metres, ``z = 0`` on the floor, ``(R, t)`` camera from floor (OpenCV: ``x_cam = R
X + t``), with floor6's camera on the side of the floor that ``up`` (+1 or -1 along ``z``) points
to. Images are undistorted before the sweep, so the homographies are exact; pixel ``(x, y)`` =
(column, row).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from pipeline.common.camera import pixel_scaling, px_scale
from pipeline.errors import DegenerateGeometryError


def floor_points(pixels: np.ndarray, K, dist, R, t) -> np.ndarray:
    """The floor points ``(N, 3)`` (``z = 0``) seen at ``pixels`` ``(N, 2)`` of a camera with pose
    ``(R, t)`` (camera from floor); a pixel whose ray misses the floor in front of the camera is
    refused."""
    from pipeline.vision.calibration import plane_hits

    pts, lam = plane_hits(pixels, K, dist, R, t)
    if not np.all(np.isfinite(lam) & (lam > 0)):
        raise DegenerateGeometryError(f"{int(np.sum(~(lam > 0)))} floor point(s) lie above the horizon of floor6's camera")
    return pts


def second_view_pose(p1: np.ndarray, p2: np.ndarray, K, dist, R1, t1) -> tuple[np.ndarray, np.ndarray, float]:
    """``(R2, t2, rms_px)``: the pose of the second view (camera from floor) from floor points
    seen at ``p1`` by the first camera (pose ``R1, t1``) and at ``p2`` by the second, by
    ``cv2.solvePnP`` (iterative, Levenberg-Marquardt) with the calibrated distortion, and the RMS
    reprojection error of the points in the second view."""
    if len(p1) < 4:
        raise DegenerateGeometryError(f"{len(p1)} floor point pair(s); the second view's pose needs at least 4")
    X = floor_points(p1, K, dist, R1, t1)
    img = np.ascontiguousarray(p2, np.float64).reshape(-1, 1, 2)
    ok, rvec, tvec = cv2.solvePnP(X, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise DegenerateGeometryError("solvePnP found no pose for floor7 from the floor points")
    proj, _ = cv2.projectPoints(X, rvec, tvec, K, dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - p2) ** 2, axis=1))))
    return cv2.Rodrigues(rvec)[0], tvec.ravel(), rms


def camera_height(R, t) -> float:
    """Signed height of the camera centre above the floor (``z`` of ``-R^T t``)."""
    return float((-R.T @ t)[2])


def plane_homography(K, R, t, h: float, up: float) -> np.ndarray:
    """Image from plane for the plane ``z = up * h`` (its points ``(X, Y)``): ``K [r1 r2 (up h
    r3 + t)]``."""
    return K @ np.column_stack([R[:, 0], R[:, 1], up * h * R[:, 2] + t])


def homography_at_height(K, R1, t1, R2, t2, h: float, up: float) -> np.ndarray:
    """View 2 from view 1 (undistorted pixels) for points on the plane ``h`` above the floor."""
    return plane_homography(K, R2, t2, h, up) @ np.linalg.inv(plane_homography(K, R1, t1, h, up))


def parallax_per_cm(K, R1, t1, R2, t2, pixel, h: float, up: float) -> float:
    """How far (px in view 2) a point seen at ``pixel`` of view 1 moves when it is 1 cm higher
    than ``h``: how finely the two views resolve heights there."""
    a = homography_at_height(K, R1, t1, R2, t2, h, up)
    b = homography_at_height(K, R1, t1, R2, t2, h + 0.01, up)
    x = np.array([pixel[0], pixel[1], 1.0])
    pa, pb = a @ x, b @ x
    return float(np.linalg.norm(pa[:2] / pa[2] - pb[:2] / pb[2]))


def floor_parallax(K, dist, R1, t1, R2, t2, pixels: np.ndarray) -> tuple[float, float]:
    """``(most, baseline)``: the largest :func:`parallax_per_cm` (px of view 2 per cm of height)
    over the floor points ``pixels`` of view 1 (as photographed: they are undistorted first),
    and the distance (m) between the two cameras' centres. Two views from one position, the
    camera turned on the spot, see every point where one homography puts it, whatever its
    height: both are then near zero."""
    R1, t1, R2, t2 = (np.asarray(a, np.float64) for a in (R1, t1, R2, t2))
    up = float(np.sign(camera_height(R1, t1)))
    und = cv2.undistortPoints(np.asarray(pixels, np.float64).reshape(-1, 1, 2), np.asarray(K, np.float64),
                              np.asarray(dist, np.float64), P=np.asarray(K, np.float64)).reshape(-1, 2)  # fmt: skip
    most = max(parallax_per_cm(K, R1, t1, R2, t2, p, 0.0, up) for p in und)
    baseline = float(np.linalg.norm(R1.T @ t1 - R2.T @ t2))
    return float(most), baseline


@dataclass(frozen=True)
class Sweep:
    """Per pixel of a region of view 1: the height whose homography matches best (m), the
    best normalised cross-correlation, and the local variance of view 1 (texture)."""

    height_m: np.ndarray
    score: np.ndarray
    texture: np.ndarray


def _box(a: np.ndarray, window: int) -> np.ndarray:
    return cv2.boxFilter(a, -1, (window, window), normalize=True, borderType=cv2.BORDER_REFLECT)


def plane_sweep(gray1, gray2, box_xywh, homographies, heights, window: int) -> Sweep:
    """Sweep the planes of ``heights`` over the region ``box_xywh`` of ``gray1`` (float32,
    undistorted): ``gray2`` warped into the region by each homography (view 2 from view 1,
    full-image pixels), the windowed zero-mean normalised cross-correlation, and per pixel the
    height of the best one."""
    x0, y0, w, h = box_xywh
    T = np.array([[1.0, 0.0, x0], [0.0, 1.0, y0], [0.0, 0.0, 1.0]])
    a = np.ascontiguousarray(gray1[y0 : y0 + h, x0 : x0 + w])
    ma = _box(a, window)
    va = np.maximum(_box(a * a, window) - ma * ma, 0.0)
    best = np.full(a.shape, -np.inf, np.float32)
    best_h = np.zeros(a.shape, np.float64)
    for hh, G in zip(heights, homographies):
        b = cv2.warpPerspective(gray2, G @ T, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=0)
        mb = _box(b, window)
        vb = np.maximum(_box(b * b, window) - mb * mb, 0.0)
        z = (_box(a * b, window) - ma * mb) / np.sqrt(np.maximum(va * vb, 1e-6))
        better = z > best
        best[better] = z[better]
        best_h[better] = hh
    return Sweep(best_h, best, va)


@dataclass(frozen=True)
class HeightEstimate:
    """One object's height (m, ``None`` when it cannot be estimated, with the ``reason``), the
    pixels that support it, their spread (median absolute deviation, m), and the pixels with a
    confident height at all."""

    height_m: float | None
    support_px: int
    spread_m: float
    matched_px: int
    reason: str = ""


def highest_mode(
    heights: np.ndarray,
    *,
    bin_m: float,
    min_height_m: float,
    min_support: int,
    max_height_m: float,
    mode_fraction: float,
    stands: Callable[[float, np.ndarray], bool] | None = None,
) -> HeightEstimate:
    """The object's height from its pixels' heights: the highest mode of their ``bin_m``
    histogram above ``min_height_m`` (the floor's own pixels, shadows and the base sit below
    it) that holds at least ``mode_fraction`` of the fullest mode's pixels and, with
    ``stands``, whose pixels ``stands(height, which)`` accepts (a top that can stand on the
    object's base), refined to the median of the heights within one and a half bins of it. The
    top is the highest plane with many textured pixels; a fuller mode lower down is a side's
    edge or a stripe of shading, and a weaker one higher up a stray match. ``None`` (with the
    reason) when no strong mode stands or fewer than ``min_support`` pixels support it."""
    hs = np.asarray(heights, np.float64)
    above_mask = hs >= min_height_m
    above = hs[above_mask]
    if len(above) < min_support:
        return HeightEstimate(None, int(len(above)), float("nan"), int(len(hs)),
                              f"{len(above)} matched pixels above {min_height_m:g} m, {min_support} needed")  # fmt: skip
    edges = np.arange(min_height_m, max_height_m + bin_m, bin_m)
    counts, _ = np.histogram(above, bins=edges)
    # a three-bin running sum, so that a peak split by a bin edge counts whole
    smooth = np.convolve(counts, np.ones(3), mode="same")
    padded = np.concatenate([[-1.0], smooth, [-1.0]])
    peaks = np.nonzero((smooth >= padded[:-2]) & (smooth >= padded[2:]) & (smooth > 0))[0]
    strong = sorted(peaks[smooth[peaks] >= mode_fraction * smooth.max()], reverse=True)
    fullest = int(np.argmax(smooth))

    def near(k):
        centre = 0.5 * (edges[k] + edges[k + 1])
        return above_mask & (np.abs(hs - centre) <= 1.5 * bin_m)

    chosen = next((k for k in strong if stands is None or stands(float(np.median(hs[near(k)])), near(k))), None)
    if chosen is None:
        h_full = float(np.median(hs[near(fullest)]))
        return HeightEstimate(None, int(near(fullest).sum()), float("nan"), int(len(hs)),
                              f"no strong height stands on the object's base (the fullest, {h_full:.3f} m, would overhang it)")  # fmt: skip
    sel = near(chosen)
    if sel.sum() < min_support:
        return HeightEstimate(None, int(sel.sum()), float("nan"), int(len(hs)),
                              f"the best height is supported by {int(sel.sum())} pixels, {min_support} needed")  # fmt: skip
    est = float(np.median(hs[sel]))
    return HeightEstimate(est, int(sel.sum()), float(np.median(np.abs(hs[sel] - est))), int(len(hs)))


def floor_distance(K, R, t, pixels: np.ndarray, h: float, up: float) -> np.ndarray:
    """Horizontal distance (m) from the camera of the points at height ``h`` seen at
    ``pixels`` (undistorted)."""
    centre = -R.T @ t
    rays = (R.T @ np.linalg.solve(K, np.column_stack([pixels, np.ones(len(pixels))]).T)).T
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (up * h - centre[2]) / rays[:, 2]
    pts = centre[:2] + lam[:, None] * rays[:, :2]
    return np.linalg.norm(pts - centre[:2], axis=1)


@dataclass(frozen=True)
class SweepSettings:
    """How the heights are swept and read: the heights stage's config section
    (:class:`pipeline.stages.heights.HeightsConfig`, where each is explained and has its
    default), pixel sizes at 640 wide."""

    step_m: float
    window_px: int
    min_score: float
    min_texture: float
    bin_m: float
    mode_fraction: float
    overhang_m: float
    min_height_m: float
    min_support_px: int
    margin_px: int
    min_parallax_px_per_cm: float


@dataclass(frozen=True)
class Heights:
    """Per object (label ``k + 1``): its estimate and its parallax per cm at its centroid;
    the undistorted working image of view 1, its labels and per-pixel heights (NaN where not
    confident), the working scale (working pixels per input pixel) and the swept range."""

    objects: list[HeightEstimate]
    parallax_px_per_cm: list[float]
    image: np.ndarray
    labels: np.ndarray
    height_map: np.ndarray
    scale: float
    max_height_m: float


def working_camera(K, size: tuple[int, int], max_width: int) -> tuple[np.ndarray, tuple[int, int], float]:
    """``(K', size', s)``: the undistorted working image's camera at most ``max_width`` pixels
    wide (the pixel centres of ``s`` times smaller pixels: ``x' = s (x + 0.5) - 0.5``)."""
    w, h = size
    s = min(1.0, max_width / w)
    return pixel_scaling(s, s) @ np.asarray(K, np.float64), (max(1, round(w * s)), max(1, round(h * s))), s


def estimate_heights(img1, img2, labels, K, dist, pose1, pose2, settings: SweepSettings, *, max_width: int) -> Heights:
    """The height above the floor of each labelled object of view 1 (``labels``: 0 floor,
    ``k`` the k-th object), from views 1 and 2 of one calibrated camera ``(K, dist)`` with
    poses ``(R, t)`` camera from floor. The images are undistorted to a working camera at most
    ``max_width`` wide; the sweep runs from the floor to 95 % of the lower camera's height."""
    R1, t1 = (np.asarray(a, np.float64) for a in pose1)
    R2, t2 = (np.asarray(a, np.float64) for a in pose2)
    c1, c2 = camera_height(R1, t1), camera_height(R2, t2)
    if c1 * c2 <= 0:
        raise DegenerateGeometryError(f"the two cameras are on opposite sides of the floor (heights {c1:.3f} and {c2:.3f} m)")
    up = float(np.sign(c1))
    max_h = 0.95 * min(abs(c1), abs(c2))
    h, w = img1.shape[:2]
    Kw, (ww, hw), s = working_camera(K, (w, h), max_width)
    m1, m2 = cv2.initUndistortRectifyMap(np.asarray(K, np.float64), np.asarray(dist, np.float64), None, Kw, (ww, hw), cv2.CV_32FC1)
    und = [cv2.remap(im, m1, m2, cv2.INTER_LINEAR) for im in (img1, img2)]
    gray = [(cv2.cvtColor(im, cv2.COLOR_RGB2GRAY) if im.ndim == 3 else im).astype(np.float32) for im in und]
    lab = cv2.remap(labels.astype(np.float32), m1, m2, cv2.INTER_NEAREST).astype(np.int32)
    heights = np.arange(0.0, max_h, settings.step_m)
    Hs = [homography_at_height(Kw, R1, t1, R2, t2, hh, up) for hh in heights]
    # pixel sizes are stated at 640 wide and grow with a larger working image; they never
    # shrink below it: a smaller window matches noise (at 320 x 240 a 5-px window put the tops
    # of three of five solids 25-32 cm too high), and fewer pixels are weaker evidence
    grow = px_scale(s * w)
    window = int(round(settings.window_px * grow)) | 1
    margin = int(round(settings.margin_px * grow))
    min_support = int(round(settings.min_support_px * grow**2))
    height_map = np.full((hw, ww), np.nan)
    objects, per_cm = [], []
    for k in range(1, int(labels.max()) + 1):
        ys, xs = np.nonzero(lab == k)
        if len(xs) == 0:
            objects.append(HeightEstimate(None, 0, float("nan"), 0, "the object is outside the undistorted image"))
            per_cm.append(float("nan"))
            continue
        x0, y0 = max(int(xs.min()) - margin, 0), max(int(ys.min()) - margin, 0)
        x1, y1 = min(int(xs.max()) + margin, ww - 1), min(int(ys.max()) + margin, hw - 1)
        sweep = plane_sweep(gray[0], gray[1], (x0, y0, x1 - x0 + 1, y1 - y0 + 1), Hs, heights, window)
        region = lab[y0 : y1 + 1, x0 : x1 + 1] == k
        confident = region & (sweep.score >= settings.min_score) & (sweep.texture >= settings.min_texture)
        cy, cx = np.nonzero(confident)
        pixels = np.column_stack([cx + x0, cy + y0]).astype(float)
        # the base: where the object's region meets the floor nearest the camera (its lowest rows)
        bottom = ys >= ys.max() - 2 * grow
        base = floor_distance(Kw, R1, t1, np.array([[np.median(xs[bottom]), ys.max()]], float), 0.0, up)[0]

        def stands(height, which, pixels=pixels, base=base):
            # a top cannot overhang the object's base towards the camera: its pixels seen at
            # that height lie no nearer the camera than the base (less a few centimetres)
            return float(np.median(floor_distance(Kw, R1, t1, pixels[which], height, up))) >= base - settings.overhang_m

        est = highest_mode(sweep.height_m[confident], bin_m=settings.bin_m, min_height_m=settings.min_height_m,
                           min_support=min_support, max_height_m=max_h, mode_fraction=settings.mode_fraction,
                           stands=stands)  # fmt: skip
        centre = (float(xs.mean()), float(ys.mean()))
        # in input pixels (what the user's photographs resolve); the test is in working pixels,
        # against the limit grown with the working image as the other pixel sizes are
        sens = parallax_per_cm(Kw, R1, t1, R2, t2, centre, est.height_m or 0.0, up) / s
        if est.height_m is not None and sens * s < settings.min_parallax_px_per_cm * grow:
            est = HeightEstimate(None, est.support_px, est.spread_m, est.matched_px,
                                 f"too little parallax: {sens:.2f} px per cm, {settings.min_parallax_px_per_cm:g} needed")  # fmt: skip
        view = height_map[y0 : y1 + 1, x0 : x1 + 1]
        view[confident] = sweep.height_m[confident]
        objects.append(est)
        per_cm.append(sens)
    return Heights(objects, per_cm, und[0], lab, height_map, s, max_h)
