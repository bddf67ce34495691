"""The homography a plane induces between two views (seed 000 §2.1), built from the cameras
and the plane, and the parallax of points off the plane (§2.1.1).

Two cameras ``P1 = K1 [R1 | t1]`` and ``P2 = K2 [R2 | t2]`` see a plane. In camera 1's frame
the second camera is ``X_c2 = R X_c1 + t`` with ``R = R2 R1^T``, ``t = t2 - R t1``, and the
plane is ``n^T X_c1 = d``. For a point of the plane ``n^T X_c1 / d = 1``, so

    X_c2 = R X_c1 + t (n^T X_c1 / d) = (R + t n^T / d) X_c1,

and with ``x1 ~ K1 X_c1``, ``x2 ~ K2 X_c2``:

    x2 ~ K2 (R + t n^T / d) K1^-1 x1.

Hartley & Zisserman (*Multiple View Geometry*, 2nd ed., Result 13.1) write the plane as
``n^T X + d' = 0``, i.e. ``d' = -d``, which gives their ``K2 (R - t n^T / d') K1^-1``: the
same matrix. The sign of ``t`` comes from the pose convention (``t`` is camera 2's image of
camera 1's origin, ``t = -R C2`` with ``C2`` camera 2's centre in camera 1's frame), the sign
of ``d`` from how the plane is written; :func:`plane_homography` uses ``n^T X = d`` with
``d > 0`` (``n`` points from camera 1's centre towards the plane).

The matrix is singular exactly when the plane passes through camera 2's centre:
``det(R + t n^T / d) = 1 + n^T R^T t / d = (d - n^T C2) / d`` (the matrix determinant lemma),
and undefined when it passes through camera 1's centre (``d = 0``). In either case that
camera sees the plane edge-on: its image of the plane is a line.

Convention
----------
OpenCV's cameras, ``X_cam = R @ X_world + t``, ``x ~ K @ X_cam``; ``H`` maps view 1 to view 2,
``x2 ~ H @ x1``, normalised to ``H[2, 2] = 1``; points ``(N, 2)`` ``(x, y)`` rows, origin at
the centre of the top-left pixel; lengths in metres, parallax in pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.common.camera import PinholeCamera, project_points
from pipeline.common.projective import (
    apply_homography,
    normalize_homography,
    rms,
    to_homogeneous,
)
from pipeline.errors import DegenerateGeometryError
from pipeline.vision.geometry import residual_sigma

#: the floor of the world, ``z = 0``, as ``n_world^T X = d_world``
FLOOR_NORMAL_WORLD = np.array([0.0, 0.0, 1.0])


def _check(name: str, a, shape) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    return arr


def relative_pose(R1, t1, R2, t2) -> tuple[np.ndarray, np.ndarray]:
    """Camera 2 from camera 1: ``X_c2 = R @ X_c1 + t`` for two camera-from-world poses.

    Returns
    -------
    R : (3, 3) array
        ``R2 @ R1.T``.
    t : (3,) array
        ``t2 - R @ t1`` (metres): camera 1's centre seen from camera 2, ``t = -R @ C2`` with
        ``C2`` camera 2's centre in camera 1's frame.
    """
    R1, R2 = _check("R1", R1, (3, 3)), _check("R2", R2, (3, 3))
    t1, t2 = _check("t1", np.ravel(t1), (3,)), _check("t2", np.ravel(t2), (3,))
    R = R2 @ R1.T
    return R, t2 - R @ t1


def plane_in_camera(R1, t1, n_world=FLOOR_NORMAL_WORLD, d_world: float = 0.0) -> tuple[np.ndarray, float]:
    """The world plane ``n_world^T X = d_world`` in camera 1's frame, as ``n^T X_c1 = d`` with
    unit ``n`` and ``d >= 0`` (``n`` points from the camera's centre towards the plane).

    Notes
    -----
    ``X = R1^T (X_c1 - t1)`` gives ``(R1 n_world)^T X_c1 = d_world + (R1 n_world)^T t1``; the
    sign of the pair ``(n, d)`` is then chosen so that ``d >= 0``. ``d`` is the distance from
    camera 1's centre to the plane (for the floor: the camera's height).
    """
    R1, t1 = _check("R1", R1, (3, 3)), _check("t1", np.ravel(t1), (3,))
    nw = _check("n_world", n_world, (3,))
    norm = np.linalg.norm(nw)
    if norm == 0:
        raise ValueError("n_world: the plane's normal must be non-zero")
    n = R1 @ (nw / norm)
    d = float(d_world / norm + n @ t1)
    return (n, d) if d >= 0 else (-n, -d)


def plane_homography(K1, K2, R, t, n, d: float, *, rel_tol: float = 1e-9) -> np.ndarray:
    """``H = K2 (R + t n^T / d) K1^-1``: the homography ``x2 ~ H @ x1`` the plane ``n^T X_c1 = d``
    induces between camera 1 and camera 2 (``X_c2 = R X_c1 + t``).

    Parameters
    ----------
    K1, K2 : (3, 3) arrays
    R : (3, 3) array
    t : (3,) array, metres
    n : (3,) array
        The plane's unit normal in camera 1's frame.
    d : float
        ``n^T X_c1`` for the plane's points (metres).
    rel_tol : float
        ``|d|`` at or below ``rel_tol * max(1, |t|)`` counts as a plane through camera 1's centre.

    Raises
    ------
    DegenerateGeometryError
        The plane passes through camera 1's centre (``d = 0``): camera 1 sees it as a line and
        no homography maps its image of the plane.

    Notes
    -----
    Hartley & Zisserman §13.1, Result 13.1 (with their plane ``n^T X + d' = 0``, ``d' = -d``).
    """
    K1, K2, R = _check("K1", K1, (3, 3)), _check("K2", K2, (3, 3)), _check("R", R, (3, 3))
    t, n = _check("t", np.ravel(t), (3,)), _check("n", np.ravel(n), (3,))
    if abs(d) <= rel_tol * max(1.0, float(np.linalg.norm(t))):
        raise DegenerateGeometryError(
            f"the plane passes through camera 1's centre (d = {d:.3g} m): its image in camera 1 is a line"
        )
    return normalize_homography(K2 @ (R + np.outer(t, n) / d) @ np.linalg.inv(K1))


def homography_determinant_factor(R, t, n, d: float) -> float:
    """``det(R + t n^T / d) = 1 + n^T R^T t / d = (d - n^T C2) / d``; zero exactly when the plane
    passes through camera 2's centre ``C2 = -R^T t`` (matrix determinant lemma)."""
    R, t, n = _check("R", R, (3, 3)), _check("t", np.ravel(t), (3,)), _check("n", np.ravel(n), (3,))
    return float(1.0 + n @ (R.T @ t) / d)


