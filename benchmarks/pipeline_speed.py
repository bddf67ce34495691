"""Pipeline speed on this machine: clean build, no-op rerun, one-value change per stage, peak memory per rule, scaling with scenes, and warp throughput beside OpenCV.

Run from the repository root:  python benchmarks/pipeline_speed.py   (about 10 minutes on 2 cores)
Goals: clean build of the default pipeline < 60 s on 2 cores, no-op rerun < 3 s, peak memory of
any rule < 1 GB, ``warp_image`` >= 0.9 x the throughput of ``cv2.warpPerspective`` on a
12-megapixel image. Peak memory is each job's own ``ru_maxrss``, written on the last line of its
log. The scaling table builds 1, 2, 4 and 8 Floor-E scenes (seeds 0..n-1) from scratch.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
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

from pipeline.vision.warp import warp_image, warped_canvas  # noqa: E402

#: one value changed per stage, applied one after another to the built default config, so that
#: each run sees exactly one changed value
ONE_VALUE_CHANGES = [
    ("render", "noise_sigma", 1.6),
    ("correspondences", "collinearity_tol", 0.002),
    ("homography", "refine", False),
    ("warps", "h1", [[1.0, 0.0, 0.0], [0.0, 2.5, 0.0], [0.0, 0.0, 1.0]]),
    ("overhead", "px_per_m", 350.0),
    ("mosaic", "blending", "multiband"),
    ("objects", "threshold", 32.0),
    ("calibration", "winx", 4),
    ("render_worksheet", "noise_sigma", 2.5),
    ("worksheet", "min_area_px", 160),
    ("arm", "rim_tol_cm", 0.002),
    ("control", "design_settling_time_s", 0.45),
]

DONE = re.compile(r"done in ([0-9.]+) s, peak memory ([0-9.]+) MB$")


def smk(work: Path, *args: str, configfile: Path | None = None) -> tuple[float, int]:
    """Run the workflow in ``work``; return the wall time and the number of jobs it ran."""
    t0 = time.perf_counter()
    proc = run_workflow(work, *args, configfile=configfile)
    secs = time.perf_counter() - t0
    jobs = sum(1 for line in proc.stderr.splitlines() if line.startswith("Finished jobid") and "Rule: all)" not in line)
    return secs, jobs


def declared_memory(configfile: Path | None = None) -> dict[str, int]:
    """Each stage's declared ``mem_mb`` (the largest over the config's scenes), from the plan the
    Snakefile derives its rules from."""
    from pipeline.io import read_yaml
    from pipeline.workflow.plan import Plan
    from pipeline.workflow.registry import load_config

    cfg = load_config(read_yaml(configfile or ROOT / "config.yaml"))
    plan = Plan(cfg, ROOT, ROOT)
    return {s.name: max(plan.mem_mb(s, n) for n in plan.scenes_of(s)) for s in plan.stages.values() if plan.scenes_of(s)}


def peak_memory(work: Path) -> dict[str, tuple[float, float, str]]:
    """Per rule, over all scenes: the largest peak resident memory (MB) and its run time, from the
    last line of each job's log (``done in T s, peak memory M MB``)."""
    peaks: dict[str, tuple[float, float, str]] = {}
    for log_file in sorted((work / "logs").glob("*/*.log")):
        lines = log_file.read_text().strip().splitlines()
        m = DONE.search(lines[-1]) if lines else None
        if not m:
            continue
        rule, scene = log_file.stem, log_file.parent.name
        secs, mb = float(m.group(1)), float(m.group(2))
        if rule not in peaks or mb > peaks[rule][0]:
            peaks[rule] = (mb, secs, scene)
    return peaks


def pipeline_rows(work: Path) -> tuple[list[tuple[str, float, int, float]], Path]:
    """Clean build, no-op and the one-value changes of the default config, in ``work``."""
    clean = smk(work)
    noop = smk(work)
    rows = [("clean build (default config)", *clean, 60.0), ("no-op rerun", *noop, 3.0)]
    cfg = yaml.safe_load((ROOT / "config.yaml").read_text())
    changed = work.parent / "changed.yaml"
    for section, key, value in ONE_VALUE_CHANGES:
        cfg[section][key] = value
        changed.write_text(yaml.safe_dump(cfg, sort_keys=False))
        rows.append((f"one-value change: {section}.{key}", *smk(work, configfile=changed), float("nan")))
    return rows, work


def scaling_rows(counts: list[int], root: Path) -> list[tuple[int, float, int]]:
    """Clean builds of 1, 2, 4, 8 Floor-E scenes (different seeds) with --cores 2."""
    base = yaml.safe_load((ROOT / "config.yaml").read_text())
    rows = []
    for n in counts:
        cfg = dict(base)
        cfg["scenes"] = {f"floore{i}": {"source": "synthetic", "kind": "floore", "seed": i} for i in range(n)}
        work = root / f"scaling{n}"
        work.mkdir()
        path = root / f"scaling{n}.yaml"
        path.write_text(yaml.safe_dump(cfg, sort_keys=False))
        rows.append((n, *smk(work, configfile=path)))
    return rows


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
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scaling", default="1,2,4,8", help="scene counts for the scaling table ('' to skip)")
    ap.add_argument("--skip-pipeline", action="store_true", help="only the warp throughput table")
    args = ap.parse_args()
    print(
        f"# pipeline speed, {time.strftime('%Y-%m-%d')}, {platform.machine()}, {os.cpu_count()} cores, OpenCV {cv2.__version__}"
    )
    if not args.skip_pipeline:
        root = Path(tempfile.mkdtemp(prefix="floore-bench-"))
        try:
            work = root / "default"
            work.mkdir()
            print()
            print("| measurement | seconds | jobs run | goal | met |")
            print("|---|---:|---:|---:|---|")
            rows, _ = pipeline_rows(work)
            for name, secs, jobs, goal in rows:
                met = "n/a" if np.isnan(goal) else ("yes" if secs < goal else "NO")
                print(f"| {name} | {secs:.2f} | {jobs} | {'' if np.isnan(goal) else f'< {goal:g}'} | {met} |")
            # peak memory of the final state's jobs: every rule of both scenes has run at least once
            print()
            print("| rule | peak memory (MB) | scene | job time (s) | declared mem_mb | goal < 1000 MB |")
            print("|---|---:|---|---:|---:|---|")
            declared = declared_memory()
            for rule, (mb, secs, scene) in sorted(peak_memory(work).items(), key=lambda kv: -kv[1][0]):
                met = "yes" if mb < 1000 else "NO"
                over = " (over its declared memory)" if mb > declared.get(rule, 0) else ""
                print(f"| {rule} | {mb:.0f} | {scene} | {secs:.2f} | {declared.get(rule, '')}{over} | {met} |")
            counts = [int(c) for c in args.scaling.split(",") if c.strip()]
            if counts:
                print()
                print("| Floor-E scenes, --cores 2 | seconds | jobs | ratio to 1 scene | seconds per scene |")
                print("|---:|---:|---:|---:|---:|")
                scaling = scaling_rows(counts, root)
                one = scaling[0][1] / scaling[0][0]
                for n, secs, jobs in scaling:
                    print(f"| {n} | {secs:.1f} | {jobs} | {secs / one:.2f} | {secs / n:.1f} |")
        finally:
            shutil.rmtree(root, ignore_errors=True)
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
