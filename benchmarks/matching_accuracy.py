"""Automatic plane correspondences: our matcher's settings beside plain OpenCV, on every pair
that can be scored.

Run from the repository root:  python benchmarks/matching_accuracy.py   (about 3 minutes)

Pairs: the Oxford graffiti pair (``../shared/data/oxford_affine``, a real viewpoint change with a
published homography), and the default world's floor pairs floor2 -> floor3 (§2.3) and
floor6 -> floor7 (§3, with objects standing on the floor), rendered here (their true plane
homographies and object masks are in the truth). Scores: the mean error of the four image
corners (the Oxford benchmark's measure) for graffiti, the RMS transfer error over a 16-px grid
of the source image for the floor pairs, and the inliers that fall on a solid object (goal: 0).
"Plain OpenCV" is SIFT + ratio test 0.8 + ``cv2.findHomography(RANSAC, 3 px)``, the reference in
``../shared/data/README.md``. Goals: ours at least as accurate as plain OpenCV on every scored
pair; on the floor pairs within 0.5 px RMS of the true homography, with no inlier on an object.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _workflow import run_workflow  # noqa: E402

from pipeline import io  # noqa: E402
from pipeline.common.projective import apply_homography  # noqa: E402
from pipeline.vision.detection import score_floor_homography  # noqa: E402
from pipeline.vision.matching import MatchingError, match_plane, photometric_refine  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "oxford_affine"

#: (name, detector, contrast threshold, robust method, threshold px, photometric refinement);
#: each is followed by the gold-standard refit of its inliers
VARIANTS = [
    ("sift, MAGSAC++ 1.5 px", "sift", 0.04, "usac_magsac", 1.5, False),
    ("sift ct 0.01, MAGSAC++ 1.5 px", "sift", 0.01, "usac_magsac", 1.5, False),
    ("asift, MAGSAC++ 1.5 px", "asift", 0.04, "usac_magsac", 1.5, False),
    ("asift ct 0.01, MAGSAC++ 1.0 px", "asift", 0.01, "usac_magsac", 1.0, False),
    ("asift ct 0.01, MAGSAC++ 1.5 px", "asift", 0.01, "usac_magsac", 1.5, False),
    ("asift ct 0.01, MAGSAC++ 3 px", "asift", 0.01, "usac_magsac", 3.0, False),
    ("asift ct 0.01, RANSAC 1.5 px", "asift", 0.01, "ransac", 1.5, False),
    ("asift ct 0.01, MAGSAC++ 1.5 px + direct alignment", "asift", 0.01, "usac_magsac", 1.5, True),
    # the planes fitted in turn and the guided matching (correspondences.auto.planes, guided_radius_px)
    ("asift ct 0.01, MAGSAC++ 1.5 px, 3 planes", "asift", 0.01, "usac_magsac", 1.5, False, {"planes": 3}),
    ("asift ct 0.01, MAGSAC++ 1.5 px, 3 planes, guided 3 px (default)", "asift", 0.01, "usac_magsac", 1.5, False,
     {"planes": 3, "guided_radius_px": 3.0}),
]


def plain_opencv(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray | None, int, int]:
    sift = cv2.SIFT_create()
    k1, d1 = sift.detectAndCompute(cv2.cvtColor(a, cv2.COLOR_RGB2GRAY), None)
    k2, d2 = sift.detectAndCompute(cv2.cvtColor(b, cv2.COLOR_RGB2GRAY), None)
    good = [p[0] for p in cv2.BFMatcher().knnMatch(d1, d2, k=2) if len(p) == 2 and p[0].distance < 0.8 * p[1].distance]
    if len(good) < 4:
        return None, len(good), 0
    src = np.float64([k1[m.queryIdx].pt for m in good])
    dst = np.float64([k2[m.trainIdx].pt for m in good])
    H, mask = cv2.findHomography(src, dst, cv2.RANSAC, 3.0)
    return H, len(good), int(mask.sum()) if mask is not None else 0


def corner_error(H, H_true, shape) -> float:
    h, w = shape[:2]
    c = np.float64([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]])
    return float(np.mean(np.linalg.norm(apply_homography(H, c) - apply_homography(H_true, c), axis=1)))


def pairs(scene: Path):
    out = []
    if DATA.is_dir():
        S = np.diag([0.5, 0.5, 1.0])
        H = S @ np.loadtxt(DATA / "H1to2p_fullres.txt") @ np.linalg.inv(S)
        out.append(("graf1 -> graf2", io.read_image(DATA / "graf1.png"), io.read_image(DATA / "graf2.png"), H, None, corner_error))
    truth = io.read_json(scene / "truth" / "floore.json")
    masks = io.read_masks(scene / "truth" / "object_masks.npz")
    solids = np.zeros(io.read_image(scene / "floor6.jpg").shape[:2], bool)
    for o in truth["objects"]:
        if o["solid"]:
            solids |= masks[f"floor6/{o['name']}"]
    for a, b, key, mask in (("floor2", "floor3", "floor3_from_floor2", None), ("floor6", "floor7", "floor7_from_floor6", solids)):
        H = np.asarray(truth["homographies"][key])
        out.append((f"{a} -> {b}", io.read_image(scene / f"{a}.jpg"), io.read_image(scene / f"{b}.jpg"), H, mask, score_floor_homography))
    return out


def on_objects(src: np.ndarray, mask) -> str:
    if mask is None:
        return "n/a"
    p = np.clip(np.round(src).astype(int), 0, [mask.shape[1] - 1, mask.shape[0] - 1])
    return str(int(mask[p[:, 1], p[:, 0]].sum()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", type=Path, help="a rendered scene folder to reuse (results/<scene>/scene)")
    args = ap.parse_args()
    print(f"# matching accuracy, {time.strftime('%Y-%m-%d')}, {platform.machine()}, {os.cpu_count()} cores, OpenCV {cv2.__version__}")
    root = Path(tempfile.mkdtemp(prefix="floore-matching-"))
    try:
        scene = args.scene
        if scene is None:
            cfg = root / "c.yaml"
            cfg.write_text(yaml.safe_dump({"scenes": {"floore": {"source": "synthetic"}}}))
            run_workflow(root, "results/floore/scene/floor1.jpg", configfile=cfg)
            scene = root / "results" / "floore" / "scene"
        print()
        print("| pair | method | matches | inliers | on objects | error (px) | seconds |")
        print("|---|---|---:|---:|---:|---:|---:|")
        verdicts = []
        for name, a, b, H_true, mask, score in pairs(scene):
            t0 = time.perf_counter()
            H, n, k = plain_opencv(a, b)
            ref = score(H, H_true, a.shape) if H is not None else float("inf")
            print(f"| {name} | plain OpenCV | {n} | {k} | | {ref:.3f} | {time.perf_counter() - t0:.2f} |")
            for label, det, ct, method, thr, photometric, *extra in VARIANTS:
                t0 = time.perf_counter()
                try:
                    H, fit = match_plane(
                        a, b, detector=det, ratio=0.8, contrast_threshold=ct, max_pixels=None, method=method,
                        threshold_px=thr, min_matches=8, min_inliers=8, section="benchmark", **(extra[0] if extra else {}),
                    )  # fmt: skip
                    if photometric:
                        H, _ = photometric_refine(a, b, H, fit, threshold_px=thr)
                except MatchingError as err:
                    print(f"| {name} | {label} | | | | failed: {err} | {time.perf_counter() - t0:.2f} |")
                    verdicts.append((label, name, False))
                    continue
                e = score(H, H_true, a.shape)
                print(
                    f"| {name} | {label} | {len(fit.src)} | {fit.n_inliers} | {on_objects(fit.src[fit.inliers], mask)} "
                    f"| {e:.3f} | {time.perf_counter() - t0:.2f} |"
                )
                verdicts.append((label, name, e <= ref))
        print()
        for label in (v[0] for v in VARIANTS):
            lost = [p for lab, p, ok in verdicts if lab == label and not ok]
            print(f"Goal (at least as accurate as plain OpenCV on every pair), {label}: {'met' if not lost else 'NOT met on ' + ', '.join(lost)}.")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