def floor_homography(cam1: PinholeCamera, cam2: PinholeCamera) -> np.ndarray:
    """The floor's (``z = 0``) homography ``x2 ~ H @ x1`` from the two cameras alone, by
    :func:`relative_pose`, :func:`plane_in_camera` and :func:`plane_homography` (ideal lenses)."""
    R, t = relative_pose(cam1.R, cam1.t, cam2.R, cam2.t)
    n, d = plane_in_camera(cam1.R, cam1.t)
    return plane_homography(cam1.K, cam2.K, R, t, n, d)


def matrix_difference(H: np.ndarray, H_ref: np.ndarray) -> float:
    """Largest absolute entry of ``H - H_ref``, both normalised to ``H[2, 2] = 1``."""
    return float(np.max(np.abs(normalize_homography(H) - normalize_homography(H_ref))))


def transfer_rms(H: np.ndarray, H_ref: np.ndarray, pts: np.ndarray) -> float:
    """RMS distance (pixels of view 2) between ``pts`` mapped by ``H`` and by ``H_ref``."""
    return rms(np.linalg.norm(apply_homography(H, pts) - apply_homography(H_ref, pts), axis=1))


# ------------------------------------------------------------------- the fit's own error bar


def transfer_jacobian(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``d pi(H x) / d vec(H)`` for each point: ``(N, 2, 9)``, ``vec`` in row-major order.

    With ``w = H x``, ``u = w0 / w2``, ``v = w1 / w2``: ``du/dh_row0 = x / w2``,
    ``du/dh_row2 = -u x / w2``, ``dv/dh_row1 = x / w2``, ``dv/dh_row2 = -v x / w2``.
    """
    xh = to_homogeneous(np.asarray(pts, dtype=np.float64).reshape(-1, 2))
    w = xh @ np.asarray(H, dtype=np.float64).T
    u, v = w[:, 0] / w[:, 2], w[:, 1] / w[:, 2]
    J = np.zeros((len(xh), 2, 9))
    J[:, 0, 0:3] = xh / w[:, 2:3]
    J[:, 0, 6:9] = -u[:, None] * xh / w[:, 2:3]
    J[:, 1, 3:6] = xh / w[:, 2:3]
    J[:, 1, 6:9] = -v[:, None] * xh / w[:, 2:3]
    return J


@dataclass(frozen=True)
class TransferErrorBar:
    """The error a fitted ``H`` should have, predicted from its own residuals.

    Attributes
    ----------
    sigma_px : float
        Noise estimated from the residuals, ``sqrt(sum r^2 / (2 N - 8))``.
    predicted_rms_px : float
        Predicted RMS transfer error of ``H`` against the true homography over the query points
        (first-order propagation of ``sigma_px``).
    predicted_px : (M,) array
        Its value at each query point.
    """

    sigma_px: float
    predicted_rms_px: float
    predicted_px: np.ndarray


def transfer_error_bar(H: np.ndarray, pts1: np.ndarray, pts2: np.ndarray, query: np.ndarray) -> TransferErrorBar:
    """Predicted transfer error of ``H`` (fitted to ``pts1 -> pts2``) at ``query`` points.

    Notes
    -----
    First-order covariance of the estimate (Hartley & Zisserman §5.2.1-5.2.3): with ``J`` the
    stacked transfer Jacobian at the fitted points (:func:`transfer_jacobian`) and ``sigma``
    the residual noise (8 degrees of freedom removed), ``Sigma_h = sigma^2 (J^T J)^+`` (the
    pseudo-inverse drops the scale of ``h``), and at a query point with Jacobian ``G`` the
    expected squared transfer error is ``trace(G Sigma_h G^T)``.

    Raises
    ------
    DegenerateGeometryError
        With fewer than five points (no residual degree of freedom to measure the noise).
    """
    pts1, pts2 = np.asarray(pts1, float).reshape(-1, 2), np.asarray(pts2, float).reshape(-1, 2)
    n = len(pts1)
    if n != len(pts2):
        raise ValueError(f"pts1 and pts2 must have the same length, got {n} and {len(pts2)}")
    if n < 5:
        raise DegenerateGeometryError(f"{n} points leave no residual to measure the noise by; at least 5 are needed")
    Hn = normalize_homography(H)
    r = apply_homography(Hn, pts1) - pts2
    sigma = residual_sigma(np.linalg.norm(r, axis=1))
    J = transfer_jacobian(Hn, pts1).reshape(-1, 9)
    cov = sigma**2 * np.linalg.pinv(J.T @ J)
    G = transfer_jacobian(Hn, query)
    per = np.sqrt(np.maximum(np.einsum("nij,jk,nik->n", G, cov, G), 0.0))
    return TransferErrorBar(sigma, rms(per), per)


# ---------------------------------------------------------------- parallax of points off the plane


def solid_surface(kind: str, footprint, height_m: float, step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample points ``(N, 3)`` and outward unit normals ``(N, 3)`` on the sides and top of a
    solid standing on the floor: a ``box`` with footprint ``(x0, x1, y0, y1)`` or a
    ``cylinder`` ``(cx, cy, r)``, world metres, sampled every ``step_m``."""
    if step_m <= 0:
        raise ValueError(f"step_m must be positive, got {step_m}")
    zs = np.arange(step_m / 2, height_m, step_m)
    pts, nrm = [], []
    if kind == "box":
        x0, x1, y0, y1 = footprint
        xs, ys = np.arange(x0 + step_m / 2, x1, step_m), np.arange(y0 + step_m / 2, y1, step_m)
        for fixed, axis, sign in ((x0, 0, -1), (x1, 0, 1), (y0, 1, -1), (y1, 1, 1)):
            along = ys if axis == 0 else xs
            a, z = np.meshgrid(along, zs)
            p = np.zeros((a.size, 3))
            p[:, axis], p[:, 1 - axis], p[:, 2] = fixed, a.ravel(), z.ravel()
            pts.append(p)
            nrm.append(np.tile(np.eye(3)[axis] * sign, (a.size, 1)))
        gx, gy = np.meshgrid(xs, ys)
        pts.append(np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, height_m)]))
        nrm.append(np.tile([0.0, 0.0, 1.0], (gx.size, 1)))
    elif kind == "cylinder":
        cx, cy, r = footprint
        ang = np.linspace(0, 2 * np.pi, max(8, int(np.ceil(2 * np.pi * r / step_m))), endpoint=False)
        a, z = np.meshgrid(ang, zs)
        ca, sa = np.cos(a.ravel()), np.sin(a.ravel())
        pts.append(np.column_stack([cx + r * ca, cy + r * sa, z.ravel()]))
        nrm.append(np.column_stack([ca, sa, np.zeros_like(ca)]))
        g = np.arange(-r + step_m / 2, r, step_m)
        gx, gy = np.meshgrid(g, g)
        inside = gx**2 + gy**2 <= r**2
        pts.append(np.column_stack([cx + gx[inside], cy + gy[inside], np.full(inside.sum(), height_m)]))
        nrm.append(np.tile([0.0, 0.0, 1.0], (int(inside.sum()), 1)))
    else:
        raise ValueError(f"kind: expected 'box' or 'cylinder', got {kind!r}")
    return np.vstack(pts), np.vstack(nrm)


