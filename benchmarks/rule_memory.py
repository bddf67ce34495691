"""Peak memory of every rule beside the ``mem_mb`` it declares, on the default scene and on a
12-megapixel own-photo scene; and the clean build's wall time beside a baseline commit's.

Run from the repository root:  python benchmarks/rule_memory.py [--baseline REV]   (about 4 minutes)

The 12 MP scene is the default world's photographs (the rendered ``floore`` scene without its
truth) upscaled 6 x to 3840 x 2880, as a phone would take them, with every clicked coordinate
scaled to match (the pixel-centre convention: ``x' = 6 (x + 0.5) - 0.5``). Goal: no job above
the memory it declares, so a scheduler that enforces ``mem_mb`` never kills one. With
``--baseline REV`` the default config's clean build is timed at REV and at the working tree,
alternately, ``--repeats`` times each (goal: no slower than REV).
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _workflow import run_workflow, timed_run  # noqa: E402
from pipeline_speed import declared_memory, peak_memory  # noqa: E402

SCALE = 6  # 640 x 480 -> 3840 x 2880
PIXEL_COLUMNS = {"x", "y", "x1", "y1", "x2", "y2"}


def upscale_scene(src: Path, dst: Path, scale: int = SCALE) -> None:
    """Copy a rendered scene folder without its truth, every image ``scale`` x larger and every
    pixel coordinate of its correspondence files scaled to match."""
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("truth"))
    for image in dst.glob("*.jpg"):
        img = cv2.imread(str(image), cv2.IMREAD_COLOR)
        big = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
        cv2.imwrite(str(image), big, [cv2.IMWRITE_JPEG_QUALITY, 95])
    for table in (dst / "correspondences").glob("*.csv"):
        with table.open(newline="") as f:
            rows = list(csv.DictReader(f))
        fields = list(rows[0])
        for row in rows:
            for key in PIXEL_COLUMNS & set(fields):
                row[key] = f"{scale * (float(row[key]) + 0.5) - 0.5:.4f}"
        with table.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)


def memory_table(title: str, work: Path, configfile: Path | None) -> list[str]:
    declared = declared_memory(configfile)
    rows = [f"| {title}: rule | peak memory (MB) | job time (s) | declared mem_mb | within |", "|---|---:|---:|---:|---|"]
    over = []
    for rule, (mb, secs, _scene) in sorted(peak_memory(work).items(), key=lambda kv: -kv[1][0]):
        ok = mb <= declared.get(rule, 0)
        over += [] if ok else [rule]
        rows.append(f"| {rule} | {mb:.0f} | {secs:.2f} | {declared.get(rule, '')} | {'yes' if ok else 'NO'} |")
    rows.append("")
    rows.append(f"Goal (no job above its declared memory): {'met' if not over else 'NOT met by ' + ', '.join(over)}.")
    return rows


def clean_build(snakefile_root: Path, work: Path) -> float:
    """Wall time of a clean build of ``snakefile_root``'s default config in ``work``."""
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    return timed_run(snakefile_root, work)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", help="a commit to time the clean build against (checked out in a temporary worktree)")
    ap.add_argument("--repeats", type=int, default=3, help="clean builds per side with --baseline")
    args = ap.parse_args()
    print(f"# rule memory, {time.strftime('%Y-%m-%d')}, {platform.machine()}, {os.cpu_count()} cores, OpenCV {cv2.__version__}")
    root = Path(tempfile.mkdtemp(prefix="floore-memory-"))
    try:
        default = root / "default"
        default.mkdir()
        run_workflow(default)
        print()
        print("\n".join(memory_table("default config", default, None)))

        big = root / "big"
        big.mkdir()
        upscale_scene(default / "results" / "floore" / "scene", root / "photos12mp")
        cfg = root / "photos12mp.yaml"
        # the warps and the mosaic of 12 MP views are larger than the default canvas limit
        limits = {s: {"max_output_pixels": 400_000_000} for s in ("homography", "warps", "overhead", "mosaic")}
        scene = {"source": "folder", "path": str(root / "photos12mp")}
        cfg.write_text(yaml.safe_dump({"scenes": {"photos12mp": scene}, **limits}))
        run_workflow(big, configfile=cfg)
        print()
        print("\n".join(memory_table("12 MP folder scene (3840 x 2880)", big, cfg)))

        if args.baseline:
            tree = root / "baseline"
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), args.baseline], check=True, capture_output=True)
            try:
                times: dict[str, list[float]] = {args.baseline: [], "working tree": []}
                for _ in range(args.repeats):  # alternate, so drift of the machine hits both sides
                    times[args.baseline].append(clean_build(tree, root / "b"))
                    times["working tree"].append(clean_build(ROOT, root / "w"))
            finally:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], capture_output=True)
            print()
            print("| clean build, default config | median (s) | runs (s) |")
            print("|---|---:|---|")
            for name, ts in times.items():
                print(f"| {name} | {statistics.median(ts):.1f} | {', '.join(f'{t:.1f}' for t in ts)} |")
            base, ours = (statistics.median(ts) for ts in times.values())
            verdict = "met" if ours <= base * 1.03 else f"NOT met ({100 * (ours / base - 1):.0f} % slower)"
            print(f"\nGoal (no slower than {args.baseline}, within 3 % timing noise): {verdict}.")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
