"""Two-image mosaics (seed 000 §2.4): canvas, exposure (gain) compensation and blending, and
the automatic homography of a pair (matches from :mod:`pipeline.vision.matching`, a refit
under the mosaic's model).

Convention
----------
``H`` maps ``img2`` pixels to ``img1`` pixels, ``x1 ~ H @ x2``; the mosaic is drawn in
``img1``'s pixel frame, shifted by the canvas offset (canvas pixel ``(u, v)`` is ``img1`` point
``(u + ox, v + oy)``). Images are ``(rows, cols, 3)`` uint8 RGB.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.common.colour import linear_to_srgb, srgb8_to_linear
from pipeline.common.projective import apply_homography, rms
from pipeline.errors import DegenerateGeometryError
from pipeline.vision.geometry import estimate_homography
from pipeline.vision.matching import MatchingError, feature_matches, robust_inliers  # noqa: F401 (auto_homography raises it)
from pipeline.vision.scoring import psnr
from pipeline.vision.warp import (
    Canvas,
    canvas_for,
    image_corners,
    warp_points_checked,
    warp_to_canvas,
    zero_outside,
)

BLENDINGS = ("none", "feather", "multiband")
#: ``homography``: any plane-to-plane map (8 parameters); ``rotation``: a camera turning about
#: its centre, ``H = K R K^-1`` with square pixels, the principal point at the image centre and
#: one focal length for both shots (4 parameters: f and the rotation)
MODELS = ("homography", "rotation")


def mosaic_canvas(shape1, shape2, H: np.ndarray, *, max_pixels: int) -> Canvas:
    """The canvas covering ``img1``'s frame and ``img2`` warped by ``H`` (refusing corners sent
    beyond the horizon and canvases over ``max_pixels``)."""
    pts = np.vstack([image_corners(shape1), warp_points_checked(H, image_corners(shape2), "img2 corner")])
    return canvas_for(pts, max_pixels=max_pixels)


def overlap_gain(img1: np.ndarray, m1: np.ndarray, img2: np.ndarray, m2: np.ndarray) -> np.ndarray:
    """Per-channel gain for ``img2`` (in linear RGB) that matches its mean over the overlap to
    ``img1``'s: a camera's exposure is a gain on linear intensity."""
    both = m1 & m2
    if both.sum() < 100:
        return np.ones(3)
    linear = srgb8_to_linear(np.arange(256, dtype=np.uint8))

    def mean_linear(img):  # from each channel's histogram over the overlap: no per-pixel copies
        return np.array([np.bincount(img[..., c][both], minlength=256) @ linear for c in range(img.shape[2])]) / both.sum()

    return mean_linear(img1) / np.maximum(mean_linear(img2), 1e-6)


def apply_gain(img: np.ndarray, gain: np.ndarray) -> np.ndarray:
    """An 8-bit RGB image with each channel's linear intensity times ``gain``, back in sRGB
    (clipped): one 256-entry table per channel, computed from the transfer curve."""
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != len(gain):
        raise TypeError(f"expected an 8-bit image of {len(gain)} channels, got {img.dtype} of shape {img.shape}")
    levels = np.clip(np.rint(linear_to_srgb(srgb8_to_linear(np.arange(256, dtype=np.uint8))[:, None] * gain) * 255), 0, 255)
    table = levels.astype(np.uint8)
    if img.shape[2] <= 4:  # OpenCV looks up each channel in its own column at once
        return cv2.LUT(img, np.ascontiguousarray(table).reshape(256, 1, img.shape[2])).reshape(img.shape)
    return np.stack([table[img[..., c], c] for c in range(img.shape[2])], axis=-1)


def feather_weights(mask: np.ndarray) -> np.ndarray:
    """Distance of each valid pixel to the nearest invalid one or to the canvas edge (the
    feathering weight), float32."""
    padded = cv2.copyMakeBorder(mask.astype(np.uint8), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    return cv2.distanceTransform(padded, cv2.DIST_L2, 5)[1:-1, 1:-1]


def blend(w1: np.ndarray, m1: np.ndarray, w2: np.ndarray, m2: np.ndarray, mode: str, bands: int = 5) -> np.ndarray:
    """Combine two images on one canvas.

    ``none`` pastes ``img1`` over ``img2``; ``feather`` weights each by its distance to its own
    border (a linear ramp across the overlap); ``multiband`` is Burt & Adelson's Laplacian-pyramid
    blend ("A multiresolution spline with application to image mosaics", ACM TOG 2(4), 1983),
    in floating point so that it reconstructs an unblended image exactly.
    """
    if mode == "none":
        out = np.zeros_like(w1)
        out[m2] = w2[m2]
        out[m1] = w1[m1]
        return out
    if mode == "feather":
        # (d1 w1 + d2 w2) / (d1 + d2) with d each image's distance to its own border: OpenCV's
        # blendLinear computes it pixel by pixel, in single precision and rounded to 8 bits, so
        # a canvas of two 12-megapixel photographs (25-45 MP x 3 channels) needs no canvas-sized
        # floating-point temporaries; it is img1 or img2 where only one maps, zero where neither
        if w1.dtype != np.uint8 or w2.dtype != np.uint8:
            raise TypeError(f"feather blending: expected 8-bit images, got {w1.dtype} and {w2.dtype}")
        return cv2.blendLinear(w1, w2, feather_weights(m1), feather_weights(m2))
    if mode == "multiband":
        # each image owns the pixels nearer its own centre than the other's (a distance-based
        # seam); the Laplacian pyramid spreads the transition over a width that grows with scale
        d1, d2 = feather_weights(m1), feather_weights(m2)
        own1 = (m1 & ((d1 >= d2) | ~m2)).astype(np.float32)
        # fill each image's outside with the other's content so that no black bleeds across
        a = np.where(m1[..., None], w1, w2).astype(np.float32)
        b = np.where(m2[..., None], w2, w1).astype(np.float32)
        out = laplacian_blend(a, b, own1, bands)
        out = np.clip(np.rint(out), 0, 255).astype(np.uint8)
        return zero_outside(out, m1 | m2)
    raise ValueError(f"blending: expected one of {BLENDINGS}, got {mode!r}")


def laplacian_blend(a: np.ndarray, b: np.ndarray, weight_a: np.ndarray, bands: int) -> np.ndarray:
    """Blend float images ``a`` and ``b`` with per-pixel weight ``weight_a`` in [0, 1] band by
    band: Laplacian levels of the images mixed by the Gaussian levels of the weight."""
    ga = [weight_a]
    la, lb = [], []
    ca, cb = a, b
    for _ in range(bands):
        if min(ca.shape[:2]) < 4:
            break
        da, db = cv2.pyrDown(ca), cv2.pyrDown(cb)
        size = (ca.shape[1], ca.shape[0])
        la.append(ca - cv2.pyrUp(da, dstsize=size))
        lb.append(cb - cv2.pyrUp(db, dstsize=size))
        ga.append(cv2.pyrDown(ga[-1]))
        ca, cb = da, db
    out = ga[len(la)][..., None] * ca + (1 - ga[len(la)][..., None]) * cb
    for level in range(len(la) - 1, -1, -1):
        size = (la[level].shape[1], la[level].shape[0])
        g = ga[level][..., None]
        out = cv2.pyrUp(out, dstsize=size) + g * la[level] + (1 - g) * lb[level]
    return out


@dataclass(frozen=True)
class Mosaic:
    image: np.ndarray
    canvas: Canvas
    mask1: np.ndarray
    mask2: np.ndarray
    gain: np.ndarray
    warped1: np.ndarray
    warped2: np.ndarray


def create_mosaic(
    img1: np.ndarray,
    img2: np.ndarray,
    H: np.ndarray,
    *,
    blending: str = "feather",
    gain_compensation: bool = True,
    max_pixels: int = 40_000_000,
    bands: int = 5,
) -> Mosaic:
    """The seed's ``createMosaic(img1, img2, H)``: both images on one canvas, ``x1 ~ H x2``.

    Every canvas pixel is computed by inverse mapping into each source (no holes); the canvas
    covers both images whatever their sizes.

    Raises
    ------
    ValueError
        Images with different channel counts.
    DegenerateGeometryError, CanvasTooLargeError
        An ``H`` that sends a corner of ``img2`` to infinity, is singular, or needs a canvas
        larger than ``max_pixels``.
    """
    img1, img2 = np.asarray(img1), np.asarray(img2)
    if img1.ndim != 3 or img2.ndim != 3 or img1.shape[2] != img2.shape[2]:
        raise ValueError(
            f"img1 and img2 must be colour images with the same channels, got shapes {img1.shape} and {img2.shape}"
        )
    canvas = mosaic_canvas(img1.shape, img2.shape, H, max_pixels=max_pixels)
    w1, m1 = warp_to_canvas(img1, np.eye(3), canvas)
    w2, m2 = warp_to_canvas(img2, H, canvas)
    gain = overlap_gain(w1, m1, w2, m2) if gain_compensation else np.ones(3)
    if gain_compensation:
        w2 = apply_gain(w2, gain)
        w2 = zero_outside(w2, m2)
    return Mosaic(
        image=blend(w1, m1, w2, m2, blending, bands),
        canvas=canvas,
        mask1=m1,
        mask2=m2,
        gain=gain,
        warped1=w1,
        warped2=w2,
    )


# --------------------------------------------------------------------------- rotation model


def centred_intrinsics(f: float, shape) -> np.ndarray:
    """``K`` with focal length ``f`` (px), square pixels and the principal point at the centre
    of an image of ``shape`` (rows, cols, ...)."""
    h, w = shape[:2]
    return np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])


def rotation_homography(f: float, rotvec, shape_src, shape_dst) -> np.ndarray:
    """``H = K_dst R K_src^-1`` (H&Z §8.4.2) of a camera turning by ``rotvec`` (axis-angle)
    about its centre, normalised so that ``H[2, 2] = 1``."""
    from scipy.spatial.transform import Rotation  # the rotation model's alone

    R = Rotation.from_rotvec(np.asarray(rotvec, dtype=np.float64)).as_matrix()
    H = centred_intrinsics(f, shape_dst) @ R @ np.linalg.inv(centred_intrinsics(f, shape_src))
    return H / H[2, 2]


@dataclass(frozen=True)
class RotationFit:
    H: np.ndarray
    focal_px: float
    angle_deg: float
    residuals_px: np.ndarray  # transfer error src -> dst per point


def fit_rotation_homography(src: np.ndarray, dst: np.ndarray, shape_src, shape_dst) -> RotationFit:
    """``x_dst ~ H x_src`` for a camera turning about its centre (:func:`rotation_homography`),
    by least squares on the symmetric transfer error over ``f`` and the rotation.

    The start is the best of a sweep of focal lengths (0.3 to 3 image widths), each with the
    rotation nearest to ``K^-1 H0 K`` for the plain DLT ``H0``. With 4 parameters instead of 8
    the fit extrapolates better beyond the points on average, where the model holds (a
    panorama shot by turning on the spot); for a plane seen from two places it does not hold.

    Raises
    ------
    DegenerateGeometryError
        When the points do not determine even a general homography.
    """
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    est = estimate_homography(src, dst, refine=False)
    if not est:
        raise DegenerateGeometryError(f"rotation model: {est.reason}")
    width = float(max(shape_src[1], shape_dst[1]))

    def residuals(p):
        H = rotation_homography(np.exp(p[0]), p[1:], shape_src, shape_dst)
        fwd = apply_homography(H, src) - dst
        back = apply_homography(np.linalg.inv(H), dst) - src
        return np.concatenate([fwd.ravel(), back.ravel()])

    starts = []
    for f in np.geomspace(0.3, 3.0, 13) * width:
        M = np.linalg.inv(centred_intrinsics(f, shape_dst)) @ est.H @ centred_intrinsics(f, shape_src)
        U, _, Vt = np.linalg.svd(M / np.cbrt(np.linalg.det(M)))
        R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
        p0 = np.concatenate([[np.log(f)], Rotation.from_matrix(R).as_rotvec()])
        starts.append((float(np.sum(residuals(p0) ** 2)), p0))
    p0 = min(starts, key=lambda c: c[0])[1]
    sol = least_squares(residuals, p0, method="lm")
    H = rotation_homography(np.exp(sol.x[0]), sol.x[1:], shape_src, shape_dst)
    return RotationFit(
        H=H,
        focal_px=float(np.exp(sol.x[0])),
        angle_deg=float(np.degrees(np.linalg.norm(sol.x[1:]))),
        residuals_px=np.linalg.norm(apply_homography(H, src) - dst, axis=1),
    )


def fit_model(
    src: np.ndarray, dst: np.ndarray, shape_src, shape_dst, *, model: str, refine: bool
) -> tuple[np.ndarray, np.ndarray]:
    """``(H, residuals_px)`` with ``x_dst ~ H x_src`` under ``model`` (see :data:`MODELS`)."""
    if model == "rotation":
        fit = fit_rotation_homography(src, dst, shape_src, shape_dst)
        return fit.H, fit.residuals_px
    if model != "homography":
        raise ValueError(f"model: expected one of {MODELS}, got {model!r}")
    est = estimate_homography(src, dst, refine=refine)
    if not est:
        raise DegenerateGeometryError(est.reason)
    return est.H, est.residuals_px


# --------------------------------------------------------------------------- automatic matches


@dataclass(frozen=True)
class AutoMatch:
    H: np.ndarray
    pts_src: np.ndarray
    pts_dst: np.ndarray
    inliers: np.ndarray
    inlier_rms_px: float


def auto_homography(
    img_src: np.ndarray,
    img_dst: np.ndarray,
    *,
    ratio: float,
    threshold_px: float,
    method: str,
    min_matches: int,
    min_inliers: int,
    refine: bool,
    model: str = "homography",
    detector: str = "sift",
) -> AutoMatch:
    """``H`` with ``x_dst ~ H x_src`` from feature matches (:mod:`pipeline.vision.matching`:
    SIFT or ASIFT, the ratio test, USAC MAGSAC++ or RANSAC) and a final fit on the inliers under
    ``model`` (:func:`fit_model`: least squares, optionally maximum-likelihood, for a general
    homography).

    Raises
    ------
    MatchingError
        Naming how many matches or inliers were found and how many are required.
    """
    src, dst = feature_matches(img_src, img_dst, detector=detector, ratio=ratio)
    what = f"{detector.upper()} matches"
    fit = robust_inliers(
        src, dst, method=method, threshold_px=threshold_px, min_matches=min_matches, min_inliers=min_inliers,
        section="mosaic", what=what,
    )  # fmt: skip
    inl = fit.inliers
    try:
        H, res = fit_model(src[inl], dst[inl], img_src.shape, img_dst.shape, model=model, refine=refine)
    except DegenerateGeometryError as err:
        raise DegenerateGeometryError(f"inlier refit failed: {err}") from None
    return AutoMatch(H=H, pts_src=src, pts_dst=dst, inliers=inl, inlier_rms_px=rms(res))


# ---------------------------------------------------------------------------------- scoring


def seam_band(m1: np.ndarray, m2: np.ndarray, mode: str, width: int = 2) -> np.ndarray:
    """Where ``mode`` puts its seam, widened by ``width``: for ``none`` (``img1`` pasted on top)
    the border of ``img1`` where ``img2`` continues beyond it; for ``feather`` and ``multiband``
    the line inside the overlap where the two images' border distances are equal (their weights
    cross one half)."""
    if mode == "none":
        edge = cv2.morphologyEx(m1.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)).astype(bool)
        line = edge & cv2.erode(m2.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    else:
        d1, d2 = feather_weights(m1), feather_weights(m2)
        line = m1 & m2 & (np.abs(d1 - d2) <= 1.0) & (np.minimum(d1, d2) > 3)
    return cv2.dilate(line.astype(np.uint8), np.ones((2 * width + 1,) * 2, np.uint8)).astype(bool) & (m1 | m2)


def seam_visibility(mosaic: np.ndarray, ideal: np.ndarray, band: np.ndarray) -> float:
    """Mean gradient magnitude of ``mosaic - ideal`` (grey, Sobel) over a seam band: zero for a
    mosaic of the true scene; smooth exposure or vignetting differences add little, a step or a
    double image along the seam adds much. The ideal removes the scene's own edges."""
    diff = cv2.cvtColor(mosaic, cv2.COLOR_RGB2GRAY).astype(np.float64) - cv2.cvtColor(ideal, cv2.COLOR_RGB2GRAY).astype(
        np.float64
    )
    gx = cv2.Sobel(diff, cv2.CV_64F, 1, 0, ksize=3)
    gy = cv2.Sobel(diff, cv2.CV_64F, 0, 1, ksize=3)
    return float(np.mean(np.hypot(gx, gy)[band])) if band.any() else float("nan")


