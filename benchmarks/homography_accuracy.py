"""Homography accuracy against the theoretical limit (Hartley & Zisserman, 2nd ed., §5.1.4).

For N correspondences with Gaussian noise sigma in both images, the maximum-likelihood (gold
standard) estimate leaves an expected RMS residual per coordinate of
``sigma * sqrt(1 - (8 + 2N) / (4N))`` (H&Z result 5.2 with d = 8 + 2N parameters and 4N
measurements). This prints, over random well-conditioned trials: that bound; the RMS residual of
our refined fit (geometric error per coordinate, from the Sampson approximation); and the RMS
error of each estimate (our DLT, our refined fit, cv2.findHomography) against the true H over a
pixel grid. A second table times the refinement: SciPy's trust-region solver given the exact
sparse Jacobian (``gold_standard_problem``, what the pipeline runs) beside the same solver
estimating it by finite differences over its sparsity pattern, on one problem each, with the
largest difference of the two fits over the pixel grid.

Run from the repository root:  python benchmarks/homography_accuracy.py [--trials 200]
Goal: refined residual within 2 % of the bound, and H error no worse than OpenCV's.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.common.projective import apply_homography, normalization_transform  # noqa: E402
from pipeline.vision.geometry import estimate_homography, gold_standard_problem  # noqa: E402


def sampson_sq(H: np.ndarray, p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
    """First-order geometric error (squared, both images) per correspondence (H&Z eq. 4.12)."""
    X = np.column_stack([p1, np.ones(len(p1))])
    hx = X @ H.T
    u, v = p2[:, 0], p2[:, 1]
    e = np.column_stack([u * hx[:, 2] - hx[:, 0], v * hx[:, 2] - hx[:, 1]])
    out = np.empty(len(p1))
    for i in range(len(p1)):
        J = np.array(
            [
                [u[i] * H[2, 0] - H[0, 0], u[i] * H[2, 1] - H[0, 1], hx[i, 2], 0.0],
                [v[i] * H[2, 0] - H[1, 0], v[i] * H[2, 1] - H[1, 1], 0.0, hx[i, 2]],
            ]
        )
        out[i] = e[i] @ np.linalg.solve(J @ J.T, e[i])
    return out


def trial(rng, n: int, sigma: float):
    src = np.array([[0, 0], [639, 0], [639, 479], [0, 479]], np.float32)
    H = cv2.getPerspectiveTransform(src, src + rng.uniform(-60, 60, (4, 2)).astype(np.float32))
    x1 = rng.uniform([0, 0], [640, 480], (n, 2))
    x2 = apply_homography(H, x1)
    p1 = x1 + rng.normal(0, sigma, x1.shape)
    p2 = x2 + rng.normal(0, sigma, x2.shape)
    grid = np.array([[x, y] for x in range(0, 640, 32) for y in range(0, 480, 32)], float)

    def h_err(Hest):
        return np.sqrt(np.mean(np.sum((apply_homography(Hest, grid) - apply_homography(H, grid)) ** 2, axis=1)))

    dlt = estimate_homography(p1, p2).H
    ml = estimate_homography(p1, p2, refine=True).H
    cvh, _ = cv2.findHomography(p1, p2, 0)
    res = np.sqrt(np.sum(sampson_sq(ml, p1, p2)) / (4 * n))
    return res, h_err(dlt), h_err(ml), h_err(cvh)


def refinement_times(rng, n: int, sigma: float, repeats: int = 7) -> tuple[float, float, float]:
    """Median seconds of the gold-standard refinement of one noisy ``n``-point problem with
    the exact Jacobian and with SciPy's finite differences over its pattern, and the largest
    distance (px, over a pixel grid) between the two fitted homographies."""
    import time

    from scipy.optimize import least_squares

    src = np.array([[0, 0], [639, 0], [639, 479], [0, 479]], np.float32)
    H = cv2.getPerspectiveTransform(src, src + rng.uniform(-60, 60, (4, 2)).astype(np.float32))
    x1 = rng.uniform([0, 0], [640, 480], (n, 2))
    p1 = x1 + rng.normal(0, sigma, x1.shape)
    p2 = apply_homography(H, x1) + rng.normal(0, sigma, x1.shape)
    T1, T2 = normalization_transform(p1), normalization_transform(p2)
    n1, n2 = apply_homography(T1, p1), apply_homography(T2, p2)
    Hn0 = T2 @ estimate_homography(p1, p2).H @ np.linalg.inv(T1)
    residuals, jacobian, unpack = gold_standard_problem(Hn0.ravel() / np.linalg.norm(Hn0), n1, n2, T1[0, 0], T2[0, 0])
    x0 = np.concatenate([np.zeros(8), n1.ravel()])
    settings = dict(method="trf", x_scale="jac", xtol=1e-12, ftol=1e-12, max_nfev=100)
    sides = {"exact": dict(jac=jacobian), "differences": dict(jac="2-point", jac_sparsity=jacobian(x0) != 0)}
    fits, secs = {}, {}
    for name, jac in sides.items():
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            sol = least_squares(residuals, x0, **jac, **settings)
            times.append(time.perf_counter() - t0)
        Hn, _ = unpack(sol.x)
        fits[name], secs[name] = np.linalg.inv(T2) @ Hn @ T1, float(np.median(times))
    grid = np.array([[x, y] for x in range(0, 640, 32) for y in range(0, 480, 32)], float)
    gap = float(np.max(np.linalg.norm(apply_homography(fits["exact"], grid) - apply_homography(fits["differences"], grid), axis=1)))
    return secs["exact"], secs["differences"], gap


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--sigma", type=float, default=1.0)
    args = ap.parse_args()
    rng = np.random.default_rng(20261213)
    print(f"# homography accuracy, sigma = {args.sigma} px in both images, {args.trials} trials per N")
    print()
    print(
        "| N | bound residual (px) | ML residual (px) | ratio | H error DLT (px) | H error ML (px) | H error cv2 (px) | goals met |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---|")
    for n in (8, 20, 50):
        rows = np.array([trial(rng, n, args.sigma) for _ in range(args.trials)])
        res = np.sqrt(np.mean(rows[:, 0] ** 2))
        bound = args.sigma * np.sqrt(1 - (8 + 2 * n) / (4 * n))
        h_dlt, h_ml, h_cv = np.sqrt(np.mean(rows[:, 1:] ** 2, axis=0))
        ok = abs(res / bound - 1) <= 0.02 and h_ml <= h_cv
        print(
            f"| {n} | {bound:.4f} | {res:.4f} | {res / bound:.3f} | {h_dlt:.4f} | {h_ml:.4f} | {h_cv:.4f} | {'yes' if ok else 'NO'} |"
        )
    print()
    print("| N | refinement, exact Jacobian (ms) | refinement, finite differences (ms) | speed-up | largest fit difference (px) |")
    print("|---:|---:|---:|---:|---:|")
    for n in (12, 200, 1500):
        exact, differences, gap = refinement_times(rng, n, args.sigma)
        print(f"| {n} | {1e3 * exact:.1f} | {1e3 * differences:.1f} | {differences / exact:.1f} | {gap:.1e} |")


if __name__ == "__main__":
    main()
