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

from pipeline.common.camera import px_scale as width_scale
from pipeline.errors import PipelineError
from pipeline.vision.warp import shrink_to_width

DISTORTION_FLAGS = {
    "none": cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3,
    "k1k2": cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3,
    "k1k2p1p2": cv2.CALIB_FIX_K3,
    "k1k2p1p2k3": 0,
}


class CalibrationError(PipelineError, ValueError):
    """Too few usable views, an implausible fit, a failed origin check, or a board whose corner
    order cannot be fixed."""


def find_board(gray: np.ndarray, inner: tuple[int, int], detector: str = "sb", *, max_width_px: int | None = None) -> np.ndarray | None:
    """OpenCV's board corners ``(nx * ny, 2)`` before refinement, or ``None`` if not found,
    searched for in a copy of ``gray`` shrunk (area averaging) to at most ``max_width_px``
    wide (``None``: at full size) and given in ``gray``'s pixels: the detectors' time grows
    with the pixels (1.2 s a view at 12 MP), and :func:`find_corners` refines at full size.

    ``detector="sb"``: ``findChessboardCornersSB`` (sector-based); ``"classic"``: the
    quad-based ``findChessboardCorners``. Both find a board of ``nx x ny`` inner corners in
    either orientation (``ny x nx`` finds the same boards, in another corner order).

    Either detector now and then returns a grid shifted by a row or column onto the edge
    between the outer squares and the white margin (measured on generated rooms: 2 of 180
    views, on strongly tilted boards or one lying on the floor). Every grid is therefore checked by
    :func:`is_checkerboard_grid`; the sector-based detector is tried with its default, then
    exhaustive, then accuracy flags (also where a flag finds no board at all), and the first
    grid that passes is returned.
    """
    h, w = gray.shape[:2]
    if max_width_px is not None and w > max_width_px:
        small = shrink_to_width(gray, max_width_px)
        corners = find_board(small, inner, detector)
        # pixel centres at integers: working x is (x + 0.5) * small width / w - 0.5
        scale = np.array([w / small.shape[1], h / small.shape[0]])
        return None if corners is None else ((corners + 0.5) * scale - 0.5).astype(np.float32)
    if detector == "sb":
        attempts = [
            lambda f=flags: cv2.findChessboardCornersSB(gray, inner, flags=f)
            for flags in (0, cv2.CALIB_CB_EXHAUSTIVE, cv2.CALIB_CB_ACCURACY)
        ]
    elif detector == "classic":
        attempts = [lambda: cv2.findChessboardCorners(gray, inner)]
    else:
        raise ValueError(f"detector: expected 'sb' or 'classic', got {detector!r}")
    for attempt in attempts:
        found, corners = attempt()
        if not found:
            continue
        corners = np.asarray(corners, dtype=np.float32).reshape(-1, 2)
        if is_checkerboard_grid(gray, corners, inner):
            return corners
    return None


