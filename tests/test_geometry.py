"""Homography estimation: exact fits, noisy fits against OpenCV, the ML refinement, degeneracy,
and real photographs with a published ground truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.common.projective import (
    apply_homography,
    build_dlt_system,
    normalization_transform,
    normalize_homography,
)
from pipeline.errors import DegenerateGeometryError
from pipeline.vision.geometry import (
    compute_homography,
    estimate_homography,
    transfer_errors,
)
from tests.conftest import shared_data


def random_homography(rng) -> np.ndarray:
    """A well-conditioned projective map of a 640 x 480 frame onto itself, roughly."""
    src = np.array([[0, 0], [639, 0], [639, 479], [0, 479]], float)
    dst = src + rng.uniform(-60, 60, size=(4, 2))
    return cv2.getPerspectiveTransform(src.astype(np.float32), dst.astype(np.float32))


def test_exact_fit_on_four_points_recovers_h(rng):
    H = normalize_homography(random_homography(rng))
    pts1 = np.array([[10, 20], [600, 30], [620, 460], [15, 450]], float)
    pts2 = apply_homography(H, pts1)
    H_est = compute_homography(pts1, pts2)
    np.testing.assert_allclose(H_est, H, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(transfer_errors(H_est, pts1, pts2), 0, atol=1e-8)


def test_four_point_fit_matches_opencv_get_perspective_transform(rng):
    pts1 = rng.uniform(0, 640, size=(4, 2))
    pts2 = pts1 + rng.uniform(-40, 40, size=(4, 2))
    H_cv = cv2.getPerspectiveTransform(pts1.astype(np.float32), pts2.astype(np.float32))
    np.testing.assert_allclose(compute_homography(pts1, pts2), normalize_homography(H_cv), rtol=1e-4, atol=1e-6)


def test_dlt_rows_vanish_for_the_true_h(rng):
    H = random_homography(rng)
    pts1 = rng.uniform(0, 640, size=(10, 2))
    A = build_dlt_system(pts1, apply_homography(H, pts1))
    np.testing.assert_allclose(A @ (H.ravel() / np.linalg.norm(H)), 0, atol=1e-9 * np.abs(A).max())


def test_normalization_moves_centroid_and_scales_mean_distance(rng):
    pts = rng.uniform(100, 900, size=(30, 2))
    n = apply_homography(normalization_transform(pts), pts)
    np.testing.assert_allclose(n.mean(axis=0), 0, atol=1e-12)
    assert np.mean(np.linalg.norm(n, axis=1)) == pytest.approx(np.sqrt(2))


@pytest.mark.parametrize("refine", [False, True])
def test_overdetermined_noisy_fit_agrees_with_opencv(rng, refine):
    H = random_homography(rng)
    pts1 = rng.uniform(0, 640, size=(40, 2))
    pts2 = apply_homography(H, pts1) + rng.normal(0, 0.5, size=(40, 2))
    est = estimate_homography(pts1, pts2, refine=refine)
    H_cv, _ = cv2.findHomography(pts1, pts2, 0)
    grid = rng.uniform(0, 640, size=(200, 2))
    gap = np.linalg.norm(apply_homography(est.H, grid) - apply_homography(H_cv, grid), axis=1)
    # both are least-squares estimates from the same points: they agree far below the noise
    assert np.sqrt(np.mean(gap**2)) < 0.25


def test_gold_standard_does_not_increase_the_geometric_cost(rng):
    """The ML refinement minimises reprojection error in both images, so its cost, with the
    optimal corrected points, is at most the DLT's (evaluated with the same correction)."""
    H = random_homography(rng)
    pts1 = rng.uniform(0, 640, size=(25, 2)) + 0
    clean2 = apply_homography(H, pts1)
    noisy1 = pts1 + rng.normal(0, 1.0, size=pts1.shape)
    noisy2 = clean2 + rng.normal(0, 1.0, size=pts1.shape)

    def sampson_cost(Hm):
        # first-order geometric error (H&Z eq. 4.12), independent of our implementation
        err = 0.0
        for (x, y), (u, v) in zip(noisy1, noisy2):
            X = np.array([x, y, 1.0])
            hx = Hm @ X
            e = np.array([u * hx[2] - hx[0], v * hx[2] - hx[1]])
            J = np.array(
                [
                    [u * Hm[2, 0] - Hm[0, 0], u * Hm[2, 1] - Hm[0, 1], hx[2], 0.0],
                    [v * Hm[2, 0] - Hm[1, 0], v * Hm[2, 1] - Hm[1, 1], 0.0, hx[2]],
                ]
            )
            err += e @ np.linalg.solve(J @ J.T, e)
        return err

    dlt = estimate_homography(noisy1, noisy2, refine=False).H
    ml = estimate_homography(noisy1, noisy2, refine=True).H
    assert sampson_cost(ml) <= sampson_cost(dlt) * (1 + 1e-6)


