"""Automatic correspondences between two views of a plane: features, a robust fit, a refit.

One module for every pair the pipeline matches: the panorama (seed 000 §2.4) and the floor
pairs floor2 -> floor3 (§2.3) and floor6 -> floor7 (§3), where the objects standing on the floor
must end up outliers of the floor's homography.

- Features: SIFT (Lowe, "Distinctive image features from scale-invariant keypoints", IJCV
  60(2), 2004) matched by the ratio test (§7.1), or ASIFT: SIFT on a set of simulated affine
  views of each image (Morel & Yu, "ASIFT: a new framework for fully affine invariant image
  comparison", SIAM J. Imaging Sciences 2(2), 2009; OpenCV's ``cv2.AffineFeature``), which keeps
  matching under the large tilts between a floor seen from two positions.
- Robust fit: OpenCV's USAC MAGSAC++ (Barath et al., CVPR 2020) or RANSAC with a threshold in
  pixels of the destination image.
- Refit: the caller's fit on the inliers (the gold-standard, maximum-likelihood homography of
  :func:`pipeline.vision.geometry.estimate_homography`, or the mosaic's rotation model).

Points follow the project's convention: ``(N, 2)`` float64 ``(x, y)``, origin at the centre of
the top-left pixel (OpenCV's keypoint coordinates).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.errors import DegenerateGeometryError, PipelineError
from pipeline.vision.geometry import estimate_homography, transfer_errors

__all__ = ["DETECTORS", "ROBUST_METHODS", "MatchingError", "RobustFit", "feature_matches", "guided_matches", "keypoints", "match_plane",
           "photometric_refine", "refine_near", "refit_inliers", "robust_inliers"]  # fmt: skip

DETECTORS = ("sift", "asift")
#: the ratio test of guided matching, among the few keypoints within its radius (on the rendered
#: floor pairs 0.8 and 0.9 gave homographies within 0.1 px of each other)
GUIDED_RATIO = 0.9
ROBUST_METHODS = {"usac_magsac": cv2.USAC_MAGSAC, "ransac": cv2.RANSAC}


class MatchingError(PipelineError, ValueError):
    """Too few features, matches or inliers; the message names the counts and the setting."""


@dataclass(frozen=True)
class RobustFit:
    """The robust estimator's homography ``H0`` (``x_dst ~ H0 x_src``) and its inlier mask over
    the matches ``(src, dst)``."""

    H0: np.ndarray
    src: np.ndarray
    dst: np.ndarray
    inliers: np.ndarray

    @property
    def n_inliers(self) -> int:
        return int(self.inliers.sum())



def _required(section: str | None, key: str, n: int) -> str:
    """How a message names a required count: by its setting (``section.key``), or for a check
    whose counts are its own (``section`` ``None``) by the number alone."""
    return f"{section}.{key} = {n} are required" if section else f"at least {n} are required"

def _grey(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img


def _scaled(img: np.ndarray, max_pixels: int | None) -> tuple[np.ndarray, np.ndarray]:
    """``img`` shrunk (area averaging) to at most ``max_pixels``, and the factors ``(fx, fy)``
    applied (each axis its own: the sizes are rounded to whole pixels)."""
    h, w = img.shape[:2]
    if not max_pixels or h * w <= max_pixels:
        return img, np.ones(2)
    f = (max_pixels / (h * w)) ** 0.5
    size = (max(1, round(w * f)), max(1, round(h * f)))
    return cv2.resize(img, size, interpolation=cv2.INTER_AREA), np.array([size[0] / w, size[1] / h])


def keypoints(img: np.ndarray, *, detector: str, contrast_threshold: float, max_pixels: int | None) -> tuple[np.ndarray, np.ndarray | None]:
    """Keypoints of ``detector`` (``"sift"`` or ``"asift"``) and their descriptors:
    ``(pts, desc)``, the points ``(N, 2)`` in full-size pixels even where the image is
    searched shrunk to ``max_pixels`` (which bounds ASIFT's time and memory)."""
    if detector not in DETECTORS:
        raise ValueError(f"detector: expected one of {DETECTORS}, got {detector!r}")
    sift = cv2.SIFT_create(contrastThreshold=contrast_threshold)
    extractor = cv2.AffineFeature_create(sift) if detector == "asift" else sift
    small, f = _scaled(img, max_pixels)
    k, d = extractor.detectAndCompute(_grey(small), None)
    # pixel centres at integers at either size: x_full = (x_small + 0.5) / fx - 0.5, y likewise
    pts = (np.array([p.pt for p in k], dtype=np.float64).reshape(-1, 2) + 0.5) / f - 0.5
    return pts, d


def _ratio_matches(p1, d1, p2, d2, ratio: float, detector: str) -> tuple[np.ndarray, np.ndarray]:
    if d1 is None or d2 is None or len(p1) < 2 or len(p2) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(d1, d2, k=2)
    good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < ratio * p[1].distance]
    src = np.array([p1[m.queryIdx] for m in good], dtype=np.float64).reshape(-1, 2)
    dst = np.array([p2[m.trainIdx] for m in good], dtype=np.float64).reshape(-1, 2)
    return _once(src, dst) if detector == "asift" else (src, dst)