def common_crop(shape_a, ox: int, oy: int, shape_b, oxt: int, oyt: int):
    """Slices of two rasters placed at offsets ``(ox, oy)`` and ``(oxt, oyt)`` of one frame
    (the left image's) that cover their common part: ``(slices_a, slices_b)``."""
    x0, y0 = max(ox, oxt), max(oy, oyt)
    x1 = min(ox + shape_a[1], oxt + shape_b[1])
    y1 = min(oy + shape_a[0], oyt + shape_b[0])
    a = (slice(y0 - oy, y1 - oy), slice(x0 - ox, x1 - ox))
    b = (slice(y0 - oyt, y1 - oyt), slice(x0 - oxt, x1 - oxt))
    return a, b


def score_mosaic(mos, H: np.ndarray, right_shape, truth: dict, ideal: np.ndarray, blending: str, bands: int) -> dict:
    """A mosaic against the rendered pair's truth: the mean corner error of ``H`` (right ->
    left, px), the PSNR against the ideal panorama over the overlap and the whole canvas, and
    the seam visibility of every blending mode."""
    H_true = np.asarray(truth["H_left_from_right"])
    corners = image_corners(right_shape)
    out = {
        "h_corner_error_px": float(
            np.mean(np.linalg.norm(apply_homography(H, corners) - apply_homography(H_true, corners), axis=1))
        )
    }
    c = mos.canvas
    oxt, oyt = truth["ideal_canvas_offset"]
    a, b = common_crop(mos.image.shape, c.ox, c.oy, ideal.shape, oxt, oyt)
    both, either = (mos.mask1 & mos.mask2)[a], (mos.mask1 | mos.mask2)[a]
    out["psnr_vs_truth_db"] = {"overlap": psnr(mos.image[a], ideal[b], both), "canvas": psnr(mos.image[a], ideal[b], either)}
    out["seam_visibility"] = {}
    for mode in BLENDINGS:
        img = mos.image if mode == blending else blend(mos.warped1, mos.mask1, mos.warped2, mos.mask2, mode, bands)
        out["seam_visibility"][mode] = seam_visibility(img[a], ideal[b], seam_band(mos.mask1, mos.mask2, mode)[a])
    return out
