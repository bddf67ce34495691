"""Pipeline speed on this machine: clean build, no-op rerun, one-value change, and warp
throughput beside OpenCV.

Run from the repository root:  python benchmarks/pipeline_speed.py
Goals: clean build of the default pipeline < 60 s on 2 cores, no-op rerun < 3 s,
``warp_image`` >= 0.9 x the throughput of ``cv2.warpPerspective`` on a 12-megapixel image.
"""

from __future__ import annotations

import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.warp import warp_image, warped_canvas  # noqa: E402


def smk(work: Path, *args: str) -> float:
    cmd = [
        sys.executable,
        "-m",
        "snakemake",
        "-s",
        str(ROOT / "Snakefile"),
        "-d",
        str(work),
        "--cores",
        "2",
        "-q",
        *args,
    ]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=dict(os.environ, CI="1"))
    return time.perf_counter() - t0


def pipeline_rows() -> list[tuple[str, float, float]]:
    work = Path(tempfile.mkdtemp(prefix="floore-bench-"))
    try:
        clean = smk(work)
        noop = smk(work)
        cfg = yaml.safe_load((ROOT / "config.yaml").read_text())
        cfg["warps"]["h1"][1][1] = 2.5
        changed = work / "changed.yaml"
        changed.write_text(yaml.safe_dump(cfg))
        one = smk(work, "--configfile", str(changed))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return [
        ("clean build (default config)", clean, 60.0),
        ("no-op rerun", noop, 3.0),
        ("one-value change (warps.h1)", one, float("nan")),
    ]


def numpy_warp(img: np.ndarray, M: np.ndarray, width: int, height: int, chunk: int = 256) -> np.ndarray:
    """A plain numpy inverse-mapping warp (bilinear), the textbook reference implementation."""
    Minv = np.linalg.inv(M)
    out = np.zeros((height, width, img.shape[2]), np.uint8)
    h, w = img.shape[:2]
    for r0 in range(0, height, chunk):
        gy, gx = np.mgrid[r0 : min(height, r0 + chunk), 0:width].astype(np.float64)
        X = Minv[0, 0] * gx + Minv[0, 1] * gy + Minv[0, 2]
        Y = Minv[1, 0] * gx + Minv[1, 1] * gy + Minv[1, 2]
        W = Minv[2, 0] * gx + Minv[2, 1] * gy + Minv[2, 2]
        u, v = X / W, Y / W
        ok = (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
        u0 = np.clip(np.floor(u).astype(np.int64), 0, w - 2)
        v0 = np.clip(np.floor(v).astype(np.int64), 0, h - 2)
        fu, fv = (u - u0)[..., None], (v - v0)[..., None]
        val = (
            img[v0, u0] * (1 - fu) * (1 - fv)
            + img[v0, u0 + 1] * fu * (1 - fv)
            + img[v0 + 1, u0] * (1 - fu) * fv
            + img[v0 + 1, u0 + 1] * fu * fv
        )
        block = np.where(ok[..., None], np.rint(val), 0).astype(np.uint8)
        out[r0 : r0 + len(block)] = block
    return out


def warp_rows(repeats: int = 9) -> list[tuple[str, float]]:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, size=(3000, 4000, 3), dtype=np.uint8)  # 12 MP colour
    H = np.array([[0.95, 0.05, 30.0], [-0.03, 1.02, 20.0], [1e-5, 2e-5, 1.0]])
    canvas = warped_canvas(img.shape, H, max_pixels=10**9, include_frame=img.shape)
    M = canvas.translation() @ H
    mp = canvas.n_pixels / 1e6

    fns = {
        "ours": lambda: warp_image(img, H, max_pixels=10**9),
        "cv2": lambda: cv2.warpPerspective(img, M, (canvas.width, canvas.height), flags=cv2.INTER_LINEAR),
    }
    t0 = time.perf_counter()
    numpy_warp(img, M, canvas.width, canvas.height)
    t_np = time.perf_counter() - t0  # once: it is slow
    times = {k: [] for k in fns}
    for _ in range(repeats):  # interleaved, so that machine noise hits both alike
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    t_ours, t_cv = min(times["ours"]), min(times["cv2"])
    return [("warp_image", mp / t_ours), ("cv2.warpPerspective", mp / t_cv), ("plain numpy inverse map", mp / t_np)]


def main() -> None:
    print(
        f"# pipeline speed, {time.strftime('%Y-%m-%d')}, {platform.machine()}, {os.cpu_count()} cores, OpenCV {cv2.__version__}"
    )
    print()
    print("| measurement | seconds | goal | met |")
    print("|---|---:|---:|---|")
    for name, secs, goal in pipeline_rows():
        met = "n/a" if np.isnan(goal) else ("yes" if secs < goal else "NO")
        print(f"| {name} | {secs:.2f} | {'' if np.isnan(goal) else f'< {goal:g}'} | {met} |")
    print()
    rows = warp_rows()
    cv_rate = rows[1][1]  # the OpenCV row
    print("| warp, 12 MP colour, bilinear | MP/s | ratio to OpenCV | warp_image goal >= 0.9 |")
    print("|---|---:|---:|---|")
    for name, rate in rows:
        ratio = rate / cv_rate
        met = ("yes" if ratio >= 0.9 else "NO") if name == "warp_image" else "n/a"
        print(f"| {name} | {rate:.1f} | {ratio:.2f} | {met} |")


if __name__ == "__main__":
    main()