def facing(points: np.ndarray, normals: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Which surface samples face a camera at ``centre`` (world): ``n . (C - X) > 0``. For a
    convex solid these are the samples the camera sees, unless another object is in front."""
    return np.einsum("ij,ij->i", normals, np.asarray(centre, float)[None, :] - points) > 0


def ideal_pixels(camera: PinholeCamera, X: np.ndarray) -> np.ndarray:
    """``x ~ K (R X + t)`` for world points ``(N, 3)``, without the lens distortion (the model
    under which the plane homography is exact)."""
    Xc = np.asarray(X, float).reshape(-1, 3) @ camera.R.T + camera.t
    x = Xc @ camera.K.T
    return x[:, :2] / x[:, 2:3]


def residual_parallax(cam1: PinholeCamera, cam2: PinholeCamera, X: np.ndarray, H_2_from_1: np.ndarray) -> np.ndarray:
    """Per world point ``(N, 3)``, how far (pixels of view 1) the floor homography misplaces it:
    ``|x1 - H^-1 x2|``, where ``x1``, ``x2`` are its ideal images. This is the displacement of
    its image in view 2 warped into view 1 (the difference image's "ghost"); zero on the plane."""
    x1, x2 = ideal_pixels(cam1, X), ideal_pixels(cam2, X)
    return np.linalg.norm(x1 - apply_homography(np.linalg.inv(H_2_from_1), x2), axis=1)


# ------------------------------------------------------------------------ the check on a scene


def grid(width: int, height: int, step: int) -> np.ndarray:
    """Pixel centres every ``step`` pixels over a ``width`` x ``height`` image, ``(N, 2)``."""
    gx, gy = np.meshgrid(np.arange(0, width, step, dtype=float), np.arange(0, height, step, dtype=float))
    return np.column_stack([gx.ravel(), gy.ravel()])


def check_plane_homographies(views: dict, homographies: dict, step: int, exact_tol_px: float) -> dict:
    """Every ``<b>_from_<a>`` floor homography of a rendered scene's truth against the one
    built here from the two true cameras (:func:`floor_homography`).

    Parameters
    ----------
    views : dict
        View name -> camera dictionary (``K``, ``R``, ``t``, ``width``, ``height``).
    homographies : dict
        ``"<b>_from_<a>"`` -> 3 x 3 list; other keys (a note, ``*_from_world``) are skipped.
    step : int
        Grid spacing (px) of view ``a`` for the transfer comparison.
    exact_tol_px : float
        Largest transfer difference that counts as equal to machine precision.

    Returns
    -------
    dict
        ``{"views": {name: {...}}}`` with, per pair, the built ``H``, the largest entry
        difference, the RMS transfer difference (px), whether it is within ``exact_tol_px``,
        camera 1's height above the plane ``d``, the determinant factor ``1 + n^T R^T t / d``
        and the transfer difference of the formula with the opposite sign.
    """
    out = {}
    for name, H_true in homographies.items():
        b, sep, a = name.partition("_from_")
        if not sep or a not in views or b not in views:
            continue
        cam_a, cam_b = PinholeCamera.from_dict(views[a]), PinholeCamera.from_dict(views[b])
        R, t = relative_pose(cam_a.R, cam_a.t, cam_b.R, cam_b.t)
        n, d = plane_in_camera(cam_a.R, cam_a.t)
        H = plane_homography(cam_a.K, cam_b.K, R, t, n, d)
        other = normalize_homography(cam_b.K @ (R - np.outer(t, n) / d) @ np.linalg.inv(cam_a.K))
        pts = grid(cam_a.width, cam_a.height, step)
        H_true = np.asarray(H_true, float)
        err = transfer_rms(H, H_true, pts)
        out[name] = {
            "H_built": H,
            "H_true": H_true,
            "max_entry_difference": matrix_difference(H, H_true),
            "transfer_rms_px": err,
            "exact": bool(err <= exact_tol_px),
            "camera1_height_m": d,
            "det_factor": homography_determinant_factor(R, t, n, d),
            "opposite_sign_transfer_rms_px": transfer_rms(other, H_true, pts),
        }
    return {"views": out}


def check_fitted_homography(
    H_fit,
    built: dict,
    view_a: dict,
    step: int,
    *,
    pts: tuple[np.ndarray, np.ndarray] | None = None,
    factor: float = 3.0,
    residual_rms_px: float | None = None,
    n_points: int | None = None,
    source: str = "",
) -> dict:
    """A fitted homography against the one built from the true cameras (an entry of
    :func:`check_plane_homographies`), over a grid of view ``a``.

    With the fitted points ``pts = (pts1, pts2)`` the fit's own error bar is predicted
    (:func:`transfer_error_bar`) and ``agrees`` says whether the actual transfer error is within
    ``factor`` times it; without them ``agrees`` is ``None`` and only the given residual shows.
    """
    q = grid(int(view_a["width"]), int(view_a["height"]), step)
    H_fit = normalize_homography(np.asarray(H_fit, float))
    actual = transfer_rms(H_fit, built["H_built"], q)
    out = {"source": source, "H": H_fit, "transfer_rms_px": actual, "agrees": None}
    if pts is not None:
        p1, p2 = (np.asarray(p, float).reshape(-1, 2) for p in pts)
        bar = transfer_error_bar(H_fit, p1, p2, q)
        out.update(
            n_points=len(p1),
            residual_rms_px=rms(np.linalg.norm(apply_homography(H_fit, p1) - p2, axis=1)),
            noise_px=bar.sigma_px,
            predicted_transfer_rms_px=bar.predicted_rms_px,
            agrees=bool(actual <= factor * bar.predicted_rms_px),
        )
    else:
        out.update(n_points=n_points, residual_rms_px=residual_rms_px, predicted_transfer_rms_px=None)
    return out


def solid_parallax(
    cam1: PinholeCamera,
    cam2: PinholeCamera,
    H_2_from_1: np.ndarray,
    kind: str,
    footprint,
    height_m: float,
    step_m: float,
    seen: np.ndarray | None = None,
) -> dict:
    """The residual parallax (:func:`residual_parallax`) of a solid's surface as view 1 sees it.

    The surface samples (:func:`solid_surface`) that face camera 1 are projected into view 1
    with its lens (``pixels``, where they appear in the image); with ``seen`` (view 1's boolean
    mask of the object) only those landing on it are kept, which drops the parts other objects
    hide. Returns ``pixels`` ``(N, 2)``, ``parallax_px`` ``(N,)`` and ``height_m`` ``(N,)``.
    """
    X, N = solid_surface(kind, footprint, height_m, step_m)
    X = X[facing(X, N, cam1.center)]
    px = project_points(cam1, X)
    keep = np.all(np.isfinite(px), axis=1)
    if seen is not None:
        safe = np.where(np.isfinite(px), px, -1.0)
        r, c = np.rint(safe[:, 1]).astype(int), np.rint(safe[:, 0]).astype(int)
        inside = keep & (r >= 0) & (r < seen.shape[0]) & (c >= 0) & (c < seen.shape[1])
        keep = inside.copy()
        keep[inside] = seen[r[inside], c[inside]]
    X, px = X[keep], px[keep]
    return {"pixels": px, "parallax_px": residual_parallax(cam1, cam2, X, H_2_from_1), "height_m": X[:, 2]}