def test_round_trip_through_inverse(rng):
    H = compute_homography(rng.uniform(0, 500, (8, 2)), rng.uniform(0, 500, (8, 2)) + 3)
    pts = rng.uniform(0, 500, (50, 2))
    np.testing.assert_allclose(apply_homography(np.linalg.inv(H), apply_homography(H, pts)), pts, atol=1e-6)


@pytest.mark.parametrize(
    "pts1, reason",
    [
        (np.array([[0, 0], [1, 0], [0, 1]], float), "at least 4"),
        (np.array([[0, 0], [10, 0], [20, 0], [30, 0], [40, 0]], float), "collinear"),
        (np.array([[0, 0], [10, 0], [20, 0], [5, 9]], float), "rank-deficient"),
    ],
    ids=["three points", "collinear", "three of four collinear"],
)
def test_degenerate_input_gives_a_falsy_result_with_reason(pts1, reason):
    pts2 = pts1 * 2.0 + 5.0
    est = estimate_homography(pts1, pts2)
    assert not est
    assert est.H is None
    assert reason in est.reason
    with pytest.raises(DegenerateGeometryError, match=reason):
        compute_homography(pts1, pts2)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_points_are_refused(bad):
    pts = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], float)
    pts2 = pts.copy()
    pts2[2, 1] = bad
    with pytest.raises(ValueError, match="pts2: row 2"):
        estimate_homography(pts, pts2)


def test_shape_errors_name_the_argument():
    with pytest.raises(ValueError, match=r"pts1: expected an \(N, 2\) array"):
        estimate_homography(np.zeros((4, 3)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="equal counts"):
        estimate_homography(np.zeros((5, 2)), np.zeros((4, 2)))


def _graf_matches():
    folder = shared_data("oxford_affine")
    img1 = cv2.imread(str(folder / "graf1.png"), cv2.IMREAD_GRAYSCALE)
    img2 = cv2.imread(str(folder / "graf2.png"), cv2.IMREAD_GRAYSCALE)
    H_full = np.loadtxt(folder / "H1to2p_fullres.txt")
    S = np.diag([0.5, 0.5, 1.0])
    H_true = S @ H_full @ np.linalg.inv(S)
    sift = cv2.SIFT_create()
    k1, d1 = sift.detectAndCompute(img1, None)
    k2, d2 = sift.detectAndCompute(img2, None)
    matches = cv2.BFMatcher().knnMatch(d1, d2, k=2)
    good = [m for m, n in matches if m.distance < 0.8 * n.distance]
    p1 = np.array([k1[m.queryIdx].pt for m in good])
    p2 = np.array([k2[m.trainIdx].pt for m in good])
    return img1.shape, p1, p2, H_true


def test_real_photographs_graf_against_published_homography():
    """On OpenCV's RANSAC inliers of real SIFT matches, our refined fit is at least as close to
    the published ground truth as OpenCV's own RANSAC estimate (both scored by corner error)."""
    shape, p1, p2, H_true = _graf_matches()
    H_cv, mask = cv2.findHomography(p1, p2, cv2.RANSAC, 3.0)
    inl = mask.ravel().astype(bool)
    est = estimate_homography(p1[inl], p2[inl], refine=True)
    assert est
    h, w = shape
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float)
    ours = np.mean(np.linalg.norm(apply_homography(est.H, corners) - apply_homography(H_true, corners), axis=1))
    theirs = np.mean(np.linalg.norm(apply_homography(H_cv, corners) - apply_homography(H_true, corners), axis=1))
    assert ours <= theirs * 1.05
    # shared/data README: OpenCV SIFT + RANSAC reaches about 0.49 px here
    assert ours < 0.5


@pytest.mark.parametrize("n", [4, 5, 60])
def test_the_dlt_null_vector_is_that_of_the_full_svd(rng, n):
    """The DLT's solution without the full left singular vectors is the last right singular
    vector of the full decomposition (NumPy's), up to sign, with the same singular values."""
    from pipeline.common.projective import build_dlt_system, solve_dlt

    A = build_dlt_system(rng.uniform(0, 640, (n, 2)), rng.uniform(0, 640, (n, 2)))
    H, sv = solve_dlt(A)
    _, s, vt = np.linalg.svd(A, full_matrices=True)
    h = H.ravel()
    assert min(np.linalg.norm(h - vt[-1]), np.linalg.norm(h + vt[-1])) < 1e-10
    assert np.allclose(sv[: len(s)], s) and np.all(sv[len(s) :] == 0)


