"""Image warps by a homography, by inverse mapping (seed 000 §2.2).

Convention
----------
``H`` maps input pixels to output pixels, ``x_out ~ H @ x_in``, with ``(x, y)`` = (column, row)
and the origin at the centre of the top-left pixel. Every output pixel is computed by mapping
it back through ``H^-1`` into the input and interpolating there (the "inverse map" of
scikit-image's ``warp``), so the output has no holes.

The output canvas is placed in the output frame by an integer ``offset = (ox, oy)``: canvas
pixel ``(u, v)`` is output-frame point ``(u + ox, v + oy)``. :func:`canvas_for` computes the
canvas that covers the warped image corners (and, optionally, a reference frame such as the
input's own, so that a pure shift shows as a shift).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.common.camera import working_size
from pipeline.common.projective import apply_homography, to_homogeneous
from pipeline.errors import CanvasTooLargeError, DegenerateGeometryError

_INTERPOLATION = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR, "cubic": cv2.INTER_CUBIC}


@dataclass(frozen=True)
class Canvas:
    """An output raster: ``width`` x ``height`` pixels whose pixel (0, 0) sits at output-frame
    point ``(ox, oy)``."""

    width: int
    height: int
    ox: int = 0
    oy: int = 0

    @property
    def n_pixels(self) -> int:
        return self.width * self.height

    def translation(self) -> np.ndarray:
        """``T`` with ``canvas_pixel = T @ output_frame_point``."""
        return np.array([[1.0, 0.0, -self.ox], [0.0, 1.0, -self.oy], [0.0, 0.0, 1.0]])


def image_corners(shape) -> np.ndarray:
    """The four corner pixel centres of an image of ``shape`` (rows, cols, ...), as (4, 2)."""
    h, w = shape[:2]
    return np.array([[0.0, 0.0], [w - 1.0, 0.0], [w - 1.0, h - 1.0], [0.0, h - 1.0]])


def warp_points_checked(H: np.ndarray, pts: np.ndarray, what: str = "image corner") -> np.ndarray:
    """Map points by ``H``, refusing any that ``H`` sends to or beyond the line at infinity.

    A point whose homogeneous ``w`` is not positive (with ``H`` scaled so that the first point's
    ``w`` sign is the reference) lies on the far side of the horizon: the warped image would be
    unbounded or folded, so no finite canvas holds it.

    Raises
    ------
    DegenerateGeometryError
    """
    H = np.asarray(H, dtype=np.float64)
    if H.shape != (3, 3) or not np.all(np.isfinite(H)):
        raise DegenerateGeometryError(f"H: expected a finite 3 x 3 matrix, got {np.asarray(H).tolist()}")
    if abs(np.linalg.det(H)) <= 1e-12 * np.linalg.norm(H) ** 3:  # <=: the zero matrix too
        raise DegenerateGeometryError(
            f"H is singular (det {np.linalg.det(H):.3g}); it does not map an image to an image"
        )
    w = to_homogeneous(pts) @ H[2]
    sign = np.sign(w[np.argmax(np.abs(w))])
    w = w * sign
    scale = np.max(np.abs(w))
    bad = w <= 1e-9 * scale
    if np.any(bad):
        p = pts[np.argmax(bad)]
        raise DegenerateGeometryError(
            f"H sends {what} ({p[0]:g}, {p[1]:g}) to or beyond the line at infinity; "
            "the warped image would be unbounded"
        )
    return apply_homography(H, pts)


def canvas_for(points: np.ndarray, *, max_pixels: int) -> Canvas:
    """Smallest integer canvas that holds every point of ``points`` (output-frame (N, 2)).

    Raises
    ------
    CanvasTooLargeError
        When the canvas would hold more than ``max_pixels`` pixels.
    """
    lo = np.floor(points.min(axis=0)).astype(np.int64)
    hi = np.ceil(points.max(axis=0)).astype(np.int64)
    width, height = (hi - lo + 1).tolist()
    if width * height > max_pixels:
        raise CanvasTooLargeError(
            f"the warped image needs a {width} x {height} canvas ({width * height / 1e6:.1f} MP), "
            f"more than the limit of {max_pixels / 1e6:.1f} MP; check the homography or raise the limit"
        )
    return Canvas(width=int(width), height=int(height), ox=int(lo[0]), oy=int(lo[1]))


def warped_canvas(shape, H: np.ndarray, *, max_pixels: int, include_frame=None) -> Canvas:
    """Canvas covering the input of ``shape`` warped by ``H``.

    Parameters
    ----------
    shape : tuple
        Input image shape.
    H : (3, 3) array
        ``x_out ~ H @ x_in``.
    max_pixels : int
        Size guard, see :func:`canvas_for`.
    include_frame : tuple or None
        Shape ``(rows, cols)`` of a frame at the output origin that the canvas must also cover
        (for example the input's own frame, so that a shift stays visible).
    """
    pts = warp_points_checked(H, image_corners(shape))
    if include_frame is not None:
        pts = np.vstack([pts, image_corners(include_frame)])
    return canvas_for(pts, max_pixels=max_pixels)


def shrink_to_width(image: np.ndarray, max_width: int, *, nearest: bool = False) -> np.ndarray:
    """``image`` shrunk to at most ``max_width`` wide (:func:`~pipeline.common.camera.working_size`)
    by area averaging, or by the nearest pixel for values that must not mix (masks, labels);
    ``image`` itself when it is no wider."""
    h, w = image.shape[:2]
    size = working_size(w, h, max_width)
    if size == (w, h):
        return image
    return cv2.resize(image, size, interpolation=cv2.INTER_NEAREST if nearest else cv2.INTER_AREA)


def resize_to(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``image`` resized to ``size`` ``(w, h)``: by area averaging where it shrinks, bilinear
    where it grows; ``image`` itself at its own size."""
    h, w = image.shape[:2]
    if size == (w, h):
        return image
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA if size[0] < w else cv2.INTER_LINEAR)


