"""Projective primitives shared by the renderer and the estimators: homogeneous points, applying
and normalising a homography, Hartley's normalisation and the linear DLT (seed 000 §2.3).

Convention
----------
Points are ``(N, 2)`` float64 arrays of ``(x, y)`` rows, ``x`` = column, ``y`` = row, origin
at the centre of the top-left pixel. A homography ``H`` maps source to destination,
``x_dst ~ H @ x_src`` in homogeneous coordinates, and is normalised so that ``H[2, 2] = 1``
where that entry is not (numerically) zero, otherwise to unit Frobenius norm.

The estimator built on these (degeneracy checks, the maximum-likelihood refinement, the result
object) is :mod:`pipeline.vision.geometry`; the renderer uses :func:`normalized_dlt` only to fix
the worksheet's geometry from the seed's printed pairs, a definition of the world rather than
an estimate scored against it.
"""

from __future__ import annotations

import numpy as np

from pipeline.errors import DegenerateGeometryError

__all__ = [
    "apply_homography",
    "as_points",
    "build_dlt_system",
    "normalization_transform",
    "normalize_homography",
    "normalized_dlt",
    "rms",
    "solve_dlt",
    "to_homogeneous",
]


def as_points(pts, name: str = "points") -> np.ndarray:
    """Return ``pts`` as a float64 ``(N, 2)`` array, or raise naming ``name``.

    Raises
    ------
    ValueError
        If the shape is not ``(N, 2)`` or a value is NaN or infinite.
    """
    arr = np.asarray(pts, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name}: expected an (N, 2) array of (x, y) rows, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name}: row {bad[0]} holds a NaN or infinite value")
    return arr


def to_homogeneous(pts: np.ndarray) -> np.ndarray:
    """``(N, 2)`` points to ``(N, 3)`` homogeneous rows ``(x, y, 1)``."""
    return np.column_stack([pts, np.ones(len(pts))])


def apply_homography(H: np.ndarray, pts) -> np.ndarray:
    """Map ``(N, 2)`` points by ``H``: ``x_dst ~ H @ x_src``.

    Points that ``H`` sends to the line at infinity come back as ``inf``.
    """
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    ph = to_homogeneous(pts) @ np.asarray(H, dtype=np.float64).T
    with np.errstate(divide="ignore", invalid="ignore"):
        out = ph[:, :2] / ph[:, 2:3]
    out[~np.isfinite(out)] = np.inf
    return out


def local_jacobian(H: np.ndarray, point) -> np.ndarray:
    """The 2 x 2 Jacobian of the homography ``H`` at ``point`` ``(x, y)``: ``d(H x) / dx``."""
    p = H @ np.array([point[0], point[1], 1.0])
    return (H[:2, :2] * p[2] - np.outer(p[:2], H[2, :2])) / p[2] ** 2


def local_scale(H: np.ndarray, point) -> float:
    """How many times a short length at ``point`` ``(x, y)`` grows under the homography ``H``:
    the square root of the determinant of its Jacobian there."""
    return float(np.sqrt(abs(np.linalg.det(local_jacobian(H, point)))))


def normalize_homography(H: np.ndarray) -> np.ndarray:
    """Scale ``H`` so that ``H[2, 2] = 1``, or to unit norm where ``H[2, 2]`` is about zero."""
    H = np.asarray(H, dtype=np.float64)
    scale = np.linalg.norm(H)
    if scale == 0 or not np.isfinite(scale):
        raise DegenerateGeometryError(f"homography has norm {scale}; expected a finite non-zero matrix")
    if abs(H[2, 2]) > 1e-12 * scale:
        return H / H[2, 2]
    return H / scale


def normalization_transform(pts: np.ndarray) -> np.ndarray:
    """Similarity ``T`` that moves the centroid to the origin and the mean distance to sqrt(2).

    Notes
    -----
    Hartley's normalisation (H&Z §4.4.4): the DLT is not invariant to the image coordinate
    frame; conditioning the points this way makes its result stable and frame independent.
    """
    centroid = pts.mean(axis=0)
    mean_dist = np.mean(np.linalg.norm(pts - centroid, axis=1))
    if mean_dist <= 0:
        raise DegenerateGeometryError("all points coincide; cannot normalise them")
    s = np.sqrt(2.0) / mean_dist
    return np.array([[s, 0.0, -s * centroid[0]], [0.0, s, -s * centroid[1]], [0.0, 0.0, 1.0]])


def build_dlt_system(pts1: np.ndarray, pts2: np.ndarray) -> np.ndarray:
    """The ``(2N, 9)`` DLT matrix ``A`` with ``A @ h = 0`` for ``h = H.ravel()``.

    Notes
    -----
    From ``x2 × (H x1) = 0`` (H&Z eq. 4.3), keeping the two independent rows per point::

        [ 0ᵀ      -w2 x1ᵀ    y2 x1ᵀ ]
        [ w2 x1ᵀ    0ᵀ      -x2 x1ᵀ ]   with w2 = 1.
    """
    n = len(pts1)
    X1 = to_homogeneous(pts1)
    x2, y2 = pts2[:, 0:1], pts2[:, 1:2]
    zeros = np.zeros((n, 3))
    rows_a = np.hstack([zeros, -X1, y2 * X1])
    rows_b = np.hstack([X1, zeros, -x2 * X1])
    A = np.empty((2 * n, 9))
    A[0::2] = rows_a
    A[1::2] = rows_b
    return A


def solve_dlt(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares null vector of ``A`` under ``||h|| = 1``: the last right singular vector.

    Returns
    -------
    H : (3, 3) array
        The solution reshaped row-major (not yet normalised).
    singular_values : (9,) array
        Singular values of ``A`` in decreasing order, padded with zeros when ``A`` has fewer
        than 9 rows, for the degeneracy test.
    """
    # the full V is needed only where A has fewer rows than columns (4 points: 8 x 9); the full U
    # never is, and for N points it is 2N x 2N (4.5 GB and minutes for 12 000 matches)
    _, s, vt = np.linalg.svd(A, full_matrices=A.shape[0] < A.shape[1])
    sv = np.zeros(9)
    sv[: len(s)] = s
    return vt[-1].reshape(3, 3), sv


def rms(values: np.ndarray) -> float:
    """Root mean square of ``values`` (all their elements)."""
    values = np.asarray(values, dtype=np.float64)
    return float(np.sqrt(np.mean(values**2))) if values.size else float("nan")



def normalized_dlt(p1: np.ndarray, p2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The normalised DLT (H&Z Algorithm 4.2) of ``(N, 2)`` points, ``p2 ~ H @ p1``.

    Returns ``H = T2^-1 H_n T1`` (not yet normalised) and the singular values of the
    conditioned system (see :func:`solve_dlt`), so that a caller can test its rank.
    """
    T1 = normalization_transform(p1)
    T2 = normalization_transform(p2)
    Hn, sv = solve_dlt(build_dlt_system(apply_homography(T1, p1), apply_homography(T2, p2)))
    return np.linalg.inv(T2) @ Hn @ T1, sv