def test_a_homography_from_twelve_thousand_matches_fits_in_two_gigabytes(tmp_path):
    """Automatic matching of two detailed photographs gives thousands of pairs (ASIFT found
    11 899 on one of the default world's views); the DLT's full left singular vectors for
    12 000 pairs alone are 24 000 x 24 000 (4.3 GB). The fit, refined, runs within a 2 GB limit
    on the process's address space and maps the points within 0.05 px of the true homography's."""
    import os
    import subprocess
    import sys

    from tests.conftest import ROOT

    code = (
        "import resource; resource.setrlimit(resource.RLIMIT_AS, (2 * 2**30,) * 2)\n"
        "import numpy as np\n"
        "from pipeline.vision.geometry import estimate_homography\n"
        "rng = np.random.default_rng(0); p = rng.uniform(0, 640, (12000, 2))\n"
        "H = np.array([[1.1, 0.02, 5.0], [-0.01, 0.95, -3.0], [1e-5, 2e-5, 1.0]])\n"
        "q = p @ H[:2, :2].T + H[:2, 2]; q /= (p @ H[2, :2] + 1.0)[:, None]\n"
        "est = estimate_homography(p, q + rng.normal(0, 0.3, p.shape), refine=True)\n"
        "f = p @ est.H[:2, :2].T + est.H[:2, 2]; f /= (p @ est.H[2, :2] + est.H[2, 2])[:, None]\n"
        "print(est.success, float(np.linalg.norm(f - q, axis=1).max()))\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-800:]
    ok, err = done.stdout.split()
    assert ok == "True" and float(err) < 0.05  # px: the true H's points, 0.3 px noise averaged over 12 000


def test_gold_standard_jacobian_is_the_residuals_derivative(rng):
    """The refinement's exact Jacobian against central differences of its residuals (the
    definition), at a point away from the start, and zero outside its sparsity pattern."""
    from pipeline.common.projective import normalization_transform
    from pipeline.vision.geometry import gold_standard_problem

    H = np.array([[1.1, 0.05, 30.0], [-0.02, 0.95, 12.0], [1e-4, -2e-4, 1.0]])
    p1 = rng.uniform(0, 640, (7, 2))
    p2 = apply_homography(H, p1) + rng.normal(0, 0.5, p1.shape)
    T1, T2 = normalization_transform(p1), normalization_transform(p2)
    n1, n2 = apply_homography(T1, p1), apply_homography(T2, p2)
    Hn = T2 @ H @ np.linalg.inv(T1)
    h0 = Hn.ravel() / np.linalg.norm(Hn)
    residuals, jacobian, _ = gold_standard_problem(h0, n1, n2, T1[0, 0], T2[0, 0])
    x = np.concatenate([rng.normal(0, 0.01, 8), (n1 + rng.normal(0, 0.01, n1.shape)).ravel()])
    e = 1e-6
    numeric = np.column_stack([(residuals(x + e * d) - residuals(x - e * d)) / (2 * e) for d in np.eye(len(x))])
    exact = jacobian(x).toarray()
    assert exact.shape == numeric.shape == (4 * 7, 8 + 2 * 7)
    np.testing.assert_allclose(exact, numeric, rtol=1e-6, atol=1e-6 * np.abs(numeric).max())


def test_local_scale_is_the_square_root_of_the_jacobians_determinant():
    """A homography's local scale against its Jacobian by central differences (the definition)."""
    from pipeline.common.projective import apply_homography, local_jacobian, local_scale

    H = np.array([[2.0, 0.1, 3.0], [0.05, 1.5, 2.0], [1e-3, 2e-4, 1.0]])
    p, e = np.array([100.0, 50.0]), 1e-4
    f = lambda q: apply_homography(H, np.asarray(q)[None])[0]  # noqa: E731
    J = np.column_stack([(f(p + [e, 0]) - f(p - [e, 0])) / (2 * e), (f(p + [0, e]) - f(p - [0, e])) / (2 * e)])
    np.testing.assert_allclose(local_jacobian(H, p), J, rtol=1e-7)
    assert local_scale(H, p) == pytest.approx(float(np.sqrt(abs(np.linalg.det(J)))), rel=1e-7)
    assert local_scale(np.diag([2.0, 2.0, 1.0]), (5.0, 7.0)) == pytest.approx(2.0)


def _look_at(centre, target, x_dir=None) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's ``R, t`` of a camera at ``centre`` looking at ``target`` (x right, y down)."""
    z = np.subtract(target, centre) / np.linalg.norm(np.subtract(target, centre))
    x = np.cross(z, [0.0, 0.0, 1.0]) if x_dir is None else np.asarray(x_dir, float)
    x /= np.linalg.norm(x)
    R = np.array([x, np.cross(z, x), z])
    return R, -R @ np.asarray(centre, float)


def test_floor_coordinates_are_refused_where_mirrored(tmp_path):
    """Floor points projected by OpenCV from a camera above a z-up floor: the coordinates as
    given, and turned half a turn (both negated), are accepted; swapped, or one negated, they
    are a mirror image of the floor, and refused."""
    import cv2

    from pipeline.errors import InputFileError
    from pipeline.stages._inputs import check_floor_handedness

    floor = np.array([[x, y] for x in (0.0, 0.31, 0.62, 0.93) for y in (0.0, 0.31, 0.62)]) + [0.2, 1.0]
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    cameras = [
        _look_at([0.6, -0.5, 1.2], [0.6, 1.5, 0.0]),  # ahead and down
        _look_at([2.5, 0.2, 0.6], [0.6, 1.3, 0.0]),  # low, from the side, diagonally
        _look_at([0.65, 1.3, 1.5], [0.65, 1.3, 0.0], x_dir=[np.cos(1.3), np.sin(1.3), 0.0]),  # straight down, turned
    ]
    floor3 = np.column_stack([floor, np.zeros(len(floor))])
    path = tmp_path / "floor6_world.csv"
    for R, t in cameras:
        assert np.all((R @ floor3.T + t[:, None])[2] > 0)  # every point in front of the camera
        xy = cv2.projectPoints(floor3, cv2.Rodrigues(R)[0], t, K, None)[0][:, 0]
        check_floor_handedness(path, xy, floor, ("X", "Y"))
        check_floor_handedness(path, xy, -floor, ("X", "Y"))
        for mirrored in (floor[:, ::-1], floor * [-1.0, 1.0], floor * [1.0, -1.0]):
            with pytest.raises(InputFileError, match=r"floor6_world.csv: the X, Y coordinates are mirrored"):
                check_floor_handedness(path, xy, mirrored, ("X", "Y"))


def test_the_floor_handedness_holds_for_noisy_clicks_near_the_horizon():
    """A camera 0.3-1.5 m above the floor looking almost level, 4-12 points clicked to 1 px
    anywhere from 0.5 to 30 m away (OpenCV's projection, with a strong barrel in half of the
    sets): points near the horizon are a few pixels apart, yet no set given right is refused,
    and at most 1 % of the swapped or negated ones pass."""
    import cv2

    from pipeline.errors import InputFileError
    from pipeline.stages._inputs import check_floor_handedness

    rng = np.random.default_rng(7)
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    tried = refused = mirrored = passed = 0
    while tried < 300:
        h, n = rng.choice([0.3, 0.8, 1.5]), int(rng.integers(4, 13))
        R, t = _look_at([0.0, 0.0, h], [0.0, 50.0, rng.uniform(0.0, 0.9) * h])
        floor = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(0.5, 30.0, n)])
        floor3 = np.column_stack([floor, np.zeros(n)])
        dist = np.array([-0.35, 0.1, 0, 0, 0]) if tried % 2 else None
        xy = cv2.projectPoints(floor3, cv2.Rodrigues(R)[0], t, K, dist)[0][:, 0] + rng.normal(0, 1.0, (n, 2))
        if np.any((R @ floor3.T + t[:, None])[2] < 0.1) or np.any(xy < 0) or np.any(xy > [639, 479]):
            continue
        tried += 1
        try:
            check_floor_handedness("f.csv", xy, floor, ("X", "Y"))
        except InputFileError:
            refused += 1
        for wrong in (floor[:, ::-1], floor * [-1.0, 1.0]):
            mirrored += 1
            try:
                check_floor_handedness("f.csv", xy, wrong, ("X", "Y"))
                passed += 1
            except InputFileError:
                pass
    assert refused == 0
    assert passed <= 0.01 * mirrored, (passed, mirrored)