def _once(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ASIFT finds one point in several simulated views: keep each source point once (the
    first, so that the result is the same on every run)."""
    _, first = np.unique(np.round(src, 2), axis=0, return_index=True)
    keep = np.sort(first)
    return src[keep], dst[keep]


def feature_matches(
    img_src: np.ndarray,
    img_dst: np.ndarray,
    *,
    detector: str = "sift",
    ratio: float = 0.8,
    contrast_threshold: float = 0.04,
    max_pixels: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints of ``detector`` (``"sift"`` or ``"asift"``) matched by Lowe's ratio test:
    ``(pts_src, pts_dst)``, ``(N, 2)`` each, in the order of the source keypoints (so the result
    is the same on every run).

    ``contrast_threshold`` is SIFT's (0.04, Lowe's value for natural images; a plain floor's
    faint texture needs less). Images over ``max_pixels`` are matched shrunk to that size (the
    points are returned in full-size pixels), which bounds the time and memory ASIFT needs.
    """
    p1, d1 = keypoints(img_src, detector=detector, contrast_threshold=contrast_threshold, max_pixels=max_pixels)
    p2, d2 = keypoints(img_dst, detector=detector, contrast_threshold=contrast_threshold, max_pixels=max_pixels)
    return _ratio_matches(p1, d1, p2, d2, ratio, detector)


def guided_matches(p1, d1, p2, d2, H: np.ndarray, *, radius_px: float, ratio: float, detector: str) -> tuple[np.ndarray, np.ndarray]:
    """Matches searched near where ``H`` puts each source keypoint (Hartley & Zisserman §4.8,
    guided matching): among the destination keypoints within ``radius_px`` of ``H x``, the
    nearest descriptor, kept when it passes the ratio test against the next one there (or is
    alone). A floor of repeated tiles, whose global ratio test fails because every tile looks
    like its neighbour, matches here: only one copy of a tile lies within the radius."""
    from scipy.spatial import cKDTree

    if d1 is None or d2 is None or not len(p1) or not len(p2):
        return np.zeros((0, 2)), np.zeros((0, 2))
    near = cKDTree(p2).query_ball_point(cv2.perspectiveTransform(p1.reshape(-1, 1, 2), H).reshape(-1, 2), radius_px)
    src, dst = [], []
    for k, cand in enumerate(near):
        if not cand:
            continue
        dist = np.linalg.norm(d2[cand].astype(np.float64) - d1[k], axis=1)
        order = np.argsort(dist, kind="stable")
        if len(order) == 1 or dist[order[0]] < ratio * dist[order[1]]:
            src.append(p1[k])
            dst.append(p2[cand[order[0]]])
    src, dst = np.array(src, dtype=np.float64).reshape(-1, 2), np.array(dst, dtype=np.float64).reshape(-1, 2)
    return _once(src, dst) if detector == "asift" and len(src) else (src, dst)


def robust_inliers(
    src: np.ndarray,
    dst: np.ndarray,
    *,
    method: str,
    threshold_px: float,
    min_matches: int,
    min_inliers: int,
    section: str | None,
    what: str = "matches",
) -> RobustFit:
    """The homography inliers among the matches ``(src, dst)``.

    Raises
    ------
    MatchingError
        With fewer than ``min_matches`` matches or ``min_inliers`` inliers (the message names
        both counts and the ``section``'s keys).
    """
    if len(src) < min_matches:
        raise MatchingError(
            f"{len(src)} {what} passed the ratio test; {_required(section, 'min_matches', min_matches)} "
            "(the views share too little texture, or the ratio test is too strict)"
        )
    H0, mask = cv2.findHomography(src, dst, ROBUST_METHODS[method], threshold_px, maxIters=10000, confidence=0.9999)
    if H0 is None or mask is None:
        raise MatchingError(f"the robust estimator found no homography among {len(src)} {what}")
    inliers = mask.ravel().astype(bool)
    if inliers.sum() < min_inliers:
        raise MatchingError(
            f"{int(inliers.sum())} inliers of {len(src)} {what}; {_required(section, 'min_inliers', min_inliers)}"
        )
    return RobustFit(H0=H0 / H0[2, 2], src=src, dst=dst, inliers=inliers)


def refit_inliers(
    fit: RobustFit, *, threshold_px: float, refine: bool = True, rounds: int = 3
) -> tuple[np.ndarray, np.ndarray]:
    """``(H, inliers)``: the inliers refitted (gold standard with ``refine``), then the inliers
    chosen again among all matches by the refitted ``H`` (transfer error under
    ``threshold_px``) and refitted, until they settle or ``rounds`` are done. The robust
    estimator's minimal-sample ``H0`` is a few tenths of a pixel off; the refit on every inlier
    is not.

    Raises
    ------
    DegenerateGeometryError
        When the inliers do not determine a homography (collinear, too few).
    """
    inliers = fit.inliers.copy()
    for k in range(rounds):
        est = estimate_homography(fit.src[inliers], fit.dst[inliers], refine=refine)
        if not est:
            raise DegenerateGeometryError(f"inlier refit failed: {est.reason}")
        again = transfer_errors(est.H, fit.src, fit.dst) < threshold_px
        if k == rounds - 1 or again.sum() < 4 or np.array_equal(again, inliers):
            break
        inliers = again
    return est.H, inliers  # the inliers est.H was fitted to


def edge_map(img: np.ndarray) -> np.ndarray:
    """Gradient magnitude (Sobel, after a 1-px Gaussian): what :func:`edge_alignment` compares."""
    g = cv2.GaussianBlur(_grey(img).astype(np.float32), (0, 0), 1.0)
    return cv2.magnitude(cv2.Sobel(g, cv2.CV_32F, 1, 0), cv2.Sobel(g, cv2.CV_32F, 0, 1))


def edge_alignment(edges_src: np.ndarray, edges_dst: np.ndarray, H: np.ndarray) -> float:
    """How well ``H`` lays the destination's edges onto the source's: the zero-mean normalised
    cross-correlation of their :func:`edge_map` images over the part of the source the
    destination covers. A plane that fills most of the view (a floor) scores highest under its
    own homography; a homography of a smaller plane (an object's face) leaves the rest of the
    view's edges apart."""
    a = edges_src
    h, w = a.shape
    b = cv2.warpPerspective(edges_dst, H, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=-1.0)
    ok = b >= 0
    if ok.sum() < 100:
        return -1.0
    x, y = a[ok] - a[ok].mean(), b[ok] - b[ok].mean()
    return float(np.sum(x * y) / np.sqrt(max(np.sum(x * x) * np.sum(y * y), 1e-12)))


def match_plane(
    img_src: np.ndarray,
    img_dst: np.ndarray,
    *,
    detector: str,
    ratio: float,
    contrast_threshold: float,
    max_pixels: int | None,
    method: str,
    threshold_px: float,
    min_matches: int,
    min_inliers: int,
    section: str | None,
    planes: int = 1,
    guided_radius_px: float = 0.0,
) -> tuple[np.ndarray, RobustFit]:
    """The homography of a plane seen in two views, ``x_dst ~ H x_src``, from feature matches:
    a robust fit, then :func:`refit_inliers`. Matches on anything off the plane (an object
    standing on the floor) move by their parallax, more than ``threshold_px`` for all but its
    lowest few millimetres, and end up outliers. With ``planes`` > 1, up to that many planes
    are fitted in turn (each on the matches the earlier ones left), and the one whose
    homography aligns the views' edges best (:func:`edge_alignment`) is kept: where a textured
    object's face holds more matches than a plain floor, the floor still wins by covering most
    of the view. With ``guided_radius_px`` > 0 the keypoints are matched again near where the
    chosen homography puts them (:func:`guided_matches`) and refitted, kept where the views'
    edges line up at least as well. Returns ``(H, fit)`` with the final inliers.

    Raises
    ------
    MatchingError
        Too few matches or inliers (counts and ``section``'s settings named).
    """
    p1, d1 = keypoints(img_src, detector=detector, contrast_threshold=contrast_threshold, max_pixels=max_pixels)
    p2, d2 = keypoints(img_dst, detector=detector, contrast_threshold=contrast_threshold, max_pixels=max_pixels)
    src, dst = _ratio_matches(p1, d1, p2, d2, ratio, detector)
    fit = robust_inliers(
        src, dst, method=method, threshold_px=threshold_px, min_matches=min_matches, min_inliers=min_inliers,
        section=section, what=f"{detector.upper()} matches",
    )  # fmt: skip
    candidates = [fit]
    left = ~fit.inliers
    while len(candidates) < planes and left.sum() >= min_inliers:
        try:
            more = robust_inliers(src[left], dst[left], method=method, threshold_px=threshold_px, min_matches=min_inliers,
                                  min_inliers=min_inliers, section=section)  # fmt: skip
        except MatchingError:
            break
        inl = np.zeros(len(src), bool)
        inl[np.nonzero(left)[0][more.inliers]] = True
        candidates.append(RobustFit(H0=more.H0, src=src, dst=dst, inliers=inl))
        left &= ~inl
    edges = (edge_map(img_src), edge_map(img_dst)) if planes > 1 or guided_radius_px > 0 else None
    if len(candidates) > 1:
        fit = max(candidates, key=lambda f: edge_alignment(*edges, f.H0))
    H, inliers = refit_inliers(fit, threshold_px=threshold_px)
    if inliers.sum() < min_inliers:
        raise MatchingError(f"{int(inliers.sum())} inliers of {len(src)} matches after the refit; {_required(section, 'min_inliers', min_inliers)}")
    best = (H, RobustFit(H0=fit.H0, src=src, dst=dst, inliers=inliers))
    if guided_radius_px > 0:
        radii = (3.0 * guided_radius_px, 5.0 / 3.0 * guided_radius_px, guided_radius_px)
        best, _ = _guided_rounds((p1, d1, p2, d2), best, edge_alignment(*edges, H), edges, radii, detector=detector,
                                 method=method, threshold_px=threshold_px, min_inliers=min_inliers, section=section)  # fmt: skip
    return best


def _guided_round(features, H, radius_px, edges, *, detector, method, threshold_px, min_inliers, section):
    """One round of guided matching: the keypoints ``features = (p1, d1, p2, d2)`` matched
    within ``radius_px`` of where ``H`` puts them (:func:`guided_matches`), fitted robustly and
    the inliers refitted. ``((H, fit), score, (src, dst))`` with the views' edge alignment under
    the new homography (``-inf`` with fewer than ``min_inliers`` left after the refit) and the
    round's matches, or ``None`` where too few matched or no homography fits them."""
    p1, d1, p2, d2 = features
    g_src, g_dst = guided_matches(p1, d1, p2, d2, H, radius_px=radius_px, ratio=GUIDED_RATIO, detector=detector)
    if len(g_src) < min_inliers:
        return None
    try:
        g_fit = robust_inliers(g_src, g_dst, method=method, threshold_px=threshold_px, min_matches=min_inliers,
                               min_inliers=min_inliers, section=section)  # fmt: skip
        H_g, g_inl = refit_inliers(g_fit, threshold_px=threshold_px)
    except (MatchingError, DegenerateGeometryError):
        return None
    score = edge_alignment(*edges, H_g) if g_inl.sum() >= min_inliers else -np.inf
    return (H_g, RobustFit(H0=g_fit.H0, src=g_src, dst=g_dst, inliers=g_inl)), score, (g_src, g_dst)


def _guided_rounds(features, best, best_score, edges, radii, **settings):
    """Guided rounds (:func:`_guided_round`) at each of ``radii`` in turn (coarse to fine),
    each searching around the last kept round's homography, and kept where it lines the views'
    edges up at least as well (it starts from ``best``'s plane, so another plane cannot take
    over). ``best``: ``(H, fit)`` to start from, scoring ``best_score``. Returns the last kept
    ``((H, fit), score)``."""
    for radius in radii:
        done = _guided_round(features, best[0], radius, edges, **settings)
        if done is None or done[1] < best_score:
            break
        best, best_score = done[0], done[1]
    return best, best_score


#: a refined homography must lie within the inlier threshold of at least this many times the
#: guided matches that chance alone would put there: of matches spread over the widest search
#: radius around the rough homography, the share (threshold / radius)^2 (views that share no
#: features still give chance matches, and a fit among them)
SUPPORT_OVER_CHANCE = 4.0


def refine_near(
    img_src: np.ndarray,
    img_dst: np.ndarray,
    H: np.ndarray,
    *,
    detector: str,
    contrast_threshold: float,
    max_pixels: int | None,
    method: str,
    threshold_px: float,
    min_inliers: int,
    section: str | None,
    radius_px: float,
) -> tuple[np.ndarray, RobustFit] | None:
    """A rough homography of a plane (``x_dst ~ H x_src``, from a dozen hand-clicked points,
    say) refined by the views' own features: the keypoints of ``detector`` matched within
    ``radius_px`` (the error ``H`` may have) of where ``H`` puts them, then within 5/9 and 1/3
    of it around each round's homography, fitted robustly and refitted (:func:`_guided_round`).
    Features off the plane move by their parallax and end up outliers, as in
    :func:`match_plane`. Returns ``(H, fit)`` with the final inliers, or ``None`` where the
    features do not refine ``H``: no round lined the views' edges up better than ``H`` does
    (:func:`edge_alignment`), or the result is not supported by more of the widest round's
    matches than :data:`SUPPORT_OVER_CHANCE` times chance would give (too few features, or
    none that agree with ``H``'s plane)."""
    p1, d1 = keypoints(img_src, detector=detector, contrast_threshold=contrast_threshold, max_pixels=max_pixels)
    p2, d2 = keypoints(img_dst, detector=detector, contrast_threshold=contrast_threshold, max_pixels=max_pixels)
    features, edges = (p1, d1, p2, d2), (edge_map(img_src), edge_map(img_dst))
    settings = dict(detector=detector, method=method, threshold_px=threshold_px, min_inliers=min_inliers, section=section)
    start = edge_alignment(*edges, H)
    first = _guided_round(features, H, radius_px, edges, **settings)
    if first is None or first[1] <= start:
        return None
    (H_new, fit), _ = _guided_rounds(features, first[0], first[1], edges, (5.0 / 9.0 * radius_px, radius_px / 3.0), **settings)
    w_src, w_dst = first[2]
    support = int(np.count_nonzero(transfer_errors(H_new, w_src, w_dst) < threshold_px))
    chance = len(w_src) * min(1.0, (threshold_px / radius_px) ** 2)
    if support < max(min_inliers, SUPPORT_OVER_CHANCE * chance):
        return None
    return H_new, fit


def photometric_refine(
    img_src: np.ndarray, img_dst: np.ndarray, H: np.ndarray, fit: RobustFit, *, threshold_px: float
) -> tuple[np.ndarray, bool]:
    """``H`` refined by direct alignment of the two images (OpenCV's ECC, Evangelidis & Psarakis,
    "Parametric image alignment using enhanced correlation coefficient maximization", IEEE
    PAMI 30(10), 2008, with OpenCV's default smoothing), which uses every pixel's gradient
    rather than the keypoints; kept only where it converges and the feature inliers still fit
    it within ``threshold_px`` (RMS), so that views with much off the plane, whose pixels pull
    the alignment away, keep the feature fit. Returns ``(H, refined)``.

    Measured (``benchmarks/matching_accuracy.py``): better where the keypoints crowd into part
    of the view (the rendered floor2 -> floor3), worse on a textured real plane (graffiti), so
    it is a setting, off by default.
    """
    g_src = _grey(img_src).astype(np.float32)
    g_dst = _grey(img_dst).astype(np.float32)
    W = np.linalg.inv(H)  # ECC warps the destination's pixels into the source
    W = (W / W[2, 2]).astype(np.float32)
    try:
        _, W = cv2.findTransformECC(
            g_dst, g_src, W, cv2.MOTION_HOMOGRAPHY, (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-6), None, 5
        )
    except cv2.error:  # did not converge
        return H, False
    H_ecc = np.linalg.inv(W.astype(np.float64))
    H_ecc /= H_ecc[2, 2]
    src, dst = fit.src[fit.inliers], fit.dst[fit.inliers]
    if not np.all(np.isfinite(H_ecc)) or float(np.sqrt(np.mean(transfer_errors(H_ecc, src, dst) ** 2))) > threshold_px:
        return H, False
    return H_ecc, True
