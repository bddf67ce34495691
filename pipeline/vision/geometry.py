"""Planar homographies from point correspondences (seed 000 §2.3).

Convention
----------
Points are ``(N, 2)`` float64 arrays of ``(x, y)`` rows, ``x`` = column, ``y`` = row, origin
at the centre of the top-left pixel. A homography ``H`` maps source to destination,
``x_dst ~ H @ x_src`` in homogeneous coordinates, and is normalised so that ``H[2, 2] = 1``
where that entry is not (numerically) zero, otherwise to unit Frobenius norm.

The estimator is the normalised direct linear transform (DLT) of Hartley & Zisserman,
*Multiple View Geometry*, 2nd ed., Algorithm 4.2, optionally followed by the maximum-likelihood
("gold standard") refinement of Algorithm 4.3, which minimises the geometric reprojection error
in both images over ``H`` and the corrected points.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.common.projective import (
    apply_homography,
    as_points,
    normalization_transform,
    normalize_homography,
    normalized_dlt,
    to_homogeneous,
)
from pipeline.errors import DegenerateGeometryError

#: Smallest number of correspondences that determines a homography (8 degrees of freedom).
MIN_POINTS = 4












def collinearity(pts: np.ndarray) -> float:
    """Ratio of the smaller to the larger principal spread of ``pts`` (0 = exactly collinear)."""
    centred = pts - pts.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    return float(sv[1] / sv[0]) if sv[0] > 0 else 0.0






def transfer_errors(H: np.ndarray, pts1: np.ndarray, pts2: np.ndarray) -> np.ndarray:
    """One-way transfer error ``||pi(H x1) - x2||`` per correspondence, in pixels of image 2."""
    return np.linalg.norm(apply_homography(H, pts1) - pts2, axis=1)


def residual_sigma(residuals_px: np.ndarray) -> float | None:
    """The noise of the points a homography was fitted to, per coordinate (px): from the
    transfer residuals of its ``n`` points, ``sqrt(sum r^2 / (2n - 8))``, the homography's 8
    parameters taken out of their ``2n`` coordinates. ``None`` for 4 points, which any
    homography fits exactly (nothing is left to measure the noise by)."""
    r = np.asarray(residuals_px, dtype=np.float64)
    dof = 2 * len(r) - 8
    return None if dof <= 0 else float(np.sqrt(np.sum(r**2) / dof))


def click_error_px(residuals_px: np.ndarray) -> float | None:
    """How far off a homography's clicked points are, as the RMS transfer error the true
    homography would leave on them: their fit's RMS, which the fit's 8 parameters make smaller,
    times sqrt(2n / (2n - 8)) for n points, which is sqrt(2) times the noise per coordinate
    (:func:`residual_sigma`; px of the second image). ``None`` for 4 points, which any
    homography fits exactly: nothing tells their error."""
    sigma = residual_sigma(residuals_px)
    return None if sigma is None else sigma * 2.0**0.5


def most_discordant(pts1: np.ndarray, pts2: np.ndarray) -> tuple[int, float, float] | None:
    """The correspondence without which the others agree best (a deletion diagnostic): for
    each of the ``n`` pairs, the RMS transfer error (px of image 2) the DLT homography of the
    other ``n - 1`` leaves on them; the index ``k`` of the smallest, that RMS, and pair ``k``'s
    own transfer error under the others' homography (how far they place it). A wrong pair
    among right ones is the one whose removal leaves them agreeing (predicting each left-out
    pair instead named the wrong one in 5 of 42 mislabelled tile corners of a 320 x 240 view:
    a wrong pair bends the others' homography most where it extrapolates). ``None`` for fewer
    than 6 pairs (any 4 fit exactly: nothing is left to compare) or where no fit of the others
    exists."""
    pts1, pts2 = np.asarray(pts1, np.float64), np.asarray(pts2, np.float64)
    n = len(pts1)
    if n < 6:
        return None
    spread, own = np.full(n, np.nan), np.full(n, np.nan)
    for k in range(n):
        keep = np.arange(n) != k
        est = estimate_homography(pts1[keep], pts2[keep])
        if est:
            spread[k] = float(np.sqrt(np.mean(transfer_errors(est.H, pts1[keep], pts2[keep]) ** 2)))
            own[k] = float(transfer_errors(est.H, pts1[k : k + 1], pts2[k : k + 1])[0])
    if not np.isfinite(spread).any():
        return None
    k = int(np.nanargmin(spread))
    return k, float(spread[k]), float(own[k])



@dataclass(frozen=True)
class HomographyEstimate:
    """Result of :func:`estimate_homography`; falsy when the estimate failed.

    Attributes
    ----------
    H : (3, 3) array or None
        ``x2 ~ H @ x1``, normalised; ``None`` when ``success`` is False.
    success : bool
    reason : str
        Why the estimate failed, or ``"ok"``.
    n_points : int
    residuals_px : (N,) array
        One-way transfer errors in image 2 (empty on failure).
    method : str
        ``"dlt"`` or ``"dlt+gold_standard"``.
    """

    H: np.ndarray | None
    success: bool
    reason: str
    n_points: int
    residuals_px: np.ndarray = field(default_factory=lambda: np.empty(0))
    method: str = "dlt"

    def __bool__(self) -> bool:
        return self.success


def _fail(reason: str, n: int) -> HomographyEstimate:
    return HomographyEstimate(H=None, success=False, reason=reason, n_points=n)


def estimate_homography(
    pts1,
    pts2,
    *,
    refine: bool = False,
    collinearity_tol: float = 1e-3,
    rank_tol: float = 1e-8,
) -> HomographyEstimate:
    """Estimate ``H`` with ``x2 ~ H @ x1`` from ``N >= 4`` correspondences.

    Parameters
    ----------
    pts1, pts2 : (N, 2) array_like
        Corresponding points in image 1 and image 2.
    refine : bool
        Follow the DLT with the maximum-likelihood refinement
        (:func:`refine_homography_gold_standard`).
    collinearity_tol : float
        Points whose :func:`collinearity` is below this in either image are refused.
    rank_tol : float
        The DLT system is refused as rank deficient when its second smallest singular value is
        below ``rank_tol`` times its largest (the solution would not be unique).

    Returns
    -------
    HomographyEstimate
        Falsy with a ``reason`` when the points do not determine a homography.

    Convention
    ----------
    ``x2 ~ H @ x1``; ``(x, y)`` = (column, row); ``H[2, 2] = 1``.

    Notes
    -----
    Normalised DLT (H&Z Algorithm 4.2): ``T1``, ``T2`` condition the points, ``A_n h_n = 0`` is
    solved by SVD, and ``H = T2^-1 H_n T1``.
    """
    p1 = as_points(pts1, "pts1")
    p2 = as_points(pts2, "pts2")
    if len(p1) != len(p2):
        raise ValueError(f"pts1 has {len(p1)} rows but pts2 has {len(p2)}; expected equal counts")
    n = len(p1)
    if n < MIN_POINTS:
        return _fail(f"{n} correspondences given; at least {MIN_POINTS} are needed", n)
    for name, p in (("pts1", p1), ("pts2", p2)):
        c = collinearity(p)
        if c < collinearity_tol:
            return _fail(f"{name} points are (nearly) collinear (spread ratio {c:.2e} < {collinearity_tol:g})", n)
    H, sv = normalized_dlt(p1, p2)
    if sv[7] < rank_tol * sv[0]:
        return _fail(
            "the correspondences do not determine a unique homography (rank-deficient DLT system; "
            "three or more points on one line?)",
            n,
        )
    if abs(np.linalg.det(H)) < 1e-12 * np.linalg.norm(H) ** 3:
        return _fail("the estimated homography is singular", n)
    H = normalize_homography(H)
    method = "dlt"
    if refine and n > MIN_POINTS:
        H = refine_homography_gold_standard(H, p1, p2)
        method = "dlt+gold_standard"
    res = transfer_errors(H, p1, p2)
    if not np.all(np.isfinite(res)):
        return _fail("the estimated homography sends a correspondence to infinity", n)
    return HomographyEstimate(H=H, success=True, reason="ok", n_points=n, residuals_px=res, method=method)


def compute_homography(pts1, pts2, *, refine: bool = False) -> np.ndarray:
    """The seed's ``computeHomography(pts1, pts2)``: ``H`` with ``pts2 ~ H @ pts1``.

    Same arguments as the seed's MATLAB prototype (``N x 2`` arrays, one point per row). Raises
    instead of returning a bad matrix; see :func:`estimate_homography` for the details and the
    result object.

    Raises
    ------
    DegenerateGeometryError
        When the points do not determine a homography; the message says why.
    """
    est = estimate_homography(pts1, pts2, refine=refine)
    if not est:
        raise DegenerateGeometryError(est.reason)
    return est.H


def _tangent_basis(h: np.ndarray) -> np.ndarray:
    """``(9, 8)`` orthonormal basis of the plane orthogonal to unit vector ``h``."""
    _, _, vt = np.linalg.svd(h.reshape(1, 9))
    return vt[1:].T


def gold_standard_problem(h0: np.ndarray, n1: np.ndarray, n2: np.ndarray, s1: float, s2: float):
    """The least-squares problem of :func:`refine_homography_gold_standard`, in normalised
    coordinates: ``(residuals, jacobian, unpack)`` of the parameters ``[a, x̂]``.

    ``h0`` is the unit-norm starting ``Hn`` (raveled); ``n1``, ``n2`` the ``(N, 2)`` normalised
    points; ``s1``, ``s2`` the normalisations' scales, which divide the residuals back into
    pixels. ``Hn = h0 + basis @ a`` with ``a`` in the 8-dimensional tangent space at ``h0``;
    ``x̂`` are the corrected first-image points. The residuals are ``(n1 - x̂) / s1`` and
    ``(n2 - pi(Hn x̂)) / s2``; the Jacobian is their exact derivative, a sparse matrix (a point
    touches only the 8 parameters of ``H`` and its own ``x̂``).
    """
    from scipy.sparse import csr_matrix

    basis = _tangent_basis(h0)
    n = len(n1)

    def unpack(params):
        h = h0 + basis @ params[:8]
        return h.reshape(3, 3), params[8:].reshape(n, 2)

    def residuals(params):
        Hn, xh = unpack(params)
        proj = to_homogeneous(xh) @ Hn.T
        proj = proj[:, :2] / proj[:, 2:3]
        return np.concatenate([((n1 - xh) / s1).ravel(), ((n2 - proj) / s2).ravel()])

    # the pattern: the first image's rows 2i, 2i+1 touch x̂_i alone; the second image's touch
    # the 8 parameters of H, then x̂_i
    own = 8 + 2 * np.repeat(np.arange(n), 2)  # x̂_i's first column, for each of point i's two rows
    rows = np.concatenate([np.arange(2 * n), np.repeat(2 * n + np.arange(2 * n), 10)])
    cols = np.concatenate([8 + np.arange(2 * n), np.column_stack([np.tile(np.arange(8), (2 * n, 1)), own, own + 1]).ravel()])

    def jacobian(params):
        Hn, xh = unpack(params)
        q = to_homogeneous(xh)
        uvw = q @ Hn.T
        w = uvw[:, 2:3]
        proj = uvw[:, :2] / w
        # d(u/w, v/w)/dh for h = Hn.ravel(): row k of Hn gives q/w to coordinate k, the last row
        # -proj_k q/w
        dproj_dh = np.zeros((n, 2, 9))
        dproj_dh[:, 0, 0:3] = q / w
        dproj_dh[:, 1, 3:6] = q / w
        dproj_dh[:, :, 6:9] = -proj[:, :, None] * q[:, None, :] / w[:, :, None]
        d_a = -(dproj_dh @ basis) / s2  # (n, 2, 8)
        # d(u/w, v/w)/d(x, y) = (Hn[k, :2] - proj_k Hn[2, :2]) / w
        d_x = -(Hn[None, :2, :2] - proj[:, :, None] * Hn[None, 2:3, :2]) / (w[:, :, None] * s2)  # (n, 2, 2)
        values = np.concatenate([np.full(2 * n, -1.0 / s1), np.concatenate([d_a, d_x], 2).ravel()])
        return csr_matrix((values, (rows, cols)), shape=(4 * n, 8 + 2 * n))

    return residuals, jacobian, unpack


def refine_homography_gold_standard(H0: np.ndarray, pts1: np.ndarray, pts2: np.ndarray) -> np.ndarray:
    """Maximum-likelihood ("gold standard") refinement of ``H`` (H&Z Algorithm 4.3).

    Minimises ``sum_i ||x1_i - x̂_i||² + ||x2_i - pi(H x̂_i)||²`` over ``H`` and the corrected
    points ``x̂_i``, the ML estimate under i.i.d. Gaussian noise in both images.

    Parameters
    ----------
    H0 : (3, 3) array
        Starting estimate (the normalised DLT).
    pts1, pts2 : (N, 2) arrays

    Returns
    -------
    (3, 3) array
        The refined, normalised ``H``.

    Notes
    -----
    Work in Hartley-normalised coordinates for conditioning; residuals are scaled back to pixels
    so that the cost is the geometric error in each image. ``H`` is updated on the 8-dimensional
    tangent space of the unit sphere at the current estimate (no gauge freedom), and the sparse
    Jacobian (:func:`gold_standard_problem`: exact, each point touching ``H`` and its own ``x̂``)
    is passed to SciPy's trust-region solver.
    """
    T1 = normalization_transform(pts1)
    T2 = normalization_transform(pts2)
    n1 = apply_homography(T1, pts1)
    n2 = apply_homography(T2, pts2)
    Hn0 = T2 @ H0 @ np.linalg.inv(T1)
    h0 = Hn0.ravel() / np.linalg.norm(Hn0)
    residuals, jacobian, unpack = gold_standard_problem(h0, n1, n2, T1[0, 0], T2[0, 0])

    from scipy.optimize import least_squares  # here: 0.4 s to import, and only a refinement needs it

    x0 = np.concatenate([np.zeros(8), n1.ravel()])
    # consistent data converge in a handful of iterations; the cap bounds the time spent on data
    # that no homography explains (the fit then keeps its best point so far)
    sol = least_squares(residuals, x0, jac=jacobian, method="trf", x_scale="jac", xtol=1e-12, ftol=1e-12, max_nfev=100)
    Hn, _ = unpack(sol.x)
    return normalize_homography(np.linalg.inv(T2) @ Hn @ T1)