def is_checkerboard_grid(gray: np.ndarray, corners: np.ndarray, inner: tuple[int, int], reach: float = 0.3) -> bool:
    """Whether ``corners`` (OpenCV's row-major ``(nx * ny, 2)``) are the inner corners of a
    checkerboard. Around a true corner the four squares alternate: sampled ``reach`` of a grid
    step along both diagonals, the two diagonal pairs are alike within a pair and unlike across,
    and which pair is dark flips from corner to corner. ``reach`` stays inside outer squares cut
    to half width (as on OpenCV's sample board). A grid shifted onto the board's margin fails on
    its whole outer row: there two of each corner's squares are margin. The grid passes when no
    grid row or column has more than half of its corners failing (glare on one corner is not a
    shifted grid)."""
    nx, ny = inner
    grid = corners.reshape(ny, nx, 2).astype(np.float64)
    # grid steps along rows (u) and columns (v) at every corner, one-sided at the ends
    u = np.gradient(grid, axis=1) if nx > 1 else np.zeros_like(grid)
    v = np.gradient(grid, axis=0) if ny > 1 else np.zeros_like(grid)
    blur = cv2.GaussianBlur(gray, (0, 0), 0.7).astype(np.float32)

    def at(p):
        q = p.reshape(-1, 1, 2).astype(np.float32)
        return cv2.remap(blur, q[..., 0], q[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(ny, nx)

    pp, mm = at(grid + reach * (u + v)), at(grid - reach * (u + v))
    pm, mp = at(grid + reach * (u - v)), at(grid - reach * (u - v))
    across = 0.5 * (pp + mm) - 0.5 * (pm + mp)
    within = np.maximum(np.abs(pp - mm), np.abs(pm - mp))
    parity = (-1.0) ** np.add.outer(np.arange(ny), np.arange(nx))
    sign = np.sign(np.median(across * parity))
    if sign == 0:
        return False
    bad = ~(across * parity * sign > np.maximum(2.0 * within, 8.0))
    return bool(bad.mean(axis=1).max() <= 0.5 and bad.mean(axis=0).max() <= 0.5)


def find_corners(
    gray: np.ndarray, inner: tuple[int, int], win: tuple[int, int], detector: str = "sb", *, max_width_px: int | None = None
) -> np.ndarray | None:
    """Inner corners ``(nx * ny, 2)`` refined to sub-pixel accuracy, or ``None`` if not found.

    ``detector="sb"`` uses OpenCV's sector-based detector (``findChessboardCornersSB``), whose
    estimates are already sub-pixel; ``"classic"`` the quad-based ``findChessboardCorners``,
    whose estimates can be several pixels off on small or strongly tilted boards (beyond the
    reach of the refinement window). Either way the corners are then refined with
    ``cornerSubPix`` in the toolbox's ``(2 winx + 1) x (2 winy + 1)`` window, in the full image
    (the board is looked for at most ``max_width_px`` wide, :func:`find_board`). ``win`` is
    stated for a 640-pixel-wide image, as the toolbox's images are, and grows with wider ones
    (:func:`~pipeline.common.camera.px_scale`): a corner's blur spans more pixels there (the
    default world's calibration views enlarged to 3840 x 2880 fit with 2.2 px RMS in a 5-px
    window, 1.0 px in a 30-px one: 0.16 px at 640 wide, as the views themselves fit).
    """
    corners = find_board(gray, inner, detector, max_width_px=max_width_px)
    if corners is None:
        return None
    grow = width_scale(gray.shape[1])
    win = subpixel_window(corners, inner, (int(round(win[0] * grow)), int(round(win[1] * grow))))
    corners = corners.reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    refined = cv2.cornerSubPix(gray, corners, win, (-1, -1), criteria)
    return np.asarray(refined, dtype=np.float64).reshape(-1, 2)


def subpixel_window(corners: np.ndarray, inner: tuple[int, int], win: tuple[int, int]) -> tuple[int, int]:
    """The refinement window ``win`` (half sizes), shrunk where the board's corners are closer
    together than twice it: a window that reaches a neighbouring corner pulls the estimate
    towards it (a board lying on the floor at 320 x 240 has corners 5.7 px apart, where the
    toolbox's 5 px window moved them by 4 px). The closeness is the smallest Chebyshev distance
    between grid neighbours, the window being a square of pixels."""
    nx, ny = inner
    grid = np.asarray(corners, dtype=np.float64).reshape(ny, nx, 2)
    steps = [np.abs(np.diff(grid, axis=a)).reshape(-1, 2) for a in (0, 1) if grid.shape[a] > 1]
    if not steps:
        return win
    reach = max(1, int(np.max(np.vstack(steps), axis=1).min() // 2))
    return (min(win[0], reach), min(win[1], reach))


def board_corners(image: np.ndarray, inner: tuple[int, int], win: tuple[int, int], detector: str = "sb",
                  *, marker_order: bool = False, source: str = "", max_width_px: int | None = None) -> np.ndarray | None:
    """A board's inner corners in ``image`` (grey or RGB), refined (:func:`find_corners`);
    with ``marker_order``, re-ordered so that corner 1 is beside the red dot (which needs the
    RGB image). ``None`` when no board is found."""
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    corners = find_corners(gray, inner, win, detector, max_width_px=max_width_px)
    if corners is None or not marker_order:
        return corners
    if image.ndim == 2:
        raise ValueError(f"{source}: board_corners needs the RGB image to find the red marker")
    spacing = float(np.median(np.linalg.norm(np.diff(corners[: inner[0]], axis=0), axis=1)))
    return order_by_marker(corners, inner, red_marker(image, corners, 3 * spacing), source)


def red_marker(
    image: np.ndarray, near: np.ndarray | None = None, reach_px: float = 0.0, min_area_px: int = 8
) -> np.ndarray | None:
    """Centroids ``(M, 2)`` of strongly red regions (the board's corner-1 marker), keeping only
    those within ``reach_px`` of the bounding box of ``near`` (the detected corners) when given,
    so that red things elsewhere in the scene are not taken for the marker."""
    r, g, b = cv2.split(np.asarray(image, np.uint8)[..., :3])
    # OpenCV's uint8 sum saturates at 255, where r > 2 g is false either way: exact comparisons
    # without a wider copy of the photograph
    red = (r > 120) & (r > cv2.add(g, g)) & (r > cv2.add(b, b))
    n, _, stats, cents = cv2.connectedComponentsWithStats(red.view(np.uint8))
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


#: names of the distortion coefficients, in OpenCV's order
DISTORTION_NAMES = ("k1", "k2", "p1", "p2", "k3")


@dataclass(frozen=True)
class Calibration:
    """A fit of ``K`` and the distortion to several board views.

    Attributes
    ----------
    K : (3, 3) array
        Intrinsics, pixels.
    dist : (5,) array
        ``k1, k2, p1, p2, k3`` (those the model fixes are 0).
    rms_px : float
        RMS reprojection error over all corners of all views (OpenCV's ``retval``).
    per_view_rms_px : list of float
        RMS reprojection error of each view, in the order of the views given.
    rvecs, tvecs : list of (3, 1) arrays
        Each view's board pose (Rodrigues vector, translation in board units).
    std_K : (4,) array
        Standard deviations of ``fx, fy, cx, cy``, pixels.
    std_dist : (5,) array
        Standard deviations of ``k1, k2, p1, p2, k3`` (0 for the coefficients the model fixes).
    """

    K: np.ndarray
    dist: np.ndarray
    rms_px: float
    per_view_rms_px: list[float]
    rvecs: list[np.ndarray]
    tvecs: list[np.ndarray]
    std_K: np.ndarray
    std_dist: np.ndarray


def calibrate(
    object_points: list[np.ndarray], image_points: list[np.ndarray], image_size: tuple[int, int], model: str
) -> Calibration:
    """Intrinsics from several views of the board (Zhang 2000), OpenCV's implementation, with
    the standard deviations of the parameters.

    ``cv2.calibrateCameraExtended`` gives the same fit as ``cv2.calibrateCamera`` and also the
    standard deviations of the intrinsics and each view's RMS reprojection error.

    Notes
    -----
    The standard deviations are OpenCV's ``stdDeviationsIntrinsics``: the square roots of the
    diagonal of ``sigma^2 (J^T J)^-1`` at the solution, with ``J`` the Jacobian of all
    reprojection residuals with respect to all parameters (intrinsics and every view's pose)
    and ``sigma^2 = sum(r^2) / (2 N - P)`` the residual variance per coordinate (``N`` corners,
    ``P`` free parameters). They are thus already scaled by the observed residual, and they
    hold as far as the residuals are independent, zero-mean and of equal variance: a
    systematic corner error (a biased detector, a bent board) shows in ``sigma`` but not as
    a bias of the parameters, which these deviations do not bound.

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
    rms, K, dist, rvecs, tvecs, std_intr, _, per_view = cv2.calibrateCameraExtended(
        obj, img, image_size, None, None, flags=DISTORTION_FLAGS[model]
    )
    std_intr = np.asarray(std_intr, dtype=np.float64).ravel()  # fx, fy, cx, cy, k1, k2, p1, p2, k3, ...
    return Calibration(
        K=K,
        dist=np.asarray(dist).ravel()[:5],
        rms_px=float(rms),
        per_view_rms_px=[float(e) for e in np.asarray(per_view).ravel()],
        rvecs=list(rvecs),
        tvecs=list(tvecs),
        std_K=std_intr[:4].copy(),
        std_dist=std_intr[4:9].copy(),
    )


def uncertainty(cal: Calibration) -> dict:
    """The standard deviations of a fit as metrics: ``intrinsics_std_px`` (``fx, fy, cx, cy``,
    pixels) and ``distortion_std`` (``k1 .. k3``, unitless), see :func:`calibrate`."""
    return {
        "intrinsics_std_px": {name: float(v) for name, v in zip(("fx", "fy", "cx", "cy"), cal.std_K)},
        "distortion_std": {name: float(v) for name, v in zip(DISTORTION_NAMES, cal.std_dist)},
    }


@dataclass(frozen=True)
class FitLimits:
    """What a plausible calibration stays within (see ``CalibrationConfig`` for the defaults
    and their reasons). ``focal_range_widths`` bounds ``fx`` and ``fy`` as multiples of the
    image width."""

    max_rms_px: float
    max_view_rms_px: float
    focal_range_widths: tuple[float, float]
    #: the pixel limits are stated for a 640-px-wide image (the seed's camera) and scaled by
    #: this factor, the image's width over 640 for a larger image: corner errors in pixels grow
    #: with the resolution at the same blur
    px_scale: float = 1.0

    def px(self, limit: float, key: str, width: int) -> tuple[float, str]:
        """A pixel limit at this scale, and how a message names it."""
        if self.px_scale == 1.0:
            return limit, f"calibration.{key} = {limit:g}"
        return limit * self.px_scale, f"calibration.{key} = {limit:g} x {self.px_scale:.3g} for a {width}-px-wide image"


def board_tilts_deg(rvecs) -> np.ndarray:
    """Each view's board tilt (deg): the angle between the board's normal and the camera's
    optical axis, 0 for a board facing the camera square-on, from the views' rotation vectors
    (camera from board)."""
    out = []
    for rv in rvecs:
        R, _ = cv2.Rodrigues(np.asarray(rv, dtype=np.float64).reshape(3, 1))
        out.append(np.degrees(np.arccos(min(1.0, abs(R[2, 2])))))
    return np.asarray(out)


def fit_problems(cal: Calibration, image_size: tuple[int, int], limits: FitLimits, view_names: list[str]) -> list[str]:
    """What makes a fit implausible, one clause per problem naming the measured value, the limit
    and its config key (empty when the fit is plausible).

    Checked: the overall RMS reprojection error, each view's RMS, ``fx`` and ``fy`` against
    ``focal_range_widths`` times the image width, and the principal point inside the image
    (pixel centres from 0 to ``w - 1``, ``h - 1``).
    """
    w, h = image_size
    out = []
    max_rms, rms_key = limits.px(limits.max_rms_px, "max_rms_px", image_size[0])
    max_view, view_key = limits.px(limits.max_view_rms_px, "max_view_rms_px", image_size[0])
    if cal.rms_px > max_rms:
        out.append(f"RMS reprojection error {cal.rms_px:.2f} px > {rms_key}")
    bad = sorted(((e, n) for e, n in zip(cal.per_view_rms_px, view_names) if e > max_view), reverse=True)
    if bad:
        more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
        listed = ", ".join(f"{n} {e:.2f} px" for e, n in bad[:5]) + more
        out.append(f"view RMS {listed} > {view_key}")
    lo, hi = limits.focal_range_widths
    for name, f in (("fx", cal.K[0, 0]), ("fy", cal.K[1, 1])):
        if not lo * w <= f <= hi * w:
            out.append(
                f"{name} = {f:.0f} px = {f / w:.2f} x the image width {w} px, outside "
                f"calibration.focal_range_widths = [{lo:g}, {hi:g}]"
            )
    cx, cy = cal.K[0, 2], cal.K[1, 2]
    if not (0.0 <= cx <= w - 1 and 0.0 <= cy <= h - 1):
        out.append(f"principal point ({cx:.0f}, {cy:.0f}) px outside the {w} x {h} image")
    return out


def seen_board_sizes(grays, *, max_width_px: int | None = None) -> dict[tuple[int, int], int]:
    """How many of the images ``grays`` show a board of each size (squares, the larger count
    first), whatever size it is: OpenCV's sector-based detector with ``CALIB_CB_LARGER`` finds
    the whole board around a pattern of at least 3 x 3 inner corners and gives its size in its
    meta output (``findChessboardCornersSBWithMeta``), in a copy shrunk to ``max_width_px``."""
    counts: dict[tuple[int, int], int] = {}
    for gray in grays:
        if max_width_px is not None and gray.shape[1] > max_width_px:
            gray = shrink_to_width(gray, max_width_px)
        ok, _, meta = cv2.findChessboardCornersSBWithMeta(gray, (3, 3), cv2.CALIB_CB_LARGER)
        if ok and meta is not None:
            size = tuple(sorted((meta.shape[0] + 1, meta.shape[1] + 1), reverse=True))
            counts[size] = counts.get(size, 0) + 1
    return counts


def board_size_hint(
    given: tuple[int, int], n_given: int, counts: dict[tuple[int, int], int], n_views: int
) -> str | None:
    """A hint naming the board size the views show in many of them, phrased for a
    board stated in squares (``calibration.squares_x``, ``squares_y``), or ``None``.

    ``n_given`` is how many of the ``n_views`` images show a board of the ``given`` size;
    ``counts`` holds the same for other sizes (:func:`seen_board_sizes`). A size finds "many"
    when it finds more boards than the given one and in at least half of the views. Of those
    the largest board is named (then the one found most often): both detectors also find a
    smaller pattern inside a larger board, so every size smaller than the printed one may find
    as many boards as the printed one, while larger ones find none.
    """
    many = [s for s, n in counts.items() if n > n_given and 2 * n >= n_views]
    if not many:
        return None
    best = max(many, key=lambda s: (s[0] * s[1], counts[s]))
    d = (best[0] - given[0], best[1] - given[1])
    why = {
        (1, 1): "these count squares, not inner corners",
        (-1, -1): "these count squares, not the lines between them",
    }.get(d, "count the squares on each side again")
    return (
        f"calibration.squares_x x squares_y = {given[0]} x {given[1]} finds the board in {n_given} of {n_views} "
        f"views, {best[0]} x {best[1]} in {counts[best]}; {why}: did you mean {best[0]} x {best[1]}?"
    )


def outlier_views(per_view_rms_px: list[float], factor: float) -> list[int]:
    """Indices of the views whose RMS exceeds ``factor`` times the median of all views' RMS
    (MATLAB's Camera Calibrator leaves that choice to the user's eye on its bar chart)."""
    e = np.asarray(per_view_rms_px, dtype=np.float64)
    return [int(k) for k in np.flatnonzero(e > factor * np.median(e))]


def check_image_size(size: tuple[int, int], expected: tuple[int, int], source: str) -> None:
    """Refuse an image (``source``) whose ``(width, height)`` is not the calibration views':
    ``K`` holds only for images of the size it was calibrated at.

    Raises
    ------
    CalibrationError
        Naming both sizes.
    """
    if tuple(size) != tuple(expected):
        turned = tuple(size) == (expected[1], expected[0])
        raise CalibrationError(
            f"{source}: {size[0]} x {size[1]} px, but the calibration views are {expected[0]} x {expected[1]} px; "
            + (
                "it is turned a quarter turn (taken upright, or turned by its EXIF orientation tag, which is applied as "
                "viewers apply it); K holds for one way up: take it the way up the calibration views were taken"
                if turned
                else "K holds only at the size it was calibrated at: take it with the camera setting (resolution, zoom) "
                "of the calibration views"
            )
        )


def check_origin(origin_err_px: float, tol_px: float, pose_rms_px: float, source: str, px_scale: float = 1.0) -> None:
    """Refuse the extrinsics when ``M`` maps the board origin ``origin_err_px`` from the
    detected corner 1, more than ``tol_px`` times ``px_scale`` (see :class:`FitLimits`);
    ``pose_rms_px`` (the pose fit's RMS over all corners) tells a pose that fits no corner from
    one that misses corner 1 alone.

    Raises
    ------
    CalibrationError
        Naming the distance, the tolerance key and the likely cause.
    """
    key = f"calibration.origin_check_tol_px = {tol_px:g}" + (f" x {px_scale:.3g}" if px_scale != 1.0 else "")
    tol_px = tol_px * px_scale
    if origin_err_px <= tol_px:
        return
    if pose_rms_px > tol_px:
        cause = (
            f"the board pose fits none of its corners well (RMS {pose_rms_px:.2f} px over all corners): "
            "the view was taken with another camera, zoom, focus or image size than the calibration views, "
            "or the board (calibration.squares_x, squares_y) is not the one in the image"
        )
    else:
        cause = "corner 1 alone is off: a damaged or hidden board corner near the red marker"
    raise CalibrationError(
        f"{source}: M maps the board origin {origin_err_px:.1f} px from the detected corner 1, more than "
        f"{key}; likely cause: {cause}"
    )


def check_printed_side(R: np.ndarray, t: np.ndarray, squares: tuple[int, int], source: str) -> None:
    """Refuse a board frame that puts the camera behind the board. The frame corner 1's marker
    fixes has ``X`` along the rows of corners (``squares_x`` squares), ``Y`` along the columns
    and ``Z = X x Y`` out of the printed side (up, for a board on the floor: the hummingbird's
    ``Z`` is its height). A camera sees the printed side, so its centre ``-R^T t`` has ``Z > 0``
    in a right frame; the board's sides given the other way round (``squares_x`` and
    ``squares_y`` swapped) or a marker beside another corner mirror the frame, and the camera
    comes out behind the board (the world map mirrored, heights below the floor).

    Raises
    ------
    CalibrationError
        Naming the camera's distance behind the board and the likely causes.
    """
    z = float((-R.T @ t)[2])
    if z > 0:
        return
    sx, sy = squares
    what = f"{abs(z):.0f} mm behind the board (its Z, out of the printed side, must point towards the camera): the frame is mirrored."
    if sx == sy:
        raise CalibrationError(
            f"{source}: the board's frame puts the camera {what} A board with as many squares along both sides "
            f"({sx} x {sy}) does not tell its rows from its columns, and OpenCV found its corners in the other order: "
            "use a board with one square more along one side (as the seed's 5 x 7)"
        )
    raise CalibrationError(
        f"{source}: the board's frame puts the camera {what} Are calibration.squares_x and "
        f"squares_y swapped (given {sx} x {sy}: squares_x counts the squares along the side the red dot's corner "
        f"1 starts the rows of corners on; try squares_x: {sy}, squares_y: {sx})? Or is the red dot beside "
        "another corner of the board?"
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


def plane_hits(px: np.ndarray, K: np.ndarray, dist: np.ndarray, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the rays of pixels ``px`` meet the plane ``Z = 0`` of a frame (``R, t``: camera
    from that frame): the points ``(N, 3)`` and each ray's parameter (positive where the point
    is in front of the camera). The lens is undistorted to convergence (OpenCV's default 5
    iterations leave about 1e-5 px)."""
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    src = np.ascontiguousarray(px, dtype=np.float64).reshape(-1, 1, 2)
    und = cv2.undistortPoints(src, K, dist, None, None, None, criteria).reshape(-1, 2)
    # camera centre and ray directions in the frame
    c = -R.T @ t
    d = np.column_stack([und, np.ones(len(und))]) @ R  # R^T r for each row
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -c[2] / d[:, 2]
    return np.ascontiguousarray(c + s[:, None] * d), s


def backproject_to_plane(px: np.ndarray, K: np.ndarray, dist: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Board-frame ``(X, Y)`` where the rays of pixels ``px`` meet the board plane ``Z = 0``."""
    return plane_hits(px, K, dist, R, t)[0][:, :2]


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
    answer is right. A pixel outside floor6 hides no blob of it (``hummingbird_in_view``
    false): the nearest one could lie hundreds of pixels away."""
    n = int(labels.max())
    in_image = _in_view(pt, labels.shape)
    none = {"hummingbird_object": None, "hummingbird_blob": None, "hummingbird_blob_distance_px": None}
    if n == 0 or not in_image:
        out = {"hummingbird_in_view": in_image, **none}
        if truth is not None and cal_truth is not None and masks is not None:
            behind = _truly_behind(hummingbird_mm, labels.shape, truth, cal_truth, masks)
            out.update(hummingbird_true_object=behind, hummingbird_correct=behind is None)
        return out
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
        behind = _truly_behind(hummingbird_mm, labels.shape, truth, cal_truth, masks)
        out["hummingbird_true_object"] = behind
        out["hummingbird_correct"] = behind is not None and behind == name
    out.update(hummingbird_in_view=True, hummingbird_object=name, hummingbird_blob=blob, hummingbird_blob_distance_px=float(d[k]))
    return out


def _in_view(xy, shape) -> bool:
    """Whether the pixel ``xy`` (finite) rounds to one of an image of ``shape`` (rows, cols)."""
    h, w = shape[:2]
    return bool(np.all(np.isfinite(xy))) and 0 <= round(float(xy[0])) < w and 0 <= round(float(xy[1])) < h


def _truly_behind(hummingbird_mm, shape, truth: dict, cal_truth: dict, masks: dict) -> str | None:
    """The object whose true floor6 mask holds the hummingbird's pixel as the true camera
    projects it, or ``None`` (no object there, or outside floor6's view)."""
    from pipeline.common.camera import PinholeCamera, project_points

    cam = PinholeCamera.from_dict(truth["views"]["floor6"])
    o = np.asarray(cal_truth["ext_board_origin_floor_m"])
    hb_world = o + _floor_from_board(cal_truth) @ (np.asarray(hummingbird_mm) / 1000.0)
    xy = project_points(cam, hb_world[None])[0]
    if not _in_view(xy, shape):
        return None
    px = np.rint(xy).astype(int)
    behind = [ob["name"] for ob in truth["objects"] if masks[f"floor6/{ob['name']}"][px[1], px[0]]]
    return behind[0] if behind else None


def cross_check_frames(
    H_world: np.ndarray, K, dist, R, t, shape, truth: dict | None, cal_truth: dict | None, world_frame: str = "clicks"
) -> dict:
    """Disagreement of the §3.3 floor homography (m) and the calibrated camera (board frame) on
    floor points, after fitting the rigid transform between the two frames (in metres), and
    the ratio of the two frames' scales (``frames_scale``: board metres per §3.3 unit), on a
    grid over the lower half of the image (nearer the camera and check_ext's board than the
    clicks reach: at the default world's clicks the board's frame, extrapolated, was 3 cm off
    against 0.5 cm, and a generated world's was refused). ``floor_frames_disagreement_rel``
    is what is left once the scale is taken out as well (a similarity, no mirror), relative to
    the points' spread: the scale is ``frames_scale``'s to judge, so this measures only a
    mirrored or bent frame. Only grid points on the floor near the camera count (within
    :data:`FRAMES_MAX_RANGE` camera heights, in front of it in both frames); with fewer than
    :data:`FRAMES_MIN_POINTS` of them the frames are not compared (``None``). ``world_frame``
    is the §3.3 frame: ``clicks``, the tile frame (the truth gives the transform expected
    between the two), or ``board`` (objects.world: board: the same board, so the identity)."""
    from pipeline.common.projective import apply_homography, rms

    h, w = shape[:2]
    grid = np.array([[x, y] for x in np.linspace(40, w - 40, 12) for y in np.linspace(h * 0.45, h - 20, 8)])
    # only the floor near the camera: in front of it in both frames, and within
    # FRAMES_MAX_RANGE camera heights (toward the horizon a point's position grows without
    # bound with the smallest error of either frame, and those few points would decide both
    # sums of squares)
    hits, s = plane_hits(grid, K, dist, R, t)
    c = -np.asarray(R).T @ np.asarray(t, np.float64).ravel()
    reach = np.linalg.norm(hits[:, :2] - c[:2], axis=1)
    H3 = np.asarray(H_world, np.float64)[2]
    ahead = np.sign(np.column_stack([grid, np.ones(len(grid))]) @ H3) == np.sign(np.array([w / 2, h - 20, 1.0]) @ H3)
    with np.errstate(invalid="ignore"):
        near = (s > 0) & (reach <= FRAMES_MAX_RANGE * abs(c[2])) & ahead
    if near.sum() < FRAMES_MIN_POINTS:
        return {"frames_compared_points": int(near.sum()), "frames_scale": None, "floor_frames_disagreement_rel": None,
                "floor_frames_disagreement_rms_m": None}  # fmt: skip
    grid = grid[near]
    tile = apply_homography(H_world, grid)
    board = hits[near, :2] / 1000.0
    Rf, tf = fit_rigid_2d(tile, board)
    resid = np.linalg.norm(tile @ Rf.T + tf - board, axis=1)
    out = {
        "frames_compared_points": int(near.sum()),
        # the spread of the points in the board's frame over their spread in the §3.3 frame:
        # 1 where both frames are in metres; 0.01 where the §3.3 one is in centimetres
        "frames_scale": float(np.sqrt(((board - board.mean(axis=0)) ** 2).sum() / ((tile - tile.mean(axis=0)) ** 2).sum())),
        "frames_rotation_deg": float(np.degrees(np.arctan2(Rf[1, 0], Rf[0, 0]))),
        "frames_translation_m": tf,
        "floor_frames_disagreement_rms_m": rms(resid),
        "floor_frames_disagreement_max_m": float(resid.max()),
        # the RMS disagreement, scale taken out, over the RMS distance of the points from their
        # centre (board metres): a few thousandths where the frames agree, about 1 where one is
        # mirrored
        "floor_frames_disagreement_rel": _similar_disagreement(tile, board, Rf),
    }
    if truth is not None and cal_truth is not None:
        # the tile frame has its axes along the floor's x, y; the board's are turned about z by R:
        # board = R^T (tile + tile origin - board origin)
        R2 = _floor_from_board(cal_truth)[:2, :2]
        shift = np.asarray(truth["world_frame"]["origin_floor_m"]) - np.asarray(cal_truth["ext_board_origin_floor_m"][:2])
        expected_t, true_deg = R2.T @ shift, float(np.degrees(np.arctan2(R2[0, 1], R2[0, 0])))  # R^T's angle
        if world_frame == "board":
            expected_t, true_deg = np.zeros(2), 0.0
        out["frames_translation_error_m"] = float(np.linalg.norm(tf - expected_t))
        out["frames_rotation_error_deg"] = float(abs((out["frames_rotation_deg"] - true_deg + 180.0) % 360.0 - 180.0))
    return out


#: the floor points the frames are compared at lie within this many camera heights of the
#: camera (the default and ten generated worlds' grids reach 2.0-3.7)
FRAMES_MAX_RANGE = 6.0
#: fewer grid points than this on the near floor, and the frames are not compared
FRAMES_MIN_POINTS = 8


def _similar_disagreement(a: np.ndarray, b: np.ndarray, R: np.ndarray) -> float:
    """The RMS residual of the similarity (rotation, uniform scale, translation; no mirror)
    taking the points ``a`` onto ``b`` by least squares (Umeyama), over the RMS distance of
    ``b`` from its centre: 0 for frames that differ by a similarity, about 1 for a mirrored one.
    ``R`` is :func:`fit_rigid_2d`'s rotation of ``a`` onto ``b``, which is the similarity's too
    (the scale does not change the best rotation)."""
    ca, cb = a - a.mean(axis=0), b - b.mean(axis=0)
    turned = ca @ R.T
    spread_b = float(np.sqrt((cb**2).sum(axis=1).mean()))
    var_a = float((ca**2).sum())
    if not (spread_b > 0 and var_a > 0):
        return float("nan")
    resid = cb - (float((turned * cb).sum()) / var_a) * turned
    return float(np.sqrt((resid**2).sum(axis=1).mean())) / spread_b


def _floor_from_board(cal_truth: dict) -> np.ndarray:
    """``R_floor_from_board`` of check_ext's board, from the calibration truth."""
    return np.asarray(cal_truth["ext_board_R_floor_from_board"], dtype=np.float64)