def test_the_pair_without_which_the_others_agree_is_the_one_moved():
    """most_discordant on exact correspondences of a known homography with one pair's second
    point moved by 50 px: without it the others are exact (RMS 0 to the DLT's rounding) and
    place it 50 px off, without any other the moved pair is left in and bends the fit, so it is
    the one named; with fewer than 6 pairs there is none."""
    from pipeline.common.projective import apply_homography
    from pipeline.vision.geometry import click_error_px, estimate_homography, most_discordant

    H = np.array([[0.9, 0.2, 30.0], [-0.1, 1.1, 12.0], [3e-4, 2e-4, 1.0]])
    rng = np.random.default_rng(7)
    pts1 = rng.uniform([0, 0], [640, 480], size=(12, 2))
    pts2 = apply_homography(H, pts1)
    for k in (0, 5, 11):
        moved = pts2.copy()
        moved[k] += [30.0, -40.0]
        found, others, own = most_discordant(pts1, moved)
        assert found == k and others < 1e-6 and abs(own - 50.0) < 1e-6  # the others' homography is the true one
    assert most_discordant(pts1[:5], pts2[:5]) is None
    est = estimate_homography(pts1, pts2)
    assert click_error_px(est.residuals_px) < 1e-6 and click_error_px(est.residuals_px[:4]) is None