def zero_outside(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """A copy of ``image`` with every pixel outside ``mask`` (bool, the image's rows and
    columns) set to zero: OpenCV's masked copy, some 20 times faster than ``image[~mask] = 0``
    on a large colour canvas (which is used where OpenCV would not keep the array's type or
    shape: 64-bit integers, a third axis of one channel)."""
    mask = np.ascontiguousarray(mask, dtype=bool)
    if mask.shape != image.shape[:2]:
        raise ValueError(f"mask of shape {mask.shape} for an image of shape {image.shape}")
    out = cv2.copyTo(image, mask.view(np.uint8))  # a new array: zero where the mask is zero
    if out.dtype != image.dtype or out.shape != image.shape:
        out = np.array(image)
        out[~mask] = 0
    return out


def warp_to_canvas(
    image: np.ndarray,
    H: np.ndarray,
    canvas: Canvas,
    *,
    interpolation: str = "linear",
    reference_point=None,
) -> tuple[np.ndarray, np.ndarray]:
    """Warp ``image`` by ``H`` onto ``canvas`` by inverse mapping.

    ``reference_point`` is an input ``(x, y)`` known to lie on the valid side of ``H``'s
    horizon (default: the image centre); canvas pixels whose preimage lies on the other side
    are left black (see :func:`in_front_mask`).

    Returns
    -------
    warped : array, canvas-sized, same dtype and channels as ``image``
        Zero where no input pixel maps.
    valid : (height, width) bool array
        Where the output was sampled from inside the input.

    Notes
    -----
    ``cv2.warpPerspective`` with ``T @ H`` (``T`` the canvas translation) computes, for each
    canvas pixel, ``x_in = (T H)^-1 x_canvas`` and interpolates: the inverse mapping the seed
    asks for.
    """
    warped = _warp(image, H, canvas, interpolation)
    M = canvas.translation() @ np.asarray(H, dtype=np.float64)
    size = (canvas.width, canvas.height)
    ones = np.full(image.shape[:2], 255, np.uint8)
    valid = cv2.warpPerspective(ones, M, size, flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT) > 0
    if straddles_horizon(M, image.shape):
        front = in_front_mask(M, image.shape, canvas, reference_point)
        warped = zero_outside(warped, front)
        valid &= front
    return warped, valid


def _warp(image: np.ndarray, H: np.ndarray, canvas: Canvas, interpolation: str) -> np.ndarray:
    if interpolation not in _INTERPOLATION:
        raise ValueError(f"interpolation: expected one of {sorted(_INTERPOLATION)}, got {interpolation!r}")
    M = canvas.translation() @ np.asarray(H, dtype=np.float64)
    return cv2.warpPerspective(
        image,
        M,
        (canvas.width, canvas.height),
        flags=_INTERPOLATION[interpolation],
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )


def straddles_horizon(M: np.ndarray, shape) -> bool:
    """Whether the line that ``M`` sends to infinity crosses the input image.

    If it does not, every input pixel has the same sign of ``w`` and every canvas pixel whose
    preimage falls inside the input is a true image of it (no mirrored content is possible).
    """
    w = to_homogeneous(image_corners(shape)) @ np.asarray(M, dtype=np.float64)[2]
    return bool(np.any(w > 0) and np.any(w <= 0))


def in_front_mask(M: np.ndarray, shape, canvas: Canvas, reference_point=None) -> np.ndarray:
    """Canvas pixels whose inverse image lies on the same side of the horizon as the input.

    For a canvas point ``x_c ~ M x_in`` the third component of ``M^-1 x_c`` has the sign of
    ``(M x_in)_3``; canvas pixels with the other sign are the mirror image of points behind the
    camera, which a plain division by ``w`` would paint in. They are masked out. The valid
    side is the side of ``reference_point`` (input ``(x, y)``; default the image centre).
    """
    Minv = np.linalg.inv(M)
    h, w = shape[:2]
    ref = np.array([(w - 1) / 2, (h - 1) / 2]) if reference_point is None else np.asarray(reference_point, float)
    s0 = np.sign(M[2] @ np.array([ref[0], ref[1], 1.0]))
    u = np.arange(canvas.width, dtype=np.float64)[None, :]
    v = np.arange(canvas.height, dtype=np.float64)[:, None]
    w_in = Minv[2, 0] * u + Minv[2, 1] * v + Minv[2, 2]
    return np.sign(w_in) == s0


def warp_image(
    image: np.ndarray,
    H: np.ndarray,
    *,
    max_pixels: int = 40_000_000,
    keep_frame: bool = True,
    interpolation: str = "linear",
) -> np.ndarray:
    """The seed's ``warpImage(inputImage, H)``: ``image`` warped so that ``x_out ~ H @ x_in``.

    Same arguments as the seed's MATLAB prototype; the keywords are this project's additions.

    Parameters
    ----------
    image : (rows, cols) or (rows, cols, channels) array
    H : (3, 3) array
    max_pixels : int
        Refuse (``CanvasTooLargeError``) an output canvas larger than this.
    keep_frame : bool
        Let the canvas also cover the input's own frame at the output origin, so that a pure
        translation appears as one (the seed's H2 "shifts the image"). With False the canvas is
        the bounding box of the warped image alone.
    interpolation : {"nearest", "linear", "cubic"}

    Returns
    -------
    array
        The warped image on the smallest canvas covering it; zero outside the warped input.

    Convention
    ----------
    ``x_out ~ H @ x_in``; canvas pixel ``(u, v)`` = output point ``(u + ox, v + oy)`` with the
    offset from :func:`warped_canvas`.
    """
    image = np.asarray(image)
    if image.ndim not in (2, 3) or image.shape[0] < 1 or image.shape[1] < 1:
        raise ValueError(f"image: expected a (rows, cols[, channels]) array, got shape {image.shape}")
    canvas = warped_canvas(image.shape, H, max_pixels=max_pixels, include_frame=image.shape if keep_frame else None)
    # warped_canvas refused any corner beyond the horizon, so no pixel can be mirrored
    return _warp(image, H, canvas, interpolation)
